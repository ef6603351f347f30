#!/usr/bin/env bash
# Quick start, main job: set up, build every FMU and the SSP system into dist/,
# verify the track module through fmpy (results/track_verification.png, track_*.csv)
# and run the brake-steer manoeuvre on the whole vehicle (results/brake-steer.{csv,png}).
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
.venv/bin/python build.py
.venv/bin/python -m track_cosim.verify_track --fmu dist/TrackModule.fmu --out results
.venv/bin/track-cosim run brake-steer --out results
