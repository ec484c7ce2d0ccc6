"""The schema of a biax run config: one frozen pydantic model tree read from TOML.

The parameters follow Gómez & Lizcano's Table 1 (the PFC-2D "fishtank" biaxial test) and the values
of their Table 2; see ``configs/table2.toml`` and ``docs/config.md``.  Units are SI throughout.
Sign conventions: stresses are compression positive (the paper's targets sigma_x^t = 1e6 Pa),
strains are compression negative (PFC's convention, the paper's (eps_y)_lim = -1.5e-2).

Every model forbids unknown keys, refuses NaN and infinities (TOML allows ``nan`` and ``inf``) and
is strict about types (a string is not a number, 400.0 is not an integer; an integer is accepted
where a float is expected) (:mod:`.fields`).  The cross-field checks are in :mod:`.checks`.
"""

from __future__ import annotations

from typing import Annotated, Literal, Optional

from pydantic import AfterValidator, BaseModel, BeforeValidator, Field, ValidationInfo, create_model, model_validator

from . import files
from .checks import specimen_problems, stiffness_problems, velocity_problems
from .fields import MODEL_CONFIG, NonNegFloat, PosFloat, PosInt, Section, UnitOpen, as_tuple, bounded, param
from .grading import KINDS, curve_problems
from .messages import show
from .stage_list import DEFAULT_STAGES, StageName, check_stages, stages_of_the_mode

__all__ = ["Config", "SpecimenConfig", "SizeDistributionConfig", "ParticlesConfig", "WallsConfig", "ServoConfig", "LoadingConfig",
           "BoundaryConfig", "EngineConfig", "GenerateConfig", "SECTIONS"]


class SpecimenConfig(Section):
    """``[specimen]``: the box the assembly is generated in (Table 1)."""

    height: PosFloat = param(desc="Specimen height (Table 2: 64.01e-3)", unit="m", symbol="H")
    width: PosFloat = param(desc="Specimen width (Table 2: 32e-3)", unit="m", symbol="w")
    thickness: PosFloat = param(1.0, desc="Out-of-plane thickness of the disks; PFC-2D's unit thickness",
                                unit="m", symbol="t")


def _pairs(v):
    """A TOML array of arrays as a tuple of tuples (a ``BeforeValidator``; anything else unchanged)."""
    return tuple(tuple(p) if isinstance(p, list) else p for p in v) if isinstance(v, list) else v


class SizeDistributionConfig(Section):
    """``[particles.size_distribution]``: the grain sizes (:mod:`biaxcli.config.grading`), between
    ``r_min`` and ``r_min x r_ratio``."""

    kind: Literal[KINDS] = param(
        "uniform", desc="'uniform': radii uniform by number in [R_min, R_max] (biax's original generator); "
                        "'lognormal': log-normal by mass (median, sigma), truncated to [2 R_min, 2 R_max]; "
                        "'curve': a grading curve of (diameter, percent passing by mass) points or a CSV file",
        unit="-")
    median: Optional[PosFloat] = param(None, desc="'lognormal': the median diameter by mass before truncation",
                                       unit="m", symbol="d_50")
    sigma: Optional[PosFloat] = param(None, desc="'lognormal': standard deviation of ln d (by mass)", unit="1",
                                      symbol="sigma_ln d")
    points: Annotated[Optional[tuple[tuple[float, ...], ...]], BeforeValidator(_pairs)] = param(
        None, desc="'curve': [diameter, percent passing] pairs from 0 % at the finest to 100 % at the coarsest, "
                   "the percent by mass (area x density x thickness in 2-D), interpolated linearly in log d",
        unit="[m, %]")
    file: Optional[str] = param(
        None, desc="'curve': a CSV file of the points (diameter_m, percent_passing), relative to the config "
                   "file; read into points when the config is read", unit="-")

    @model_validator(mode="after")
    def _kind_keys(self):
        key = "particles.size_distribution"
        out = []
        wanted = {"uniform": (), "lognormal": ("median", "sigma"), "curve": ("points",)}[self.kind]
        for name in ("median", "sigma", "points"):
            value = getattr(self, name)
            if name in wanted and value is None:
                out.append(f"{key}.{name}: required when {key}.kind = {show(self.kind)}"
                           + (f" (or {key}.file)" if name == "points" else ""))
            if name not in wanted and value is not None:
                out.append(f"{key}.{name} = {show(value)}: only for kind = "
                           f"{show('curve' if name == 'points' else 'lognormal')}, not {show(self.kind)}")
        if self.file is not None and self.kind != "curve":
            out.append(f"{key}.file = {show(self.file)}: only for kind = \"curve\", not {show(self.kind)}")
        if self.points is not None:
            source = f" (read from {self.file})" if self.file else ""
            out += [f"{key}.points{source}: {p}" for p in curve_problems(self.points)]
        return _refuse(out, self)


