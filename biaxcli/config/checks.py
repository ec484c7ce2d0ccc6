"""Plausibility checks of a config, beyond each value's own range: a box that holds its
particles, a particle count biax can index, stiffnesses that carry the target stresses with small
overlaps, a gravity the servo can hold, a ``velocity`` mode load its columns can hold.  The
schema's model validators call these; the limits are shared with the blow-up check
(:mod:`biaxcli.guard`), so that the config refuses up front what would only blow up later."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from . import contact_law
from ..stages.registry import CONTROL_INTERVAL
from .derived import (ball_contact_kn, ball_kn, boundary_ball_timestep, contact_kn, contact_modulus, fishtank_count,
                      load_timestep_factor, platen_impedance_ratio, r_max, reference_stress, velocity_servo_lag,
                      wall_kn)
from .messages import show

if TYPE_CHECKING:  # hints only: the schema imports this module
    from .schema import Config

__all__ = ["MIN_RMAX_ACROSS", "MAX_OVERLAP_FRACTION", "FORCE_CHAIN_FACTOR", "OUTSIDE_FRACTION", "MAX_PARTICLES",
           "MIN_PARTICLES", "MAX_VELOCITY_LAG", "MAX_VELOCITY_IMPEDANCE", "specimen_problems", "stiffness_problems", "velocity_problems"]

#: Specimen must be at least this many largest radii wide (and high): 4 largest particles across.
MIN_RMAX_ACROSS = 8.0

#: A ball-ball overlap beyond this fraction of the smaller radius is a blow-up (guard); the
#: config refuses contact moduli whose mean contact overlap at the largest target stress exceeds
#: 1/FORCE_CHAIN_FACTOR of it: the strong force chains of a 2-D granular packing carry up to about
#: 5-6 times the mean normal force (Radjai et al. 1996, Phys. Rev. Lett. 77, 274: the force
#: distribution's exponential tail).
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

#: ``velocity`` mode: the largest servo lag Lambda (config.velocity_servo_lag, in shares of a
#: ball's load per control interval at the platen speed) whose load the columns hold, and the
#: largest platen impedance ratio Z = rho c v_p / sigma_3 (config.platen_impedance_ratio) of a
#: load whose confinement inside the specimen a boundary holds (the membranes of ``stress`` mode
#: included); each placed between the held and the missed runs of docs/velocity-mode.md ("Fast
#: loading")
MAX_VELOCITY_LAG = 4.0
MAX_VELOCITY_IMPEDANCE = 4.5


def _over(a: float, b: float) -> float:
    """a / b, inf where b underflowed to 0 (tiny stiffnesses must be refused, not divide by 0)."""
    return a / b if b > 0.0 else math.inf


def stiffness_problems(cfg: Config) -> list[str]:
    """Stiffnesses that cannot carry the target stresses with small overlaps, and a gravity whose
    weight the servo cannot hold (one message per problem; ``Config._stiff_enough``).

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
    key, sigma = reference_stress(cfg)
    allowed = MAX_OVERLAP_FRACTION / FORCE_CHAIN_FACTOR
    if pa.contact_model == "hertz_mindlin":
        out += _hertz_problems(cfg, key, sigma, allowed)
    elif not (rel := _over(2.0 * sigma * sp.thickness, contact_kn(cfg))) <= allowed:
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
            out.append(f"engine.gravity = {show(list(cfg.engine.gravity))}: the specimen's weight, "
                       f"rho (1 - n) |g| {size_key.split('.')[1]} = {weight:.4g} Pa, exceeds servo.tolerance x "
                       f"{stress_key} = {sv.tolerance * stress:.4g} Pa, so the servo cannot hold the opposite walls "
                       f"at one target stress; lower the gravity or raise the stress")
    return out


def _hertz_problems(cfg: Config, key: str, sigma: float, allowed: float) -> list[str]:
    """The ball-contact check of :func:`stiffness_problems` for ``hertz_mindlin`` contacts, as the
    linear one: two disks of the mean radius r carrying the mean force 2 r sigma t of the largest
    target stress overlap U (config.contact_law.line_overlap); U / r must stay below
    MAX_OVERLAP_FRACTION / FORCE_CHAIN_FACTOR."""
    pa = cfg.particles
    r = 0.5 * (pa.r_min + r_max(cfg))
    kappa = contact_law.line_compliance(pa.shear_modulus, pa.poisson_ratio)
    force = 2.0 * r * sigma  # per unit length, N/m
    # the law ends where ln(B / P) = 2 (config.contact_law): a force beyond it is too soft anyway
    end = 2.0 * math.pi * 2.0 * r / kappa * math.exp(-2.0)
    rel = contact_law.line_overlap(force, 2.0 * r, kappa) / r if force < end else math.inf
    if rel <= allowed:
        return []
    return [f"particles.shear_modulus = {pa.shear_modulus!r}: too soft for {key} = {sigma!r} Pa with "
            f"particles.poisson_ratio = {pa.poisson_ratio!r}: two disks of the mean radius carrying the mean "
            f"contact force 2 r sigma t would overlap {rel:.3g} of a radius (the plane-strain Hertz law, "
            f"docs/engine.md), and the strong force chains about {FORCE_CHAIN_FACTOR:g} times that; need at most "
            f"{allowed:g}: raise particles.shear_modulus"]


