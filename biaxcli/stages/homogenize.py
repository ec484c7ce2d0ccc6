"""Stage ``homogenize`` (``stress`` mode): the boundary forces go from the wall's chain-force
pattern to a uniform pressure (the paper's HOMOGENIZATION OF BOUNDARY FORCES).

The paper makes each boundary particle's share of its side's force proportional to its
relative height h_k^r = h_k^e / h (Fig. 4) and stops when the standard deviation of the force
shares is below that of the relative heights on both sides; the boundary particles' x-velocity
is held at zero meanwhile.  Its update rule is only sketched ("reduced in a proportion of the
standard deviation ... a proportion of the sum of reductions is added"), so biax uses a rule
with the same end point and a bounded number of iterations:

* h_k^e is the tributary height of particle k on the probe membrane
  (:mod:`biaxcli.engine.membrane`); the target share is t_k = h_k^e / sum(h^e) on its side;
* the side's particles U are those of membrane-init (wall contacts) and of the membrane;
  p0_k is the share membrane-init gave k (0 for membrane-only particles), t_k is 0 for
  wall-contact particles the membrane does not reach;
* iteration i of N (``boundary.homogenize_iterations``, one control interval of 10 cycles each)
  sets the shares p = (1 - s) p0 + s t with s = i / N, and the side's total from the balanced
  wall force F0 towards sigma_x^t t H, (1 - s) F0 + s sigma_x^t t H, pushing horizontally;
* it stops at the first iteration where std(p) <= std(t) on both sides (at the latest at
  i = N, where p = t).  The iterations and the four standard deviations are reported.

Then the boundary particles are released and the membranes push with the confining stress
exactly as in loading (:class:`membranes.Membranes`, re-detected whenever the boundary can have
changed),
while the platens' servo holds the vertical stress (over the membranes' width) at
``servo.vertical_stress``, until the unbalanced-force ratio is below ``servo.equilibrium_ratio``
and the mean platen stress within ``servo.tolerance`` (at most ``boundary.settle_cycles``).  With
the platens fixed instead, the lateral creep under the new boundary relaxed the vertical
stress: measured on quick.toml, a deviator of -0.07 MPa at the start of loading under 1 MPa and
-0.34 MPa under 2 MPa.  The load stage starts from that equilibrium rather than from the
jolt of releasing held particles.  The paper's loading rule of zeroing the boundary particles'
velocity every cycle is not used: it is an unphysical damping of the boundary.
"""

from __future__ import annotations

import numpy as np

from ..engine import FIX_VX, Simulation
from . import base, registry
from .membrane_init import SideForces
from .membranes import SIDES, Membranes, apply_pressure, membrane_width, platens, probe

#: this stage's name, modes and the config keys it reads (:mod:`biaxcli.stages.registry`)
STAGE = registry.HOMOGENIZE


def start(sim: Simulation, cfg, rng):
    if sim is None:
        raise base.StageError("homogenize needs the membranes of the membrane-init stage")
    return sim, {"phase": "ramp", "iteration": 0, "settle_cycles": 0}


def _side_sets(sim: Simulation, cfg, state: dict):
    """Per side: (U, p0 over U, t over U, F0)."""
    out = {}
    given = SideForces.of(state)
    for name, side in SIDES:
        init_idx = np.asarray(getattr(given, f"{name}_index"), dtype=np.int64)
        init_f = np.abs(np.asarray(getattr(given, f"{name}_force"), dtype=np.float64))
        idx, h, _ = probe(sim, cfg, side)
        union = np.union1d(init_idx, idx)
        p0 = np.zeros(union.size)
        p0[np.searchsorted(union, init_idx)] = init_f / init_f.sum()
        t = np.zeros(union.size)
        t[np.searchsorted(union, idx)] = h / h.sum()
        out[name] = (union, p0, t, float(given.side_force))
    return out


def _hold(sim: Simulation, state: dict, sets: dict) -> None:
    """Hold the x-velocity of every particle the ramp pushes now and has not held yet (the
    membrane can gain a particle between iterations), remembering its own FIX_VX bit."""
    p = sim.particles
    held = np.asarray(state.get("held", np.empty(0, dtype=np.int64)), dtype=np.int64)
    bits = np.asarray(state.get("held_bits", np.empty(0, dtype=np.int64)), dtype=np.int64)
    new = np.setdiff1d(np.union1d(sets["left"][0], sets["right"][0]), held)
    if "held" in state and new.size == 0:
        return
    state["held"] = np.concatenate([held, new])
    state["held_bits"] = np.concatenate([bits, (p.fixed[new] & FIX_VX).astype(np.int64)])
    p.fixed[new] |= FIX_VX
    p.velocities[new, 0] = 0.0


def _release(sim: Simulation, state: dict) -> None:
    p = sim.particles
    held = np.asarray(state["held"], dtype=np.int64)
    bits = np.asarray(state["held_bits"], dtype=np.uint8)
    p.fixed[held] = (p.fixed[held] & ~np.uint8(FIX_VX)) | bits


