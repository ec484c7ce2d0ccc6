"""Configuration of a biax run: one frozen pydantic model tree read from TOML.

The parameters follow Gómez & Lizcano's Table 1 (the PFC-2D "fishtank" biaxial test) and the values
of their Table 2; see ``configs/table2.toml`` and ``docs/config.md``.  Units are SI throughout.
Sign conventions: stresses are compression positive (the paper's targets sigma_x^t = 1e6 Pa),
strains are compression negative (PFC's convention, the paper's (eps_y)_lim = -1.5e-2).

Every model forbids unknown keys, refuses NaN and infinities (TOML allows ``nan`` and ``inf``) and
is strict about types (a string is not a number, 400.0 is not an integer; an integer is accepted
where a float is expected).  :func:`load_config` turns pydantic's error list into one plain message
per problem, ``<dotted.key> = <value as given>: <what is allowed>``, collected in a
:class:`ConfigError`.

Public API::

    load_config(path) -> Config
    config_from_dict(data, source=None) -> Config
    config_from_toml_text(text, source=None) -> Config
    config_to_toml(cfg) -> str
    config_with_overrides(cfg, ["section.key=value", ...]) -> Config
    ball_kn(cfg), ball_ks(cfg), contact_kn(cfg), wall_kn(cfg, which), wall_ks(cfg, which)
    r_max(cfg), mean_r2(cfg), estimated_particle_count(cfg), fishtank_particle_count(cfg)
"""

from __future__ import annotations

import difflib
import json
import math
import tomllib
from datetime import date, datetime, time
from pathlib import Path
from typing import Annotated, Any, Iterable, Literal, Optional

import tomli_w
from pydantic import (AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field, ValidationError,
                      model_validator)

from .stages import registry as _registry

__all__ = [
    "STAGES", "ConfigError", "Config", "SpecimenConfig", "ParticlesConfig", "WallsConfig", "ServoConfig",
    "LoadingConfig", "BoundaryConfig", "EngineConfig", "GenerateConfig",
    "load_config", "config_from_dict", "config_from_toml_text", "config_to_toml", "config_with_overrides",
    "ball_kn", "ball_ks", "contact_kn", "wall_kn", "wall_ks",
    "r_max", "mean_r2", "estimated_particle_count", "fishtank_particle_count",
    "estimated_memory", "machine_memory", "check_resources",
]

#: the pipeline in the order the stages run, and each boundary mode's whole pipeline: from the
#: stages' declarations
STAGES, default_stages = _registry.NAMES, _registry.default_stages

#: ``stages`` when the config does not set it (the default boundary mode, "stress")
DEFAULT_STAGES: tuple[str, ...] = default_stages("stress")

#: Specimen must be at least this many largest radii wide (and high): 4 largest particles across.
MIN_RMAX_ACROSS = 8.0

#: Limits shared with the blow-up check (biaxcli.guard), here so that the config refuses up front
#: what would only blow up later.  A ball-ball overlap beyond this fraction of the smaller radius
#: is a blow-up; the config refuses contact moduli whose mean contact overlap at the largest
#: target stress exceeds 1/FORCE_CHAIN_FACTOR of it: the strong force chains of a 2-D granular
#: packing carry up to about 5-6 times the mean normal force (Radjai et al. 1996, Phys. Rev. Lett.
#: 77, 274: the force distribution's exponential tail).
MAX_OVERLAP_FRACTION = 0.5
FORCE_CHAIN_FACTOR = 5.0
#: A particle centre beyond the box of the four walls by more than this fraction of the box size is
#: outside the specimen (guard); the config refuses walls so soft that the largest disk, pressed at
#: the wall's target stress over its diameter, would sink that far into them.
OUTSIDE_FRACTION = 0.25
#: At most this many particles: the contact arrays index particles with int32 (engine.neighbors).
MAX_PARTICLES = 2**31 - 1
#: At least this many: 4 x 4 disks, what the smallest box MIN_RMAX_ACROSS allows holds when dense.
#: Fewer cannot form a specimen (2 disks: the seat servo closed the lateral walls past each other).
MIN_PARTICLES = 16


class ConfigError(Exception):
    """A configuration that cannot be used.  ``problems`` holds one plain message per problem,
    e.g. ``particles.porosity = 1.5: must be in (0, 1)``; ``source`` is the file, if any."""

    def __init__(self, problems: Iterable[str], source: str | None = None):
        self.problems: list[str] = list(problems)
        self.source = source
        head = f"{source}: " if source else ""
        super().__init__("; ".join(p if p.startswith(head) else head + p for p in self.problems))


# --------------------------------------------------------------------------------------------------
# constrained numbers: the message names what is allowed, as in "must be in (0, 1)"


def _g(x: float) -> str:
    return f"{x:g}"


def _interval_text(lo, hi, lo_closed, hi_closed) -> str:
    if lo is not None and hi is not None:
        return f"must be in {'[' if lo_closed else '('}{_g(lo)}, {_g(hi)}{']' if hi_closed else ')'}"
    if lo is not None:
        return f"must be {'>=' if lo_closed else '>'} {_g(lo)}"
    return f"must be {'<=' if hi_closed else '<'} {_g(hi)}"


