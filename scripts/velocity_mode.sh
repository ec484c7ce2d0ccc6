#!/usr/bin/env bash
# The measurements of docs/velocity-mode.md: configs/table2.toml in velocity mode with the columns'
# feed-forward servo (the default) and with the paper's error-only servo, branched from one
# membrane-init end, at v_p and 2 v_p, and the quick hard cases; then the summary keys of each.
#   scripts/velocity_mode.sh OUT_DIR [SEEDS...]     (default seed: the config's)
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
out="$(mkdir -p "$1" && cd "$1" && pwd)"; shift
export PYTHONPATH="$here${PYTHONPATH:+:$PYTHONPATH}"
biax() { (cd "$here" && python3 -c 'from biaxcli.cli.main import app; app()' "$@"); }
seeds=("${@:-default}")
for seed in "${seeds[@]}"; do
  set_seed=(); [ "$seed" = default ] || set_seed=(--set "generate.seed=$seed")
  base="$out/table2-velocity-$seed"
  biax run configs/table2.toml -o "$base" --overwrite -q --set 'boundary.mode="velocity"' "${set_seed[@]}"
  biax branch "$base" --from membrane-init -o "$base-2vp" -q --set loading.platen_velocity=0.1
done
# the error-only servo from the start (the key is first read by membrane-init)
biax run configs/table2.toml -o "$out/table2-velocity-error-only" --overwrite -q \
  --set 'boundary.mode="velocity"' --set servo.velocity_feedforward=0.0
for mode in stress rigid; do
  biax run configs/table2.toml -o "$out/table2-$mode" --overwrite -q --set "boundary.mode=\"$mode\""
done
# the hard cases on the quick specimen
hard() { local name="$1"; shift; biax run configs/quick.toml -o "$out/quick-$name" --overwrite -q \
  --set 'boundary.mode="velocity"' "$@"; }
hard friction0 --set particles.friction=0.0
hard gravity --set 'engine.gravity=[0.0,-9.81]'
hard 10vp --set loading.platen_velocity=0.5
hard rratio3 --set particles.r_ratio=3.0 --set particles.r_min=2.6e-4  # 8 R_max fits the width
for d in "$out"/*/; do
  biax report "$d" > /dev/null
  python3 - "$d" <<'PY'
import json, sys
s = json.load(open(sys.argv[1] + "/report/summary.json"))
keys = ("confining_stress_bias", "confining_stress_error_mean", "confining_stress_error_max",
        "confining_stress_applied_bias", "deviatoric_max", "indentation_membrane_init_mean_rb",
        "indentation_membrane_init_max_rb", "indentation_load_mean_rb", "indentation_load_max_rb")
print(sys.argv[1], {k: s.get(k) for k in keys}, "wall", s.get("wall_time_s"))
PY
done
