#!/usr/bin/env bash
# The measurements of docs/velocity-mode.md.  Each RUN is one run directory under OUT_DIR, run
# niced with one numba thread, its CPU time (user + system, s) written to OUT_DIR/RUN.cpu; then the
# summary keys of every run under OUT_DIR are printed, one table row each (CPU: the whole run's;
# scripts/velocity_table.py), and the fast-loading table when fast runs were asked for.  The
# groups table and fast write their tables into docs/velocity-mode.md.
#   scripts/velocity_mode.sh OUT_DIR [RUN...]      (default: table hard)
# RUN names:
#   rigid stress velocity        configs/table2.toml in each mode from scratch
#   velocity-2vp                 velocity, branched from the velocity run's membrane-init at 2 v_p with
#                                loading.timestep_factor = 0.8 (at the default 1 the config check refuses
#                                it: Lambda = 4.7); velocity-2vp-f1: the same at 1 (servo.velocity_limits
#                                = false, as every run that the check refuses: fast-*, the 10vp ones)
#   velocity-seed2 velocity-seed3  velocity mode, generate.seed = 2 and 3
#   velocity-10vp stress-10vp    the velocity and stress runs branched at 10 v_p (velocity: from its
#                                membrane-init; stress: from its homogenize)
#   velocity-10vp-soft           the velocity run branched from its seat at 10 v_p with
#                                boundary.ball_stiffness_factor = 0.01
#   velocity-error-only          the paper's servo (feed-forward and integral term off)
#   quick-CASE small-CASE        a hard case in velocity mode, CASE one of base (as shipped),
#                                friction0, gravity, 10vp, rratio3, rbR_B (boundary.boundary_radius
#                                = R_B), vpV (loading.platen_velocity = V), on configs/quick.toml (quick-) or on configs/table2.toml's
#                                grains in a 16 mm x 32 mm box (small-); -seedN: generate.seed = N
#   fast-mi-seedN                velocity mode up to membrane-init on table2.toml's grains in the
#                                16 mm x 32 mm box (small-), generate.seed = N
#   fast-MODE-vV[-fF][-bB]-seedN MODE (velocity, rigid or stress) loaded at loading.platen_velocity = V
#                                (and loading.timestep_factor = F; boundary.ball_stiffness_factor = B),
#                                branched from fast-mi-seedN (velocity: from its membrane-init, or with B
#                                from its seat; rigid and stress: from its seat: one specimen)
#   radius  = quick-rb1.33e-4, quick-rb4e-4, seeds 1-3 (with quick-base's radius, 2.5e-4)
#   fast    = for N = 1-3: fast-mi-seedN, velocity at V = 3, 5, 7, 10 v_p with the load's time-step
#             factor 0.3 and 1 (the default), stress at the same speeds, rigid at 7 and 10 v_p, velocity with
#             boundary.ball_stiffness_factor = 0.01 at 10 v_p
#   table   = rigid stress velocity velocity-2vp velocity-2vp-f1 velocity-seed2 velocity-seed3
#   hard    = every quick-CASE, then every small-CASE
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
out="$(mkdir -p "$1" && cd "$1" && pwd)"; shift
export PYTHONPATH="$here${PYTHONPATH:+:$PYTHONPATH}" NUMBA_NUM_THREADS=1
biax() { (cd "$here" && nice -n 15 /usr/bin/time -f "%U %S" -o "$out/$name.cpu" \
  python3 -c 'from biaxcli.cli.main import app; app()' "$@"); }