#: the keys of each contact model (``particles.contact_model``): required with it, not read with the other
CONTACT_MODEL_KEYS = {"linear": ("contact_modulus", "stiffness_ratio"),
                      "hertz_mindlin": ("shear_modulus", "poisson_ratio")}


class ParticlesConfig(Section):
    """``[particles]``: the disks and their contact model (Table 1's linear one by default)."""

    # Table 2 prints the density as "2630 Kg/cm3": a typo for kg/m^3 (2630 kg/m^3 is quartz;
    # 2630 kg/cm^3 would be a thousand times denser than osmium).
    density: PosFloat = param(desc="Ball (grain) density; Table 2's '2630 Kg/cm3' is a typo for kg/m^3",
                              unit="kg/m^3", symbol="rho")
    porosity: UnitOpen = param(desc="Gross areal porosity of the generated assembly, in (0, 1)",
                               unit="1 (area fraction)", symbol="n")
    r_min: PosFloat = param(desc="Minimum ball radius (Table 2: 7.5e-4)", unit="m", symbol="R_min")
    r_ratio: bounded(float, 1.0, lo_closed=True, note="it is R_max/R_min") = param(
        desc="Ratio of maximum to minimum radius, radii uniform in [R_min, R_max]",
        unit="1", symbol="R_max/R_min")
    contact_model: Literal["linear", "hertz_mindlin"] = param(
        "linear", desc="Ball-ball contact law: 'linear' (Table 1, Eqs. 10-13: contact_modulus, stiffness_ratio) or "
                       "'hertz_mindlin' (plane-strain Hertz line contact with Mindlin's no-slip shear stiffness: "
                       "shear_modulus, poisson_ratio; walls stay linear)", unit="-")
    contact_modulus: Optional[PosFloat] = param(None, desc="Ball-ball contact modulus; ball kn = 2 t E_c "
                                                           "(contact_model 'linear', required with it)",
                                                unit="Pa", symbol="E_c")
    stiffness_ratio: Optional[PosFloat] = param(None, desc="Ball stiffness ratio; ball ks = kn / ratio "
                                                           "(contact_model 'linear', required with it)",
                                                unit="1", symbol="k_n/k_s")
    shear_modulus: Optional[PosFloat] = param(None, desc="Shear modulus of the grains' material "
                                                         "(contact_model 'hertz_mindlin', required with it)",
                                              unit="Pa", symbol="G")
    poisson_ratio: Optional[bounded(float, -1.0, 0.5)] = param(
        None, desc="Poisson's ratio of the grains' material (contact_model 'hertz_mindlin', required with it)",
        unit="1", symbol="nu")
    friction: NonNegFloat = param(desc="Ball friction coefficient", unit="1", symbol="mu")
    # not in the paper: Iwashita & Oda (1998) rolling resistance, the usual way to get realistic
    # shear bands from disks (kernels.ball_ball_rolling)
    rolling_friction: NonNegFloat = param(
        0.0, desc="Rolling resistance coefficient: limit moment mu_r R_r Fn with R_r = r_i r_j/(r_i + r_j); "
                  "0 = no rolling resistance (the paper's model)", unit="1", symbol="mu_r")
    rolling_stiffness: PosFloat = param(
        1.0, desc="Rolling stiffness factor: k_r = factor x ks x R_r^2 (Iwashita & Oda 1998)", unit="1",
        symbol="beta_r")
    size_distribution: SizeDistributionConfig = Field(
        default_factory=SizeDistributionConfig, description="[particles.size_distribution] table")

    @model_validator(mode="after")
    def _curve_in_bounds(self):
        """A grading curve must lie within [2 R_min, 2 R_max], which size the box and the time step."""
        sd = self.size_distribution
        if sd.kind != "curve" or curve_problems(sd.points):
            return self
        lo, hi = 2.0 * self.r_min, 2.0 * self.r_min * self.r_ratio
        d0, d1 = sd.points[0][0], sd.points[-1][0]
        if d0 < lo * (1 - 1e-12) or d1 > hi * (1 + 1e-12):
            raise ValueError(
                f"particles.size_distribution.points: the curve spans diameters {d0!r} to {d1!r} m, outside "
                f"[2 particles.r_min, 2 particles.r_min x particles.r_ratio] = [{lo!r}, {hi!r}] m; set r_min "
                f"and r_ratio to bound the curve (r_min <= d_min / 2, r_ratio >= d_max / d_min)")
        return self

    @model_validator(mode="after")
    def _model_keys(self):
        """The contact model's own keys are required with it.  The other model's may stay (a
        base config's, which an override cannot remove): they are not read."""
        problems = []
        for key in CONTACT_MODEL_KEYS[self.contact_model]:
            if getattr(self, key) is None:
                text = type(self).model_fields[key].json_schema_extra
                problems.append(f"particles.{key}: required key is missing with particles.contact_model = "
                                f"\"{self.contact_model}\" ({text['text']}; {text['symbol']} in {text['unit']})")
        return _refuse(problems, self)


