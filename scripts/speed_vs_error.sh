#!/usr/bin/env bash
# The speed-error study (issue: "speed against error"): wall time against error for the time-step
# factor, local damping, Verlet skin, platen velocity and particle count, on the quick specimen;
# writes docs/speed-vs-error.md and docs/speed-vs-error.png and prints the tables.
# One numba thread: timings of parallel numba on a shared machine are meaningless.
#   scripts/speed_vs_error.sh [--fast] [other `biax bench --study` options]
# Default settings: ~5 minutes on a quiet 2-core machine; --fast: under a minute.
set -euo pipefail
cd "$(dirname "$0")/.."
export NUMBA_NUM_THREADS=1
exec biax bench --study --threads 1 --config configs/quick.toml --doc docs/speed-vs-error.md "$@"
