#!/usr/bin/env python3
"""Where a neighbour-list rebuild's time goes, part by part, or with ``--step`` a step's, kernel
by kernel (docs/engine.md, "Rebuild of the neighbour list" and "The deck's skin, a branch-free
gather and unsigned indices").

    python3 scripts/rebuild_split.py [--packing ../shared/bench/walled20k.csv] [--repeats N] [--step]

Builds the `biax bench` scene of the packing (kn = ks = 2e6 N/m, mu = 0.5, dt = 2e-6 s), runs
300 steps so that the contacts carry history, then times each part of
``neighbors.build_contacts`` called alone on that state, and the whole rebuild (µs per call,
mean of ``--repeats``, default 20); with ``--step``, each kernel of the step called alone: the
pair kernel, the wall kernel and the gather with dt = 0, so that the state does not move (ns per
particle and call, default 200 repeats; a kernel timed alone keeps its data in cache and replays
the same branches, so these are lower bounds of its share of the full step).  CPU time of this
process on the current numba thread count.  Timings, not a test.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from biaxcli import bench
from biaxcli.engine import kernels as K
from biaxcli.engine import neighbors as nb
from biaxcli.engine import simulation


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--packing", default="../shared/bench/walled20k.csv")
    ap.add_argument("--repeats", type=int, default=None, help="calls timed (default 20, with --step 200)")
    ap.add_argument("--step", action="store_true", help="the step's kernels instead of the rebuild's parts")
    a = ap.parse_args()
    pos, r = bench.read_packing(a.packing)
    sim = bench.scene(pos, r, kn=2e6, ks=2e6, mu=0.5, dt=2e-6)
    sim.run(300)
    if a.step:
        step_kernels(sim, a.repeats or 200)
        return
    a.repeats = a.repeats or 20
    p, w, c = sim.particles, sim.walls, sim.contacts
    n, skin = p.n, sim.skin
    cell = 2.0 * float(p.radius.max()) + skin

    def cpu_us(f):
        f()
        t0 = time.process_time()
        for _ in range(a.repeats):
            f()
        return (time.process_time() - t0) / a.repeats * 1e6

    x0, y0, size, gx, gy, cs, items = nb._cell_sort(p.positions, cell, 4 * n)
    ps, rs = nb._sorted_copy(p.positions, p.radius, items)
    buf, counts = np.empty((n, nb.SCAN_WIDTH), dtype=nb.INDEX), np.empty(n, dtype=np.int64)
    nb._scan_pairs(ps, rs, skin, x0, y0, size, gx, gy, cs, items, buf, counts)
    ptr, pi, pj = nb._offsets_and_slots(counts, n)
    pidx = nb._match_pairs(c.row_ptr, c.pair_j, c.row_ptr, c.pair_j)
    parts = {
        "cell sort (serial)": lambda: nb._cell_sort(p.positions, cell, 4 * n),
        "sorted copy": lambda: nb._sorted_copy(p.positions, p.radius, items),
        "pair scan": lambda: nb._scan_pairs(ps, rs, skin, x0, y0, size, gx, gy, cs, items, buf, counts),
        "row offsets (serial)": lambda: nb._offsets_and_slots(counts, n),
        "row fill": lambda: nb._fill_rows(buf, ptr, pi, pj),
        "by-j columns (serial)": lambda: nb._columns(n, c.pair_j),
        "wall candidates": lambda: nb._wall_candidates(p.positions, p.radius, skin, w.point, w.normal, w.active),
        "history merge": lambda: nb._match_pairs(c.row_ptr, c.pair_j, c.row_ptr, c.pair_j),
        "wall merge (serial)": lambda: nb._match_walls(c.wall_p, c.wall_w, c.wall_p, c.wall_w),
        "carried pair history": lambda: nb._carried_all(pidx, c.fs, c.pair_fn, c.pair_mr, c.pair_out),
        "pair parameters": lambda: nb.pair_parameters(p, w, c),
        "critical time step": lambda: simulation.critical_timestep(p, c, 0.0),
        "whole rebuild": sim.rebuild,
    }
    print(f"{n} disks, {c.n_pairs} candidate pairs")
    for name, f in parts.items():
        print(f"{name:26s} {cpu_us(f):9.1f} µs CPU")


def step_kernels(sim, repeats: int) -> None:
    """CPU time of each kernel of one step called alone on ``sim``'s state, ns per particle."""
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
        for _ in range(repeats):
            f()
        print(f"{name:18s} {(time.process_time() - t0) / repeats / n * 1e9:6.1f} ns per particle (CPU)")


if __name__ == "__main__":
    main()