def _bounded(kind, lo=None, hi=None, *, lo_closed=False, hi_closed=False, note: str = ""):
    """``Annotated[kind, ...]`` checking lo < x < hi (closed ends where asked)."""
    text = _interval_text(lo, hi, lo_closed, hi_closed) + (f"; {note}" if note else "")

    def check(v):
        ok = True
        if lo is not None:
            ok &= v >= lo if lo_closed else v > lo
        if hi is not None:
            ok &= v <= hi if hi_closed else v < hi
        if not ok:
            raise ValueError(text)
        return v

    return Annotated[kind, AfterValidator(check)]


PosFloat = _bounded(float, 0.0)
NonNegFloat = _bounded(float, 0.0, lo_closed=True)
UnitOpen = _bounded(float, 0.0, 1.0)          # (0, 1)
PosInt = _bounded(int, 1, lo_closed=True)


def _as_tuple(v):
    return tuple(v) if isinstance(v, list) else v


def _f(default: Any = ..., *, desc: str, unit: str, symbol: str | None = None) -> Any:
    """A field whose description states the unit and the paper's symbol (also kept as metadata)."""
    sym = f" Symbol: {symbol}." if symbol else ""
    return Field(default, description=f"{desc}.{sym} Unit: {unit}.",
                 json_schema_extra={"text": desc, "unit": unit, "symbol": symbol})


_MODEL = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False,
                    validate_default=True)


class _Section(BaseModel):
    model_config = _MODEL


# --------------------------------------------------------------------------------------------------
# sections


class SpecimenConfig(_Section):
    """``[specimen]``: the box the assembly is generated in (Table 1)."""

    height: PosFloat = _f(desc="Specimen height (Table 2: 64.01e-3)", unit="m", symbol="H")
    width: PosFloat = _f(desc="Specimen width (Table 2: 32e-3)", unit="m", symbol="w")
    thickness: PosFloat = _f(1.0, desc="Out-of-plane thickness of the disks; PFC-2D's unit thickness",
                             unit="m", symbol="t")


class ParticlesConfig(_Section):
    """``[particles]``: the disks and their linear contact model (Table 1)."""

    # Table 2 prints the density as "2630 Kg/cm3": a typo for kg/m^3 (2630 kg/m^3 is quartz;
    # 2630 kg/cm^3 would be a thousand times denser than osmium).
    density: PosFloat = _f(desc="Ball (grain) density; Table 2's '2630 Kg/cm3' is a typo for kg/m^3",
                           unit="kg/m^3", symbol="rho")
    porosity: UnitOpen = _f(desc="Gross areal porosity of the generated assembly, in (0, 1)",
                            unit="1 (area fraction)", symbol="n")
    r_min: PosFloat = _f(desc="Minimum ball radius (Table 2: 7.5e-4)", unit="m", symbol="R_min")
    r_ratio: _bounded(float, 1.0, lo_closed=True, note="it is R_max/R_min") = _f(
        desc="Ratio of maximum to minimum radius, radii uniform in [R_min, R_max]",
        unit="1", symbol="R_max/R_min")
    contact_modulus: PosFloat = _f(desc="Ball-ball contact modulus; ball kn = 2 t E_c", unit="Pa",
                                   symbol="E_c")
    stiffness_ratio: PosFloat = _f(desc="Ball stiffness ratio; ball ks = kn / ratio", unit="1",
                                   symbol="k_n/k_s")
    friction: NonNegFloat = _f(desc="Ball friction coefficient", unit="1", symbol="mu")
    # not in the paper: Iwashita & Oda (1998) rolling resistance, the usual way to get realistic
    # shear bands from disks (kernels.ball_ball_rolling)
    rolling_friction: NonNegFloat = _f(
        0.0, desc="Rolling resistance coefficient: limit moment mu_r R_r Fn with R_r = r_i r_j/(r_i + r_j); "
                  "0 = no rolling resistance (the paper's model)", unit="1", symbol="mu_r")
    rolling_stiffness: PosFloat = _f(
        1.0, desc="Rolling stiffness factor: k_r = factor x ks x R_r^2 (Iwashita & Oda 1998)", unit="1",
        symbol="beta_r")


class WallsConfig(_Section):
    """``[walls]``: the four walls (platens top/bottom, lateral walls left/right)."""

    lateral_stiffness_factor: PosFloat = _f(
        desc="Lateral wall stiffness-reduction factor: wall kn = factor x mean ball kn", unit="1",
        symbol="beta_x")
    vertical_stiffness_factor: PosFloat = _f(
        desc="Vertical wall (platen) stiffness-reduction factor: wall kn = factor x mean ball kn",
        unit="1", symbol="beta_y")
    friction: NonNegFloat = _f(0.0, desc="Wall friction coefficient (frictionless walls by default)",
                               unit="1", symbol="mu_w")


class ServoConfig(_Section):
    """``[servo]``: the wall servo-mechanism that applies and holds the target stresses."""

    confining_stress: PosFloat = _f(desc="Target confining (lateral) stress, compression positive",
                                    unit="Pa", symbol="sigma_x^t")
    vertical_stress: PosFloat = _f(desc="Target vertical stress during seating, compression positive",
                                   unit="Pa", symbol="sigma_y^t")
    tolerance: UnitOpen = _f(desc="Wall-servo tolerance: a wall is on target when "
                                  "|(sigma - sigma^t) / sigma^t| <= tolerance", unit="1", symbol="epsilon")
    gain: _bounded(float, 0.0, 1.0, hi_closed=True) = _f(
        0.5, desc="Servo gain: the fraction of a wall's stress error its speed would remove in one "
                  "control interval (10 cycles) against fixed particles, v = gain (sigma^t - sigma) A / "
                  "(k_w N_c dt 10) (PFC's G = alpha A / (k_n N_c dt) held for the interval)",
        unit="1", symbol="alpha_servo")
    max_velocity: PosFloat = _f(1.0, desc="Cap on the servo wall speed", unit="m/s", symbol="v_max")
    sustain_cycles: PosInt = _f(200, desc="Cycles all servo walls must stay within tolerance, with the "
                                          "assembly in equilibrium, before seating ends", unit="cycles")
    equilibrium_ratio: UnitOpen = _f(
        1e-3, desc="Equilibrium when mean unbalanced force / mean contact force is below this",
        unit="1")


