#!/usr/bin/env python3
"""The hardest robustness cases of issue 7, too long for the test suite (docs/robustness.md).

    python3 scripts/hard_cases.py drift [--steps 10000000] [--friction 0.5]
        1e7 undamped steps of the seated quick specimen, walls still: the energy drift
    python3 scripts/hard_cases.py large [--particles 200000] [--cycles 2000] [--full]
        a specimen of ~200,000 disks (quick.toml's grains, the box scaled): peak memory per
        disk, time per cycle, guard cost; --full runs the whole pipeline
    python3 scripts/hard_cases.py soft-walls [--full]
        Table 2 with walls.lateral_stiffness_factor = 0.001 (generate + seat, rigid mode; --full:
        the whole stress-mode pipeline)
    python3 scripts/hard_cases.py guard-cost [--particles 20000 200000]
        ns per particle of one blow-up check (biaxcli.guard.check)
    python3 scripts/hard_cases.py cases
        the quick.toml hard cases of tests/test_robustness_hard.py plus the two that fail
        (friction 0 and kn/ks = 10 in stress mode): one line each

Each prints what it measured, one line per figure.  Use --threads to set numba's threads (the
default 1 keeps figures comparable on a shared machine).
"""

from __future__ import annotations

import argparse
import json
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from biaxcli import checkpoint as ck
from biaxcli import config as C
from biaxcli import guard, pipeline

ROOT = Path(__file__).resolve().parents[1]
QUICK = ROOT / "configs" / "quick.toml"
TABLE2 = ROOT / "configs" / "table2.toml"


def peak_rss_bytes() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024.0


def cfg_of(path: Path, *overrides: str):
    return C.config_with_overrides(C.load_config(path), list(overrides))


def run_pipeline(cfg, where: Path, max_cycles: int | None = None) -> tuple[Path, float, bool]:
    d = where / "run"
    pipeline.create(d, cfg)
    t0 = time.perf_counter()
    done = pipeline.execute(d, max_cycles=max_cycles)
    return d, time.perf_counter() - t0, done


def seated_quick(where: Path, friction: float):
    cfg = cfg_of(QUICK, 'stages=["generate","seat"]', f"particles.friction={friction}")
    d, _, _ = run_pipeline(cfg, where)
    return ck.load_checkpoint(pipeline.run_file(d), stage="seat")[0]


