#!/usr/bin/env python3
"""This tree's engine against another checkout's, in one process, alternating (docs/engine.md,
"Against LAMMPS").

    python3 scripts/engine_ab.py OTHER [--packing ../shared/bench/walled20k.csv] [--rounds 6]
        [--steps 500] [--skin S] [--particles N] [--rebuild]

OTHER is a checkout of biax (e.g. /work/main): its ``biaxcli`` package is copied to a temporary
directory and imported under another name, so both engines run in this one process on one numba
thread, on the same `biax bench` scene (kn = ks = 2e6 N/m, mu = 0.5, dt = 2e-6 s, no damping; the
packing, or ``--particles`` disks of the synthetic lattice with kn = ks = 1e6).  After one untimed
round, each round runs ``--steps`` steps of each, in turn, timed in CPU time of this process: on
a shared machine the other processes slow both alike, which separate runs minutes apart do not.
Prints ns per particle-step of each (median of the rounds), their ratio, and whether the two runs
reached the same positions.  With ``--rebuild``: the neighbour-list rebuild instead (after 300
steps, ``--rounds`` rounds of 5 rebuilds each, the lists checked equal bit for bit).  The other
checkout's numba kernels compile on the first run (a minute or two).  Timings, not a test.
"""

from __future__ import annotations

import argparse
import importlib
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

from biaxcli import bench
from biaxcli.engine import neighbors

OTHER = "biax_other"


def other_package(checkout: str, tmp: str):
    """The other checkout's ``biaxcli`` imported as :data:`OTHER` (its bench module)."""
    shutil.copytree(Path(checkout) / "biaxcli", Path(tmp) / OTHER, ignore=shutil.ignore_patterns("__pycache__"))
    sys.path.insert(0, tmp)
    return importlib.import_module(f"{OTHER}.bench"), importlib.import_module(f"{OTHER}.engine.neighbors")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("other", help="the other checkout (a directory holding biaxcli/)")
    ap.add_argument("--packing", default="../shared/bench/walled20k.csv")
    ap.add_argument("--particles", type=int, default=0, help="synthetic lattice of N disks instead of the packing")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--skin", type=float, default=None, help="Verlet skin, m (default: the engine's)")
    ap.add_argument("--rebuild", action="store_true", help="time the rebuild of the neighbour list instead")
    a = ap.parse_args()
    numba.set_num_threads(1)
    kn = 1e6 if a.particles else 2e6
    pos, r = bench.synthetic_packing(a.particles) if a.particles else bench.read_packing(a.packing)
    n = pos.shape[0]
    with tempfile.TemporaryDirectory() as tmp:
        other_bench, other_nb = other_package(a.other, tmp)
        sims = {name: b.scene(pos, r, kn=kn, ks=kn, mu=0.5, density=2630.0, dt=2e-6, skin=a.skin)
                for name, b in (("other", other_bench), ("this", bench))}
        if a.rebuild:
            rebuild_rounds(sims["this"], {"other": other_nb, "this": neighbors}, a.rounds)
            return
        cpu = {k: [] for k in sims}
        for s in sims.values():
            s.run(a.steps)  # untimed: compilation (of the rebuild's kernels too), the first contacts
        for _ in range(a.rounds):
            for k, s in sims.items():
                t0 = time.process_time()
                s.run(a.steps)
                cpu[k].append((time.process_time() - t0) / (a.steps * n) * 1e9)
    x, y = sims["other"], sims["this"]
    same = np.array_equal(x.particles.positions, y.particles.positions) and x.rebuilds == y.rebuilds
    print(f"{n} disks, {a.rounds} rounds x {a.steps} steps, skin {y.skin:.4g} m, rebuilds {x.rebuilds} / "
          f"{y.rebuilds}, same positions: {same}")
    for k, v in cpu.items():
        print(f"  {k:5s} {np.median(v):6.1f} ns per particle-step (CPU, median; rounds {' '.join(f'{t:.1f}' for t in v)})")
    print(f"  this / other {np.median(cpu['this']) / np.median(cpu['other']):.3f} (medians)")


def rebuild_rounds(sim, modules: dict, rounds: int) -> None:
    """CPU time of ``build_contacts`` of each module on one state, alternating rounds of 5."""
    sim.run(300)
    p, w, c, skin = sim.particles, sim.walls, sim.contacts, sim.skin
    lists = {k: m.build_contacts(p, w, skin, c) for k, m in modules.items()}
    same = all(getattr(lists["other"], f).tobytes() == getattr(lists["this"], f).tobytes()
               for f in ("pair_i", "pair_j", "row_ptr", "col_ptr", "col_pair", "pair_par", "pair_par_uniform", "fs",
                         "pair_out", "pair_fn", "pair_mr", "wall_p", "wall_w", "wall_ptr", "wall_par", "wall_fs",
                         "wall_out", "wall_mr"))
    cpu = {k: [] for k in modules}
    for _ in range(rounds):
        for k, m in modules.items():
            t0 = time.process_time()
            for _ in range(5):
                m.build_contacts(p, w, skin, c)
            cpu[k].append((time.process_time() - t0) / 5 * 1e6)
    print(f"{p.n} disks, {c.n_pairs} candidate pairs, the same lists bit for bit: {same}")
    for k, v in cpu.items():
        print(f"  {k:5s} rebuild {np.median(v):7.0f} µs CPU (median of {rounds} rounds of 5)")
    print(f"  this / other {np.median(cpu['this']) / np.median(cpu['other']):.3f}")


if __name__ == "__main__":
    main()