class LoadingConfig(_Section):
    """``[loading]``: the strain-controlled axial load phase."""

    platen_velocity: PosFloat = _f(desc="Final platen velocity (each platen moves towards the other at it)",
                                   unit="m/s", symbol="v_p")
    acceleration_cycles: PosInt = _f(desc="Total cycles of platen acceleration", unit="cycles",
                                     symbol="N_p")
    acceleration_stages: PosInt = _f(desc="Accelerate the platens in this many equal stages, "
                                          "<= acceleration_cycles", unit="1", symbol="S_p")
    strain_limit: _bounded(float, -1.0, 0.0, note="it must be negative: compression is negative "
                                                  "(PFC sign convention), e.g. -1.5e-2") = _f(
        desc="Limiting vertical strain: the test ends when eps_y < limit (compression negative)",
        unit="1", symbol="(eps_y)_lim")
    history_interval: PosInt = _f(100, desc="Cycles between time-series samples", unit="cycles",
                                  symbol="K")
    affine_damping: bool = _f(
        True, desc="Measure local damping against the imposed vertical strain-rate field while loading "
                   "(false: PFC's plain local damping, which also resists the imposed motion)", unit="-")
    local_damping: _bounded(float, 0.0, 1.0, lo_closed=True) = _f(
        0.3, desc="PFC local damping coefficient while loading (the stages before use engine.local_damping). "
                  "Local damping resists every non-affine motion, a sliding shear band included, and so adds "
                  "to the confinement the specimen feels; 0.3 is closer to the quasi-static response than "
                  "PFC's 0.7 at the same loading rate (docs/config.md, [loading]; docs/speed-vs-error.md)",
        unit="1", symbol="alpha_load")
    weak_zone_friction: _bounded(float, 0.0, 1.0, lo_closed=True, hi_closed=True) = _f(
        1.0, desc="An imperfection to start a shear band: the friction of the particles whose centres lie "
                  "within weak_zone_radius of the zone's centre is multiplied by this factor when loading "
                  "starts (1: no imperfection)", unit="1")
    weak_zone_x: _bounded(float, 0.0, 1.0, lo_closed=True, hi_closed=True) = _f(
        0.0, desc="Centre of the weak zone across the specimen, as a fraction of its width from the left "
                  "edge", unit="1")
    weak_zone_y: _bounded(float, 0.0, 1.0, lo_closed=True, hi_closed=True) = _f(
        0.25, desc="Centre of the weak zone up the specimen, as a fraction of the height between the "
                   "platens from the bottom one", unit="1")
    weak_zone_radius: PosFloat = _f(
        5.0, desc="Radius of the weak zone in mean particle diameters", unit="d")
    snapshots: _bounded(int, 0, lo_closed=True, note="0 records none") = _f(
        20, desc="Particle snapshots recorded over the load for the report's local-field history, the "
                 "k-th when eps_y passes k/N of the strain limit", unit="1", symbol="N_snap")

    @model_validator(mode="after")
    def _stages_fit(self):
        if self.acceleration_stages > self.acceleration_cycles:
            raise ValueError(
                f"loading.acceleration_stages = {self.acceleration_stages}: must be <= "
                f"loading.acceleration_cycles = {self.acceleration_cycles} (S_p stages over N_p cycles)")
        return self


class BoundaryConfig(_Section):
    """``[boundary]``: how the lateral confinement is applied during loading."""

    mode: Literal["rigid", "velocity", "stress"] = _f(
        "stress", desc="Lateral boundary during loading: 'rigid' servo walls, 'velocity'-controlled "
                       "boundary-ball columns, or 'stress'-controlled boundary particles (membranes)",
        unit="-")
    boundary_radius: PosFloat = _f(2.5e-4, desc="Radius of the boundary balls of the 'velocity' mode's "
                                                "columns (Table 2: 2.5e-4)",
                                   unit="m", symbol="R_b")
    probe_radius_factor: PosFloat = _f(
        1.0, desc="Radius of the membrane's probe disk as a fraction of the mean particle radius: gaps "
                  "narrower than twice it are bridged by the membrane ('stress' mode)", unit="1", symbol="r_p")
    slice_factor: _bounded(float, 0.0, 1.0, hi_closed=True) = _f(
        0.0625, desc="Height of the membrane's slices as a fraction of the smallest radius: a particle's "
                     "tributary height is the slices it wins, so its force changes in steps of sigma t dy "
                     "as the boundary moves ('stress' mode)", unit="1", symbol="dy/r_min")
    redetect_fraction: NonNegFloat = _f(
        0.25, desc="The membranes are detected again only after some particle or a platen has moved "
                   "more than this fraction of a slice height since the last detection (0: at every "
                   "control interval); in between the particles keep their membrane forces ('stress' mode)",
        unit="1")
    homogenize_iterations: PosInt = _f(
        100, desc="Control intervals (10 cycles each) over which homogenize moves the boundary forces from "
                  "the wall-force shares to the relative-height shares ('stress' mode)", unit="1")
    settle_cycles: PosInt = _f(
        50_000, desc="Most cycles homogenize may take to reach equilibrium under the membrane pressure "
                     "once the boundary particles are released ('stress' mode); most cycles membrane-init "
                     "lets the boundary-ball columns settle at the confining stress ('velocity' mode)",
        unit="cycles")


