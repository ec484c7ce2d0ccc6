#!/usr/bin/env bash
# The runs that a refactor must leave bit-identical: configs/quick.toml, configs/table2.toml in its
# three boundary modes, and configs/shear-band.toml loaded to -0.3 % only.
#   scripts/refactor_runs.sh OUT_DIR [REPO]     runs them with the biax of REPO (default: this one)
#   scripts/refactor_runs.sh --compare A B      compares the runs of B with those of A (scripts/compare_runs.py)
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
if [ "${1:-}" = "--compare" ]; then
  rc=0
  for d in "$3"/*/; do
    name="$(basename "$d")"
    python3 "$here/scripts/compare_runs.py" "$2/$name/run.h5" "$3/$name/run.h5" || rc=1
  done
  exit $rc
fi
out="$(mkdir -p "$1" && cd "$1" && pwd)"
repo="$(cd "${2:-$here}" && pwd)"
export PYTHONPATH="$repo${PYTHONPATH:+:$PYTHONPATH}"
biax() { (cd "$repo" && python3 -c 'from biaxcli.cli.main import app; app()' "$@"); }
run() {  # name config [--set ...]; ONLY="quick table2-stress" runs a subset
  local name="$1" cfg="$2"; shift 2
  if [ -n "${ONLY:-}" ] && [[ " $ONLY " != *" $name "* ]]; then return; fi
  local t0=$SECONDS
  biax run "$cfg" -o "$out/$name" --overwrite --quiet "$@"
  echo "$name: $((SECONDS - t0)) s"
}
run quick configs/quick.toml
run table2-stress configs/table2.toml
run table2-rigid configs/table2.toml --set boundary.mode=rigid
run table2-velocity configs/table2.toml --set boundary.mode=velocity
run shear-band-short configs/shear-band.toml --set loading.strain_limit=-0.003
