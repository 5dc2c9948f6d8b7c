"""A Parquet file written in row groups as rows arrive, so a long drive's table is never held whole.

:class:`RowGroupWriter` collects polars frames and writes one row group whenever ``group_rows`` rows are
pending (pyarrow's ``ParquetWriter``, zstd like polars' own writer). The file is written under
:func:`replay.atomic.tmp_file` and renamed onto its path by :meth:`RowGroupWriter.commit` only when complete;
:meth:`RowGroupWriter.abort` removes it. A scratch file is :meth:`RowGroupWriter.close`-d instead, read
at its temporary path and then aborted. The result is one ordinary Parquet file (polars reads it whole).
"""

from __future__ import annotations

import os
from contextlib import suppress
from pathlib import Path

import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq

from replay.atomic import output_error, remove_stale, tmp_file
from tracking.errors import OutputError

GROUP_ROWS = 16_384  # observation rows per row group (~3 MB of columns): what a flush builds and writes at once


class RowGroupWriter:
    """``add(df)`` pending rows (polars frames or Arrow tables), a row group per ``group_rows``;
    ``commit(empty)`` or ``abort()`` at the end."""

    def __init__(self, path: str | Path, group_rows: int = GROUP_ROWS) -> None:
        if group_rows < 1:
            raise ValueError(f"group_rows must be >= 1, got {group_rows}")
        self.path = Path(path)
        self.group_rows = int(group_rows)
        self.tmp = tmp_file(self.path)
        self.rows = 0
        self.groups = 0
        self._pending: list[pl.DataFrame | pa.Table] = []
        self._pending_rows = 0
        self._writer: pq.ParquetWriter | None = None
        self._schema: pa.Schema | None = None

    def add(self, df: pl.DataFrame | pa.Table) -> None:
        rows = df.height if isinstance(df, pl.DataFrame) else df.num_rows
        if rows == 0:
            return
        self._pending.append(df)
        self._pending_rows += rows
        if self._pending_rows >= self.group_rows:
            self._flush()

    def _flush(self) -> None:
        if not self._pending:
            return
        frames = [d for d in self._pending if isinstance(d, pl.DataFrame)]
        if len(frames) == len(self._pending):
            table = pl.concat(frames, how="vertical").to_arrow()
        else:  # Arrow tables (a file's row groups) go in as they are
            table = pa.concat_tables([d.to_arrow() if isinstance(d, pl.DataFrame) else d for d in self._pending])
        self._pending, self._pending_rows = [], 0
        try:
            if self._writer is None:
                remove_stale(self.path, (f".{self.path.name}.tmp-",))
                self._schema = table.schema
                self._writer = pq.ParquetWriter(self.tmp, table.schema, compression="zstd")
            elif table.schema != self._schema:
                table = table.cast(self._schema)
            self._writer.write_table(table, row_group_size=table.num_rows)
        except OSError as e:
            self.abort()
            raise output_error(self.path, e) from e
        except pa.ArrowException as e:
            self.abort()
            raise OutputError(f"{self.path}: cannot write a row group: {e}") from e
        self.rows += table.num_rows
        self.groups += 1

    def close(self, empty: pl.DataFrame) -> Path:
        """Write what is pending and close the file (``empty`` gives the schema if no row came); its path."""
        self._flush()
        if self._writer is None:
            remove_stale(self.path, (f".{self.path.name}.tmp-",))
            try:
                empty.write_parquet(self.tmp)
            except OSError as e:
                raise output_error(self.path, e) from e
            return self.tmp
        try:
            self._writer.close()
        except OSError as e:
            self.abort()
            raise output_error(self.path, e) from e
        finally:
            self._writer = None
        return self.tmp

    def commit(self, empty: pl.DataFrame) -> None:
        """Close and rename the file onto its path."""
        tmp = self.close(empty)
        try:
            os.replace(tmp, self.path)
        except OSError as e:
            self.abort()
            raise output_error(self.path, e) from e

    def abort(self) -> None:
        """Drop the partial file (a failed or interrupted run leaves nothing at the path)."""
        if self._writer is not None:
            with suppress(OSError, pa.ArrowException):
                self._writer.close()
            self._writer = None
        self._pending, self._pending_rows = [], 0
        self.tmp.unlink(missing_ok=True)
