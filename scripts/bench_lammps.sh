#!/usr/bin/env bash
# biax's engine against LAMMPS (gran/hooke/history) on the walled 20k scene (../shared/bench/README.md),
# one core and two: the two codes alternate ROUNDS times in this one run, and the script prints each
# figure (ns per particle-step), the load average, and the medians' ratio biax / LAMMPS per core count.
#   scripts/bench_lammps.sh [ROUNDS] [STEPS]     (defaults 3, 3000)
# Run from the repository root with the tree on PYTHONPATH; needs `lmp` and `mpirun` on PATH.
set -euo pipefail
rounds=${1:-3}
steps=${2:-3000}
root=$(cd "$(dirname "$0")/.." && pwd)
bench_dir=${BENCH_DIR:-$root/../shared/bench}
W=1.0987713137864499e-01
H=1.0877835994828033e-01
export PYTHONPATH=$root${PYTHONPATH:+:$PYTHONPATH}
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT

biax_ns() {  # threads -> ns per particle-step (median of the bench's repeats)
  python3 -c 'from biaxcli.cli.main import app; app()' bench --packing "$bench_dir/walled20k.csv" --steps "$steps" \
    --repeats 1 --kn 2e6 --ks 2e6 --mu 0.5 --density 2630 --dt 2e-6 --damping 0 --threads "$1" |
    python3 -c 'import json, sys; print(json.loads(sys.stdin.read())["ns_per_particle_step"])'
}
lammps_ns() {  # ranks -> ns per particle-step from LAMMPS's "Loop time" of the timed run
  local cmd=(lmp)
  [ "$1" -gt 1 ] && cmd=(mpirun --allow-run-as-root -np "$1" lmp)
  (cd "$bench_dir" && OMP_NUM_THREADS=1 "${cmd[@]}" -in walled20k.lammps.in -var DATA walled20k.data -var W $W \
     -var H $H -var STEPS "$steps" -log none -echo none -screen "$out/lmp.txt" >/dev/null)
  grep "^Loop time" "$out/lmp.txt" | tail -1 | awk -v s="$steps" '{print $4 / (s * $(NF-1)) * 1e9}'
}

for r in $(seq "$rounds"); do
  for p in 1 2; do
    b=$(biax_ns "$p"); l=$(lammps_ns "$p")
    echo "$p $b $l" >> "$out/rows"
    printf 'round %d  cores %d  biax %8.1f ns  LAMMPS %8.1f ns  load %s\n' "$r" "$p" "$b" "$l" "$(cut -d' ' -f1 /proc/loadavg)"
  done
done
python3 - "$out/rows" <<'PY'
import sys, statistics as st
rows = [line.split() for line in open(sys.argv[1])]
for p in ("1", "2"):
    b = st.median(float(r[1]) for r in rows if r[0] == p)
    l = st.median(float(r[2]) for r in rows if r[0] == p)
    print(f"cores {p}: median biax {b:.1f} ns, LAMMPS {l:.1f} ns per particle-step, ratio biax/LAMMPS {b / l:.2f}")
PY
