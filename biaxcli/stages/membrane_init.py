"""Stage ``membrane-init`` (``stress`` mode): the lateral walls become forces on the specimen's
boundary particles (the paper's INITIALIZING THE MEMBRANE).

1. The boundary particles of each side are those touching the lateral wall after seating;
   each takes the horizontal (normal) part of its wall contact force.  The shear part is
   dropped: a membrane carries no friction.
2. The two sides' totals differ slightly (the paper: "in very small magnitude but sufficient to
   cause lateral displacement"); each side's forces are scaled so that both totals equal their
   mean, F = (F_left + F_right) / 2, keeping every particle's share of its side.
3. The lateral walls are switched off and those forces applied to the particles instead (as
   external forces, constant until homogenize takes over).

The stage is an instantaneous change of boundary condition: it runs no cycles.  Its state
carries the two sets and their forces to homogenize.
"""

from __future__ import annotations

import numpy as np

from ..engine import Simulation
from . import base
from .membranes import wall_contacts


def start(sim: Simulation, cfg, rng):
    if sim is None:
        raise base.StageError("membrane-init needs a seated specimen (the seat stage)")
    if cfg.boundary.mode != "stress":
        raise base.StageError(f"membrane-init: boundary.mode = {cfg.boundary.mode!r}; this stage is for 'stress'")
    return sim, {"applied": False}


def balance(fx_left: np.ndarray, fx_right: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Scale both sides' horizontal forces (left pushing +x, right -x) so that their totals
    have the same magnitude, their mean; returns (left, right, that magnitude in N)."""
    total_l, total_r = float(np.sum(fx_left)), float(-np.sum(fx_right))
    if total_l <= 0 or total_r <= 0:
        raise base.StageError(f"membrane-init: a lateral wall carries no force (left {total_l:.3g} N, "
                              f"right {total_r:.3g} N); seat the specimen first")
    mean = 0.5 * (total_l + total_r)
    return fx_left * (mean / total_l), fx_right * (mean / total_r), mean


def advance(sim: Simulation, cfg, state: dict, cycles: int) -> base.StepReport:
    left, fl = wall_contacts(sim, "left")
    right, fr = wall_contacts(sim, "right")
    fl, fr, total = balance(fl, fr)
    w = sim.walls
    for name in ("left", "right"):
        w.active[w.index(name)] = 0
        w.velocity[w.index(name)] = 0.0
    w.velocity[:] = 0.0
    sim.walls_changed()
    p = sim.particles
    p.external_force[:] = 0.0
    p.external_force[left, 0] += fl
    p.external_force[right, 0] += fr
    state.update({"applied": True, "left_index": left, "left_force": fl, "right_index": right,
                  "right_force": fr, "side_force": total})
    summary = {"left_particles": int(left.size), "right_particles": int(right.size), "side_force": total,
               "force_left": float(np.sum(p.external_force[:, 0][left])),
               "force_right": float(-np.sum(p.external_force[:, 0][right]))}
    return base.StepReport(0, True, "boundary particles", float(left.size + right.size), 1.0, {}, summary)
