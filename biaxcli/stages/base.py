"""What every stage shares: the stage contract, the box of four walls, wall stresses, servo.

A stage is resumable: all it knows between chunks lives in a flat ``state`` dict (numbers,
strings, small arrays), which the pipeline stores in each checkpoint.  The contract:

* ``start(sim, cfg, rng) -> (sim, state)``: set up from the previous stage's simulation
  (``None`` for the first stage);
* ``advance(sim, cfg, state, cycles) -> StepReport``: run at most ``cycles`` cycles;
* a stage knows nothing of files, progress bars or the CLI.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Callable, ClassVar

import numpy as np

from ..engine import Simulation, Walls
from ..errors import StageError  # noqa: F401  (defined in errors, importable here)
from .registry import CONTROL_INTERVAL  # noqa: F401  (cycles between two control updates; declared there)

BOX_WALLS = ("bottom", "top", "left", "right")


@dataclass
class StepReport:
    """What one ``advance`` call did: cycles run, whether the stage is finished, a convergence
    measure for the progress bar (``measure`` with its ``label``; ``fraction`` in [0, 1]), and
    time-series rows (equal-length 1-D arrays per series name); ``snapshots``: particle
    snapshots taken in the call (dicts of :func:`biaxcli.stages.snapshots.take`), which the
    pipeline appends to the run file."""

    cycles: int
    done: bool
    label: str
    measure: float
    fraction: float
    history: dict = field(default_factory=dict)
    summary: dict = field(default_factory=dict)
    snapshots: list = field(default_factory=list)


def drive(sim: Simulation, cfg, cycles: int, series: tuple[str, ...], sample: Callable, *,
          control: Callable | None = None, observe: Callable | None = None, after: Callable | None = None,
          due: Callable | None = None) -> tuple[int, dict, bool]:
    """The stage loop, written once: at most ``cycles`` cycles in control intervals.  Each
    interval, in this order:

    1. ``control(sim)`` sets the boundary (wall servo, platen speed, membrane forces);
    2. the engine runs :data:`CONTROL_INTERVAL` steps;
    3. ``observe(sim) -> ending`` updates the stage's counters and measures; ``ending`` True
       means the stage ends with this interval (its last row is then always recorded);
    4. when ``ending`` or ``due(sim)`` (default :func:`sample_due`: every
       ``loading.history_interval`` cycles on the step count), a history row ``sample(sim)``
       (values in ``series`` order, or a dict by series name);
    5. ``after(sim, ending) -> done`` (default: ``ending``) does what follows the row (a phase
       change, a snapshot, a failure check); the loop stops when it says done.

    Returns (cycles run, {series: float64 [rows]}, done)."""
    rows: dict[str, list] = {k: [] for k in series}
    run = 0
    done = False
    while run < cycles:
        if control is not None:
            control(sim)
        sim.run(CONTROL_INTERVAL)
        run += CONTROL_INTERVAL
        ending = bool(observe(sim)) if observe is not None else False
        if ending or (due(sim) if due is not None else sample_due(sim, cfg)):
            row = sample(sim)
            for k, v in (((k, row[k]) for k in series) if isinstance(row, dict) else zip(series, row)):
                rows[k].append(v)
        done = bool(after(sim, ending)) if after is not None else ending
        if done:
            break
    return run, {k: np.asarray(v, dtype=np.float64) for k, v in rows.items()}, done


class StageOutput:
    """What a stage hands on to the later ones, typed (a dataclass subclass per stage).  It lives
    in the state under ``"<stage>.<field>"`` keys (:func:`inherit` prefixes a stage's own keys),
    so checkpoints, resume and older run files keep the same layout; :meth:`of` reads it back."""

    stage: ClassVar[str]

    @classmethod
    def present(cls, state: dict) -> bool:
        return all(f"{cls.stage}.{f.name}" in state for f in fields(cls))

    @classmethod
    def of(cls, state: dict):
        """The output as a later stage sees it (the keys prefixed with the stage's name)."""
        return cls(**{f.name: state[f"{cls.stage}.{f.name}"] for f in fields(cls)})

    @classmethod
    def own(cls, state: dict):
        """The output in the stage's own state (keys not prefixed yet)."""
        return cls(**{f.name: state[f.name] for f in fields(cls)})

    def entries(self) -> dict:
        """The state entries of this output, under the stage's own (unprefixed) keys."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def inherit(state: dict, before: str, before_state: dict) -> None:
    """Hand on what the earlier stages established (e.g. seat's reference dimensions): the state
    of stage ``before`` joins ``state``, its own keys prefixed ``"<before>.<key>"``, keys it
    inherited itself (already prefixed) unchanged."""
    state.update({k if "." in k else f"{before}.{k}": v for k, v in before_state.items()})


def set_timestep_factor(sim: Simulation, factor: float | None) -> None:
    """A stage's own safety factor on the critical step of Eq. (9) (``loading.timestep_factor``,
    ``generate.timestep_factor``): set, with the step, when given and not the current one.  Left
    alone otherwise, so that a stage without its own factor runs as before bit for bit; the
    checkpoint stores the factor, so a resumed stage keeps it."""
    if factor is not None and factor != sim.timestep_factor:
        sim.timestep_factor = factor
        sim.rebuild()


def box_walls(width: float, height: float, kn_lateral: float, kn_vertical: float, ks_lateral: float,
              ks_vertical: float, mu: float) -> Walls:
    """Four walls around the box [0, width] x [0, height] (m), normals pointing inwards."""
    w = Walls()
    w.add("bottom", (0.0, 0.0), (0.0, 1.0), kn=kn_vertical, ks=ks_vertical, mu=mu)
    w.add("top", (0.0, height), (0.0, -1.0), kn=kn_vertical, ks=ks_vertical, mu=mu)
    w.add("left", (0.0, 0.0), (1.0, 0.0), kn=kn_lateral, ks=ks_lateral, mu=mu)
    w.add("right", (width, 0.0), (-1.0, 0.0), kn=kn_lateral, ks=ks_lateral, mu=mu)
    return w


def box_size(walls: Walls) -> tuple[float, float]:
    """Current (width, height) of the box of the four walls, m."""
    b, t, l, r = (walls.index(n) for n in BOX_WALLS)
    return float(walls.point[r, 0] - walls.point[l, 0]), float(walls.point[t, 1] - walls.point[b, 1])


#: the lateral boundaries: (wall name, side), side -1 left (x = -inf outside), +1 right
SIDES = (("left", -1), ("right", 1))


def platens(sim: Simulation) -> tuple[float, float]:
    """(y of the bottom platen, y of the top platen), m."""
    w = sim.walls
    return float(w.point[w.index("bottom"), 1]), float(w.point[w.index("top"), 1])


def remove_lateral_walls(sim: Simulation) -> None:
    """Switch the left and right walls off and stop every wall (membrane-init, both modes)."""
    w = sim.walls
    for name, _ in SIDES:
        w.active[w.index(name)] = 0
    w.velocity[:] = 0.0
    sim.walls_changed()


def sample_due(sim: Simulation, cfg) -> bool:
    """True on the control interval in which a time-series row is due (every
    ``loading.history_interval`` cycles, on the step count, so resuming does not shift it)."""
    return sim.step_count % cfg.loading.history_interval < CONTROL_INTERVAL


def wall_stresses(walls: Walls, thickness: float, width: float | None = None) -> dict:
    """Normal stress on each box wall, Pa, compression positive: F . (-n) / (L t), with L the
    current length of the box side the wall closes (the specimen's width or height).
    ``width`` (m) replaces the lateral walls' distance where membranes, not walls, bound the
    specimen."""
    box_width, height = box_size(walls)
    width = box_width if width is None else width
    out = {}
    for name in BOX_WALLS:
        k = walls.index(name)
        push = -float(walls.force[k] @ walls.normal[k])
        length = width if name in ("bottom", "top") else height
        out[name] = push / (length * thickness)
    return out


def wall_contact_counts(sim: Simulation) -> np.ndarray:
    """Number of particles touching each wall now: [w] int."""
    c = sim.contacts
    on = c.wall_fn > 0
    return np.bincount(c.wall_w[on], minlength=sim.walls.count)


def servo_velocities(sim: Simulation, targets: dict, gain: float, max_velocity: float,
                     interval: int, width: float | None = None) -> dict:
    """PFC-fishtank wall servo: the wall speed along its inward normal that would remove the
    stress error ``gain`` x within one control interval,

        v = gain * (sigma_target - sigma) * L * t / (k_w * N_c * dt * interval),

    capped at ``max_velocity`` (m/s); ``k_w`` is the wall's contact stiffness and ``N_c`` its
    contact count (at least 1).  Sets ``walls.velocity`` and returns the stresses used (Pa).

    This is PFC's G = alpha A / (k_n N_c dt) with the speed held for ``interval`` steps, so
    alpha is per interval: were the touching particles fixed, one interval would remove the
    fraction ``gain`` of the error (monotone for gain <= 1, stable below 2).  PFC updates every
    step with the per-step alpha; that is ``interval`` times stronger on a compliant specimen but
    costs a Python call per step here (docs/config.md, ``[servo]``, for its cost), and was not
    needed once the specimen is seated from a jammed packing: see docs/config.md, ``[servo]``,
    for the measurements behind keeping gain = 0.5, max_velocity = 1 m/s.  ``width``: as in
    :func:`wall_stresses`.
    """
    walls = sim.walls
    stresses = wall_stresses(walls, sim.thickness, width)
    box_width, height = box_size(walls)
    width = box_width if width is None else width
    counts = wall_contact_counts(sim)
    c = sim.contacts
    for name, target in targets.items():
        k = walls.index(name)
        mine = c.wall_w == k
        kw = float(c.wall_kn[mine].mean()) if np.any(mine) else float(walls.kn[k])
        length = width if name in ("bottom", "top") else height
        v = gain * (target - stresses[name]) * length * sim.thickness / (kw * max(int(counts[k]), 1) * sim.dt * interval)
        v = float(np.clip(v, -max_velocity, max_velocity))
        walls.velocity[k] = v * walls.normal[k]
    return stresses
