#!/usr/bin/env bash
# The shell-script way of a parametric study (what `biax sweep configs/sweep-example.toml` does):
# confining stress x platen velocity with biax's own commands.  One specimen is generated once;
# it is seated at each confining stress by `biax branch --from generate` (the seat stage is the
# first to read [servo]); each seated specimen is loaded at each velocity by `biax branch` from
# its last stage before load.  The branches of one level run in parallel (xargs -P), each with
# one numba thread.  Rerunning the script resumes cut runs and skips finished ones.
#
#   scripts/sweep_shell.sh [CONFIG] [OUT] [JOBS]    (defaults: configs/quick.toml, runs/sweep-shell, nproc)
#
# Prints one line per run: its directory and its report's summary.json (`biax report`).
set -euo pipefail
config=${1:-configs/quick.toml}
out=${2:-runs/sweep-shell}
jobs=${3:-$(nproc)}
sigmas="5.0e5 1.0e6 2.0e6"          # servo.confining_stress = servo.vertical_stress, Pa
velocities="0.025 0.05"             # loading.platen_velocity, m/s
export NUMBA_NUM_THREADS=1          # the parallel runs fill the cores
mkdir -p "$out"

# the config's whole pipeline, and the stages before load (they depend on boundary.mode)
full=$(biax config show "$config" | sed -n '/^stages = \[/,/^\]/p' | tr -d '\n ')   # stages=["generate",...,"load",]
export FULL=$full SEATED=${full/\"load\",/} OUT=$out

# run_or_resume DIR COMMAND...: resume DIR if it holds a run, else make it with COMMAND
run_or_resume() {
  local dir=$1; shift
  if [ -f "$dir/run.h5" ]; then biax resume "$dir" --quiet; else "$@"; fi
}
seat_one() {   # SIGMA
  run_or_resume "$OUT/sigma_$1" biax branch "$OUT/specimen" --from generate -o "$OUT/sigma_$1" --quiet \
    --set "$SEATED" --set "servo.confining_stress=$1" --set "servo.vertical_stress=$1"
}
load_one() {   # SIGMA VELOCITY
  local last
  last=$(echo "$SEATED" | sed 's/.*"\([a-z-]*\)",\]$/\1/')
  run_or_resume "$OUT/sigma_${1}_v_${2}" biax branch "$OUT/sigma_$1" --from "$last" -o "$OUT/sigma_${1}_v_${2}" \
    --quiet --set "$FULL" --set "loading.platen_velocity=$2"
}
export -f run_or_resume seat_one load_one

# generate.seating_stress is set, so that generate does not read [servo] and the branches may change it
run_or_resume "$out/specimen" biax run "$config" -o "$out/specimen" --quiet \
  --set 'stages=["generate"]' --set generate.seating_stress=1e6
printf '%s\n' $sigmas | xargs -P "$jobs" -I{} bash -c 'seat_one {}'
for s in $sigmas; do for v in $velocities; do echo "$s $v"; done; done |
  xargs -P "$jobs" -L1 bash -c 'load_one "$0" "$1"'

for s in $sigmas; do
  for v in $velocities; do
    dir="$out/sigma_${s}_v_$v"
    [ "$dir/report/summary.json" -nt "$dir/run.h5" ] || biax report "$dir" --no-figures >/dev/null
    printf '%s\t%s\n' "$dir" "$dir/report/summary.json"
  done
done
