#!/usr/bin/env python3
"""Validation of a finished ``stress``-mode run against the membrane's promises (issue: flexible
lateral boundaries): from the end of homogenize to the strain limit,

* the confining stress measured inside (``sigma_x_measured``: the contact stress of the central
  full-height strip, branch-weighted, biaxcli/stages/load.py) within 2 % of the target at every
  sample; where the run has them, the parts of its excess from the strip's force balance
  (boundary, damping, inertia: measure.strip_force_balance) are printed after the checks;
* the left and right membrane forces equal to 0.1 % of either;
* no particle outside the specimen (between the platens and inside the membranes' envelope);
* the loading quasi-static (inertial number below 1e-3).

Prints one line per check with the figures and exits 1 if one fails.  Usage:
``python3 scripts/check_stress_mode.py RUN_DIR``.
"""

from __future__ import annotations

import sys

import numpy as np

from biaxcli import checkpoint as ck
from biaxcli import pipeline
from biaxcli.stages import base, membranes


def main(run_dir: str) -> int:
    path = pipeline.run_file(run_dir)
    cfg = pipeline.load_config(run_dir)
    h = ck.read_history(path, "load")
    target = cfg.servo.confining_stress
    err = h["sigma_x_measured"] / target - 1.0
    lr = np.abs(h["force_left"] - h["force_right"]) / np.minimum(np.abs(h["force_left"]), np.abs(h["force_right"]))
    sim, _, _, _ = ck.load_checkpoint(path, stage="load")
    sides = membranes.apply_pressure(sim, cfg, target)
    y0, y1 = base.platens(sim)
    p = sim.particles
    x_lo = min(float(np.min(p.positions[sides[n][0], 0] - p.radius[sides[n][0]])) for n in ("left", "right"))
    x_hi = max(float(np.max(p.positions[sides[n][0], 0] + p.radius[sides[n][0]])) for n in ("left", "right"))
    out_y = np.count_nonzero((p.positions[:, 1] < y0) | (p.positions[:, 1] > y1))
    out_x = np.count_nonzero((p.positions[:, 0] < x_lo) | (p.positions[:, 0] > x_hi))
    checks = [
        ("confining stress inside within 2 % at every sample", np.abs(err).max() <= 0.02,
         f"{len(err)} samples: mean {err.mean():+.2%}, std {err.std():.2%}, largest {np.abs(err).max():.2%}, "
         f"{np.mean(np.abs(err) > 0.02):.1%} of samples beyond 2 %"),
        ("left/right membrane forces within 0.1 %", lr.max() <= 1e-3, f"largest relative difference {lr.max():.2e}"),
        ("no particle outside the specimen", out_x + out_y == 0,
         f"{out_y} below/above the platens, {out_x} outside the membranes' envelope, of {p.n}"),
        ("quasi-static (inertial number < 1e-3)", h["inertial_number"].max() < 1e-3,
         f"largest inertial number {h['inertial_number'].max():.2e}"),
    ]
    for name, ok, text in checks:
        print(f"{'PASS' if ok else 'FAIL'}  {name}: {text}")
    if "sigma_x_inertia" in h:  # the strip's force balance (runs written since these series exist)
        parts = {k: h[f"sigma_x_{k}"] / target for k in ("boundary", "damping", "inertia")}
        parts["boundary"] = parts["boundary"] - 1.0
        worst = int(np.argmax(np.abs(err)))
        print("where the excess comes from (strip force balance, parts of sigma_x_measured / target - 1): " +
              "; ".join(f"{k} mean {v.mean():+.2%}, std {v.std():.2%}" for k, v in parts.items()) +
              f"; at the largest excursion ({err[worst]:+.2%}, eps_y {h['eps_y'][worst]:.4f}): " +
              ", ".join(f"{k} {v[worst]:+.2%}" for k, v in parts.items()))
    print(f"strain reached {h['eps_y'][-1]:.4f}; peak deviator {h['deviatoric'].max():.4g} Pa at eps_y "
          f"{h['eps_y'][int(np.argmax(h['deviatoric']))]:.4f}; eps_v at the end {h['eps_v'][-1]:.4f}")
    return 0 if all(ok for _, ok, _ in checks) else 1


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    sys.exit(main(sys.argv[1]))
