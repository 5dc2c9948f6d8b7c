"""The ``vegetrack`` command line: parse, call, map errors to exit codes. Nothing else.

Each subcommand lives in ``replay/commands/<name>.py`` with ``add_arguments(parser)``
and ``run(args) -> int``. Modules are imported only when their command runs, so
``vegetrack info`` does not pay for onnxruntime or rerun.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import types
from collections.abc import Sequence
from typing import NoReturn

from tracking.errors import VegetrackError

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "simulate": ("replay.commands.simulate", "render a synthetic field pass with exact ground truth"),
    "simulate-season": ("replay.commands.simulate_season", "simulate one field driven on several dates"),
    "info": ("replay.commands.info", "describe a drive: format, topics, counts, rates, damage"),
    "segment": ("replay.commands.segment", "segment plants in images or a drive; write overlays and RLE"),
    "track": ("replay.commands.track", "segment and track a drive; write KITTI MOTS tracks.txt"),
    "replay": ("replay.commands.replay", "replay a drive into plant tables, a spray log and a Rerun file"),
    "audit": ("replay.commands.audit", "audit a replay's spray log, optionally against ground truth"),
    "evaluate": ("replay.commands.evaluate", "HOTA/CLEAR/Identity and spray metrics of tracks vs ground truth"),
    "compare": ("replay.commands.compare", "compare one field's passes across dates: plant by plant growth"),
    "evaluate-seg": ("replay.commands.evaluate_seg", "COCO AP/AP50/AP75 of predicted masks vs ground truth"),
    "report": ("replay.commands.report", "one self-contained HTML report of a replay or compare output folder"),
    "batch": ("replay.commands.batch", "replay many drives on a Dask cluster into one partitioned Parquet dataset"),
}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def _build(argv: Sequence[str]) -> tuple[argparse.ArgumentParser, types.ModuleType | None]:
    parser = _Parser(prog="vegetrack", description="Replay, segment and track vegetable plants in robot drives.")
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    chosen = next((a for a in argv if not a.startswith("-")), None)
    module = None
    for name, (modname, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        if name == chosen:
            module = importlib.import_module(modname)
            module.add_arguments(p)
    return parser, module


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser, module = _build(argv)
    args = parser.parse_args(argv)
    if args.version:
        from importlib.metadata import version

        print(f"vegetrack {version('vegetrack')}")
        return 0
    if module is None:
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(module.run(args) or 0)
    except VegetrackError as e:
        sys.stderr.write(f"vegetrack {args.command}: error: {e}\n")
        return e.exit_code
    except KeyboardInterrupt:
        sys.stderr.write(f"vegetrack {args.command}: interrupted\n")
        return 130
    except BrokenPipeError:
        return 1


def entry() -> None:
    """The console script: :func:`main` with the allocator tuned for frames, then exit.

    After Ctrl-C the outputs are already cleaned up; the process then leaves with ``os._exit`` so that
    native thread pools (OpenCV, Arrow) caught mid-call cannot abort the interpreter's shutdown.
    """
    from replay.allocator import tune_malloc

    tune_malloc()
    code = main()
    if code == 130:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    raise SystemExit(code)


if __name__ == "__main__":
    entry()
