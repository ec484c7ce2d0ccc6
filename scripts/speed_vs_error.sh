#!/usr/bin/env bash
# The speed-error study (issue: "speed against error"): wall time against error for the time-step
# factor, local damping, Verlet skin, platen velocity and particle count, on the quick specimen;
# writes the shipped page docs/speed-vs-error.md with its figure (.png) and results (.json) beside
# it, and prints the tables.  (`biax bench --study` alone writes ./speed-vs-error.md.)
# One numba thread: timings of parallel numba on a shared machine are meaningless.
#   scripts/speed_vs_error.sh [--fast] [other `biax bench --study` options]
# The run times are in docs/speed-vs-error.md ("This run").
set -euo pipefail
cd "$(dirname "$0")/.."
export NUMBA_NUM_THREADS=1
exec biax bench --study --threads 1 --config configs/quick.toml --output docs/speed-vs-error.md "$@"
