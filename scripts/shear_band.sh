#!/usr/bin/env bash
# Run configs/shear-band.toml (about 10,000 disks, stress mode, to 12 % vertical strain), write its
# report and check the membrane's figures.  Usage: scripts/shear_band.sh [RUN_DIR]
# (default runs/shear-band).  Resumable: rerunning continues an interrupted run.
set -euo pipefail
cd "$(dirname "$0")/.."
dir="${1:-runs/shear-band}"
if [ -f "$dir/run.h5" ]; then
  biax resume "$dir"
else
  biax run configs/shear-band.toml -o "$dir"
fi
biax status "$dir"
biax report "$dir"
python3 -c "import json,sys; s=json.load(open(sys.argv[1])); print(json.dumps(s.get('shear_band'), indent=1))" \
  "$dir/report/summary.json"
python3 scripts/check_stress_mode.py "$dir"
