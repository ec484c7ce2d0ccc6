#!/usr/bin/env bash
# A small parameter study with biax's own commands: one specimen is generated once, then seated
# at three confining stresses by branching from the end of its generate stage.
#
#   scripts/confining_study.sh [CONFIG] [OUT]      (defaults: configs/quick.toml, runs/confining)
#
# Prints one line per confining stress: its run directory and the seat stage's record (JSON).
set -euo pipefail
config=${1:-configs/quick.toml}
out=${2:-runs/confining}
mkdir -p "$out"

base="$out/base"
if [ ! -f "$base/run.h5" ]; then
  # the seating stress is set explicitly, so that generate does not depend on [servo] and
  # the branches below may change the servo stresses
  biax run "$config" -o "$base" --set 'stages=["generate"]' --set generate.seating_stress=1e6 --quiet
else
  biax resume "$base" --quiet
fi

for sigma in 5.0e5 1.0e6 2.0e6; do
  dir="$out/sigma_$sigma"
  if [ -f "$dir/run.h5" ]; then
    biax resume "$dir" --quiet            # finished runs return at once; cut ones continue
  else
    biax branch "$base" --from generate -o "$dir" --quiet \
      --set 'stages=["generate","seat"]' \
      --set "servo.confining_stress=$sigma" --set "servo.vertical_stress=$sigma"
  fi
done

for sigma in 5.0e5 1.0e6 2.0e6; do
  dir="$out/sigma_$sigma"
  printf '%s\t%s\n' "$dir" "$(biax status "$dir" --json)"
done
