"""Stage ``load``: strain-controlled axial compression with the lateral boundary of ``boundary.mode``.

The platens (the ``bottom`` and ``top`` walls) move towards each other.  Their speed grows in
``loading.acceleration_stages`` (S_p) equal steps over ``loading.acceleration_cycles`` (N_p)
cycles up to ``loading.platen_velocity`` (v_p, Table 1), then stays; the test ends when the
vertical strain passes ``loading.strain_limit``.  Each platen moves at the full v_p, so the
specimen shortens at 2 v_p (the paper's "platens move toward each other at v_p").

The lateral boundary during loading:

* ``rigid`` (PFC's fishtank): the ``left``/``right`` walls stay, servo-controlled at the
  confining stress (:func:`base.servo_velocities`).
* ``stress``: the membranes of :mod:`biaxcli.stages.membrane` push the specimen's own boundary
  particles (set up by the membrane-init and homogenize stages).
* ``velocity``: the paper's first algorithm, columns of boundary balls behind the lateral
  walls (set up by membrane-init, :mod:`biaxcli.stages.columns`).  Every control interval each
  ball gets the x-velocity of its own wall servo, v = f_ff u + gain (sigma_t h t - P) / (k N_c dt
  interval) with h = H / n its share of the height, P the horizontal force it exerts on the
  specimen (from its contacts), k and N_c its contacts' stiffness and count, u the speed of the
  specimen surface it touches and f_ff = ``servo.velocity_feedforward``; capped at
  ``servo.max_velocity``.  Per ball, not one vx per column: one vx would make the column a rigid
  rough wall.  vy stretches the column between the moving platens, omega = 0 (all held).  The
  width is that between the columns' mean inner ball edges; ``sigma_x_applied`` is what the
  columns' contacts push with (their total force over H t, the mean of both sides), measured,
  not imposed: a held ball applies whatever force its motion needs.  Unbalanced ratio,
  coordination and kinetic energy are the specimen's (the held balls excluded), the inside
  stress region is taken from the specimen's extent.

A loading path (``loading.path``, ``loading.unload_at``, ``loading.cycles``; :mod:`.paths`) replaces
the constant confining stress by the path's sigma_3 target (constant p; constant volume with
membranes), moves the lateral walls (constant volume with walls), and reverses the platens for
unload-reload loops and cycles; ``stress`` and ``rigid`` modes only (the config refuses it in
``velocity`` mode).  The default runs as before, with no state or series added.

The confining stress "measured inside" (``sigma_x_measured``) is the contact stress of the
central strip: the middle 80 % of the specimen's inner span (the x-range inside it at every
height, :func:`inner_span`) over the full height between the platens, every contact weighted by
the part of its branch vector inside the strip (the Love-Weber sum coarse-grained with a top-hat
kernel, :func:`biaxcli.engine.measure.branch_stresses`).  In a static specimen with frictionless
platens horizontal equilibrium makes sigma_xx averaged over any full-height vertical strip equal
to the lateral traction exactly, however heterogeneous the stress, so the strip measures how well
the boundary confines the specimen; what is left is inertia and local damping's forces.  The
whole-particle Love-Weber estimate of the same strip (particles whose centres are inside, area
from the strip's solid fraction) adds an edge error of the order of a diameter over the strip's
width (docs/engine.md, section "Stress inside the specimen").  A region of partial height
measures the heterogeneity as well: ``sigma_x_core`` (the central 80 % x 80 %) is recorded beside
it.  ``sigma_x_boundary`` + ``sigma_x_damping`` + ``sigma_x_inertia`` = ``sigma_x_measured`` exactly
(:func:`biaxcli.engine.measure.strip_force_balance`): the strip's horizontal force balance, which
tells a boundary that confines wrongly (the boundary part off the target) from a specimen that is
not in equilibrium (the inertia part) and from local damping's body forces (the damping part).
How far the strip and the partial regions read apart: docs/engine.md, "Stress inside the specimen".

Strains follow the paper and PFC, negative in compression: eps_y = (H - H0) / H0 with H the
platen distance and H0 the seated height; eps_x = (W - W0) / W0 with W the specimen width (wall
distance, or the span of the membranes' particles); eps_v = eps_x + eps_y (plane strain, 2-D).
Stresses are compression positive.
"""

