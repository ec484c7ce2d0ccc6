#!/usr/bin/env bash
# The shear-band ensemble study in one command: a `biax sweep` over generate.seed per variant
# (no imperfection; a weak zone placed by a rule), the ensemble statistics of each
# (`biax report --ensemble`), and the page docs/shear-bands.md with its figures.
#   scripts/band_study.sh                  # full: variants none and centre, 8 seeds, ~5,200 disks
#   scripts/band_study.sh --variants none,centre,large,large_centre   # + both rules at twice the disks (configs/shear-band.toml)
#   scripts/band_study.sh --fast           # smoke test, minutes; its page goes to the study directory
# Other options: scripts/band_study.py --help.  Rerunning resumes (finished runs are skipped).
set -euo pipefail
cd "$(dirname "$0")/.."
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
export NUMBA_NUM_THREADS="${NUMBA_NUM_THREADS:-1}"   # one thread per run: the sweep's workers fill the cores
exec python3 scripts/band_study.py "$@"
