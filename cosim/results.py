"""The record of a run and the project's one CSV format.

A :class:`Result` holds ``time`` and ``instance.variable`` columns with their
units.  Every results CSV of the project is written by :func:`write_csv`:
the column names on the first line, their units on the second (empty where
none), then one row per line with every number written exactly (``%.17g``
reads back to the same double).  :func:`read_csv` reads such a file back;
``numpy.loadtxt(path, delimiter=",", skiprows=2)`` reads its numbers.
:func:`match_outputs` selects columns by name or glob pattern.
"""

from __future__ import annotations

import fnmatch
from pathlib import Path
from typing import NamedTuple, Sequence

import numpy as np

from .names import closest


class Result(NamedTuple):
    """Recorded outputs: ``columns`` are ``time`` then ``instance.variable``; ``units`` their units."""

    columns: list[str]
    rows: np.ndarray
    units: Sequence[str] = ()
    """The unit of each column as the model descriptions declare it (``s`` for time, empty for none)."""

    def column(self, name: str) -> np.ndarray:
        return self.rows[:, self.columns.index(name)]

    def unit(self, name: str) -> str:
        return self.units[self.columns.index(name)] if self.units else ""

    def to_csv(self, path: Path, columns: Sequence[str] | None = None) -> Path:
        """Write ``columns`` (default: all) with :func:`write_csv`."""
        columns = list(self.columns if columns is None else columns)
        keep = [self.columns.index(name) for name in columns]
        return write_csv(path, columns, self.rows[:, keep], [self.unit(name) for name in columns])


def write_csv(path: Path, columns: Sequence[str], rows, units: Sequence[str]) -> Path:
    """Write a table: the names of ``columns`` on the first line, their ``units`` on the second, then ``rows``.

    ``rows`` is one sequence of numbers per line (a 2-D array); creates the
    folder of ``path`` if needed and returns ``path``.
    """
    columns, units = list(columns), list(units)
    if len(units) != len(columns):
        raise ValueError(f"{path}: {len(units)} units for {len(columns)} columns")
    for name in columns + units:
        if "," in name or "\n" in name:
            raise ValueError(f"{path}: column name or unit {name!r} holds a comma or a line break")
    table = np.asarray(rows, dtype=float).reshape(-1, len(columns))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, table, delimiter=",", header=",".join(columns) + "\n" + ",".join(units), comments="",
               fmt="%.17g")
    return path


def read_csv(path: Path) -> Result:
    """A CSV that :func:`write_csv` wrote (names, units, then the rows) as a :class:`Result`."""
    with open(path) as handle:
        columns = handle.readline().rstrip("\n").split(",")
        units = handle.readline().rstrip("\n").split(",")
        first_row = handle.tell()
        has_rows = bool(handle.readline().strip())
        handle.seek(first_row)
        rows = np.loadtxt(handle, delimiter=",", ndmin=2) if has_rows else np.empty((0, len(columns)))
    return Result(columns, rows.reshape(-1, len(columns)), units)


def match_outputs(names: Sequence[str], patterns: Sequence[str]) -> list[str]:
    """The ``names`` (in their order) that ``patterns`` select: a name itself or a glob pattern.

    ``body.*`` is every output of the instance ``body``, ``wheel_*.F`` the
    output ``F`` of every instance whose name starts with ``wheel_``; a
    pattern equal to a name is that name (``body.x[1]`` is no character
    class).  ``time`` is always recorded and may be named.  A pattern that
    selects nothing is refused (ValueError) with the closest names.
    """
    chosen: set[str] = set()
    for pattern in patterns:
        if pattern == "time":
            continue
        matched = {pattern} if pattern in names else set(fnmatch.filter(names, pattern))
        if not matched:
            close = closest(pattern, names)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise ValueError(f"no output {pattern!r} in the system (nor one matching it){hint}")
        chosen |= matched
    return [name for name in names if name in chosen]
