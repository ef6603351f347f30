"""The project's one CSV format: names, units, then rows that read back to the same doubles."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.results import Result, match_outputs, read_csv, write_csv


def test_a_table_reads_back_exactly_with_its_names_and_units(tmp_path):
    rng = np.random.default_rng(7)
    rows = np.column_stack([np.arange(5) * 0.1, rng.normal(size=5) * 1e-300, rng.normal(size=5) * 1e300,
                            [1.0 / 3.0, -0.0, np.nan, np.inf, -np.inf]])
    path = write_csv(tmp_path / "deep" / "table.csv", ["time", "a.x", "a.y[1]", "b.n"], rows, ["s", "m", "N.m", ""])
    assert path.read_text().splitlines()[:2] == ["time,a.x,a.y[1],b.n", "s,m,N.m,"]
    back = read_csv(path)
    assert back.columns == ["time", "a.x", "a.y[1]", "b.n"] and back.units == ["s", "m", "N.m", ""]
    assert np.array_equal(back.rows, rows, equal_nan=True)  # every double as written, to the last bit
    assert np.array_equal(np.loadtxt(path, delimiter=",", skiprows=2), rows, equal_nan=True)


def test_a_result_writes_the_columns_asked_in_their_order(tmp_path):
    result = Result(["time", "a.x", "a.y"], np.array([[0.0, 1.0, 2.0], [0.1, 3.0, 4.0]]), ["s", "m", "N"])
    back = read_csv(result.to_csv(tmp_path / "r.csv", ["time", "a.y"]))
    assert back.columns == ["time", "a.y"] and back.units == ["s", "N"]
    assert back.rows.tolist() == [[0.0, 2.0], [0.1, 4.0]]
    empty = read_csv(Result(result.columns, np.empty((0, 3)), result.units).to_csv(tmp_path / "e.csv"))
    assert empty.rows.shape == (0, 3)


@pytest.mark.parametrize("columns, units, words", [
    (["time", "yaw rate, co-simulation"], ["s", "rad/s"], "'yaw rate, co-simulation' holds a comma"),
    (["time", "x"], ["s"], "1 units for 2 columns"),
])
def test_a_table_that_would_not_read_back_is_refused(tmp_path, columns, units, words):
    with pytest.raises(ValueError, match=words):
        write_csv(tmp_path / "bad.csv", columns, np.zeros((1, 2)), units)
    assert not (tmp_path / "bad.csv").exists()


def test_outputs_are_matched_by_name_or_pattern_and_a_miss_names_the_closest():
    names = ["a.x", "a.y[1]", "b.x", "b.z"]
    assert match_outputs(names, ["*.x", "time"]) == ["a.x", "b.x"]
    assert match_outputs(names, ["a.y[1]"]) == ["a.y[1]"]  # a name, not a character class
    with pytest.raises(ValueError, match=r"no output 'b.zz'.*did you mean b.z"):
        match_outputs(names, ["b.zz"])
