"""Stage ``seat``: the four walls servo-controlled to the target stresses (PFC fishtank).

Each wall moves along its normal at the speed of :func:`base.servo_velocities` (gain from the
wall's contact stiffness, its contact count and the time step; capped).  The stage ends when
every wall is within ``servo.tolerance`` of its target, |(sigma - sigma_t) / sigma_t| <= eps,
and the unbalanced-force ratio is below ``servo.equilibrium_ratio``, both for
``servo.sustain_cycles`` consecutive cycles.  The walls are then stopped, and the specimen's
width and height become the reference dimensions of the loading stage.

The servo only trims: the generate stage hands over a jammed specimen already at the isotropic
seating stress (its step 5).  Seating Table 2 then takes ~2.5e3 cycles.  When seat itself had to
unload the ~330 MPa that Eq. (14) leaves, the walls reached the targets within ~3e4 cycles, but
the unloaded frictional packing was marginal (coordination ~3.0, ~100 rattlers of 563) and crept
under the platens, which sat 10-25 % below target while moving in at 0.01-0.02 m/s -- the steady
lag v / G of a proportional servo, not an oscillation -- for 6.6e5 cycles.  No servo setting
cured that (docs/config.md, ``[servo]``).
"""

from __future__ import annotations

import numpy as np

from ..engine import Simulation
from . import base, registry

#: this stage's name, modes and the config keys it reads (:mod:`biaxcli.stages.registry`)
STAGE = registry.SEAT


def targets(cfg) -> dict:
    s = cfg.servo
    return {"bottom": s.vertical_stress, "top": s.vertical_stress,
            "left": s.confining_stress, "right": s.confining_stress}


def start(sim: Simulation, cfg, rng):
    if sim is None:
        raise base.StageError("seat needs the specimen of the generate stage")
    return sim, {"within_cycles": 0, "stage_cycles": 0}


def relative_errors(stresses: dict, goal: dict) -> dict:
    return {k: abs(stresses[k] - goal[k]) / goal[k] for k in goal}


SERIES = ("cycle", "sigma_x_wall", "sigma_y_wall", "sigma_xx_inside", "sigma_yy_inside", "width", "height",
          "unbalanced_ratio", "max_error")


def advance(sim: Simulation, cfg, state: dict, cycles: int) -> base.StepReport:
    s = cfg.servo
    goal = targets(cfg)
    now = {"worst": np.inf}  # the last interval's measures

    def control(sim):
        base.servo_velocities(sim, goal, s.gain, s.max_velocity, base.CONTROL_INTERVAL)

    def observe(sim):
        state["stage_cycles"] += base.CONTROL_INTERVAL
        now["stresses"] = base.wall_stresses(sim.walls, sim.thickness)
        now["worst"] = max(relative_errors(now["stresses"], goal).values())
        now["ratio"] = sim.unbalanced_ratio()
        if now["worst"] <= s.tolerance and now["ratio"] <= s.equilibrium_ratio:
            state["within_cycles"] += base.CONTROL_INTERVAL
        else:
            state["within_cycles"] = 0
        return False

    def sample(sim):
        st, w = now["stresses"], sim.walls
        width, height = base.box_size(w)
        b, t, l, r = (w.index(n) for n in base.BOX_WALLS)
        inner = sim.stress((w.point[l, 0], w.point[r, 0], w.point[b, 1], w.point[t, 1]))
        return (sim.step_count, 0.5 * (st["left"] + st["right"]), 0.5 * (st["bottom"] + st["top"]), inner[0, 0],
                inner[1, 1], width, height, now["ratio"], now["worst"])

    def after(sim, ending):
        if state["within_cycles"] >= s.sustain_cycles:
            return True
        if state["stage_cycles"] > cfg.generate.max_cycles:
            raise base.StageError(
                f"seat: the walls did not hold the target stresses within servo.tolerance = {s.tolerance} "
                f"after {cfg.generate.max_cycles} cycles (worst relative error {now['worst']:.3g}, "
                f"unbalanced ratio {now['ratio']:.3g})")
        return False

    done_cycles, rows, done = base.drive(sim, cfg, cycles, SERIES, sample, control=control, observe=observe,
                                         after=after)
    worst = now["worst"]
    summary = {}
    if done:
        sim.walls.velocity[:] = 0.0
        width, height = base.box_size(sim.walls)
        state["reference_width"] = width
        state["reference_height"] = height
        summary = {"reference_width": width, "reference_height": height, "max_stress_error": worst,
                   "unbalanced_ratio": sim.unbalanced_ratio()}
    frac = min(1.0, state["within_cycles"] / s.sustain_cycles)
    return base.StepReport(done_cycles, done, "worst stress error", worst, frac, rows, summary)
