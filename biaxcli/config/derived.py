"""Physics derived from a validated config: the stiffnesses of balls, contacts and walls
(Table 1, Eq. 12), the radii's moments, the particle counts and the engine's options.  The one
home of these quantities: the stages, the checks and the report all read them here."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from ..stages.registry import CONTROL_INTERVAL
from . import contact_law
from .grading import grading_of

if TYPE_CHECKING:  # hints only: Config (the schema imports the checks, which import this) and numpy
    import numpy as np

    from .schema import Config

__all__ = ["ball_kn", "ball_ks", "contact_kn", "reference_stress", "hertz_reference_kn", "wall_kn", "wall_ks", "ball_stiffness", "wall_stiffness",
           "r_max", "mean_r2", "estimated_particle_count", "fishtank_particle_count", "fishtank_count",
           "engine_options", "column_count", "load_timestep_factor", "boundary_ball_stiffness", "boundary_ball_timestep",
           "ball_contact_kn", "velocity_servo_lag", "mean_diameter", "inertial_number", "nominal_inertial_number",
           "platen_impedance_ratio"]


def ball_kn(cfg: Config) -> float:
    """Normal stiffness kn of every ball, N/m: PFC-2D's mapping of the contact modulus for disks of
    thickness t, ``kn = 2 t E_c``.  Two equal disks in series (Eq. 12) then give the contact
    stiffness ``K^n = kn kn / (kn + kn) = E_c t`` (see :func:`contact_kn`).  In 2-D it does not
    depend on the radius, so it is also the mean ball kn.  With ``hertz_mindlin`` contacts,
    ``2 K_ref`` (:func:`hertz_reference_kn`), so that two balls in series give K_ref: the walls
    (Table 1's factors), the servo gains and the time step (Eq. 9) read it."""
    if cfg.particles.contact_model == "hertz_mindlin":
        return 2.0 * hertz_reference_kn(cfg)
    return 2.0 * cfg.particles.contact_modulus * cfg.specimen.thickness


def ball_ks(cfg: Config) -> float:
    """Shear stiffness ks of every ball, N/m: ``ball_kn / (kn/ks)`` (Table 1's stiffness ratio);
    with ``hertz_mindlin`` contacts Mindlin's ratio 2 (1 - nu) / (2 - nu) times ``ball_kn``."""
    if cfg.particles.contact_model == "hertz_mindlin":
        return contact_law.mindlin_ratio(cfg.particles.poisson_ratio) * ball_kn(cfg)
    return ball_kn(cfg) / cfg.particles.stiffness_ratio


def reference_stress(cfg: Config) -> tuple[str, float]:
    """(key, value Pa) of the largest target stress of the run: the servo's two and
    ``generate.seating_stress`` when set.  The stiffness checks and the Hertz reference
    stiffness are taken at it."""
    stresses = {"servo.confining_stress": cfg.servo.confining_stress,
                "servo.vertical_stress": cfg.servo.vertical_stress}
    if cfg.generate.seating_stress is not None:
        stresses["generate.seating_stress"] = cfg.generate.seating_stress
    return max(stresses.items(), key=lambda kv: kv[1])


def hertz_reference_kn(cfg: Config) -> float:
    """K_ref, N/m: the tangent stiffness dF/dU of the ``hertz_mindlin`` law (config.contact_law)
    for two disks of the mean radius r = (R_min + R_max) / 2 carrying the mean contact force of
    the largest target stress, F = 2 r sigma t (:func:`reference_stress`).  The law stiffens only
    as ln F: a strong chain at 5 times the mean force is about 15-20 % stiffer."""
    pa = cfg.particles
    r = 0.5 * (pa.r_min + r_max(cfg))
    kappa = contact_law.line_compliance(pa.shear_modulus, pa.poisson_ratio)
    return contact_law.line_tangent(2.0 * r * reference_stress(cfg)[1], 2.0 * r, kappa, cfg.specimen.thickness)


def contact_modulus(cfg: Config) -> float:
    """The contact modulus E_c, Pa, of the linear law; with ``hertz_mindlin`` contacts the
    modulus of the same stiffness, K_ref / t (:func:`hertz_reference_kn`): what a gain given per
    unit of E_c multiplies under either law."""
    if cfg.particles.contact_model == "hertz_mindlin":
        return hertz_reference_kn(cfg) / cfg.specimen.thickness
    return cfg.particles.contact_modulus


def contact_kn(cfg: Config) -> float:
    """Ball-ball contact normal stiffness K^n of Eq. (12), N/m: ``E_c t`` for two equal balls
    (``hertz_mindlin``: the reference stiffness K_ref, :func:`hertz_reference_kn`)."""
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
    return int(fishtank_count(cfg))


def fishtank_count(cfg) -> float:
    """The fishtank count of :func:`fishtank_particle_count` as a float: inf where it overflows
    (validation refuses those).  With a ``particles.size_distribution`` other than uniform, the
    count whose expected area fills the box: ``H w (1 - n) / (pi E_N[d^2] / 4)``, E_N[d^2] =
    1 / E_M[d^-2] of the mass grading (:mod:`.grading`)."""
    s = cfg.specimen
    if cfg.particles.size_distribution.kind == "uniform":
        rbar = 0.5 * (cfg.particles.r_min + cfg.particles.r_min * cfg.particles.r_ratio)
        denom = math.pi * rbar * rbar
    else:
        denom = math.pi / (4.0 * grading_of(cfg.particles).mean_inverse_square())
    area = s.height * s.width * (1.0 - cfg.particles.porosity)
    return math.floor(area / denom) if denom > 0.0 and math.isfinite(area / denom) else math.inf


def column_count(height: float, radius: float, strain_limit: float) -> int:
    """Boundary balls per column of the ``velocity`` mode (stages/columns.py): neighbours
    2 R_b apart when the height reaches H (1 + eps_lim)."""
    return max(2, int(math.floor(height * (1.0 + min(strain_limit, 0.0)) / (2.0 * radius))))


def load_timestep_factor(cfg: Config) -> float:
    """The load stage's safety factor on the critical step of Eq. 9: ``loading.timestep_factor``,
    or ``engine.timestep_factor`` where it is unset."""
    f = cfg.loading.timestep_factor
    return cfg.engine.timestep_factor if f is None else f


def boundary_ball_stiffness(cfg: Config) -> tuple[float, float]:
    """(kn, ks) of a ``velocity`` mode boundary ball, N/m: the particles' (:func:`ball_stiffness`)
    times ``boundary.ball_stiffness_factor`` beta_b."""
    beta = cfg.boundary.ball_stiffness_factor
    kn, ks = ball_stiffness(cfg)
    return beta * kn, beta * ks


#: candidates of one boundary ball in Eq. 9: its two column neighbours and two specimen particles
#: (the engine's step at the end of membrane-init, bit for bit, on configs/table2.toml and quick.toml
#: and on Table 2's grains in a 16 mm x 32 mm box; tests/test_velocity_mode.py)
BALL_CANDIDATES = 4


def boundary_ball_timestep(cfg: Config) -> float:
    """The load stage's time step (Eq. 9) as a ``velocity`` mode boundary ball sets it, s:
    f min(sqrt(m_b / k_t), sqrt(I_b / k_r)) with m_b = rho pi R_b^2 t, I_b = m_b R_b^2 / 2 and
    :data:`BALL_CANDIDATES` ball contacts in k_t = sum (K^n + K^s), k_r = sum K^s R_b^2; f is
    ``loading.timestep_factor`` (unset: ``engine.timestep_factor``); ``engine.timestep`` when
    set.  The run's step is the smallest over all disks, so at most this."""
    if cfg.engine.timestep is not None:
        return cfg.engine.timestep
    factor = load_timestep_factor(cfg)
    rb = cfg.boundary.boundary_radius
    mass = cfg.particles.density * math.pi * rb * rb * cfg.specimen.thickness
    # half the candidates are balls (kn, ks scaled by beta_b), half specimen particles; Eq. 12 in series
    (kn_ball, ks_ball), (kn_part, ks_part) = boundary_ball_stiffness(cfg), ball_stiffness(cfg)
    half = BALL_CANDIDATES // 2
    kn = half * (_series(kn_ball, kn_ball) + _series(kn_ball, kn_part))
    ks = half * (_series(ks_ball, ks_ball) + _series(ks_ball, ks_part))
    return factor * min(math.sqrt(mass / (kn + ks)), math.sqrt(0.5 * mass / ks))


def _series(a: float, b: float) -> float:
    """Two springs in series (Eq. 12), N/m."""
    return a * b / (a + b)


def ball_contact_kn(cfg: Config) -> float:
    """K^n of a ``velocity`` mode boundary ball's contact with a specimen particle (Eq. 12), N/m:
    the ball's beta_b kn (``boundary.ball_stiffness_factor``) in series with the particle's."""
    return _series(boundary_ball_stiffness(cfg)[0], ball_kn(cfg))


def velocity_servo_lag(cfg: Config) -> float:
    """Lambda, 1: how far one control interval of a ``velocity`` mode boundary ball moving at the
    platen speed against a fixed surface changes its force, in shares of the column's load:
    Lambda = K^n v_p dt_b N / (sigma_3 h t), with K^n the stiffness of a ball's contact with the
    specimen (:func:`ball_contact_kn`), dt_b :func:`boundary_ball_timestep`, N = CONTROL_INTERVAL cycles and
    h = H / n the tributary height of one of n = :func:`column_count` balls.  The error-only
    servo lags a surface moving at v by v K^n N dt / gain (stages/columns.py), Lambda / gain
    shares at v = v_p; with the feed-forward, Lambda sizes what its one-interval-old speeds
    leave (docs/velocity-mode.md)."""
    sp = cfg.specimen
    rb = cfg.boundary.boundary_radius
    h = sp.height / column_count(sp.height, rb, cfg.loading.strain_limit)
    share = cfg.servo.confining_stress * h * sp.thickness
    return ball_contact_kn(cfg) * cfg.loading.platen_velocity * boundary_ball_timestep(cfg) * CONTROL_INTERVAL / share


def mean_diameter(cfg: Config) -> float:
    """The disks' mean diameter, m: R_min + R_max for radii uniform in [R_min, R_max]; with a
    ``particles.size_distribution``, the count-weighted root mean square 1 / sqrt(E_M[d^-2]) of
    the mass grading (:mod:`.grading`, as :func:`fishtank_count`)."""
    pa = cfg.particles
    if pa.size_distribution.kind == "uniform":
        return pa.r_min + r_max(cfg)
    return 1.0 / math.sqrt(grading_of(pa).mean_inverse_square())


def inertial_number(strain_rate: float, mean_diameter: float, density: float, pressure: float) -> float:
    """I = |d eps / dt| d sqrt(rho / p), 1 (GDR MiDi 2004); quasi-static below ~1e-3."""
    if pressure <= 0.0:
        return math.inf
    return abs(strain_rate) * mean_diameter * math.sqrt(density / pressure)


def nominal_inertial_number(cfg: Config) -> float:
    """I_0 = (2 v_p / H) d sqrt(rho / sigma_3), 1: the inertial number (GDR MiDi 2004, as the load
    series' ``inertial_number``) of the load at its nominal strain rate (both platens at v_p), the
    :func:`mean_diameter` d and the confining stress; the series takes the platen stress, which
    grows above sigma_3 while loading, so I_0 is the larger."""
    rate = 2.0 * cfg.loading.platen_velocity / cfg.specimen.height
    return inertial_number(rate, mean_diameter(cfg), cfg.particles.density, cfg.servo.confining_stress)


def platen_impedance_ratio(cfg: Config) -> float:
    """Z = rho c v_p / sigma_3, 1, with c = sqrt(E_c / rho) (:func:`contact_modulus`): the stress
    of a plane wave that a platen moving at v_p sends into the grains' material, in units of the
    confining stress (the impedance rho c of one-dimensional wave theory).  How far a load is from
    quasi-static at the specimen's boundary, whatever its size; the servo lag of the ``velocity``
    mode's balls is about sqrt(pi / 8) f_dt N Z / 2 = 0.31 f_dt N Z for equal kn and ks (h = 2 R_b,
    :func:`velocity_servo_lag`)."""
    return cfg.loading.platen_velocity * math.sqrt(cfg.particles.density * contact_modulus(cfg)) / cfg.servo.confining_stress


def ball_stiffness(cfg: Config) -> tuple[float, float]:
    """(kn, ks) of every ball, N/m: :func:`ball_kn`, :func:`ball_ks`."""
    return ball_kn(cfg), ball_ks(cfg)


def wall_stiffness(cfg: Config) -> tuple[float, float, float, float]:
    """(kn lateral, kn vertical, ks lateral, ks vertical) of the walls, N/m: :func:`wall_kn` and
    :func:`wall_ks` of the lateral walls (beta_x) and the platens (beta_y)."""
    return wall_kn(cfg, "x"), wall_kn(cfg, "y"), wall_ks(cfg, "x"), wall_ks(cfg, "y")


def engine_options(cfg: Config, radius: np.ndarray) -> dict:
    """Keyword arguments of :class:`biaxcli.engine.Simulation` from ``[engine]`` and ``[specimen]``;
    ``radius`` (n,), m: the disks, whose mean radius scales the Verlet skin."""
    import numpy as np  # here, not at the top: `biax validate` and `config show` need no numpy

    e = cfg.engine
    return {"local_damping": e.local_damping, "viscous_damping": e.viscous_damping,
            "gravity": tuple(e.gravity), "timestep_factor": e.timestep_factor, "timestep": e.timestep,
            "skin": e.skin_factor * float(np.mean(radius)), "thickness": cfg.specimen.thickness,
            # rolling resistance starts off: generate assigns it with friction (assign_friction)
            "rolling_friction": 0.0, "rolling_stiffness": cfg.particles.rolling_stiffness,
            "onset_correction": e.onset_correction, "lever_arm": e.lever_arm,
            **hertz_options(cfg)}


def hertz_options(cfg: Config) -> dict:
    """The contact-model keywords of :class:`biaxcli.engine.Simulation`: none for the linear law
    (its defaults), else ``contact_model``, ``shear_modulus``, ``poisson_ratio``."""
    pa = cfg.particles
    if pa.contact_model == "linear":
        return {}
    return {"contact_model": pa.contact_model, "shear_modulus": pa.shear_modulus, "poisson_ratio": pa.poisson_ratio}
