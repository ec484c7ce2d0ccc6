#!/usr/bin/env bash
# The speed-error study (issue: "speed against error"): wall time against error for the time-step
# factor, local damping, Verlet skin, platen velocity and particle count, on the quick specimen;
# writes the shipped page docs/speed-vs-error.md with its figure (.png) and results (.json) beside
# it, and prints the tables.  (`biax bench --study` alone writes ./speed-vs-error.md.)
# One numba thread: timings of parallel numba on a shared machine are meaningless.
#   scripts/speed_vs_error.sh [--fast] [other `biax bench --study` options]
#   scripts/speed_vs_error.sh --timestep [CONFIG]
# --timestep: the per-stage time-step study (study.run_timestep_study) on CONFIG (default
# configs/shear-band-2k.toml, the representative specimen), added to the page's stored results
# and the page written again (its section "Per-stage time-step factor").
# The run times are in docs/speed-vs-error.md ("This run", "Per-stage time-step factor").
set -euo pipefail
cd "$(dirname "$0")/.."
export NUMBA_NUM_THREADS=1
if [[ "${1:-}" == "--timestep" ]]; then
    exec python3 -c 'import sys; from biaxcli import study; study.add_timestep_study("docs/speed-vs-error.md", sys.argv[1])' \
        "${2:-configs/shear-band-2k.toml}"
fi
exec biax bench --study --threads 1 --config configs/quick.toml --output docs/speed-vs-error.md "$@"
