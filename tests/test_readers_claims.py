"""The acceptance of issue 16: crafted files under 10 kB, one per size claim, through every command: exit 0
(damage reported) or 2, under 2 s, resident memory within 100 MB of a clean run (analysis.claims)."""

from __future__ import annotations

from analysis.claims import failures, run_child

COMMANDS = {"info", "segment", "track", "replay", "evaluate"}


def test_every_command_survives_every_crafted_claim():
    rows = run_child(timeout_s=300)
    assert {r["command"] for r in rows} == COMMANDS
    assert len({r["file"] for r in rows}) == 12
    assert failures(rows) == []
    # the claims are reported, not silently accepted
    warned = {r["file"] for r in rows if r["command"] == "replay" and r["stderr"]}
    assert {"mcap-lz4-chunk-6GiB", "ros1-chunk-4GiB", "gt-10000x10000-full"} <= warned
