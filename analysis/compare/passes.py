"""A pass of the field: its plants' field positions and its date, from a replay output folder or a batch dataset.

- :func:`load_pass`: ``RUN/plants.parquet`` of a ``vegetrack replay`` folder; ``run`` is the folder as given.
- :func:`load_dataset_passes`: one field's passes of a ``vegetrack batch`` dataset, read lazily from its hive
  partitions ``DATASET/plants/field=F/date=D/pass=P/part-0.parquet``; ``run`` is the pass id ``P`` (the
  manifest's ``pass``) and the date is the partition's.

Both build the same :class:`Pass` records (:func:`_as_pass`), so ``compare`` treats them alike.
"""

from __future__ import annotations

import datetime as dt
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import polars as pl

from analysis.batch.dataset import MANIFEST, PassKey, is_complete, safe_name
from analysis.batch.manifest import pass_key, read_manifest
from tracking.errors import InputError

KEEP = ("plant_id", "along_m", "across_m", "area_cm2", "ratio")
ROW = "row"  # the crop row a plant is on (-1: none found); older or foreign tables may lack it
HIVE = {"field": pl.String, "date": pl.String, "pass": pl.String}  # a field named "3" stays text


@dataclass(frozen=True, eq=False)
class Pass:
    run: str  # the folder as given, or the dataset's pass id
    date: dt.date
    plants: pl.DataFrame  # plant_id, along_m, across_m, area_cm2, ratio, [row,] fd_*  (with a field position)
    t_ns: int  # first sighting

    @property
    def xy(self) -> np.ndarray:
        return self.plants.select("along_m", "across_m").to_numpy().astype(np.float64)

    @property
    def on_rows(self) -> np.ndarray:
        """Which plants the replay put on a crop row (all, where the table has no ``row``)."""
        if ROW not in self.plants.columns:
            return np.ones(self.plants.height, bool)
        return self.plants[ROW].fill_null(-1).to_numpy() >= 0

    @property
    def fd_columns(self) -> list[str]:
        return [c for c in self.plants.columns if c.startswith("fd_")]


def parse_date(text: str) -> dt.date:
    try:
        return dt.date.fromisoformat(text.strip())
    except ValueError:
        raise InputError(f"--dates: {text!r} is not a date (YYYY-MM-DD)") from None


def _columns(names: list[str], where: Path) -> list[str]:
    """The columns a pass needs (``KEEP``, ``first_t_ns``, ``fd_*`` in order), or one line naming the file."""
    missing = [c for c in (*KEEP, "first_t_ns") if c not in names]
    if missing:
        raise InputError(f"{where}: not a vegetrack plants table (no {', '.join(missing)})")
    fds = sorted((c for c in names if c.startswith("fd_")), key=lambda c: int(c[3:]))
    return [*KEEP, "first_t_ns", *([ROW] if ROW in names else []), *fds]


def _as_pass(run: str, table: pl.DataFrame, date: dt.date | None, where: str) -> Pass:
    """A plants table (``_columns``) as a pass; ``date`` None: the UTC day of its first sighting."""
    fds = [c for c in table.columns if c.startswith("fd_")]
    located = table.filter(pl.col("along_m").is_not_null() & pl.col("across_m").is_not_null())
    if table.height == 0:
        raise InputError(f"{where}: no plants: the pass tracked none")
    if located.height == 0:
        raise InputError(
            f"{where}: no field positions (along_m is null for all {table.height} plants: replayed without motion); "
            "replay it with odometry or --motion image"
        )
    t_ns = table["first_t_ns"].drop_nulls().to_numpy()
    if date is None:
        if len(t_ns) == 0:
            raise InputError(f"{where}/plants.parquet: no timestamps to date the pass by; give --dates")
        date = dt.datetime.fromtimestamp(int(t_ns.min()) / 1e9, dt.timezone.utc).date()
    row = [pl.col(ROW).cast(pl.Int64)] if ROW in table.columns else []
    plants = located.select(*KEEP, *row, *fds).with_columns(pl.col("plant_id").cast(pl.Int64))
    return Pass(run=run, date=date, plants=plants, t_ns=int(t_ns.min()) if len(t_ns) else 0)


