"""Where a sweep's results go: one row per point in ``DIR/sweep.parquet``, its series in ``DIR/series/``.

The client writes every point as it arrives: ``DIR/sweep.parquet`` holds one
row per point (rewritten atomically after each arrival: the file on disk
always holds every point finished so far) and ``DIR/series/<point_id>.parquet``
its time series (every output as ``track-cosim run`` records them, less the
coupling's step derivatives).  Every Parquet field has its unit as field
metadata ``unit``: a series' the FMUs' model descriptions declare, the
table's the swept names' (the same source, :func:`track_cosim.settings.catalogue`)
and :data:`track_cosim.sweep.point.FIGURE_UNITS`.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Callable

import numpy as np

from .point import FIGURE_UNITS

TABLE = "sweep.parquet"
SERIES = "series"


class ResultsTable:
    """``DIR/sweep.parquet``: one row per finished point, rewritten atomically after each addition."""

    def __init__(self, out: Path, units: dict[str, str] | None = None):
        self.out = Path(out)
        self.path = self.out / TABLE
        self.series_dir = self.out / SERIES
        self.units = {**FIGURE_UNITS, **(units or {})}
        """Column -> unit, written as each Parquet field's ``unit`` metadata."""
        self.rows: dict[str, dict] = {}
        if self.path.is_file():
            import pyarrow.parquet as pq

            self.rows = {row["point_id"]: row for row in pq.read_table(self.path).to_pylist()}

    def __contains__(self, pid: str) -> bool:
        return pid in self.rows

    def add(self, record: dict, series) -> None:
        """Write the point's series (if any), then the table with its row."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        pid = record["point_id"]
        if series is not None:
            columns, rows, units = series
            self.series_dir.mkdir(parents=True, exist_ok=True)
            table = pa.table({name: np.ascontiguousarray(rows[:, k]) for k, name in enumerate(columns)},
                             schema=pa.schema([pa.field(name, pa.float64(), metadata={"unit": unit})
                                               for name, unit in zip(columns, units)]))
            record["series"] = f"{SERIES}/{pid}.parquet"
            _atomic(self.out / record["series"], lambda path: pq.write_table(  # float-friendly encoding
                table, path, compression="zstd", use_dictionary=False, use_byte_stream_split=True))
        else:
            record["series"] = None
        self.rows[pid] = record
        self.flush()

    def flush(self) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        names = list(dict.fromkeys(name for row in self.rows.values() for name in row))
        table = pa.Table.from_pylist([{name: row.get(name) for name in names} for row in self.rows.values()])
        schema = table.schema
        for k, name in enumerate(schema.names):
            if self.units.get(name):
                schema = schema.set(k, schema.field(k).with_metadata({"unit": self.units[name]}))
        table = table.cast(schema)
        self.out.mkdir(parents=True, exist_ok=True)
        _atomic(self.path, lambda path: pq.write_table(table, path))


def _atomic(path: Path, write: Callable[[str], None]) -> None:
    """Write through a temporary file in the same folder and rename: the file is whole or old."""
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(handle)
    try:
        write(temporary)
        os.chmod(temporary, 0o644)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def read_table(out: Path) -> list[dict]:
    """The rows of ``DIR/sweep.parquet`` as dictionaries."""
    import pyarrow.parquet as pq

    return pq.read_table(Path(out) / TABLE).to_pylist()