def _ramp(sim: Simulation, cfg, state: dict, sigma: float, n_it: int, now: dict) -> None:
    """One iteration of the ramp: the shares and the side totals of iteration i = s N applied as
    the boundary particles' external forces; the shares' and heights' standard deviations in
    ``now["stds"]``."""
    sets = _side_sets(sim, cfg, state)
    _hold(sim, state, sets)
    state["iteration"] += 1
    s = state["iteration"] / n_it
    y0, y1 = platens(sim)
    p = sim.particles
    p.external_force[:] = 0.0
    stds = {}
    for name, side in SIDES:
        union, p0, t, f0 = sets[name]
        share = (1.0 - s) * p0 + s * t
        total = (1.0 - s) * f0 + s * sigma * sim.thickness * (y1 - y0)
        p.external_force[union, 0] += -side * share * total
        stds[name] = (float(np.std(share)), float(np.std(t)))
    now["stds"] = stds


def _settle_control(sim: Simulation, cfg, state: dict, sigma: float, now: dict) -> None:
    """The membranes' pressure (re-detected when due) and the platens' servo at the vertical
    stress over the membranes' width; the platen stresses used in ``now["stresses"]``."""
    sv = cfg.servo
    sides = Membranes(state).update(sim, cfg, sigma)
    goal = {"bottom": sv.vertical_stress, "top": sv.vertical_stress}
    now["stresses"] = base.servo_velocities(sim, goal, sv.gain, sv.max_velocity, base.CONTROL_INTERVAL,
                                            width=membrane_width(sim, sides))
    # both platens at the mean speed: the membrane's pressure has a net vertical part
    # sigma t (W_top - W_bottom) where the specimen is not a rectangle, which the platens
    # take unequally; servoing each alone would let the specimen drift
    w = sim.walls
    b, t = w.index("bottom"), w.index("top")
    speed = 0.5 * (w.velocity[b] @ w.normal[b] + w.velocity[t] @ w.normal[t])
    w.velocity[b], w.velocity[t] = speed * w.normal[b], speed * w.normal[t]


SERIES = ("cycle", "iteration", "std_share_left", "std_share_right", "std_height_left", "std_height_right",
          "unbalanced_ratio")


def advance(sim: Simulation, cfg, state: dict, cycles: int) -> base.StepReport:
    sigma = cfg.servo.confining_stress
    sv = cfg.servo
    n_it = cfg.boundary.homogenize_iterations
    if not SideForces.present(state):
        raise base.StageError("homogenize needs the membranes of the membrane-init stage (run it first)")
    now = {"measure": float("nan")}

    def control(sim):
        if state["phase"] == "ramp":
            _ramp(sim, cfg, state, sigma, n_it, now)
        else:  # settle under the membrane pressure, the platens' servo at the vertical stress
            _settle_control(sim, cfg, state, sigma, now)

    def observe(sim):
        if state["phase"] == "settle":
            state["settle_cycles"] += base.CONTROL_INTERVAL
            now["measure"] = sim.unbalanced_ratio()
            stresses = now["stresses"]
            now["off"] = abs(0.5 * (stresses["bottom"] + stresses["top"]) / sv.vertical_stress - 1.0)
        return False

    def sample(sim):
        stds = now["stds"]
        return (sim.step_count, state["iteration"], stds["left"][0], stds["right"][0], stds["left"][1],
                stds["right"][1], sim.unbalanced_ratio())

    def after(sim, ending):
        if state["phase"] == "ramp":
            stds = now["stds"]
            below = all(sp <= st for sp, st in stds.values())
            now["measure"] = max(sp - st for sp, st in stds.values())
            if below or state["iteration"] >= n_it:
                state.update({"std_share_left": stds["left"][0], "std_share_right": stds["right"][0],
                              "std_height_left": stds["left"][1], "std_height_right": stds["right"][1],
                              "phase": "settle"})
                _release(sim, state)
            return False
        measure, off = now["measure"], now["off"]
        if measure <= sv.equilibrium_ratio and off <= sv.tolerance:
            sim.walls.velocity[:] = 0.0
            apply_pressure(sim, cfg, sigma)
            Membranes(state).forget()
            state["phase"] = "done"
            return True
        if state["settle_cycles"] >= cfg.boundary.settle_cycles:
            raise base.StageError(
                f"homogenize: no equilibrium under the membrane pressure after boundary.settle_cycles = "
                f"{cfg.boundary.settle_cycles} cycles (unbalanced ratio {measure:.3g}, "
                f"servo.equilibrium_ratio = {sv.equilibrium_ratio}; mean platen stress off its target by "
                f"{off:.2%}, servo.tolerance = {sv.tolerance:.2%})")
        return False

    if state["phase"] == "done":
        done_cycles, rows = 0, {k: np.zeros(0) for k in SERIES}
    else:
        done_cycles, rows, _ = base.drive(sim, cfg, cycles, SERIES, sample, control=control, observe=observe,
                                          after=after, due=lambda sim: state["phase"] == "ramp")
    measure = now["measure"]
    done = state["phase"] == "done"
    summary = {}
    if done:
        summary = {k: state[k] for k in ("iteration", "std_share_left", "std_share_right", "std_height_left",
                                         "std_height_right", "settle_cycles")}
    frac = min(1.0, state["iteration"] / n_it) * 0.5 + (0.5 if state["phase"] != "ramp" else 0.0)
    label = "share std excess" if state["phase"] == "ramp" else "unbalanced ratio"
    return base.StepReport(done_cycles, done, label, measure, 1.0 if done else frac, rows, summary)