class WallsConfig(Section):
    """``[walls]``: the four walls (platens top/bottom, lateral walls left/right)."""

    lateral_stiffness_factor: PosFloat = param(
        desc="Lateral wall stiffness-reduction factor: wall kn = factor x mean ball kn", unit="1",
        symbol="beta_x")
    vertical_stiffness_factor: PosFloat = param(
        desc="Vertical wall (platen) stiffness-reduction factor: wall kn = factor x mean ball kn",
        unit="1", symbol="beta_y")
    friction: NonNegFloat = param(0.0, desc="Wall friction coefficient (frictionless walls by default)",
                                  unit="1", symbol="mu_w")
    platen_friction: Optional[NonNegFloat] = param(
        None, desc="Friction coefficient of the platens (top and bottom walls); unset: walls.friction, so "
                   "lateral walls and platens share one value. Rough platens restrain the specimen's ends, which "
                   "then barrels", unit="1", symbol="mu_p")


class ServoConfig(Section):
    """``[servo]``: the wall servo-mechanism that applies and holds the target stresses."""

    confining_stress: PosFloat = param(desc="Target confining (lateral) stress, compression positive",
                                       unit="Pa", symbol="sigma_x^t")
    vertical_stress: PosFloat = param(desc="Target vertical stress during seating, compression positive",
                                      unit="Pa", symbol="sigma_y^t")
    volume_gain: bounded(float, 0.0, 1.0, hi_closed=True) = param(
        0.05, desc="'stress' mode, loading.path = 'constant_volume': the membrane pressure changes each control "
                   "interval by this fraction of E_c times the relative width error (W - A0/H)/(A0/H)", unit="1",
        symbol="g_V")
    tolerance: UnitOpen = param(desc="Wall-servo tolerance: a wall is on target when "
                                     "|(sigma - sigma^t) / sigma^t| <= tolerance", unit="1", symbol="epsilon")
    gain: bounded(float, 0.0, 1.0, hi_closed=True) = param(
        0.5, desc="Servo gain: the fraction of a wall's stress error its speed would remove in one "
                  "control interval (10 cycles) against fixed particles, v = gain (sigma^t - sigma) A / "
                  "(k_w N_c dt 10) (PFC's G = alpha A / (k_n N_c dt) held for the interval)",
        unit="1", symbol="alpha_servo")
    max_velocity: PosFloat = param(1.0, desc="Cap on the servo wall speed", unit="m/s", symbol="v_max")
    velocity_feedforward: bounded(float, 0.0, 1.0, lo_closed=True, hi_closed=True) = param(
        1.0, desc="'velocity' mode: the fraction of the touched specimen surface's speed each boundary "
                  "ball moves with on top of its servo's error term (0: the error-only servo, which lags "
                  "a dilating specimen)", unit="1", symbol="f_ff")
    velocity_integral_intervals: bounded(int, 0, None, lo_closed=True) = param(
        100, desc="'velocity' mode, membrane-init and load: the columns' integral term adds each column's mean force "
                  "shortfall over this many control intervals to every ball's share (0: off)",
        unit="intervals", symbol="N_I")
    velocity_limits: bool = param(
        True, desc="'velocity' mode: refuse a load faster than the columns' servo can follow or than a "
                   "quasi-static test allows (config check, docs/velocity-mode.md, \"Fast loading\"); false "
                   "runs it anyway, as the measurements that placed those limits did (its confinement is "
                   "then not held)", unit="-")
    sustain_cycles: PosInt = param(200, desc="Cycles all servo walls must stay within tolerance, with the "
                                             "assembly in equilibrium, before seating ends", unit="cycles")
    equilibrium_ratio: UnitOpen = param(
        1e-3, desc="Equilibrium when mean unbalanced force / mean contact force is below this",
        unit="1")