def load_pass(run: str, date: dt.date | None = None) -> Pass:
    """Read ``run/plants.parquet``; the date is the UTC day of the first sighting unless given."""
    path = Path(run) / "plants.parquet"
    if not path.is_file():
        if (Path(run) / MANIFEST).is_file():
            raise InputError(f"{run}: a batch dataset, not a replay output: give --field ({field_list(Path(run))})")
        raise InputError(f"{run}: not a replay output (no plants.parquet)")
    try:
        table = pl.read_parquet(path)
    except Exception as e:  # a damaged or foreign file: one line, not a traceback
        raise InputError(f"{path}: cannot read: {e}") from e
    return _as_pass(run, table.select(_columns(table.columns, path)), date, run)


def dataset_passes(root: Path) -> dict[str, list[PassKey]]:
    """The dataset's passes by field: every pass its manifest points at whose partitions are complete.

    The manifest decides, as for ``vegetrack batch``: partitions it does not record (a batch killed, or
    one still running) are not passes yet.
    """
    if not (root / MANIFEST).is_file():
        raise InputError(f"{root}: not a vegetrack batch dataset (no {MANIFEST})")
    keys = {k for r in read_manifest(root).values() if (k := pass_key(r)) is not None}
    by_field: dict[str, list[PassKey]] = defaultdict(list)
    for k in sorted(keys, key=lambda k: (k.field, k.date, k.pass_id)):
        if is_complete(root, k):
            by_field[k.field].append(k)
    return dict(by_field)


def field_list(root: Path) -> str:
    """``fields found: north (3 passes), south (1 pass)``, or that there are none."""
    try:
        by_field = dataset_passes(root)
    except InputError as e:
        return str(e)
    if not by_field:
        return "the dataset holds no complete passes"
    listed = ", ".join(f"{f} ({len(k)} pass{'es' if len(k) > 1 else ''})" for f, k in sorted(by_field.items()))
    return f"fields found: {listed}"


def load_dataset_passes(dataset: str | Path, field: str) -> list[Pass]:
    """``field``'s passes in the batch dataset, in date order (then first sighting, then pass id).

    The field's ``plants`` partitions are read by one lazy ``pl.scan_parquet(..., hive_partitioning=True)``
    (the union of their compare columns; the ``pass`` partition column splits the rows), after each file's
    footer was read on its own so that a damaged one is named.
    """
    root = Path(dataset)
    by_field = dataset_passes(root)
    name = field if field in by_field else safe_name(field)  # as batch stored it
    if name not in by_field:
        raise InputError(f"{dataset}: no field {field!r} in the dataset; {field_list(root)}")
    keys = by_field[name]
    if len(keys) < 2:
        k = keys[0]
        raise InputError(
            f"{dataset}: field {name} has one pass ({k.date}, pass {k.pass_id}); compare needs at least two"
        )
    files: list[Path] = []
    dates: list[dt.date] = []
    own: list[list[str]] = []
    schema: dict[str, pl.DataType] = {}
    for k in keys:  # each partition's footer: its columns (a damaged file is named here)
        path = k.table_dir(root, "plants") / "part-0.parquet"
        try:
            dates.append(dt.date.fromisoformat(k.date))
        except ValueError:
            raise InputError(f"{path}: partition date={k.date} is not a date (YYYY-MM-DD)") from None
        try:
            file_schema = pl.read_parquet_schema(path)
        except Exception as e:
            raise InputError(f"{path}: cannot read: {' '.join(str(e).split())}") from e
        own.append(_columns(list(file_schema), path))
        schema |= {c: file_schema[c] for c in own[-1]}
        files.append(path)
    # one lazy scan of the field's partitions, only compare's columns; a pass with fewer fd_* gets nulls there
    # (dropped again below, so both inputs give the same records)
    scan = pl.scan_parquet(
        files, hive_partitioning=True, hive_schema=HIVE, schema=schema, missing_columns="insert", extra_columns="ignore"
    )
    try:
        table = scan.select(*schema, "pass").collect()
    except Exception as e:  # damage past the footer, or a column of another type in one pass
        raise InputError(f"{root / 'plants'}: cannot read field {name}: {' '.join(str(e).split())}") from e
    by_pass = table.partition_by("pass", as_dict=True, include_key=False)
    empty = table.clear().drop("pass")
    passes = [
        _as_pass(k.pass_id, by_pass.get((k.pass_id,), empty).select(cols), d, f"{k.table_dir(root, 'plants')}")
        for k, d, cols in zip(keys, dates, own, strict=True)
    ]
    return sorted(passes, key=lambda p: (p.date, p.t_ns, p.run))