class EngineConfig(_Section):
    """``[engine]``: integration settings of the DEM engine."""

    local_damping: _bounded(float, 0.0, 1.0, lo_closed=True) = _f(
        0.7, desc="PFC local damping coefficient", unit="1", symbol="alpha")
    viscous_damping: _bounded(float, 0.0, 1.0, lo_closed=True, hi_closed=True) = _f(
        0.0, desc="Contact dashpots as a fraction of critical damping", unit="1", symbol="beta_v")
    timestep_factor: _bounded(float, 0.0, 1.0, hi_closed=True) = _f(
        0.3, desc="Safety factor on the critical time step of Eq. (9)", unit="1", symbol="f_dt")
    timestep: Optional[PosFloat] = _f(None, desc="Fixed time step; overrides timestep_factor when set",
                                      unit="s", symbol="dt")
    skin_factor: PosFloat = _f(0.2, desc="Verlet skin as a fraction of the mean radius", unit="1")
    gravity: Annotated[tuple[float, float], BeforeValidator(_as_tuple)] = _f(
        (0.0, 0.0), desc="Gravitational acceleration (x, y)", unit="m/s^2", symbol="g_i")


class GenerateConfig(_Section):
    """``[generate]``: the radius-expansion generation of the assembly (Eq. 14, Fig. 1)."""

    seed: _bounded(int, 0, lo_closed=True) = _f(1, desc="Random seed of the particle placement", unit="-")
    # at least 0.1: placed at f of their size and expanded by ~1/f, disks overlap by up to ~2 (1 - f)
    # of a radius, nearly on top of each other for small f; below ~1e-8 Eq. 14's measured
    # porosity rounds to 1 and the expansion factor is a division by zero
    initial_size_factor: _bounded(float, 0.1, 1.0, lo_closed=True, hi_closed=True,
                                  note="smaller sizes pile the expanded disks on top of each other") = _f(
        0.5, desc="Radii are generated at this fraction of their final size (Fig. 1: half)", unit="1")
    seating_stress: Optional[PosFloat] = _f(
        None, desc="Isotropic stress installed at the end of generation, before friction is assigned; "
                   "unset: the mean of servo.confining_stress and servo.vertical_stress", unit="Pa",
        symbol="sigma_0")
    max_expansions: PosInt = _f(50, desc="Most radius multiplications (Eq. 14's, then those installing the "
                                         "isotropic seating stress) before giving up", unit="1")
    equilibrium_ratio: UnitOpen = _f(
        1e-3, desc="Equilibrium when mean unbalanced force / mean contact force is below this", unit="1")
    max_cycles: PosInt = _f(200_000, desc="Safety cap on the cycles of one equilibration", unit="cycles")


def _nonempty(v: str) -> str:
    if not v.strip():
        raise ValueError("must not be empty")
    return v


def _check_stages(v: tuple[str, ...]) -> tuple[str, ...]:
    if not v:
        raise ValueError(f"must name at least one stage of {_show(list(STAGES))}")
    if len(set(v)) != len(v):
        raise ValueError("must not repeat a stage")
    if list(v) != sorted(v, key=STAGES.index):
        raise ValueError(f"must be in pipeline order {_show(list(STAGES))}")
    return v


StageName = Literal[_registry.NAMES]


