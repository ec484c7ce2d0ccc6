#!/usr/bin/env bash
# biax's engine against LAMMPS (gran/hooke/history) on the walled 20k scene (../shared/bench/README.md),
# one core and two: the two codes alternate ROUNDS times in this one run, and the script prints each
# figure (ns per particle-step), the load average, and the medians' ratio biax / LAMMPS per core count.
# biax runs twice a round: with its default Verlet skin (0.2 mean radii) and with the deck's skin
# (`neighbor SKIN bin`, read from the deck), the like-for-like list rule (docs/engine.md, "Against LAMMPS").
#   scripts/bench_lammps.sh [ROUNDS] [STEPS] [CORES]     (defaults 3, 3000, "1 2")
# Run from the repository root with the tree on PYTHONPATH; needs `lmp` and `mpirun` on PATH.
set -euo pipefail
rounds=${1:-3}
steps=${2:-3000}
cores=${3:-1 2}
root=$(cd "$(dirname "$0")/.." && pwd)
bench_dir=${BENCH_DIR:-$root/../shared/bench}
W=1.0987713137864499e-01
H=1.0877835994828033e-01
deck_skin=$(awk '$1 == "neighbor" {print $2}' "$bench_dir/walled20k.lammps.in")
export PYTHONPATH=$root${PYTHONPATH:+:$PYTHONPATH}
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT

biax_ns() {  # threads [--skin S] -> ns per particle-step (median of the bench's repeats)
  python3 -c 'from biaxcli.cli.main import app; app()' bench --packing "$bench_dir/walled20k.csv" --steps "$steps" \
    --repeats 1 --kn 2e6 --ks 2e6 --mu 0.5 --density 2630 --dt 2e-6 --damping 0 --threads "$@" |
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
  for p in $cores; do
    b=$(biax_ns "$p"); s=$(biax_ns "$p" --skin "$deck_skin"); l=$(lammps_ns "$p")
    echo "$p $b $s $l" >> "$out/rows"
    printf 'round %d  cores %d  biax %8.1f ns  biax skin %s %8.1f ns  LAMMPS %8.1f ns  load %s\n' "$r" "$p" "$b" \
      "$deck_skin" "$s" "$l" "$(cut -d' ' -f1 /proc/loadavg)"
  done
done
python3 - "$out/rows" "$deck_skin" <<'PY'
import sys, statistics as st
rows = [line.split() for line in open(sys.argv[1])]
for p in dict.fromkeys(r[0] for r in rows):
    b, s, l = (st.median(float(r[c]) for r in rows if r[0] == p) for c in (1, 2, 3))
    print(f"cores {p}: median biax {b:.1f} ns (default skin), {s:.1f} ns (the deck's skin {sys.argv[2]} m), "
          f"LAMMPS {l:.1f} ns per particle-step; ratio biax/LAMMPS {b / l:.2f} (default skin), {s / l:.2f} (deck's)")
PY
