"""The record of a run: :class:`Result`, its CSV (:meth:`Result.to_csv`, :func:`read_csv`), and
:func:`match_outputs`, which selects columns by name or glob pattern."""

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
        """Write ``columns`` (default: all): the names on the first line, their units on the second."""
        columns = list(self.columns if columns is None else columns)
        keep = [self.columns.index(name) for name in columns]
        path.parent.mkdir(parents=True, exist_ok=True)
        header = ",".join(columns) + "\n" + ",".join(self.unit(name) for name in columns)
        np.savetxt(path, self.rows[:, keep].reshape(len(self.rows), len(keep)), delimiter=",", header=header,
                   comments="", fmt="%.17g")
        return path


def read_csv(path: Path) -> Result:
    """A CSV that :meth:`Result.to_csv` wrote (names, units, then the rows) as a :class:`Result`."""
    with open(path) as handle:
        columns = handle.readline().rstrip("\n").split(",")
        units = handle.readline().rstrip("\n").split(",")
    rows = np.loadtxt(path, delimiter=",", skiprows=2, ndmin=2).reshape(-1, len(columns))
    return Result(columns, rows, units)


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