class LoadingConfig(Section):
    """``[loading]``: the strain-controlled axial load phase."""

    platen_velocity: PosFloat = param(desc="Final platen velocity (each platen moves towards the other at it)",
                                      unit="m/s", symbol="v_p")
    acceleration_cycles: PosInt = param(desc="Total cycles of platen acceleration", unit="cycles",
                                        symbol="N_p")
    acceleration_stages: PosInt = param(desc="Accelerate the platens in this many equal stages, "
                                             "<= acceleration_cycles", unit="1", symbol="S_p")
    strain_limit: bounded(float, -1.0, 0.0, note="it must be negative: compression is negative "
                                                 "(PFC sign convention), e.g. -1.5e-2") = param(
        desc="Limiting vertical strain: the test ends when eps_y < limit (compression negative)",
        unit="1", symbol="(eps_y)_lim")
    history_interval: PosInt = param(100, desc="Cycles between time-series samples", unit="cycles",
                                     symbol="K")
    affine_damping: bool = param(
        True, desc="Measure local damping against the imposed vertical strain-rate field while loading "
                   "(false: PFC's plain local damping, which also resists the imposed motion)", unit="-")
    local_damping: bounded(float, 0.0, 1.0, lo_closed=True) = param(
        0.3, desc="PFC local damping coefficient while loading (the stages before use engine.local_damping). "
                  "Local damping resists every non-affine motion, a sliding shear band included, and so adds "
                  "to the confinement the specimen feels; 0.3 is closer to the quasi-static response than "
                  "PFC's 0.7 at the same loading rate (docs/config.md, [loading]; docs/speed-vs-error.md)",
        unit="1", symbol="alpha_load")
    timestep_factor: Optional[bounded(float, 0.0, 1.0, hi_closed=True)] = param(
        1.0, desc="Safety factor on the critical time step of Eq. (9) while loading (the stages before loading "
                  "use engine.timestep_factor). A quasi-static load needs the step only for stability, not for "
                  "collision accuracy: the default is the factor the time-step study chose by its stated rule "
                  "(docs/speed-vs-error.md, \"Per-stage time-step factor\"); ignored when engine.timestep fixes "
                  "the step",
        unit="1", symbol="f_dt,load")
    weak_zone_friction: bounded(float, 0.0, 1.0, lo_closed=True, hi_closed=True) = param(
        1.0, desc="An imperfection to start a shear band: the friction of the particles whose centres lie "
                  "within weak_zone_radius of the zone's centre is multiplied by this factor when loading "
                  "starts (1: no imperfection)", unit="1")
    weak_zone_x: bounded(float, 0.0, 1.0, lo_closed=True, hi_closed=True) = param(
        0.0, desc="Centre of the weak zone across the specimen, as a fraction of its width from the left "
                  "edge", unit="1")
    weak_zone_y: bounded(float, 0.0, 1.0, lo_closed=True, hi_closed=True) = param(
        0.25, desc="Centre of the weak zone up the specimen, as a fraction of the height between the "
                   "platens from the bottom one", unit="1")
    weak_zone_radius: PosFloat = param(
        5.0, desc="Radius of the weak zone in mean particle diameters", unit="d")
    snapshots: bounded(int, 0, lo_closed=True, note="0 records none") = param(
        20, desc="Particle snapshots recorded over the load for the report's local-field history, the "
                 "k-th when eps_y passes k/N of the strain limit", unit="1", symbol="N_snap")

    # loading paths beyond the paper's constant sigma_3 (stages/paths.py; docs/config.md, "Loading paths")
    path: Literal["constant_sigma3", "constant_p", "constant_volume"] = param(
        "constant_sigma3", desc="What the lateral boundary holds while the platens move: 'constant_sigma3' the "
                                "confining stress (the paper's test), 'constant_p' the mean stress (sigma_1 + sigma_3)/2 "
                                "(sigma_3 = 2 p0 - sigma_1 each control interval), 'constant_volume' the specimen's "
                                "area (the DEM analogue of an undrained test)", unit="-")
    unload_at: Annotated[tuple[float, ...], BeforeValidator(as_tuple)] = param(
        (), desc="Unload-reload loops: vertical strains (negative, in loading order) at which the platens reverse "
                 "until the deviator has fallen by unload_by of its value there, then load again", unit="1")
    unload_by: bounded(float, 0.0, 1.0, hi_closed=True) = param(
        0.5, desc="Each unload-reload loop unloads until the deviator q = sigma_1 - sigma_3 has fallen by this "
                  "fraction of its value at the reversal (1: to q = 0)", unit="1")
    cycles: bounded(int, 0, lo_closed=True, note="0 is no cyclic loading") = param(
        0, desc="Cyclic loading: this many cycles between the two levels of cycle_between, then monotonic "
                "loading to the strain limit (0: none)", unit="1", symbol="N_cyc")
    cycle_control: Literal["deviator", "strain"] = param(
        "deviator", desc="What cycle_between bounds: the deviator q (Pa) or the vertical strain eps_y", unit="-")
    cycle_between: Optional[Annotated[tuple[float, float], BeforeValidator(as_tuple)]] = param(
        None, desc="The two levels of the cycles, the smaller in magnitude first: deviator [q_low, q_high] "
                   "(Pa, 0 <= q_low < q_high) or strain [eps_low, eps_high] (strain_limit < eps_high < eps_low < 0)",
        unit="Pa or 1")

    @model_validator(mode="after")
    def _program_fits(self):
        problems = []
        if self.unload_at:
            s = self.unload_at
            if any(not (self.strain_limit < e < 0.0) for e in s):
                problems.append(f"loading.unload_at = {list(s)}: every strain must be in ({self.strain_limit:g}, 0), "
                                "between the start and loading.strain_limit (compression negative)")
            elif any(b >= a for a, b in zip(s, s[1:])):
                problems.append(f"loading.unload_at = {list(s)}: the strains must be in loading order, each more "
                                "negative than the one before")
        if self.cycles and self.cycle_between is None:
            problems.append(f"loading.cycles = {self.cycles}: needs loading.cycle_between, the two levels "
                            "of the cycles")
        if self.cycles and self.unload_at:
            problems.append("loading.cycles and loading.unload_at: one axial program at a time (cycles, or "
                            "unload-reload loops)")
        if self.cycles and self.cycle_between is not None:
            lo, hi = self.cycle_between
            if self.cycle_control == "deviator" and not 0.0 <= lo < hi:
                problems.append(f"loading.cycle_between = {[lo, hi]}: with cycle_control = 'deviator' it is "
                                "[q_low, q_high] in Pa with 0 <= q_low < q_high")
            if self.cycle_control == "strain" and not self.strain_limit < hi < lo < 0.0:
                problems.append(f"loading.cycle_between = {[lo, hi]}: with cycle_control = 'strain' it is "
                                f"[eps_low, eps_high] with {self.strain_limit:g} (loading.strain_limit) < eps_high "
                                "< eps_low < 0 (compression negative, the smaller magnitude first)")
        if problems:
            raise ValueError(" | ".join(problems))
        return self

    @model_validator(mode="after")
    def _stages_fit(self):
        if self.acceleration_stages > self.acceleration_cycles:
            raise ValueError(
                f"loading.acceleration_stages = {self.acceleration_stages}: must be <= "
                f"loading.acceleration_cycles = {self.acceleration_cycles} (S_p stages over N_p cycles)")
        return self


