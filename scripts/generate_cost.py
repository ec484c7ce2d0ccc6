#!/usr/bin/env python3
"""What the generate stage costs, in CPU time: its steps, rebuilds, and (``--profile``) where the
time goes, by cProfile on CPU time.

    python3 scripts/generate_cost.py CONFIG [--profile] [--set KEY=VALUE ...]

Runs the stage alone (``generate.start`` then ``generate.advance`` in the driver's 2,000-cycle
chunks) on one numba thread and prints the steps, rebuilds, CPU seconds and ns per
particle-step, and the stage's summary (porosity, installed stress).  ``--set`` as in
``biax run`` (e.g. ``--set generate.timestep_factor=1``).  CPU time, so it means something on a
shared machine; the first chunk includes loading the numba cache.  Figures: docs/engine.md,
"Generate's cost".
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

import numba
import numpy as np

from biaxcli import config as C
from biaxcli.engine import simulation
from biaxcli.stages import generate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("config")
    ap.add_argument("--profile", action="store_true", help="cProfile on CPU time, 25 rows by cumulative time")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args()
    numba.set_num_threads(1)
    cfg = C.config_with_overrides(C.load_config(a.config), a.sets)
    sim, state = generate.start(None, cfg, np.random.default_rng(cfg.generate.seed))
    rebuilds = [0]
    plain = simulation.Simulation.rebuild

    def counted(self, *args, **kw):
        rebuilds[0] += 1
        return plain(self, *args, **kw)

    simulation.Simulation.rebuild = counted
    prof = cProfile.Profile(time.process_time) if a.profile else None
    t0 = time.process_time()
    if prof:
        prof.enable()
    while True:
        report = generate.advance(sim, cfg, state, 2000)
        if report.done:
            break
    if prof:
        prof.disable()
    cpu = time.process_time() - t0
    n = sim.particles.n
    print(f"{n} disks, {sim.step_count} steps, {rebuilds[0]} rebuilds, {state['expansions']} radius multiplications, "
          f"CPU {cpu:.2f} s, {cpu / sim.step_count / n * 1e9:.1f} ns per particle-step")
    print({k: v for k, v in report.summary.items() if not k.startswith("grading")})
    if prof:
        pstats.Stats(prof).sort_stats("cumulative").print_stats(25)


if __name__ == "__main__":
    main()
