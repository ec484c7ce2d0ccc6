#!/usr/bin/env python3
"""Where a neighbour-list rebuild's time goes, part by part (docs/engine.md, "Rebuild of the
neighbour list").

    python3 scripts/rebuild_split.py [--packing ../shared/bench/walled20k.csv] [--repeats 20]

Builds the `biax bench` scene of the packing (kn = ks = 2e6 N/m, mu = 0.5, dt = 2e-6 s), runs
300 steps so that the contacts carry history, then times each part of
``neighbors.build_contacts`` called alone on that state, and the whole rebuild, in CPU time of
this process on the current numba thread count (µs per call, mean of ``--repeats``).  Timings,
not a test.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from biaxcli import bench
from biaxcli.engine import neighbors as nb
from biaxcli.engine import simulation


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--packing", default="../shared/bench/walled20k.csv")
    ap.add_argument("--repeats", type=int, default=20)
    a = ap.parse_args()
    pos, r = bench.read_packing(a.packing)
    sim = bench.scene(pos, r, kn=2e6, ks=2e6, mu=0.5, dt=2e-6)
    sim.run(300)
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


if __name__ == "__main__":
    main()