class BoundaryConfig(Section):
    """``[boundary]``: how the lateral confinement is applied during loading."""

    mode: Literal["rigid", "velocity", "stress"] = param(
        "stress", desc="Lateral boundary during loading: 'rigid' servo walls, 'velocity'-controlled "
                       "boundary-ball columns, or 'stress'-controlled boundary particles (membranes)",
        unit="-")
    boundary_radius: PosFloat = param(2.5e-4, desc="Radius of the boundary balls of the 'velocity' mode's "
                                                   "columns (Table 2: 2.5e-4)",
                                      unit="m", symbol="R_b")
    ball_stiffness_factor: bounded(float, 0.0, 1.0, hi_closed=True) = param(
        1.0, desc="'velocity' mode: the boundary balls' kn and ks as a fraction of the particles' (1: the "
                  "particles' material, as the paper's columns). Softer balls shorten the force change of one "
                  "control interval, the servo lag Lambda the config check bounds, and lengthen the time step",
        unit="1", symbol="beta_b")
    probe_radius_factor: PosFloat = param(
        1.0, desc="Radius of the membrane's probe disk as a fraction of the mean particle radius: gaps "
                  "narrower than twice it are bridged by the membrane ('stress' mode)", unit="1", symbol="r_p")
    slice_factor: bounded(float, 0.0, 1.0, hi_closed=True) = param(
        0.0625, desc="Height of the membrane's slices as a fraction of the smallest radius: a particle's "
                     "tributary height is the slices it wins, so its force changes in steps of sigma t dy "
                     "as the boundary moves ('stress' mode)", unit="1", symbol="dy/r_min")
    redetect_fraction: NonNegFloat = param(
        0.25, desc="The membranes are detected again only after some particle or a platen has moved "
                   "more than this fraction of a slice height since the last detection (0: at every "
                   "control interval); in between the particles keep their membrane forces ('stress' mode)",
        unit="1")
    homogenize_iterations: PosInt = param(
        100, desc="Control intervals (10 cycles each) over which homogenize moves the boundary forces from "
                  "the wall-force shares to the relative-height shares ('stress' mode)", unit="1")
    settle_cycles: PosInt = param(
        50_000, desc="Most cycles homogenize may take to reach equilibrium under the membrane pressure "
                     "once the boundary particles are released ('stress' mode); most cycles membrane-init "
                     "lets the boundary-ball columns settle at the confining stress ('velocity' mode)",
        unit="cycles")


