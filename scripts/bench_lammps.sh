#!/usr/bin/env bash
# biax's engine against LAMMPS (gran/hooke/history) on the walled 20k scene (../shared/bench/README.md),
# one core and two: the two codes alternate ROUNDS times in this one run, and the script prints each
# figure (ns per particle-step), the load average, and the medians' ratio biax / LAMMPS per core count.
# biax runs twice a round: with its default Verlet skin (0.2 mean radii) and with the deck's skin
# (`neighbor SKIN bin`, read from the deck), the like-for-like list rule (docs/engine.md, "Against LAMMPS").
# Each timed run's line gives the host's steal during it (s of CPU on this machine's cores, biaxcli.cpustat;
# for LAMMPS over its whole process, set-up included; n/a without /proc/stat).  With more than one core
# count, each round ends with `biax bench --threads 1,2` (the counts alternating run by run on copies of the
# scene, both orders) and prints its time ratio k/first beside LAMMPS's k-rank/first-rank ratio of the round.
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

steal_now() {  # the host's steal on this process's cores since boot (s), or n/a
  python3 -m biaxcli.cpustat | cut -d' ' -f1
}
steal_since() {  # START -> the steal since START (s), or n/a
  awk -v a="$1" -v b="$(steal_now)" 'BEGIN { if (a == "n/a" || b == "n/a") print "n/a"; else printf "%.2f\n", b - a }'
}
bench() {  # biax bench on the walled scene with the given options -> its JSON
  python3 -c 'from biaxcli.cli.main import app; app()' bench --packing "$bench_dir/walled20k.csv" --steps "$steps" \
    --kn 2e6 --ks 2e6 --mu 0.5 --density 2630 --dt 2e-6 --damping 0 "$@"
}
biax_ns() {  # threads [--skin S] -> "ns steal": ns per particle-step (median of the bench's repeats), steal s
  bench --repeats 1 --threads "$@" | python3 -c 'import json, sys; d = json.loads(sys.stdin.read()); s = d["steal_s"]
print(d["ns_per_particle_step"], "n/a" if s is None else f"{s:.2f}")'
}
biax_alternating() {  # counts (1,2) -> one line per count after the first: "k ratio steal steal ..."
  bench --repeats 2 --threads "$1" | python3 -c 'import json, sys; d = json.loads(sys.stdin.read())
for k in d["threads"][1:]:
    c = d["by_threads"][str(k)]
    print(k, c["ratio_to_first"], *["n/a" if s is None else f"{s:.2f}" for s in d["steal_s_repeats"]])'
}
lammps_ns() {  # ranks -> "ns steal": ns per particle-step from LAMMPS's "Loop time" of the timed run, steal s
  local cmd=(lmp) start
  [ "$1" -gt 1 ] && cmd=(mpirun --allow-run-as-root -np "$1" lmp)
  start=$(steal_now)
  (cd "$bench_dir" && OMP_NUM_THREADS=1 "${cmd[@]}" -in walled20k.lammps.in -var DATA walled20k.data -var W $W \
     -var H $H -var STEPS "$steps" -log none -echo none -screen "$out/lmp.txt" >/dev/null)
  echo "$(grep "^Loop time" "$out/lmp.txt" | tail -1 | awk -v s="$steps" '{print $4 / (s * $(NF-1)) * 1e9}') $(steal_since "$start")"
}

set -- $cores
first=$1
counts=$(echo $cores | tr ' ' ',')
for r in $(seq "$rounds"); do
  declare -A lmp_round=()
  for p in $cores; do
    bout=$(biax_ns "$p"); sout=$(biax_ns "$p" --skin "$deck_skin"); lout=$(lammps_ns "$p")  # (set -e stops on a failure)
    read -r b bst <<< "$bout"; read -r s sst <<< "$sout"; read -r l lst <<< "$lout"
    lmp_round[$p]=$l
    echo "$p $b $s $l" >> "$out/rows"
    printf 'round %d  cores %d  biax %8.1f ns (steal %s s)  biax skin %s %8.1f ns (steal %s s)  LAMMPS %8.1f ns (steal %s s)  load %s\n' \
      "$r" "$p" "$b" "$bst" "$deck_skin" "$s" "$sst" "$l" "$lst" "$(cut -d' ' -f1 /proc/loadavg)"
  done
  [ "$#" -gt 1 ] || continue
  aout=$(biax_alternating "$counts")
  while read -r k ratio steals; do
    lratio=$(awk -v a="${lmp_round[$first]}" -v b="${lmp_round[$k]}" 'BEGIN { print b / a }')
    echo "$k $ratio $lratio" >> "$out/alternating"
    printf 'round %d  biax --threads %s alternating (2 repeats, both orders): %d/%d threads %.2f (steal per repeat %s s)  LAMMPS %d/%d ranks %.2f (this round)\n' \
      "$r" "$counts" "$k" "$first" "$ratio" "${steals// /, }" "$k" "$first" "$lratio"
  done <<< "$aout"
done
python3 - "$out/rows" "$deck_skin" <<'PY'
import sys, statistics as st
rows = [line.split() for line in open(sys.argv[1])]
for p in dict.fromkeys(r[0] for r in rows):
    b, s, l = (st.median(float(r[c]) for r in rows if r[0] == p) for c in (1, 2, 3))
    print(f"cores {p}: median biax {b:.1f} ns (default skin), {s:.1f} ns (the deck's skin {sys.argv[2]} m), "
          f"LAMMPS {l:.1f} ns per particle-step; ratio biax/LAMMPS {b / l:.2f} (default skin), {s / l:.2f} (deck's)")
PY
if [ -s "$out/alternating" ]; then
  python3 - "$out/alternating" "$first" <<'PY'
import sys, statistics as st
rows = [line.split() for line in open(sys.argv[1])]
for k in dict.fromkeys(r[0] for r in rows):
    b, l = (st.median(float(r[c]) for r in rows if r[0] == k) for c in (1, 2))
    print(f"{k} against {sys.argv[2]} core(s), median over the rounds: biax alternating {b:.2f}, LAMMPS {l:.2f}")
PY
fi