def specimen_problems(cfg: Config) -> list[str]:
    """A box too small for its largest particles (one message per side), or else a particle count
    out of [MIN_PARTICLES, MAX_PARTICLES] (``Config._fits_particles``)."""
    rmax = r_max(cfg)
    need = MIN_RMAX_ACROSS * rmax
    problems = []
    for key in ("width", "height"):
        size = getattr(cfg.specimen, key)
        if size < need:
            problems.append(
                f"specimen.{key} = {size!r}: too small for the particles (particles.r_min = "
                f"{cfg.particles.r_min!r}, particles.r_ratio = {cfg.particles.r_ratio!r}, so "
                f"R_max = {rmax:g} m); need specimen.{key} >= 8 R_max = {need:g} m "
                f"(at least 4 of the largest particles across)")
    if problems:
        return problems
    count = fishtank_count(cfg)
    if count < MIN_PARTICLES:
        return [
            f"particles.porosity = {cfg.particles.porosity!r}, specimen.height = {cfg.specimen.height!r}, "
            f"specimen.width = {cfg.specimen.width!r} with particles.r_min = {cfg.particles.r_min!r}: "
            f"{count:.0f} disks; a biaxial specimen needs at least {MIN_PARTICLES} (4 across, 4 high); "
            f"use a larger specimen, smaller particles or a lower porosity"]
    if not count <= MAX_PARTICLES:
        return [
            f"specimen.height = {cfg.specimen.height!r}, specimen.width = {cfg.specimen.width!r} with "
            f"particles.r_min = {cfg.particles.r_min!r}: about {count:.3g} disks, more than biax can index "
            f"({MAX_PARTICLES}); use a smaller specimen or larger particles"]
    return []


def velocity_problems(cfg: Config) -> list[str]:
    """A ``velocity`` mode load its columns cannot hold (``Config._servo_follows``; the runs that
    place both limits are in docs/velocity-mode.md, "Fast loading"):

    * **faster than the servo can follow**: in one control interval a boundary ball moving at the
      platen speed v_p against a fixed surface changes its force by Lambda shares of its load
      (:func:`~.derived.velocity_servo_lag`, Lambda = K^n v_p dt N / (sigma_3 h t)).  The
      feed-forward cancels the surface's mean speed but not what changes within an interval; once
      that is of the order of a share, balls lose contact and come back with force spikes, the
      columns' integral term runs into its limit and the columns over-confine.  Lambda grows with
      v_p, the load's time step and the balls' stiffness, and falls with sigma_3;
    * **not quasi-static**: above the platen impedance ratio :data:`MAX_VELOCITY_IMPEDANCE`
      (:func:`~.derived.platen_impedance_ratio`, Z = rho c v_p / sigma_3) the confining stress
      inside the specimen misses the target by more than the 3 % bound with the membranes of
      ``stress`` mode too, so no boundary holds it.  (The inertial number does not separate the
      runs: Table 2 at 10 v_p and its 16 mm x 32 mm box at 5 v_p share I_0 = 1.6e-3; the first
      misses, the second holds.)

    ``servo.velocity_limits = false`` accepts such a load (to reproduce the measurements)."""
    if cfg.boundary.mode != "velocity" or not cfg.servo.velocity_limits:
        return []
    lo, out = cfg.loading, []
    lag = velocity_servo_lag(cfg)
    if not lag <= MAX_VELOCITY_LAG:
        scale = MAX_VELOCITY_LAG / lag
        step = ("engine.timestep = " + repr(cfg.engine.timestep) if cfg.engine.timestep is not None else
                "loading.timestep_factor = " + repr(load_timestep_factor(cfg)))
        out.append(f"loading.platen_velocity = {lo.platen_velocity!r}: too fast for the columns' servo of "
                   f"boundary.mode = 'velocity': in one control interval a boundary ball at that speed would change "
                   f"its force by {lag:.3g} shares of its load (Lambda = K^n v_p dt N / (sigma_3 h t), with K^n = "
                   f"{ball_contact_kn(cfg):.3g} N/m, the balls' time step dt = {boundary_ball_timestep(cfg):.3g} s at "
                   f"{step}, N = {CONTROL_INTERVAL} cycles, servo.confining_stress = {cfg.servo.confining_stress!r} Pa); the servo "
                   f"holds the confinement up to {MAX_VELOCITY_LAG:g}: need loading.platen_velocity <= "
                   f"{lo.platen_velocity * scale:.3g} m/s, or a time step {scale:.3g} times this one "
                   f"(loading.timestep_factor), or softer balls (boundary.ball_stiffness_factor = "
                   f"{cfg.boundary.ball_stiffness_factor!r}), or boundary.mode = 'stress'")
    z = platen_impedance_ratio(cfg)
    if not z <= MAX_VELOCITY_IMPEDANCE:
        out.append(f"loading.platen_velocity = {lo.platen_velocity!r}: too fast for a quasi-static load in "
                   f"boundary.mode = 'velocity': the platens' impedance stress over the confining stress, "
                   f"Z = rho c v_p / sigma_3 = {z:.3g} (c = sqrt(E_c / rho) with particles.density = "
                   f"{cfg.particles.density!r}, E_c = {contact_modulus(cfg):.3g} Pa, servo.confining_stress = "
                   f"{cfg.servo.confining_stress!r} Pa), exceeds {MAX_VELOCITY_IMPEDANCE:g}, above which the confining "
                   f"stress inside the specimen misses its target by more than 3 % whatever holds the boundary (the "
                   f"membranes of boundary.mode = 'stress' too); need loading.platen_velocity <= "
                   f"{lo.platen_velocity * MAX_VELOCITY_IMPEDANCE / z:.3g} m/s")
    return out