class EngineConfig(Section):
    """``[engine]``: integration settings of the DEM engine."""

    local_damping: bounded(float, 0.0, 1.0, lo_closed=True) = param(
        0.7, desc="PFC local damping coefficient", unit="1", symbol="alpha")
    viscous_damping: bounded(float, 0.0, 1.0, lo_closed=True, hi_closed=True) = param(
        0.0, desc="Contact dashpots as a fraction of critical damping", unit="1", symbol="beta_v")
    timestep_factor: bounded(float, 0.0, 1.0, hi_closed=True) = param(
        0.3, desc="Safety factor on the critical time step of Eq. (9)", unit="1", symbol="f_dt")
    timestep: Optional[PosFloat] = param(None, desc="Fixed time step; overrides timestep_factor when set",
                                         unit="s", symbol="dt")
    skin_factor: PosFloat = param(0.2, desc="Verlet skin as a fraction of the mean radius", unit="1")
    gravity: Annotated[tuple[float, float], BeforeValidator(as_tuple)] = param(
        (0.0, 0.0), desc="Gravitational acceleration (x, y)", unit="m/s^2", symbol="g_i")
    onset_correction: bool = param(
        True, desc="Correct the normal force of a contact that opens or closes within a step (the exact "
                   "window mean of max(U, 0)); false: plain central differences, Fn = Kn max(U, 0), as in "
                   "PFC and LAMMPS", unit="-")
    lever_arm: Literal["contact_point", "radius"] = param(
        "contact_point", desc="Where the shear force acts: the contact point of Eq. 3 (r - U/2, PFC) or the "
                              "radius r (LAMMPS)", unit="-")


