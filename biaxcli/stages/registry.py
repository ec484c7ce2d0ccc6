"""What each stage declares about itself: its name, the boundary modes that run it and the config
keys it reads.  Declarations only (no numpy, no engine), so that the config (which validates
``stages`` and fills in each mode's default list) can use them from below the stages' layer.

Everything about the pipeline's shape is derived from :data:`SPECS`, in pipeline order: the stage
list (:data:`NAMES`), each mode's default stages (:func:`default_stages`), the stages a mode adds
between seat and load (:data:`MODE_STAGES`), and the branch rule (:func:`first_use`: the first
stage that reads a key).  Each stage module binds its declaration as ``STAGE``;
tests/test_stage_reads.py runs every stage of every mode with a config that records what it reads
and fails on a key a stage reads without declaring it (or declares without reading it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

#: cycles between two servo / control updates (the engine runs this many steps per call); here,
#: not in stages/base.py, so that the config's checks can size a servo's interval with it
CONTROL_INTERVAL = 10

#: the boundary modes (``boundary.mode``), in the order the documentation lists them
MODES: tuple[str, ...] = ("rigid", "stress", "velocity")


@dataclass(frozen=True)
class ReadIf:
    """A config key a stage reads only when ``when(cfg)`` holds; ``reason`` says when and why
    (the branch rule quotes it)."""

    key: str
    when: Callable
    reason: str


@dataclass(frozen=True)
class StageSpec:
    """A stage's declaration: ``name``; ``modes``, the boundary modes that run it; ``reads``, the
    config keys (``section.key``) it reads whenever it runs; ``reads_if``, those it reads only
    under a condition (:class:`ReadIf`)."""

    name: str
    modes: tuple[str, ...]
    reads: tuple[str, ...]
    reads_if: tuple[ReadIf, ...] = ()

    def reads_key(self, cfg, key: str) -> tuple[bool, str]:
        """(whether this stage reads ``key`` when it runs ``cfg``, the condition's reason or "")."""
        if cfg.boundary.mode not in self.modes:
            return False, ""
        if _within(key, self.reads):
            return True, ""
        for r in self.reads_if:
            if _within(key, (r.key,)) and r.when(cfg):
                return True, r.reason
        return False, ""

    def declared(self, cfg) -> set[str]:
        """Every key this stage may read when it runs ``cfg``."""
        return set(self.reads) | {r.key for r in self.reads_if if r.when(cfg)}


def _within(key: str, declared) -> bool:
    """Whether ``key`` is a declared key or lies inside a declared table
    (``particles.size_distribution.kind`` inside ``particles.size_distribution``)."""
    return any(key == d or key.startswith(d + ".") for d in declared)


def _mode(*modes: str) -> Callable:
    return lambda cfg: cfg.boundary.mode in modes


#: the engine's options and the particles' and walls' material (config.derived)
_MATERIAL = ("particles.contact_model", "particles.density", "particles.friction")
#: each contact model's own keys (config.schema.CONTACT_MODEL_KEYS), read only under it
_LAW_KEYS = {"linear": ("particles.contact_modulus", "particles.stiffness_ratio"),
             # and the reference stiffness: the mean radius, the largest target stress (config.derived)
             "hertz_mindlin": ("particles.shear_modulus", "particles.poisson_ratio", "particles.r_min",
                               "particles.r_ratio", "servo.confining_stress", "servo.vertical_stress",
                               "generate.seating_stress")}


def _law(model: str, also: Callable = lambda cfg: True) -> tuple[ReadIf, ...]:
    """The keys of contact model ``model``, read when the run uses it (and ``also`` holds)."""
    return tuple(ReadIf(key, lambda cfg: cfg.particles.contact_model == model and also(cfg),
                        f"the stiffnesses come from the {model} contact law's keys") for key in _LAW_KEYS[model])

#: a wall servo (base.servo_velocities) to targets within a tolerance, in equilibrium for a while
_SERVO = ("servo.gain", "servo.max_velocity", "servo.tolerance", "servo.equilibrium_ratio")
_SEATING = "generate installs the mean servo stress when generate.seating_stress is unset"
_VELOCITY = "membrane-init builds and settles the boundary-ball columns of the velocity mode"

GENERATE = StageSpec(
    "generate", MODES,
    reads=("specimen.width", "specimen.height", "specimen.thickness", *_MATERIAL, "particles.porosity",
           "particles.r_min", "particles.r_ratio", "particles.rolling_friction", "particles.rolling_stiffness",
           # the whole table: the grain sizes (config.grading)
           "particles.size_distribution",
           "walls.lateral_stiffness_factor", "walls.vertical_stiffness_factor", "walls.friction",
           "walls.platen_friction", "generate.from",
           "engine.gravity", "engine.local_damping", "engine.viscous_damping", "engine.skin_factor",
           "engine.timestep", "engine.timestep_factor", "engine.onset_correction", "engine.lever_arm",
           # generate.seed: the driver seeds the run's generator with it for the first stage
           "generate.seed", "generate.equilibrium_ratio", "generate.initial_size_factor", "generate.max_cycles",
           "generate.max_expansions", "generate.seating_stress", "generate.spatial_order",
           "generate.timestep_factor",
           "loading.history_interval"),
    reads_if=(ReadIf("servo.confining_stress", lambda cfg: cfg.generate.seating_stress is None, _SEATING),
              ReadIf("servo.vertical_stress", lambda cfg: cfg.generate.seating_stress is None, _SEATING),
              ReadIf("generate.from_sha256", lambda cfg: getattr(cfg.generate, "from") is not None,
                     "generate checks the imported packing's content against its SHA-256"),
              *_law("linear"), *_law("hertz_mindlin")))

SEAT = StageSpec(
    "seat", MODES,
    reads=(*_SERVO, "servo.sustain_cycles", "servo.confining_stress", "servo.vertical_stress",
           # the cap on the seating cycles is generate's (one cap for both equilibrations)
           "generate.max_cycles", "loading.history_interval"))

MEMBRANE_INIT = StageSpec(
    "membrane-init", ("stress", "velocity"),
    reads=("boundary.mode",),
    reads_if=tuple(ReadIf(key, _mode("velocity"), _VELOCITY) for key in (
        *_MATERIAL, "specimen.thickness", *_SERVO, "servo.sustain_cycles", "servo.confining_stress",
        "servo.velocity_feedforward", "servo.velocity_integral_intervals", "boundary.boundary_radius",
        "boundary.ball_stiffness_factor", "boundary.settle_cycles", "loading.history_interval")) + (
        ReadIf("loading.strain_limit", _mode("velocity"),
               "membrane-init sizes the boundary-ball columns of the velocity mode so that neighbours touch "
               "at the strain limit"), *_law("linear", _mode("velocity")), *_law("hertz_mindlin", _mode("velocity"))))

HOMOGENIZE = StageSpec(
    "homogenize", ("stress",),
    reads=(*_SERVO, "servo.confining_stress", "servo.vertical_stress", "boundary.homogenize_iterations",
           "boundary.settle_cycles", "boundary.probe_radius_factor", "boundary.slice_factor",
           "boundary.redetect_fraction"))

_MEMBRANES = "the load stage detects the membranes in stress mode"
_WEAK = "the load stage places an imperfection when loading.weak_zone_friction is not 1"
LOAD = StageSpec(
    "load", MODES,
    reads=("boundary.mode", "servo.confining_stress", "particles.density", "loading.platen_velocity",
           "loading.acceleration_cycles", "loading.acceleration_stages", "loading.strain_limit",
           "loading.local_damping", "loading.affine_damping", "loading.history_interval", "loading.snapshots",
           "loading.weak_zone_friction", "loading.timestep_factor",
           # the loading path (stages/paths.py reads all of its keys whatever the path)
           "loading.path", "loading.unload_at", "loading.unload_by", "loading.cycles", "loading.cycle_control",
           "loading.cycle_between", "servo.vertical_stress", "servo.volume_gain", "particles.contact_model"),
    reads_if=(ReadIf("particles.contact_modulus", lambda cfg: cfg.particles.contact_model == "linear",
                     "the constant-volume path's gain is per unit of the contact modulus (config.contact_modulus; "
                     "with hertz_mindlin contacts from the law's keys, which generate reads first)"),
              *(ReadIf(k, _mode("stress"), _MEMBRANES) for k in
                ("boundary.probe_radius_factor", "boundary.slice_factor", "boundary.redetect_fraction")),
              *(ReadIf(k, _mode("rigid", "velocity"), "the load stage servoes the lateral walls or the columns")
                for k in ("servo.gain", "servo.max_velocity")),
              *(ReadIf(k, _mode("velocity"), "the load stage servoes the columns")
                for k in ("servo.velocity_feedforward", "servo.velocity_integral_intervals")),
              *(ReadIf(k, lambda cfg: cfg.loading.weak_zone_friction != 1.0, _WEAK) for k in
                ("loading.weak_zone_radius", "loading.weak_zone_x", "loading.weak_zone_y"))))

#: every stage, in pipeline order
SPECS: tuple[StageSpec, ...] = (GENERATE, SEAT, MEMBRANE_INIT, HOMOGENIZE, LOAD)
#: the stage names in pipeline order
NAMES: tuple[str, ...] = tuple(s.name for s in SPECS)
BY_NAME: dict[str, StageSpec] = {s.name: s for s in SPECS}
#: the stages a boundary mode runs that not every mode runs (its membrane stages, between seat and load)
MODE_STAGES: dict[str, tuple[str, ...]] = {
    m: tuple(s.name for s in SPECS if m in s.modes and s.modes != MODES) for m in MODES}


def default_stages(mode: str) -> tuple[str, ...]:
    """The whole pipeline of a boundary mode: every stage that serves it, in order (an unknown
    mode gets the stages every mode runs)."""
    return tuple(s.name for s in SPECS if mode in s.modes or s.modes == MODES)


def first_use(cfg, key: str) -> tuple[str | None, str, str]:
    """(the first stage, in pipeline order, that reads ``key`` when running ``cfg``, or None;
    the key; why, as " (reason)" for a conditional read, else "") for the branch rule."""
    for spec in SPECS:
        reads, reason = spec.reads_key(cfg, key)
        if reads:
            return spec.name, key, f" ({reason})" if reason else ""
    return None, key, ""
