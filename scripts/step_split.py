#!/usr/bin/env python3
"""Where a step's time goes, kernel by kernel (docs/engine.md, "The deck's skin, a branch-free
gather and unsigned indices").

    python3 scripts/step_split.py [--packing ../shared/bench/walled20k.csv] [--repeats 200]

Builds the `biax bench` scene of the packing (kn = ks = 2e6 N/m, mu = 0.5, dt = 2e-6 s, no
damping), runs 300 steps, then calls each kernel of the step alone on that state ``--repeats``
times: the pair kernel, the wall kernel, and the gather (with dt = 0, so that the state does not
move), in CPU time of this process on the current numba thread count (ns per particle and call).
A kernel timed alone keeps its data in cache and replays the same branches, so these figures
are lower bounds of its share of the full step.  Timings, not a test.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from biaxcli import bench
from biaxcli.engine import kernels as K


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--packing", default="../shared/bench/walled20k.csv")
    ap.add_argument("--repeats", type=int, default=200)
    a = ap.parse_args()
    pos, r = bench.read_packing(a.packing)
    sim = bench.scene(pos, r, kn=2e6, ks=2e6, mu=0.5, dt=2e-6)
    sim.run(300)
    P, C, W = sim.particles.arrays(), sim.contacts.arrays(), sim.walls.arrays()
    n, c = sim.particles.n, sim.contacts
    a_bound = 4.0 * float(np.sqrt((P.acceleration ** 2).sum(axis=1)).max())
    energy = np.zeros(4)
    kernels = {
        "pair kernel": lambda: K.ball_ball_forces(
            P.positions, P.velocities, P.omega, P.radius, P.mass, P.acceleration, C.pair_i, C.pair_j, C.pair_par,
            C.fs, C.pair_out, C.pair_fn, sim.dt, None, a_bound, True, c.par_uniform, True, None, None, 0.0, 0.0,
            None),
        "wall kernel": lambda: K.ball_wall_forces(
            P.positions, P.velocities, P.omega, P.radius, P.mass, P.acceleration, C.wall_p, C.wall_w, C.wall_par,
            C.wall_fs, C.wall_out, W.point, W.normal, W.velocity, W.force, sim.dt, None, energy, a_bound, True,
            True, None),
        "gather (dt = 0)": lambda: K.gather_and_integrate(
            P.positions, P.velocities, P.omega, P.theta, P.mass, P.inertia, P.force, P.acceleration, P.moment,
            P.external_force, P.fixed, C.row_ptr, C.col_ptr, C.col_pair, C.pair_out, C.wall_ptr, C.wall_out, 0.0,
            0.0, 0.0, 0.0, C.ref_positions, sim.damping_frame, True, False),
    }
    print(f"{n} disks, {c.n_pairs} candidate pairs, {int((c.pair_fn > 0).sum())} touching, {c.n_wall} wall candidates")
    for name, f in kernels.items():
        f()
        t0 = time.process_time()
        for _ in range(a.repeats):
            f()
        print(f"{name:18s} {(time.process_time() - t0) / a.repeats / n * 1e9:6.1f} ns per particle (CPU)")


if __name__ == "__main__":
    main()