#: ``generate.from`` is a Python keyword, so the field is declared by name (read it with
#: ``getattr(cfg.generate, "from")``)
_ImportedPacking = create_model("_ImportedPacking", __base__=Section, **{"from": (Optional[str], param(
    None, desc="A packing to import instead of the random placement: a CSV file with columns x, y, r (m; "
               "'radius' for r, as biax export writes) and the optional material columns density and friction, "
               "relative to the config file (stored absolute); docs/config.md, [generate]", unit="-"))})


class GenerateConfig(_ImportedPacking):
    """``[generate]``: the radius-expansion generation of the assembly (Eq. 14, Fig. 1), or the
    import of a packing (``from``)."""

    from_sha256: Optional[Annotated[str, AfterValidator(files.check_sha256)]] = param(
        None, desc="SHA-256 of the generate.from file's content, filled in when the config is read (a run "
                   "refuses the file once its content differs); set it to pin the file", unit="-")

    seed: bounded(int, 0, lo_closed=True) = param(1, desc="Random seed of the particle placement", unit="-")
    # at least 0.1: placed at f of their size and expanded by ~1/f, disks overlap by up to ~2 (1 - f)
    # of a radius, nearly on top of each other for small f; below ~1e-8 Eq. 14's measured
    # porosity rounds to 1 and the expansion factor is a division by zero
    initial_size_factor: bounded(float, 0.1, 1.0, lo_closed=True, hi_closed=True,
                                 note="smaller sizes pile the expanded disks on top of each other") = param(
        0.5, desc="Radii are generated at this fraction of their final size (Fig. 1: half)", unit="1")
    seating_stress: Optional[PosFloat] = param(
        None, desc="Isotropic stress installed at the end of generation, before friction is assigned; "
                   "unset: the mean of servo.confining_stress and servo.vertical_stress", unit="Pa",
        symbol="sigma_0")
    max_expansions: PosInt = param(50, desc="Most radius multiplications (Eq. 14's, then those installing the "
                                            "isotropic seating stress) before giving up", unit="1")
    equilibrium_ratio: UnitOpen = param(
        1e-3, desc="Equilibrium when mean unbalanced force / mean contact force is below this", unit="1")
    max_cycles: PosInt = param(200_000, desc="Safety cap on the cycles of one equilibration", unit="cycles")
    timestep_factor: Optional[bounded(float, 0.0, 1.0, hi_closed=True)] = param(
        None, desc="Safety factor on the critical time step of Eq. (9) while generating; unset: "
                   "engine.timestep_factor. Generation only has to reach a jammed state at rest, so a larger "
                   "factor reaches it in fewer steps, along another trajectory (another specimen); the stages "
                   "after it use engine.timestep_factor. Ignored when engine.timestep fixes the step",
        unit="1", symbol="f_dt,gen")
    spatial_order: bool = param(
        True, desc="Number the placed disks along the neighbour grid's cells, so that touching disks are "
                    "close in memory (the same physics, other rounding: a faster step on large specimens)",
        unit="-")


def _nonempty(v: str) -> str:
    if not v.strip():
        raise ValueError("must not be empty")
    return v


