#!/usr/bin/env python3
"""What each "model only what a scene needs" shortcut saves, in ns per particle-step.

    python3 scripts/shortcuts_bench.py [--particles 20000] [--steps 2000] [--repeats 5] [--threads 1]

Runs the `biax bench` scene (biaxcli.bench: dense lattice, four walls, no damping) in pairs,
the shortcut against the full computation it replaces, one after the other in one process, and
prints one JSON line per pair with the medians and their ratio.  The pairs:

* frictionless (mu = 0): no tangential law, no rotation (Simulation.shear_active) against the
  same scene with the full law forced;
* rolling resistance off (mu_r = 0, its kernels not called) against mu_r = 0.2;
* nothing applied (no gravity, no external force) and alpha = 0: the gather keeps no work and
  damping accounts; against gravity on, which needs them (the gravity term itself costs nothing);
* one material (every pair has the same Kn, ks, mu: Contacts.par_uniform): the pair kernel is
  compiled without the per-pair parameter loads; against the general kernel forced.

The membrane-detection shortcut is a stage-level one (boundary.redetect_fraction); its figures
are in docs/engine.md, from `biax run` on Table 2 with the fraction 0 and 0.25.
"""

from __future__ import annotations

import argparse
import json

import numba
import numpy as np

from biaxcli import bench
from biaxcli.bench import synthetic_packing
from biaxcli.engine import Simulation


def scene(n: int, mu: float, **sim_kw) -> Simulation:
    pos, r = synthetic_packing(n)
    return bench.scene(pos, r, kn=1e6, ks=1e6, mu=mu, **sim_kw)


def median_ns(sim: Simulation, steps: int, repeats: int) -> float:
    return float(np.median(bench.timed_runs(sim, steps, repeats))) / (steps * sim.particles.n) * 1e9


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--particles", type=int, default=20_000)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    numba.set_num_threads(a.threads)

    def pair(name: str, shortcut: Simulation, full: Simulation) -> None:
        fast, slow = median_ns(shortcut, a.steps, a.repeats), median_ns(full, a.steps, a.repeats)
        print(json.dumps({"shortcut": name, "particles": shortcut.particles.n, "threads": a.threads,
                          "ns_shortcut": round(fast, 1), "ns_full": round(slow, 1),
                          "full_over_shortcut": round(slow / fast, 3)}), flush=True)

    forced = scene(a.particles, 0.0)
    forced.shear_active = lambda: True
    pair("frictionless: no tangential law, no rotation", scene(a.particles, 0.0), forced)
    pair("rolling resistance off", scene(a.particles, 0.5), scene(a.particles, 0.5, rolling_friction=0.2))
    pair("nothing applied, undamped: no work or damping accounts (against gravity on)", scene(a.particles, 0.5),
         scene(a.particles, 0.5, gravity=(0.0, -9.81)))
    general = scene(a.particles, 0.5)
    rebuild = general.rebuild

    def rebuild_general() -> None:
        rebuild()
        general.contacts.pair_par_uniform = np.zeros(0)  # as if the pairs differed

    general.rebuild = rebuild_general
    general.rebuild()
    pair("one material: no per-pair parameter loads", scene(a.particles, 0.5), general)


if __name__ == "__main__":
    main()