velocity=(--set 'boundary.mode="velocity"')
# the runs on both sides of the fast-loading rule (config.checks.velocity_problems) turn it off
unlimited=(--set servo.velocity_limits=false)
# the hard cases (item 4 of issue 17): NAME -> --set overrides; Rmax/Rmin = 3 keeps the specimen's
# mean radius (quick: r_min 4e-4 at 1.66; Table 2: 7.5e-4 at 1.66); one override a line
cases=(base friction0 gravity 10vp rratio3)
hard_sets() {  # CASE R_MIN_AT_RATIO_3
  case "$1" in
    base) ;;
    friction0) echo particles.friction=0.0 ;;
    gravity) echo 'engine.gravity=[0.0,-9.81]' ;;
    10vp) echo loading.platen_velocity=0.5 ;;
    vp*) echo "loading.platen_velocity=${1#vp}" ;;
    rratio3) echo particles.r_ratio=3.0; echo "particles.r_min=$2" ;;
    rb*) echo "boundary.boundary_radius=${1#rb}" ;;
    *) echo "unknown case: $1" >&2; exit 2 ;;
  esac
}
small=(--set specimen.width=16e-3 --set specimen.height=32e-3)
fast_speeds=(0.15 0.25 0.35 0.5)  # 3, 5, 7, 10 x Table 2's v_p
stages_of() {  # MODE: its whole pipeline, as a --set value
  case "$1" in
    rigid) echo 'stages=["generate","seat","load"]' ;;
    stress) echo 'stages=["generate","seat","membrane-init","homogenize","load"]' ;;
    velocity) echo 'stages=["generate","seat","membrane-init","load"]' ;;
  esac
}
one() {
  name="$1"
  local seed=() base="$1"
  if [[ "$name" =~ ^(quick|small)-.*-seed([0-9]+)$ ]]; then
    seed=(--set "generate.seed=${BASH_REMATCH[2]}"); base="${name%-seed*}"
  fi
  case "$name" in
    rigid|stress) biax run configs/table2.toml -o "$out/$name" --overwrite -q --set "boundary.mode=\"$name\"" ;;
    velocity) biax run configs/table2.toml -o "$out/$name" --overwrite -q "${velocity[@]}" ;;
    velocity-2vp) biax branch "$out/velocity" --from membrane-init -o "$out/$name" -q \
      --set loading.platen_velocity=0.1 --set loading.timestep_factor=0.8 ;;  # the default 1: Lambda 4.7, refused
    velocity-2vp-f1) biax branch "$out/velocity" --from membrane-init -o "$out/$name" -q \
      --set loading.platen_velocity=0.1 "${unlimited[@]}" ;;
    velocity-10vp) biax branch "$out/velocity" --from membrane-init -o "$out/$name" -q --set loading.platen_velocity=0.5 \
      "${unlimited[@]}" ;;
    velocity-10vp-soft) biax branch "$out/velocity" --from seat -o "$out/$name" -q --set loading.platen_velocity=0.5 \
      --set boundary.ball_stiffness_factor=0.01 "${unlimited[@]}" ;;
    stress-10vp) biax branch "$out/stress" --from homogenize -o "$out/$name" -q --set loading.platen_velocity=0.5 ;;
    velocity-seed*) biax run configs/table2.toml -o "$out/$name" --overwrite -q "${velocity[@]}" \
      --set "generate.seed=${name#velocity-seed}" ;;
    velocity-error-only) biax run configs/table2.toml -o "$out/$name" --overwrite -q "${velocity[@]}" \
      --set servo.velocity_feedforward=0.0 --set servo.velocity_integral_intervals=0 ;;
    fast-mi-seed*) biax run configs/table2.toml -o "$out/$name" --overwrite -q "${velocity[@]}" "${small[@]}" \
      --set "generate.seed=${name#fast-mi-seed}" --set 'stages=["generate","seat","membrane-init"]' "${unlimited[@]}" ;;
    fast-*-v*-seed*) local mode="${name#fast-}" from=seat factor=()
      local speed="${mode#*-v}"; speed="${speed%-seed*}"; mode="${mode%%-*}"
      [[ "$mode" == velocity ]] && from=membrane-init
      if [[ "$speed" == *-b* ]]; then  # softer balls: membrane-init builds them, so from seat
        factor+=(--set "boundary.ball_stiffness_factor=${speed#*-b}"); speed="${speed%-b*}"; from=seat; fi
      if [[ "$speed" == *-f* ]]; then factor+=(--set "loading.timestep_factor=${speed#*-f}"); speed="${speed%-f*}"; fi
      # the mode is set only where it changes (a branch from membrane-init may not name it)
      [[ "$from" == seat ]] && factor+=(--set "boundary.mode=\"$mode\"" --set "$(stages_of "$mode")")
      rm -rf "${out:?}/$name"
      biax branch "$out/fast-mi-seed${name##*-seed}" --from "$from" -o "$out/$name" -q \
        --set "loading.platen_velocity=$speed" --set "$(stages_of velocity)" "${factor[@]}" ;;
    quick-*) local sets=(); mapfile -t sets < <(hard_sets "${base#quick-}" 2.66e-4 | sed 's/^/--set\n/')
      biax run configs/quick.toml -o "$out/$name" --overwrite -q "${velocity[@]}" "${sets[@]}" "${seed[@]}" ;;
    small-*) local sets=(); mapfile -t sets < <(hard_sets "${base#small-}" 4.99e-4 | sed 's/^/--set\n/')
      biax run configs/table2.toml -o "$out/$name" --overwrite -q "${velocity[@]}" "${small[@]}" "${sets[@]}" \
        "${seed[@]}" ;;
    *) echo "unknown run: $name" >&2; exit 2 ;;
  esac
}
fast_seed() {  # N: the fast group's runs of one seed
  [[ -f "$out/fast-mi-seed$1/run.h5" ]] || one "fast-mi-seed$1" || true
  for v in "${fast_speeds[@]}"; do for f in 0.3 1.0; do one "fast-velocity-v$v-f$f-seed$1" || true; done; done
  for v in "${fast_speeds[@]}"; do one "fast-stress-v$v-seed$1" || true; done
  for v in 0.35 0.5; do one "fast-rigid-v$v-seed$1" || true; done
  one "fast-velocity-v0.5-b0.01-seed$1" || true
}
runs=("${@:-table hard}")
for r in ${runs[@]}; do
  case "$r" in
    table) for n in rigid stress velocity velocity-2vp velocity-2vp-f1 velocity-seed2 velocity-seed3; do one "$n" || true; done ;;
    fast) for n in 1 2 3; do fast_seed "$n"; done ;;
    fast-seed*) fast_seed "${r#fast-seed}" ;;
    radius) for n in 1 2 3; do for rb in 1.33e-4 2.5e-4 4e-4; do one "quick-rb$rb-seed$n" || true; done; done ;;
    hard) for c in "${cases[@]}"; do one "quick-$c" || true; done
      for c in "${cases[@]}"; do one "small-$c" || true; done ;;
    *) one "$r" || true ;;
  esac
done
# one table row per run (scripts/velocity_table.py); the groups table and fast also write theirs
# into docs/velocity-mode.md, between its markers
table=(nice -n 15 python3 "$here/scripts/velocity_table.py" "$out")
for r in ${runs[@]}; do
  case "$r" in
    table) "${table[@]}" --doc "$here/docs/velocity-mode.md" --section table \
      --command "scripts/velocity_mode.sh OUT table" >/dev/null ;;
    fast) "${table[@]}" --fast --doc "$here/docs/velocity-mode.md" --section fast \
      --command "scripts/velocity_mode.sh OUT fast" >/dev/null ;;
  esac
done
"${table[@]}"
if [[ " ${runs[*]} " == *" fast"* ]]; then "${table[@]}" --fast; fi
