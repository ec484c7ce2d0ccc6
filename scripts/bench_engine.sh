#!/usr/bin/env bash
# The engine's speed figures (issue: "faster than LAMMPS"): ns per particle-step on the synthetic
# dense frictional assembly (~4.6 contacts per disk) at 2k, 20k and 200k disks, on 1 and 2 threads.
# One JSON line per case, from `biax bench` (median of 5 repeats, JIT excluded).
#   scripts/bench_engine.sh [THREADS...]        (default: 1 2)
set -euo pipefail
threads=${*:-1 2}
for t in $threads; do
  for n in 2000 20000 200000; do
    steps=$(( 60000000 / n )); [ "$steps" -gt 3000 ] && steps=3000
    biax bench --particles "$n" --steps "$steps" --threads "$t"
  done
done
