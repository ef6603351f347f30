"""The benchmark's --instructions mode runs under valgrind's callgrind and prints its lines (no count is asserted)."""

from __future__ import annotations

import re

import pytest

from cosim_bench import bench
from cosim_bench.instructions import LONG, SHORT, TARGETS, Counts, find_valgrind, target_lines, total_instructions


@pytest.mark.slow  # five processes under callgrind: minutes
def test_the_instructions_mode_prints_the_counts_beside_the_wall_times(built_fmus, capsys):
    valgrind, missing = find_valgrind()
    if valgrind is None:
        pytest.skip(missing)
    assert bench.main(["--instructions", "--quick", "--dist", str(built_fmus["TrackedVehicle"].parent)]) == 0
    lines = capsys.readouterr().out.splitlines()
    patterns = [r"vehicle step, .* instructions/step .* us/step",
                r"one run's set-up .* instructions .* ms",
                r"process start to a 100-step run's end .* instructions",
                r"force law alone, n = 5 .* instructions/evaluation .* us/evaluation",
                *(rf"target {re.escape(name)}: .* (met|NOT MET)" for name in TARGETS)]
    for pattern in patterns:
        assert any(re.search(pattern, line) for line in lines), (pattern, lines)


def test_the_total_is_read_from_a_callgrind_file(tmp_path):
    out = tmp_path / "callgrind.out"
    out.write_text("version: 1\ncreator: callgrind-3.19.0\nevents: Ir\nsummary: 1234\n\nfn=(1) main\n3 1234\n"
                   "totals: 1234\n")
    assert total_instructions(out) == 1234


def _counts(step: float, setup: float, start: float, evaluation: float) -> Counts:
    """The process counts that give these figures (the inverse of Counts' properties)."""
    return Counts(start, start + (LONG - SHORT) * step, start + setup + SHORT * step,
                  (10**9, 10**9 + 10000 * evaluation))


def test_each_target_is_met_just_below_its_limit_and_not_above_it():
    limits = {name: 0.999 * limit for name, (limit, _) in TARGETS.items()}
    below = _counts(limits["vehicle step"], limits["one run's set-up"], limits["process start"],
                    limits["force law"])
    assert all(" met" in line and "NOT MET" not in line for line in target_lines(below, 0.999e-6))
    for name in limits:
        over = {key: value * (1.011 if key == name else 1.0) for key, value in limits.items()}
        lines = target_lines(_counts(over["vehicle step"], over["one run's set-up"], over["process start"],
                                     over["force law"]), 0.999e-6)
        assert [line.split(":")[0] for line in lines if "NOT MET" in line] == [f"target {name}"], lines
    assert "NOT MET" in target_lines(below, 1.01e-6)[-1]
