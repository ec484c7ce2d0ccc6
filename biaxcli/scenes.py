"""Small scenes with known answers, shared by the engine's tests (tests/test_engine.py) and the
speed-error study (:mod:`biaxcli.study`).

Every scene is built from disks of nominal radius :data:`R` (m), density :data:`RHO` (kg/m^3)
and unit thickness, so a disk's mass is :data:`MASS` (kg).  SI units throughout.
"""

from __future__ import annotations

import math

import numpy as np

from .engine import Particles, Walls

RHO = 2630.0  # kg/m^3
R = 1.0e-3  # m
KN = 1.0e8  # N/m
MASS = RHO * math.pi * R**2  # kg, thickness 1 m


def series(a: float, b: float) -> float:
    """Two springs in series, a b / (a + b) (the contact stiffness of Eqs. 12-13)."""
    return a * b / (a + b)


def hex_box(n_side=12, spread=0.02, seed=1, kn=KN, ks=KN, mu=0.5, wall_mu=0.5, squeeze=0.01, thickness=1.0):
    """A dense random assembly: a hexagonal lattice of n_side x n_side disks of nominal radius R
    with radii uniform in R (1 +- spread) (so neighbours overlap by up to ~2 spread R) inside four
    fixed walls pushed in by ``squeeze`` of the lattice's width and height.

    Returns (particles, walls, (x0, x1, y0, y1) the box between the walls, m).
    """
    rng = np.random.default_rng(seed)
    s = 2.0 * R
    xy = np.array([(i * s + (0.5 * s if j % 2 else 0.0) + R, R + j * s * math.sqrt(3.0) / 2.0)
                   for j in range(n_side) for i in range(n_side)])
    radius = R * (1.0 + spread * (2.0 * rng.random(len(xy)) - 1.0))
    x0, x1 = 0.0, (n_side + 0.5) * s
    y0, y1 = 0.0, (n_side - 1) * s * math.sqrt(3.0) / 2.0 + s
    dx, dy = 0.5 * squeeze * (x1 - x0), 0.5 * squeeze * (y1 - y0)
    x0, x1, y0, y1 = x0 + dx, x1 - dx, y0 + dy, y1 - dy
    p = Particles.from_arrays(xy, radius, density=RHO, kn=kn, ks=ks, mu=mu, thickness=thickness)
    w = Walls()
    w.add("bottom", (0.0, y0), (0.0, 1.0), kn=kn, ks=ks, mu=wall_mu)
    w.add("top", (0.0, y1), (0.0, -1.0), kn=kn, ks=ks, mu=wall_mu)
    w.add("left", (x0, 0.0), (1.0, 0.0), kn=kn, ks=ks, mu=wall_mu)
    w.add("right", (x1, 0.0), (-1.0, 0.0), kn=kn, ks=ks, mu=wall_mu)
    return p, w, (x0, x1, y0, y1)


def shake(p: Particles, seed: int, speed: float = 0.5) -> None:
    """Random translational (m/s) and angular (rad/s) velocities of order ``speed``."""
    rng = np.random.default_rng(seed)
    p.velocities[:] = rng.normal(scale=speed, size=(p.n, 2))
    p.omega[:] = rng.normal(scale=speed / R, size=p.n)


def head_on_pair(kn2: float = KN, gap: float = 1.3e-5, v_in: float = 0.1) -> Particles:
    """Two disks of radius R on the x axis, ``gap`` (m) apart, closing at ``v_in`` (m/s), each at
    half of it; disk 0 has kn = ks = KN, disk 1 kn = ks = ``kn2`` (N/m), mu = 0.5.

    Known answer (linear model, Eq. 12): contact duration pi sqrt(m_eff / Kn) with
    m_eff = MASS / 2 and Kn = series(KN, kn2); restitution 1 without damping.
    """
    p = Particles.from_arrays([[0.0, 0.0], [2 * R + gap, 0.0]], [R, R], density=RHO,
                              kn=[KN, kn2], ks=[KN, kn2], mu=0.5)
    p.velocities[:] = [(0.5 * v_in, 0.0), (-0.5 * v_in, 0.0)]
    return p


def sliding_disk(v0: float = 0.1, g: float = 9.81, kw: float = 3.0 * KN, mu: float = 0.3) -> tuple[Particles, Walls]:
    """One disk of radius R sliding at ``v0`` (m/s), not spinning, on a floor (y = 0, stiffness
    ``kw`` N/m, mu 0.5) under gravity ``g`` (m/s^2, applied by the caller), placed at its static
    overlap so it does not bounce; the disk's friction ``mu`` (the smaller, so the contact's).

    Known answer: friction decelerates it by mu g until it rolls without slipping at
    v0 / (1 + I / (m r^2)) = 2/3 v0, after (v0 / 3) / (mu g) s; the work of friction is
    m v0^2 / 6.
    """
    overlap = MASS * g / series(KN, kw)
    p = Particles.from_arrays([[0.0, R - overlap]], [R], density=RHO, kn=KN, ks=KN, mu=mu)
    p.velocities[0] = (v0, 0.0)
    w = Walls()
    w.add("bottom", (0.0, 0.0), (0.0, 1.0), kn=kw, ks=kw, mu=0.5)
    return p, w