class Config(BaseModel):
    """A whole biax run."""

    model_config = _MODEL

    name: Annotated[str, AfterValidator(_nonempty)] = _f(
        "biax", desc="Name of the run (used for output file names)", unit="-")
    stages: Annotated[tuple[StageName, ...], BeforeValidator(_as_tuple), AfterValidator(_check_stages)] = _f(
        DEFAULT_STAGES, desc="Stages to run, a subset of the pipeline in its order; unset: the whole "
                             "pipeline of boundary.mode (generate, seat, its membrane stages, load)", unit="-")
    specimen: SpecimenConfig
    particles: ParticlesConfig
    walls: WallsConfig
    servo: ServoConfig
    loading: LoadingConfig
    boundary: BoundaryConfig = Field(default_factory=BoundaryConfig, description="[boundary] table")
    engine: EngineConfig = Field(default_factory=EngineConfig, description="[engine] table")
    generate: GenerateConfig = Field(default_factory=GenerateConfig, description="[generate] table")

    @model_validator(mode="before")
    @classmethod
    def _stages_of_the_mode(cls, data):
        if isinstance(data, dict) and "stages" not in data:
            boundary = data.get("boundary")
            mode = boundary.get("mode", "stress") if isinstance(boundary, dict) else "stress"
            data = {**data, "stages": default_stages(mode) if isinstance(mode, str) else DEFAULT_STAGES}
        return data

    @model_validator(mode="after")
    def _fits_particles(self):
        rmax = self.particles.r_min * self.particles.r_ratio
        need = MIN_RMAX_ACROSS * rmax
        problems = []
        for key in ("width", "height"):
            size = getattr(self.specimen, key)
            if size < need:
                problems.append(
                    f"specimen.{key} = {size!r}: too small for the particles (particles.r_min = "
                    f"{self.particles.r_min!r}, particles.r_ratio = {self.particles.r_ratio!r}, so "
                    f"R_max = {rmax:g} m); need specimen.{key} >= 8 R_max = {need:g} m "
                    f"(at least 4 of the largest particles across)")
        if problems:
            raise ValueError(" | ".join(problems))
        count = _count(self)
        if count < MIN_PARTICLES:
            raise ValueError(
                f"particles.porosity = {self.particles.porosity!r}, specimen.height = {self.specimen.height!r}, "
                f"specimen.width = {self.specimen.width!r} with particles.r_min = {self.particles.r_min!r}: "
                f"{count:.0f} disks; a biaxial specimen needs at least {MIN_PARTICLES} (4 across, 4 high); "
                f"use a larger specimen, smaller particles or a lower porosity")
        if not count <= MAX_PARTICLES:
            raise ValueError(
                f"specimen.height = {self.specimen.height!r}, specimen.width = {self.specimen.width!r} with "
                f"particles.r_min = {self.particles.r_min!r}: about {count:.3g} disks, more than biax can index "
                f"({MAX_PARTICLES}); use a smaller specimen or larger particles")
        return self

    @model_validator(mode="after")
    def _stiff_enough(self):
        """Refuse stiffnesses that cannot carry the target stresses with small overlaps, and a
        gravity whose weight the platen servo cannot hold within its tolerance."""
        problems = _stiffness_problems(self)
        if problems:
            raise ValueError(" | ".join(problems))
        return self


SECTIONS: tuple[str, ...] = ("specimen", "particles", "walls", "servo", "loading", "boundary", "engine",
                             "generate")


# --------------------------------------------------------------------------------------------------
# error messages


def _show(v: Any, limit: int = 80) -> str:
    """A value as the user wrote it, in TOML syntax."""
    if isinstance(v, bool):
        s = "true" if v else "false"
    elif isinstance(v, float):
        s = "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    elif isinstance(v, int):
        s = str(v)
    elif isinstance(v, str):
        s = json.dumps(v, ensure_ascii=False)  # a TOML basic string: quotes, backslashes, newlines escaped
    elif isinstance(v, (list, tuple)):
        s = "[" + ", ".join(_show(x, limit) for x in v) + "]"
    elif isinstance(v, dict):
        s = "{" + ", ".join(f"{k} = {_show(x, limit)}" for k, x in v.items()) + "}"
    elif isinstance(v, (date, datetime, time)):
        s = v.isoformat()
    else:
        s = repr(v)
    return s if len(s) <= limit else s[: limit - 3] + "..."


def _dotted(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _model_at(loc: tuple) -> type[BaseModel] | None:
    """The model class whose table lives at ``loc`` (() is the top level)."""
    cls: type[BaseModel] = Config
    for part in loc:
        f = cls.model_fields.get(part) if isinstance(part, str) else None
        ann = f.annotation if f else None
        if not (isinstance(ann, type) and issubclass(ann, BaseModel)):
            return None
        cls = ann
    return cls


def _field_at(loc: tuple):
    cls = _model_at(loc[:-1])
    return cls.model_fields.get(loc[-1]) if cls and isinstance(loc[-1], str) else None


def _where(loc: tuple) -> str:
    return f"in [{_dotted(loc)}]" if loc else "at the top level"


_TYPE_TEXT = {
    "float_type": "must be a number",
    "int_type": "must be an integer",
    "int_from_float": "must be an integer",
    "finite_number": "must be a finite number (nan and inf are not allowed)",
    "string_type": "must be a string",
    "bool_type": "must be true or false",
    "tuple_type": "must be an array",
    "list_type": "must be an array",
    "model_type": "must be a table",
    "dict_type": "must be a table",
}


def _message(err: dict) -> str:
    loc, typ, value = tuple(err["loc"]), err["type"], err.get("input")
    key = _dotted(loc)
    if typ == "missing":
        f = _field_at(loc)
        if f is not None and isinstance(f.annotation, type) and issubclass(f.annotation, BaseModel):
            return f"{key}: required table [{key}] is missing"
        extra = (f.json_schema_extra or {}) if f is not None else {}
        what = ""
        if extra.get("text"):
            sym = f" {extra['symbol']}" if extra.get("symbol") else ""
            what = f" ({extra['text']};{sym} in {extra['unit']})"
        return f"{key}: required key is missing{what}"
    if typ == "extra_forbidden":
        cls = _model_at(loc[:-1])
        allowed = list(cls.model_fields) if cls else []
        near = difflib.get_close_matches(str(loc[-1]), allowed, n=1)
        hint = f"; did you mean '{near[0]}'?" if near else ""
        return (f"{key} = {_show(value)}: unknown key{hint} (allowed {_where(loc[:-1])}: "
                f"{', '.join(allowed)})")
    if typ == "value_error":
        text = str(err["ctx"]["error"]) if "ctx" in err and "error" in err["ctx"] else err["msg"]
        if isinstance(value, dict):          # a model-level (cross-field) check: message is complete
            return text
        return f"{key} = {_show(value)}: {text}"
    if typ == "literal_error":
        text = "must be one of " + str(err.get("ctx", {}).get("expected", "")).replace("'", '"')
    elif typ in ("too_short", "too_long"):
        f = _field_at(loc)
        text = err["msg"][0].lower() + err["msg"][1:]
        if f is not None and f.annotation == tuple[float, float]:
            text = "must be an array of exactly 2 numbers"
    elif typ in _TYPE_TEXT:
        text = _TYPE_TEXT[typ]
        if typ in ("model_type", "dict_type"):
            text += f" ([{key}])"
    else:
        text = err["msg"][0].lower() + err["msg"][1:]
    return f"{key or '<top level>'} = {_show(value)}: {text}"


def _problems(exc: ValidationError) -> list[str]:
    out: list[str] = []
    for err in exc.errors(include_url=False):
        for msg in _message(err).split(" | "):
            if msg not in out:
                out.append(msg)
    return out


# --------------------------------------------------------------------------------------------------
# reading, writing, overriding


def config_from_dict(data: Any, source: str | None = None) -> Config:
    """Validate a parsed TOML document; raise :class:`ConfigError` listing every problem."""
    if not isinstance(data, dict):
        raise ConfigError([f"the configuration must be a table, got {_show(data)}"], source)
    try:
        return Config.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_problems(exc), source) from None


