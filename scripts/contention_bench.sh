#!/usr/bin/env bash
# The issue's contention table: `biax bench --particles 5000 --steps 1000 --repeats 3` on 1 and 2
# threads with HOGS other CPU-bound processes running (default: 1, then 3), for each libgomp wait
# policy given (default: PASSIVE, biax's default, and ACTIVE, libgomp's).  The 1- and 2-thread runs
# alternate ROUNDS times; prints each median ns per particle-step with the load average.
#   scripts/contention_bench.sh [ROUNDS] [HOGS...]      env POLICIES="PASSIVE ACTIVE"
set -euo pipefail
rounds=${1:-2}
shift || true
hogs_list=${*:-1 3}
root=$(cd "$(dirname "$0")/.." && pwd)
export PYTHONPATH=$root${PYTHONPATH:+:$PYTHONPATH}
pids=()
stop_hogs() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; pids=(); }
trap stop_hogs EXIT
for hogs in $hogs_list; do
  for _ in $(seq "$hogs"); do python3 -c 'while True: pass' & pids+=($!); done
  for policy in ${POLICIES:-PASSIVE ACTIVE}; do
    for r in $(seq "$rounds"); do
      for t in 1 2; do
        ns=$(OMP_WAIT_POLICY=$policy python3 -c 'from biaxcli.cli.main import app; app()' bench --particles 5000 \
               --steps 1000 --repeats 3 --threads "$t" |
             python3 -c 'import json, sys; print(round(json.loads(sys.stdin.read())["ns_per_particle_step"], 1))')
        echo "hogs $hogs  $policy  round $r  threads $t  $ns ns  load $(cut -d' ' -f1 /proc/loadavg)"
      done
    done
  done
  stop_hogs
done
