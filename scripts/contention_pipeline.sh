#!/usr/bin/env bash
# The thread choice under shared cores, on whole pipeline runs: CONFIG end to end with
# NUMBA_NUM_THREADS=2 (the driver's thread choice) and =1, alternating ROUNDS times, beside HOGS
# CPU-bound processes (default: 1, then 3); prints wall and user seconds of each run, the load
# average, and how often its log says "cores shared".  `biax bench --threads` forces the count and
# bypasses the choice: scripts/contention_bench.sh measures that case.
#   scripts/contention_pipeline.sh [CONFIG] [ROUNDS] [HOGS...]   (defaults configs/shear-band-2k.toml 2 "1 3")
set -euo pipefail
cd "$(dirname "$0")/.."
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
config=${1:-configs/shear-band-2k.toml}
rounds=${2:-2}
shift 2 || shift $# || true
hogs_list=${*:-1 3}
out=$(mktemp -d)
pids=()
stop() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; pids=(); }
trap 'stop; rm -rf "$out"' EXIT
for hogs in $hogs_list; do
  for _ in $(seq "$hogs"); do python3 -c 'while True: pass' & pids+=($!); done
  for _ in $(seq "$rounds"); do
    for t in 2 1; do
      rm -rf "$out/run"
      /usr/bin/time -f "%e %U" -o "$out/time" env NUMBA_NUM_THREADS=$t \
        python3 -c 'from biaxcli.cli.main import app; app()' run "$config" -o "$out/run" -q >/dev/null 2>&1
      read -r wall user < "$out/time"
      echo "hogs $hogs  threads $t  wall $wall s  user $user s  load $(cut -d' ' -f1 /proc/loadavg)  cores-shared $(grep -c 'cores shared' "$out/run/log.txt" || true)"
    done
  done
  stop
done
