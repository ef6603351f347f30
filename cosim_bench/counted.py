"""One process that :mod:`cosim_bench.instructions` counts under callgrind, and nothing else.

    python -m cosim_bench.counted vehicle SSP STEPS RUNS
    python -m cosim_bench.counted force-law EVALUATIONS

The counted process runs this module, which imports only what the counted
work needs: the process start it counts is the tool's (importing
``track_cosim.scenario`` and running), not the benchmark's.
"""

from __future__ import annotations

import sys
from pathlib import Path

STEP = 1e-3
"""The communication step of the counted runs, s."""
FORCE_LAW_N = 5
"""Road wheels of the counted force law."""
FORCE_LAW_ARGS = (4.0, 0.1, 0.3, 58860.0, 5886.0, 3.9)
"""The arguments of every counted Track.respond (the benchmark's wall time uses the same)."""


def main(argv: list[str]) -> int:
    """One counted process: ``vehicle SSP STEPS RUNS`` or ``force-law EVALUATIONS``."""
    if argv[:1] == ["vehicle"] and len(argv) == 4:
        from track_cosim.scenario import load, run_scenario

        ssp, steps, runs = Path(argv[1]), int(argv[2]), int(argv[3])
        scenario = load("brake-steer")
        for _ in range(runs):
            run_scenario(scenario, ssp, step=STEP, stop_time=steps * STEP)
        return 0
    if argv[:1] == ["force-law"] and len(argv) == 2:
        from track_fmu.track import Track, TrackParameters

        respond = Track(TrackParameters(n=FORCE_LAW_N)).respond
        for _ in range(int(argv[1])):
            respond(*FORCE_LAW_ARGS)
        return 0
    print("usage: python -m cosim_bench.counted vehicle SSP STEPS RUNS | force-law EVALUATIONS "
          "(run by python -m cosim_bench.bench --instructions)", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