class Config(BaseModel):
    """A whole biax run."""

    model_config = MODEL_CONFIG

    name: Annotated[str, AfterValidator(_nonempty)] = param(
        "biax", desc="Name of the run (used for output file names)", unit="-")
    stages: Annotated[tuple[StageName, ...], BeforeValidator(as_tuple), AfterValidator(check_stages)] = param(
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
        return stages_of_the_mode(data)

    @model_validator(mode="before")
    @classmethod
    def _read_files(cls, data, info: ValidationInfo):
        """The files a config names, resolved against the config file's directory (the context's
        ``base_dir``; the working directory without one): ``generate.from`` (its path made absolute,
        its SHA-256 filled in) and ``particles.size_distribution.file`` (read into ``points``)."""
        return files.read_files(data, info.context)

    @model_validator(mode="after")
    def _packing_fits(self, info: ValidationInfo):
        """A packing read by this validation (a new ``generate.from``) must fit the box, without
        deep overlaps (:func:`biaxcli.config.files.packing_problems`); one read at the generate
        stage checks it again."""
        path = getattr(self.generate, "from")
        if path is None or path not in (info.context or {}).get("read", ()):
            return self
        try:
            files.read_packing(path, self.generate.from_sha256, self.specimen.width, self.specimen.height)
        except files.PackingError as exc:
            raise ValueError(" | ".join(f"generate.from: {p}" for p in exc.problems)) from None
        return self

    @model_validator(mode="after")
    def _fits_particles(self):
        """Refuse a box too small for its largest particles, and too few or too many particles."""
        return _refuse(specimen_problems(self), self)

    @model_validator(mode="after")
    def _path_fits_mode(self):
        """The loading paths run in the ``stress`` and ``rigid`` modes only."""
        lo = self.loading
        if self.boundary.mode == "velocity":
            used = [f"loading.path = {lo.path!r}"] if lo.path != "constant_sigma3" else []
            used += ["loading.unload_at"] if lo.unload_at else []
            used += ["loading.cycles"] if lo.cycles else []
            if used:
                raise ValueError(f"{', '.join(used)}: boundary.mode = 'velocity' loads at constant sigma_3 "
                                 "only (its columns' servo holds the confining stress); use 'stress' or 'rigid'")
        return self

    @model_validator(mode="after")
    def _stiff_enough(self):
        """Refuse stiffnesses that cannot carry the target stresses with small overlaps, and a
        gravity whose weight the platen servo cannot hold within its tolerance."""
        return _refuse(stiffness_problems(self), self)

    @model_validator(mode="after")
    def _servo_follows(self, info: ValidationInfo):
        """Refuse a ``velocity`` mode load faster than its columns' servo can follow (a new run's
        check: not applied to a stored run's config, see NEW_RUN_CHECKS)."""
        if (info.context or {}).get("stored"):
            return self
        return _refuse(velocity_problems(self), self)


#: the checks that refuse what a new run may ask for but leave a stored run readable: a run made
#: before one of them existed must still report and resume (config_from_dict(stored=True))
NEW_RUN_CHECKS = ("velocity_problems",)

#: keys whose default changed, with the value that gives the behaviour of the versions before the
#: change.  A stored config (the run file's: every key written except those unset) that lacks one
#: was written before the change, so it is read with this value, not the new default: a run made
#: in placement order stays so, and resuming a load made at engine.timestep_factor does not switch
#: its step mid-run (config_from_dict(stored=True)).
STORED_DEFAULTS = {
    ("generate", "spatial_order"): False,      # default true since the band ensemble judged it
    ("loading", "timestep_factor"): None,      # default 1 since the time-step study; before: unset
}


def _refuse(problems: list[str], cfg):
    """A model validator's end: ``cfg``, or one ValueError whose text joins the problems with
    `` | `` (split again into one message each by :func:`~biaxcli.config.messages.problems`)."""
    if problems:
        raise ValueError(" | ".join(problems))
    return cfg


SECTIONS: tuple[str, ...] = ("specimen", "particles", "walls", "servo", "loading", "boundary", "engine",
                             "generate")