from __future__ import annotations

import math

import numpy as np

from ..config.derived import inertial_number
from ..engine import Simulation, fabric
from . import base, columns, membranes, paths, registry, snapshots
from .membrane_init import BallColumns

#: this stage's name, modes and the config keys it reads (:mod:`biaxcli.stages.registry`)
STAGE = registry.LOAD

#: series recorded every ``loading.history_interval`` cycles (one float64 dataset each)
SERIES = ("cycle", "time", "eps_y", "eps_x", "eps_v", "height", "width", "platen_velocity", "sigma_y_platen",
          "sigma_x_applied", "sigma_x_measured", "sigma_y_measured", "sigma_x_core", "sigma_y_core",
          "sigma_x_boundary", "sigma_x_damping", "sigma_x_inertia", "deviatoric",
          "unbalanced_ratio",
          "coordination", "kinetic_energy", "inertial_number", "force_left", "force_right",
          *fabric.SERIES)


def platen_speed(cfg, load_cycles: int) -> float:
    """Platen speed (m/s) after ``load_cycles`` cycles of loading: v_p (s + 1) / S_p during the
    s-th of S_p equal acceleration stages spanning N_p cycles, v_p afterwards (Table 1)."""
    lo = cfg.loading
    if load_cycles >= lo.acceleration_cycles:
        return lo.platen_velocity
    per_stage = lo.acceleration_cycles / lo.acceleration_stages
    stage = min(int(load_cycles // per_stage), lo.acceleration_stages - 1)
    return lo.platen_velocity * (stage + 1) / lo.acceleration_stages


def reference_dimensions(sim: Simulation, state: dict, boundary) -> tuple[float, float]:
    """(W0, H0), m: the specimen's width and height when loading starts (fixed at the first
    call).  H0 is the platen distance; W0 is measured the way ``boundary`` measures the width
    (between the walls, or between the membranes' outer particle edges), so eps_x starts at 0
    in every mode.  Seating leaves both at rest, so they are also the seated dimensions."""
    if "reference_width" not in state:
        state["reference_width"] = float(boundary.width(sim))
        state["reference_height"] = float(base.box_size(sim.walls)[1])
    return float(state["reference_width"]), float(state["reference_height"])


def inner_span(sim: Simulation, specimen: np.ndarray | None = None) -> tuple[float, float]:
    """(x0, x1), m: the horizontal span inside the specimen at every height, the largest of the
    leftmost centres and the smallest of the rightmost centres over bands 4 R_max high between
    the platens.  A specimen that has bulged or sheared is no rectangle: the extent of all its
    particles then covers void at some heights, and a strip over a fraction of the whole extent
    reads the confining stress low (docs/engine.md, "Stress inside the specimen")."""
    y0, y1 = base.platens(sim)
    pos = sim.particles.positions if specimen is None else sim.particles.positions[specimen]
    r = sim.particles.radius if specimen is None else sim.particles.radius[specimen]
    bands = max(int((y1 - y0) / (4.0 * float(r.max()))), 1)
    k = np.clip(((pos[:, 1] - y0) / (y1 - y0) * bands).astype(np.int64), 0, bands - 1)
    lo, hi = np.full(bands, np.inf), np.full(bands, -np.inf)
    np.minimum.at(lo, k, pos[:, 0])
    np.maximum.at(hi, k, pos[:, 0])
    full = np.isfinite(lo)
    return float(lo[full].max()), float(hi[full].min())


def central_region(sim: Simulation, width_fraction: float = 0.8, height_fraction: float | None = None,
                   specimen: np.ndarray | None = None, span: tuple[float, float] | None = None
                   ) -> tuple[float, float, float, float]:
    """A rectangle (x0, x1, y0, y1), m, centred in the specimen: the middle ``width_fraction`` of
    its inner span (``span``, default :func:`inner_span`) and ``height_fraction`` (default: the
    same fraction) of the platens' distance.  ``specimen`` (a [n] bool mask) leaves boundary
    balls out."""
    y0, y1 = base.platens(sim)
    x0, x1 = inner_span(sim, specimen) if span is None else span
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    hf = width_fraction if height_fraction is None else height_fraction
    hw, hh = 0.5 * width_fraction * (x1 - x0), 0.5 * hf * (y1 - y0)
    return cx - hw, cx + hw, cy - hh, cy + hh


class PositionScan:
    """What the stage loop needs of the positions at one step count, taken in one pass
    (:func:`membranes.position_scan`) and kept until the step count, the positions array or the
    membrane's reference positions change: whether all are finite (the blow-up check after the
    engine's steps), the largest displacement since the last membrane detection (the next
    control's re-detection test) and the specimen's x-range (the damping frame)."""

    def __init__(self, specimen: np.ndarray | None, reference=None):
        self.specimen = specimen
        self.reference = reference  # () -> [n, 2] m or None: the membrane's last detection
        self._key = self._value = None

    def at(self, sim: Simulation) -> tuple[bool, float, float, float]:
        pos = sim.particles.positions
        ref = self.reference() if self.reference is not None else None
        if ref is not None and ref.shape != pos.shape:
            ref = None  # a new particle count: the membrane detects again anyway
        key = (sim.step_count, pos, ref)
        if self._key is None or key[0] != self._key[0] or key[1] is not self._key[1] or key[2] is not self._key[2]:
            self._value = membranes.position_scan(pos, ref, self.specimen)
            self._key = key
        return self._value


class RigidBoundary:
    """``rigid``: the lateral walls, servo-controlled at the confining stress."""

    #: particles that are the specimen ([n] bool), or None for all of them
    specimen = None

    def __init__(self, sim: Simulation, cfg, state: dict):
        self.cfg = cfg

    def control(self, sim: Simulation, sigma3: float | None = None) -> None:
        """Servo both walls to ``sigma3`` (Pa; None: ``servo.confining_stress``)."""
        s = self.cfg.servo
        sigma3 = s.confining_stress if sigma3 is None else sigma3
        target = {"left": sigma3, "right": sigma3}
        base.servo_velocities(sim, target, s.gain, s.max_velocity, base.CONTROL_INTERVAL)

    def width(self, sim: Simulation) -> float:
        return base.box_size(sim.walls)[0]

    def lateral_forces(self, sim: Simulation) -> tuple[float, float]:
        """Horizontal force (N) the left and right boundaries exert on the specimen, inwards."""
        w = sim.walls
        return (-float(w.force[w.index("left"), 0]), float(w.force[w.index("right"), 0]))

    def applied_stress(self, sim: Simulation) -> float:
        st = base.wall_stresses(sim.walls, sim.thickness)
        return 0.5 * (st["left"] + st["right"])


class StressBoundary:
    """``stress``: the probe membranes push the boundary particles with the confining stress; the
    set, tributary heights and normals are found again whenever the boundary can have changed
    (:class:`membranes.Membranes`: some particle or platen moved a set fraction of a slice
    height), so exposed particles join and buried ones leave."""

    specimen = None

    def __init__(self, sim: Simulation, cfg, state: dict):
        self.cfg = cfg
        self.membranes = membranes.Membranes(state)
        self.sides = self.membranes.sides()
        self.scan: PositionScan | None = None  # the stage loop's, when it has one

    def control(self, sim: Simulation, sigma3: float | None = None) -> None:
        """Membrane pressure ``sigma3`` (Pa; None: ``servo.confining_stress``)."""
        # the scan's displacement is 0 without a comparable reference; update then detects anyway
        moved = self.scan.at(sim)[1] if self.scan is not None else None
        self.sides = self.membranes.update(sim, self.cfg, self.cfg.servo.confining_stress if sigma3 is None else sigma3,
                                           moved=moved)

    def _current(self, sim):
        if self.sides is None:
            self.control(sim)
        return self.sides

    def width(self, sim: Simulation) -> float:
        return membranes.membrane_width(sim, self._current(sim))

    def lateral_forces(self, sim: Simulation) -> tuple[float, float]:
        f = sim.particles.external_force[:, 0]
        sides = self._current(sim)
        return float(np.sum(f[sides["left"][0]])), float(-np.sum(f[sides["right"][0]]))

    def applied_stress(self, sim: Simulation) -> float:
        y0, y1 = base.platens(sim)
        left, right = self.lateral_forces(sim)
        return 0.5 * (left + right) / ((y1 - y0) * sim.thickness)


class VelocityBoundary:
    """``velocity``: the columns of boundary balls of membrane-init, each ball's x-velocity
    servo-controlled (module docstring, :mod:`biaxcli.stages.columns`)."""

    def __init__(self, sim: Simulation, cfg, state: dict):
        if not BallColumns.present(state):
            raise base.StageError("load with boundary.mode = 'velocity' needs the boundary-ball columns of "
                                  "the membrane-init stage (run it first)")
        self.cfg = cfg
        self.state = state  # the integral term lives in it (checkpointed, so a resume continues it)
        given = BallColumns.of(state)
        self.columns = columns.Columns(sim, given.left_index, given.right_index)
        self.specimen = self.columns.specimen
        # the integral term goes on from membrane-init's (its state keys, inherited with a prefix)
        mi = BallColumns.stage
        self.start_bias = {name: float(state[f"{mi}.{key}"]) for name, key in columns.BIAS_KEYS.items()
                           if f"{mi}.{key}" in state}

    def control(self, sim: Simulation) -> None:
        columns.control(self.columns, sim, self.cfg.servo, self.state, self.start_bias)

    def width(self, sim: Simulation) -> float:
        return self.columns.width(sim)

    def lateral_forces(self, sim: Simulation) -> tuple[float, float]:
        return self.columns.forces(sim)

    def applied_stress(self, sim: Simulation) -> float:
        return 0.5 * sum(self.columns.stress(sim))


BOUNDARIES = {"rigid": RigidBoundary, "stress": StressBoundary, "velocity": VelocityBoundary}


def start(sim: Simulation, cfg, rng):
    if sim is None:
        raise base.StageError("load needs a seated specimen (the seat stage)")
    mode = cfg.boundary.mode
    if mode not in BOUNDARIES:
        raise base.StageError(f"boundary.mode = {mode!r}: the load stage of this version supports "
                              f"{sorted(BOUNDARIES)}")
    sim.local_damping = cfg.loading.local_damping
    base.set_timestep_factor(sim, cfg.loading.timestep_factor)  # the load's own step (Eq. 9)
    return sim, {"load_cycles": 0, "finished": False}


def weak_zone(sim: Simulation, cfg, specimen=None) -> np.ndarray:
    """Indices [k] int64 of the particles of the imperfection (``loading.weak_zone_*``): centres
    within ``weak_zone_radius`` mean diameters of the point at (``weak_zone_x``, ``weak_zone_y``)
    of the specimen's box (the disks' horizontal extent, the height between the platens).  Empty
    when ``weak_zone_friction`` is 1.  ``specimen`` ([n] bool, or None for all) leaves out the
    velocity mode's boundary balls."""
    lo = cfg.loading
    if lo.weak_zone_friction == 1.0:
        return np.empty(0, dtype=np.int64)
    p = sim.particles
    pos, r = (p.positions, p.radius) if specimen is None else (p.positions[specimen], p.radius[specimen])
    x0, x1 = float((pos[:, 0] - r).min()), float((pos[:, 0] + r).max())
    y0, y1 = base.platens(sim)
    cx, cy = x0 + lo.weak_zone_x * (x1 - x0), y0 + lo.weak_zone_y * (y1 - y0)
    reach = lo.weak_zone_radius * 2.0 * float(np.mean(r))
    inside = np.flatnonzero(np.hypot(pos[:, 0] - cx, pos[:, 1] - cy) <= reach)
    return (inside if specimen is None else np.flatnonzero(specimen)[inside]).astype(np.int64)


def _platens(sim: Simulation, speed: float) -> None:
    w = sim.walls
    w.velocity[w.index("bottom")] = (0.0, speed)
    w.velocity[w.index("top")] = (0.0, -speed)


def _damping_frame(sim: Simulation, speed: float, rate_x: float, x_mid: float) -> None:
    """The frame local damping is measured against while loading (``loading.affine_damping``):
    the imposed vertical strain-rate field v_y = -(2 speed / H) (y - y_mid) and the specimen's
    lateral strain rate of the last control interval, v_x = rate_x (x - x_mid).  PFC's local
    damping opposes every velocity, the imposed motion included, and so acts as extra confinement
    while straining; measured against both imposed fields it no longer does (docs/stages.md,
    "load: local damping against the imposed strain rate")."""
    y0, y1 = base.platens(sim)
    sim.damping_frame[:] = (rate_x, 0.0, 0.0, -2.0 * speed / (y1 - y0), x_mid, 0.5 * (y0 + y1))


def _sample(sim: Simulation, cfg, boundary, w0: float, h0: float, speed: float) -> dict:
    width, height = boundary.width(sim), base.box_size(sim.walls)[1]
    eps_y = (height - h0) / h0
    eps_x = (width - w0) / w0
    # platen stress over the specimen's own width (the lateral walls are gone in the membrane
    # modes, so their distance is not the width)
    sigma_y = paths.platen_stress(sim, width)
    spec = boundary.specimen
    r = sim.particles.radius if spec is None else sim.particles.radius[spec]
    span = inner_span(sim, spec)
    strip = central_region(sim, height_fraction=1.0, span=span)
    inside, core = sim.branch_stresses([strip, central_region(sim, span=span)])
    boundary_part, damping_part, inertia_part = sim.strip_force_balance(strip)
    if isinstance(boundary, VelocityBoundary):  # the held balls' force is the boundary's, not damping
        held = boundary.columns.strip_part(sim, strip)
        boundary_part, damping_part = boundary_part + held, damping_part - held
    left, right = boundary.lateral_forces(sim)
    applied = boundary.applied_stress(sim)
    d_mean = 2.0 * float(np.mean(r))
    rate = 2.0 * speed / height
    return {"cycle": sim.step_count, "time": sim.time, "eps_y": eps_y, "eps_x": eps_x, "eps_v": eps_x + eps_y,
            "height": height, "width": width, "platen_velocity": speed, "sigma_y_platen": sigma_y,
            "sigma_x_applied": applied, "sigma_x_measured": inside[0, 0],
            "sigma_y_measured": inside[1, 1], "sigma_x_core": core[0, 0], "sigma_y_core": core[1, 1],
            "sigma_x_boundary": boundary_part, "sigma_x_damping": damping_part, "sigma_x_inertia": inertia_part,
            "deviatoric": sigma_y - applied,
            "unbalanced_ratio": sim.unbalanced_ratio(spec), "coordination": sim.coordination(spec),
            "kinetic_energy": sim.kinetic_energy(spec),
            "inertial_number": inertial_number(rate, d_mean, cfg.particles.density, max(sigma_y, 1e-300)),
            "force_left": left, "force_right": right,
            **fabric.series_row(fabric.of_state(sim.particles, sim.contacts, spec))}


def _path_control(sim: Simulation, path, boundary, speed: float, area0: float) -> None:
    """The lateral boundary of a loading path for the next interval (:mod:`.paths`): the walls
    moved to hold the area (``constant_volume`` between walls), or the boundary's sigma_3 target."""
    width, height = boundary.width(sim), base.box_size(sim.walls)[1]
    if path.walls:
        interval = sim.dt * base.CONTROL_INTERVAL
        paths.move_lateral_walls(sim, path.wall_velocity(width, area0, height - 2.0 * speed * interval, interval))
    else:
        boundary.control(sim, path.sigma3_target(paths.platen_stress(sim, width), width, area0, height))


def advance(sim: Simulation, cfg, state: dict, cycles: int) -> base.StepReport:
    lo = cfg.loading
    boundary = BOUNDARIES[cfg.boundary.mode](sim, cfg, state)
    if "weak_zone" not in state:  # once, at the start of loading (the checkpoints keep mu)
        zone = weak_zone(sim, cfg, boundary.specimen)
        if zone.size:
            sim.particles.mu[zone] *= cfg.loading.weak_zone_friction
            sim.properties_changed()
        state["weak_zone"] = zone
    w0, h0 = reference_dimensions(sim, state, boundary)
    path = paths.Path(cfg, state)
    scan = PositionScan(boundary.specimen, boundary.membranes.reference if isinstance(boundary, StressBoundary) else None)
    if isinstance(boundary, StressBoundary):
        boundary.scan = scan
    snaps = []  # particle snapshots for the report (loading.snapshots)
    now = {"eps_y": (base.box_size(sim.walls)[1] - h0) / h0}

    def control(sim):
        now["speed"] = speed = platen_speed(cfg, path.cycles_since_reversal(state["load_cycles"]))
        if path.direction < 0:  # unloading: the platens part (reached again in S_p stages)
            now["speed"] = speed = -speed
        _platens(sim, speed)
        if path.active:
            _path_control(sim, path, boundary, speed, w0 * h0)
        else:
            boundary.control(sim)
        if lo.affine_damping:
            width_now = boundary.width(sim)
            rate_x = 0.0
            if "last_width" in state and sim.time > state["last_time"]:
                rate_x = (width_now - state["last_width"]) / (sim.time - state["last_time"]) / width_now
            state["last_width"], state["last_time"] = width_now, sim.time
            _, _, x_lo, x_hi = scan.at(sim)
            _damping_frame(sim, speed, rate_x, 0.5 * (x_lo + x_hi))

    def observe(sim):
        state["load_cycles"] += base.CONTROL_INTERVAL
        now["eps_y"] = eps_y = (base.box_size(sim.walls)[1] - h0) / h0
        if not math.isfinite(eps_y) or not scan.at(sim)[0]:
            raise base.StageError(f"load: the simulation blew up at step {sim.step_count} (non-finite state)")
        if path.program:
            width = boundary.width(sim)
            path.step(state["load_cycles"], eps_y, paths.platen_stress(sim, width) - boundary.applied_stress(sim))
        # the end of the test (never while unloading): its last row is always recorded
        return eps_y <= lo.strain_limit and path.may_end()

    def after(sim, ending):
        snap = snapshots.take_if_due(sim, cfg, state, now["eps_y"])
        if snap is not None:
            snaps.append(snap)
        if ending:
            state["finished"] = True
        return ending

    def sample(sim):
        row = _sample(sim, cfg, boundary, w0, h0, now["speed"])
        return {**row, **path.recorded()} if path.active else row

    done_cycles, rows, _ = base.drive(sim, cfg, cycles, SERIES + paths.SERIES if path.active else SERIES, sample,
                                      control=control, observe=observe, after=after)
    eps_y = now["eps_y"]
    summary = {}
    if state["finished"]:
        sim.walls.velocity[:] = 0.0
        sim.damping_frame[:] = 0.0
        summary = {"eps_y": eps_y, "load_cycles": state["load_cycles"]}
        if path.active:
            summary.update({"path": path.kind, "path_reversals": int(state["path_reversals"])})
        if "membrane_detections" in state:
            summary["membrane_detections"] = int(state["membrane_detections"])
        if isinstance(boundary, VelocityBoundary):
            sl, sr = boundary.columns.stress(sim)
            summary.update({"sigma_left": sl, "sigma_right": sr, **boundary.columns.indentation_summary(sim)})
    frac = min(1.0, max(0.0, eps_y / lo.strain_limit))
    return base.StepReport(done_cycles, state["finished"], "vertical strain", eps_y, frac, rows, summary,
                           snapshots=snaps)