# -- drift -------------------------------------------------------------------------------------------
def drift(args) -> None:
    """Undamped, walls still, the seated specimen stirred (0.05 m/s random velocities): the
    relative drift of kinetic + elastic + dissipated - boundary work."""
    with tempfile.TemporaryDirectory() as tmp:
        sim = seated_quick(Path(tmp), args.friction)
    sim.local_damping = 0.0
    sim.walls.velocity[:] = 0.0
    sim.timestep_factor = args.timestep_factor
    sim.properties_changed()
    sim.particles.velocities += np.random.default_rng(0).normal(0.0, 0.05, sim.particles.velocities.shape)
    e0 = sim.energy_balance()
    scale = e0["kinetic"] + e0["elastic"]
    samples = max(int(args.samples), 1)
    per = max(args.steps // samples, 1)
    worst, t0 = 0.0, time.perf_counter()
    for k in range(samples):
        sim.run(per)
        e = sim.energy_balance()
        rel = (e["total"] - e0["total"]) / scale
        worst = max(worst, abs(rel))
        if args.verbose:
            print(f"  step {sim.step_count:>12,}  drift {rel:+.3e}  kinetic {e['kinetic']:.3e} J  "
                  f"friction {e['friction']:.3e} J", flush=True)
        problem = guard.check(sim)
        if problem:
            print(f"  blow-up: {problem.text}")
            break
    wall = time.perf_counter() - t0
    print(json.dumps({"case": "undamped drift", "steps": per * samples, "friction": args.friction,
                      "timestep_factor": args.timestep_factor, "particles": sim.particles.n,
                      "energy_scale_J": scale, "final_drift": rel, "max_abs_drift": worst,
                      "kinetic_end_J": e["kinetic"], "friction_J": e["friction"], "seconds": wall}))


# -- large ---------------------------------------------------------------------------------------------
def large(args) -> None:
    """quick.toml's grains in a box scaled to ~``particles`` disks."""
    base = cfg_of(QUICK)
    scale = float(np.sqrt(args.particles / C.fishtank_particle_count(base)))
    cfg = cfg_of(QUICK, f"specimen.width={base.specimen.width * scale!r}",
                 f"specimen.height={base.specimen.height * scale!r}")
    n = C.fishtank_particle_count(cfg)
    rss0 = peak_rss_bytes()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        d, wall, done = run_pipeline(cfg, Path(tmp), None if args.full else args.cycles)
        rows = pipeline.status(d)
        sim = ck.load_checkpoint(pipeline.run_file(d))[0]
        size = pipeline.run_file(d).stat().st_size
    cycles = sum(r["steps"] for r in rows)
    t1 = time.perf_counter()
    problem = guard.check(sim)
    check_ns = (time.perf_counter() - t1) / n * 1e9
    peak = peak_rss_bytes()
    print(json.dumps({"case": "large specimen", "particles": n, "width_m": cfg.specimen.width,
                      "height_m": cfg.specimen.height, "cycles": cycles, "finished": done,
                      "seconds": wall, "s_per_cycle": wall / max(cycles, 1),
                      "ns_per_particle_cycle": wall / max(cycles, 1) / n * 1e9,
                      "peak_rss_GB": peak / 1e9, "bytes_per_particle": (peak - 0.0) / n,
                      "bytes_per_particle_above_start": (peak - rss0) / n,
                      "estimated_memory_GB": C.estimated_memory(cfg) / 1e9, "run_file_MB": size / 1e6,
                      "guard_ns_per_particle": check_ns, "guard_problem": problem.text if problem else None,
                      "stages": [(r["stage"], r["completed"], r["steps"]) for r in rows]}))


# -- soft walls ----------------------------------------------------------------------------------------
def soft_walls(args) -> None:
    from biaxcli.engine import measure
    from biaxcli.stages import base as stage_base

    extra = [] if args.full else ['boundary.mode="rigid"', 'stages=["generate","seat"]']
    cfg = cfg_of(TABLE2, "walls.lateral_stiffness_factor=0.001", *extra)
    with tempfile.TemporaryDirectory() as tmp:
        d, wall, done = run_pipeline(cfg, Path(tmp))
        rows = pipeline.status(d)
        sim = ck.load_checkpoint(pipeline.run_file(d), stage="seat")[0]
    c, w = sim.contacts, sim.walls
    touching = np.isin(c.wall_w, [w.index("left"), w.index("right")]) & (c.wall_fn > 0)
    overlap = measure.wall_overlaps(sim.particles, w, c)[touching]
    kb, kw = C.ball_kn(cfg), C.wall_kn(cfg, "lateral")
    estimate = 2 * C.r_max(cfg) * cfg.servo.confining_stress * cfg.specimen.thickness / (kb * kw / (kb + kw))
    print(json.dumps({"case": "Table 2, lateral factor 0.001", "finished": done, "seconds": wall,
                      "stages": [(r["stage"], r["completed"], r["steps"]) for r in rows],
                      "seat_wall_stresses_Pa": stage_base.wall_stresses(w, sim.thickness),
                      "lateral_overlap_mean_m": float(overlap.mean()), "lateral_overlap_max_m": float(overlap.max()),
                      "estimate_m": estimate, "r_min_m": cfg.particles.r_min}))


# -- guard cost ----------------------------------------------------------------------------------------
def guard_cost(args) -> None:
    from biaxcli.bench import box_walls, synthetic_packing
    from biaxcli.engine import Particles, Simulation

    for n in args.particles:
        pos, r = synthetic_packing(n)
        p = Particles.from_arrays(pos, r, density=2630.0, kn=1e6, ks=1e6, mu=0.5)
        sim = Simulation(p, box_walls(pos, r, 1e6, 1e6, 0.5), local_damping=0.0, timestep=2e-6)
        sim.run(20)
        guard.check(sim)
        times = []
        for _ in range(9):
            t0 = time.perf_counter()
            guard.check(sim)
            times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        sim.run(200)
        step = (time.perf_counter() - t0) / 200
        ns = float(np.median(times)) / n * 1e9
        print(json.dumps({"case": "guard cost", "particles": n, "pairs_per_particle": sim.contacts.n_pairs / n,
                          "guard_ns_per_particle": ns, "engine_ns_per_particle_step": step / n * 1e9,
                          "overhead_per_2000_cycle_chunk": ns / (step / n * 1e9 * pipeline.CHUNK_CYCLES)}))


# -- the quick cases -------------------------------------------------------------------------------------
CASES = {
    "radius ratio 10": ["particles.r_min=1e-4", "particles.r_ratio=10"],
    "kn/ks = 0.1": ["particles.stiffness_ratio=0.1"],
    "kn/ks = 10 (rigid)": ["particles.stiffness_ratio=10", 'boundary.mode="rigid"'],
    "kn/ks = 10 (stress)": ["particles.stiffness_ratio=10"],
    "porosity 0.10": ["particles.porosity=0.10"],
    "platen velocity 10x": ["loading.platen_velocity=0.5"],
    "friction 0 (rigid)": ["particles.friction=0", 'boundary.mode="rigid"'],
    "friction 0 (stress)": ["particles.friction=0"],
    "friction 10": ["particles.friction=10"],
    "identical radii": ["particles.r_ratio=1.0"],
    "gravity 9.81": ["engine.gravity=[0, -9.81]"],
    "17 disks": ["particles.r_ratio=1.0", "specimen.width=3.2e-3", "specimen.height=3.2e-3"],
}


def cases(args) -> None:
    for name, overrides in CASES.items():
        with tempfile.TemporaryDirectory() as tmp:
            try:
                d, wall, done = run_pipeline(cfg_of(QUICK, *overrides), Path(tmp))
            except Exception as exc:  # report and go on
                print(f"{name:<22} FAILED  {type(exc).__name__}: {str(exc)[:300]}")
                continue
            rows = pipeline.status(d)
            h = ck.read_history(pipeline.run_file(d), "load")
            print(f"{name:<22} ok {wall:6.1f} s  cycles {sum(r['steps'] for r in rows):>7,}  peak deviator "
                  f"{h['deviatoric'].max():.4g} Pa  sigma_x inside {h['sigma_x_measured'].mean():.4g} Pa  "
                  f"inertial number {np.median(h['inertial_number']):.2g}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=1)
    sub = ap.add_subparsers(dest="what", required=True)
    p = sub.add_parser("drift")
    p.add_argument("--steps", type=int, default=10_000_000)
    p.add_argument("--samples", type=int, default=100)
    p.add_argument("--friction", type=float, default=0.5)
    p.add_argument("--timestep-factor", type=float, default=0.3)
    p.add_argument("--verbose", action="store_true")
    p = sub.add_parser("large")
    p.add_argument("--particles", type=int, default=200_000)
    p.add_argument("--cycles", type=int, default=2000)
    p.add_argument("--full", action="store_true")
    p = sub.add_parser("soft-walls")
    p.add_argument("--full", action="store_true")
    p = sub.add_parser("guard-cost")
    p.add_argument("--particles", type=int, nargs="+", default=[20_000, 200_000])
    sub.add_parser("cases")
    args = ap.parse_args(argv)
    import numba

    numba.set_num_threads(args.threads)
    {"drift": drift, "large": large, "soft-walls": soft_walls, "guard-cost": guard_cost, "cases": cases}[args.what](args)


if __name__ == "__main__":
    main()