def config_from_toml_text(text: str, source: str | None = None) -> Config:
    """Parse and validate TOML text (e.g. a config stored in a checkpoint); raise
    :class:`ConfigError` for a TOML syntax error (line and column named) or invalid values."""
    label = source or "<config>"
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError([f"{label}: TOML syntax error: {exc}"], source) from None
    return config_from_dict(data, source)


def load_config(path: str | Path) -> Config:
    """Read and validate a TOML configuration file.

    Raises :class:`ConfigError` for a missing or unreadable file, a TOML syntax error (the message
    names line and column) or any invalid value (one message per problem)."""
    p = Path(path)
    src = str(path)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise ConfigError([f"{src}: no such file"], src) from None
    except IsADirectoryError:
        raise ConfigError([f"{src}: is a directory, not a TOML file"], src) from None
    except OSError as exc:
        raise ConfigError([f"{src}: cannot read: {exc.strerror or exc}"], src) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError([f"{src}: not UTF-8 text (byte {exc.start})"], src) from None
    return config_from_toml_text(text, src)


def config_to_toml(cfg: Config) -> str:
    """The resolved configuration (defaults included, unset optional keys left out) as TOML."""
    return tomli_w.dumps(cfg.model_dump(mode="python", exclude_none=True))


def _parse_value(text: str) -> Any:
    """A TOML value (``0.1``, ``-1.5e-2``, ``"stress"``, ``[0, -9.81]``, ``{a = 1}``); anything that
    is not valid TOML is taken as a bare string (so ``boundary.mode=rigid`` works)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text.strip()


def config_with_overrides(cfg: Config, overrides: Iterable[str]) -> Config:
    """A copy of ``cfg`` with ``section.key=value`` overrides applied (values in TOML syntax, falling
    back to a bare string), validated again.  A whole table may be given as an inline table
    (``engine={local_damping = 0.8}``); its keys are merged into the section.  Unknown keys and
    malformed items raise :class:`ConfigError` naming them."""
    data = cfg.model_dump(mode="python")
    if tuple(cfg.stages) == default_stages(cfg.boundary.mode):
        # stages were the mode's default: let them follow a change of boundary.mode
        del data["stages"]
    problems: list[str] = []
    for item in overrides:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            problems.append(f"override {item!r}: expected key=value, e.g. loading.platen_velocity=0.1")
            continue
        parts = tuple(key.split("."))
        cls: type[BaseModel] = Config
        node = data
        bad = None
        for i, part in enumerate(parts):
            if part not in cls.model_fields:
                where = _where(parts[:i])
                near = difflib.get_close_matches(part, list(cls.model_fields), n=1)
                hint = f"; did you mean '{'.'.join(parts[:i] + (near[0],))}'?" if near else ""
                bad = (f"override {key} = {_show(_parse_value(text))}: unknown key '{key}'{hint} "
                       f"(allowed {where}: {', '.join(cls.model_fields)})")
                break
            sub = _model_at(parts[: i + 1])
            if i < len(parts) - 1:
                if sub is None:
                    bad = f"override {key}: '{_dotted(parts[: i + 1])}' is a value, not a table"
                    break
                cls = sub
                node = node[part]
        if bad:
            problems.append(bad)
            continue
        value = _parse_value(text)
        last = parts[-1]
        if _model_at(parts) is not None and isinstance(value, dict) and isinstance(node.get(last), dict):
            node[last] = {**node[last], **value}
        else:
            node[last] = value
    try:
        out = config_from_dict(data)
    except ConfigError as exc:
        problems += exc.problems
    if problems:
        raise ConfigError(problems)
    return out


# --------------------------------------------------------------------------------------------------
# derived quantities


def ball_kn(cfg: Config) -> float:
    """Normal stiffness kn of every ball, N/m: PFC-2D's mapping of the contact modulus for disks of
    thickness t, ``kn = 2 t E_c``.  Two equal disks in series (Eq. 12) then give the contact
    stiffness ``K^n = kn kn / (kn + kn) = E_c t`` (see :func:`contact_kn`).  In 2-D it does not
    depend on the radius, so it is also the mean ball kn."""
    return 2.0 * cfg.particles.contact_modulus * cfg.specimen.thickness


def ball_ks(cfg: Config) -> float:
    """Shear stiffness ks of every ball, N/m: ``ball_kn / (kn/ks)`` (Table 1's stiffness ratio)."""
    return ball_kn(cfg) / cfg.particles.stiffness_ratio


def contact_kn(cfg: Config) -> float:
    """Ball-ball contact normal stiffness K^n of Eq. (12), N/m: ``E_c t`` for two equal balls."""
    kn = ball_kn(cfg)
    return kn * kn / (kn + kn)


def _beta(cfg: Config, which: str) -> float:
    if which in ("lateral", "x"):
        return cfg.walls.lateral_stiffness_factor
    if which in ("vertical", "y"):
        return cfg.walls.vertical_stiffness_factor
    raise ValueError(f"which must be 'lateral' (or 'x') or 'vertical' (or 'y'), got {which!r}")


def wall_kn(cfg: Config, which: str) -> float:
    """Normal stiffness of a wall, N/m: the stiffness-reduction factor times the mean ball normal
    stiffness (Table 1: beta_x for the lateral walls, beta_y for the platens).  ``which`` is
    'lateral' / 'x' or 'vertical' / 'y'."""
    return _beta(cfg, which) * ball_kn(cfg)


def wall_ks(cfg: Config, which: str) -> float:
    """Shear stiffness of a wall, N/m.  The paper only defines the factor for kn; biax applies the same
    factor to the mean ball shear stiffness, so walls keep the balls' kn/ks ratio.  With the default
    frictionless walls (walls.friction = 0) the wall shear force is zero whatever this value."""
    return _beta(cfg, which) * ball_ks(cfg)


def r_max(cfg: Config) -> float:
    """Largest radius R_max = R_min x (R_max/R_min), m."""
    return cfg.particles.r_min * cfg.particles.r_ratio


def mean_r2(cfg: Config) -> float:
    """E[r^2] of radii uniform in [a, b] = [R_min, R_max]: (a^2 + a b + b^2) / 3, m^2."""
    a, b = cfg.particles.r_min, r_max(cfg)
    return (a * a + a * b + b * b) / 3.0


def estimated_particle_count(cfg: Config) -> float:
    """Expected number of disks that fill the box at the target porosity with radii uniform in
    [R_min, R_max]: ``H w (1 - n) / (pi E[r^2])``."""
    s = cfg.specimen
    return s.height * s.width * (1.0 - cfg.particles.porosity) / (math.pi * mean_r2(cfg))


def fishtank_particle_count(cfg: Config) -> int:
    """The count PFC's fishtank generator uses, from the mean radius r = (R_min + R_max)/2:
    ``int(H w (1 - n) / (pi r^2))``.  For Table 2 it gives 563, the paper's "number of assembly
    balls"; the E[r^2] estimate of :func:`estimated_particle_count` gives about 552."""
    return int(_count(cfg))


def _count(cfg) -> float:
    """The fishtank count as a float: inf where it overflows (validation refuses those)."""
    s = cfg.specimen
    rbar = 0.5 * (cfg.particles.r_min + cfg.particles.r_min * cfg.particles.r_ratio)
    denom = math.pi * rbar * rbar
    area = s.height * s.width * (1.0 - cfg.particles.porosity)
    return math.floor(area / denom) if denom > 0.0 and math.isfinite(area / denom) else math.inf


def _over(a: float, b: float) -> float:
    """a / b, inf where b underflowed to 0 (tiny stiffnesses must be refused, not divide by 0)."""
    return a / b if b > 0.0 else math.inf


def _stiffness_problems(cfg) -> list[str]:
    """The checks of ``Config._stiff_enough`` (one message per problem).

    * Ball contacts: a contact carrying the mean force of a stress sigma over a disk's diameter,
      F = 2 r sigma t, overlaps U = F / K^n, i.e. U / r = 2 sigma t / K^n with K^n = E_c t
      (Eq. 12).  With sigma the largest target (servo stresses, seating stress), U / r must stay
      below MAX_OVERLAP_FRACTION / FORCE_CHAIN_FACTOR.
    * Walls: the largest disk against a wall at its target stress sinks U = 2 R_max sigma t / K_w
      into it (K_w the ball-wall series stiffness); U must stay below OUTSIDE_FRACTION of the
      specimen's width (lateral walls, sigma_x^t) or height (platens, sigma_y^t).
    * Gravity: the platens' servo holds each platen at sigma_y^t within servo.tolerance, but the
      bottom one also carries the weight, rho (1 - n) |g_y| H per unit area; that must stay
      below tolerance x sigma_y^t (likewise g_x with the lateral walls and sigma_x^t).
    """
    sp, pa, sv = cfg.specimen, cfg.particles, cfg.servo
    out = []
    sigma0 = cfg.generate.seating_stress
    stresses = {"servo.confining_stress": sv.confining_stress, "servo.vertical_stress": sv.vertical_stress}
    if sigma0 is not None:
        stresses["generate.seating_stress"] = sigma0
    key, sigma = max(stresses.items(), key=lambda kv: kv[1])
    rel = _over(2.0 * sigma * sp.thickness, contact_kn(cfg))
    allowed = MAX_OVERLAP_FRACTION / FORCE_CHAIN_FACTOR
    if not rel <= allowed:
        out.append(f"particles.contact_modulus = {pa.contact_modulus!r}: too soft for {key} = {sigma!r} Pa: a contact "
                   f"carrying the mean force would overlap {rel:.3g} of a radius (2 sigma t / K^n, K^n = E_c t with "
                   f"specimen.thickness = {sp.thickness!r}), and the strong "
                   f"force chains about {FORCE_CHAIN_FACTOR:g} times that; need at most {allowed:g}, i.e. "
                   f"particles.contact_modulus >= {2.0 * sigma / allowed:.3g} Pa")
    rmax = r_max(cfg)
    kn_ball = ball_kn(cfg)
    for which, factor_key, stress_key, stress, size_key, size in (
            ("lateral", "walls.lateral_stiffness_factor", "servo.confining_stress", sv.confining_stress,
             "specimen.width", sp.width),
            ("vertical", "walls.vertical_stiffness_factor", "servo.vertical_stress", sv.vertical_stress,
             "specimen.height", sp.height)):
        kw = wall_kn(cfg, which)
        k_contact = _over(kn_ball * kw, kn_ball + kw)
        sink = _over(2.0 * rmax * stress * sp.thickness, k_contact)
        if not sink <= OUTSIDE_FRACTION * size:
            factor = getattr(cfg.walls, factor_key.split(".")[1])
            out.append(f"{factor_key} = {factor!r}: the {'lateral walls' if which == 'lateral' else 'platens'} are "
                       f"too soft for {stress_key} = {stress!r} Pa: the largest disk (R_max = {rmax:.3g} m) would "
                       f"sink {sink:.3g} m into them (2 R_max sigma t / K_w, K_w = {k_contact:.3g} N/m with "
                       f"specimen.thickness = {sp.thickness!r}), more than "
                       f"{OUTSIDE_FRACTION:g} of {size_key} = {size!r} m; raise the factor or "
                       f"particles.contact_modulus")
    gx, gy = cfg.engine.gravity
    rho = pa.density * (1.0 - pa.porosity)
    for g, across, size_key, stress_key, stress in ((gy, sp.height, "specimen.height", "servo.vertical_stress",
                                                     sv.vertical_stress),
                                                    (gx, sp.width, "specimen.width", "servo.confining_stress",
                                                     sv.confining_stress)):
        weight = rho * abs(g) * across
        if not weight <= sv.tolerance * stress:
            out.append(f"engine.gravity = {_show(list(cfg.engine.gravity))}: the specimen's weight, "
                       f"rho (1 - n) |g| {size_key.split('.')[1]} = {weight:.4g} Pa, exceeds servo.tolerance x "
                       f"{stress_key} = {sv.tolerance * stress:.4g} Pa, so the servo cannot hold the opposite walls "
                       f"at one target stress; lower the gravity or raise the stress")
    return out


#: bytes of memory per particle at the peak of a run.  Measured (scripts/hard_cases.py large,
#: 201,307 disks): 1.5 kB a disk for the state, the contact list and its rebuild temporaries;
#: plus the run file, which every write holds in memory once (checkpoint.py, "Atomic writes"):
#: 0.3 kB a disk per checkpoint, and a finished run keeps up to two per stage (its end and its
#: last partial), 3 kB.  Rounded up.
BYTES_PER_PARTICLE = 5000
#: memory of the interpreter, numpy, h5py and the compiled kernels, bytes (measured ~0.13 GB)
BASE_MEMORY = 200e6


def machine_memory() -> float:
    """Memory this process may use, bytes: the physical memory, or less where a cgroup limit or
    RLIMIT_AS says so (inf when unknown)."""
    import os
    import resource

    limits = [math.inf]
    try:
        limits.append(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        pass
    for cg in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(cg).read_text().strip()
        except OSError:
            continue
        if text.isdigit():
            limits.append(float(text))
    soft = resource.getrlimit(resource.RLIMIT_AS)[0]
    if soft not in (resource.RLIM_INFINITY, -1) and soft > 0:
        limits.append(float(soft))
    return float(min(limits))


def estimated_memory(cfg: Config) -> float:
    """Peak memory of a run, bytes: BASE_MEMORY + BYTES_PER_PARTICLE x (the disks generate
    makes + the boundary balls of the ``velocity`` mode)."""
    n = _count(cfg)
    if cfg.boundary.mode == "velocity":
        n += 2.0 * cfg.specimen.height / (2.0 * cfg.boundary.boundary_radius) + 2.0
    return BASE_MEMORY + BYTES_PER_PARTICLE * n


def check_resources(cfg: Config, available: float | None = None) -> None:
    """Refuse, before anything is allocated, a run whose particles would not fit in memory
    (:func:`estimated_memory` against :func:`machine_memory`, or ``available`` bytes); raises
    :class:`ConfigError` naming the keys that set the particle count."""
    need = estimated_memory(cfg)
    have = machine_memory() if available is None else float(available)
    if need <= have:
        return
    s, p = cfg.specimen, cfg.particles
    balls = " and the velocity mode's boundary balls (boundary.boundary_radius)" if cfg.boundary.mode == "velocity" else ""
    raise ConfigError([
        f"specimen.height = {s.height!r}, specimen.width = {s.width!r}, particles.r_min = {p.r_min!r}, "
        f"particles.r_ratio = {p.r_ratio!r}, particles.porosity = {p.porosity!r}: about {_count(cfg):.4g} disks"
        f"{balls}, which need about {need / 1e9:.3g} GB of memory; this machine allows {have / 1e9:.3g} GB; use a "
        f"smaller specimen or larger particles"])
