"""Rolling resistance (optional contact law, kernels.ball_ball_rolling / ball_wall_rolling).

Known answers: a disk rolling on a flat wall under gravity decelerates at the rate the limit
moment gives, (I + m r^2) d omega / dt = -mu_r r m g, i.e. d omega / dt = -mu_r g / (1.5 r); a
kinematically imposed relative rotation of two touching disks loads the rolling spring at k_r
per radian up to the limit mu_r R_r Fn; a rigid rotation of a pair loads nothing; without
damping the energy balance closes with the rolling slip booked as friction.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from biaxcli.engine import FIX_ROT, FIX_VX, FIX_VY, Particles, Simulation, Walls

R, RHO, KN = 1e-3, 2630.0, 1e6
MASS = RHO * math.pi * R**2
FIX_ALL = FIX_VX | FIX_VY | FIX_ROT


def _rolling_disk(mu_r: float, omega0: float, kw: float = 3.0 * KN):
    g = 9.81
    kn_series = KN * kw / (KN + kw)
    overlap = MASS * g / kn_series  # vertical equilibrium: no bounce
    p = Particles.from_arrays([[0.0, R - overlap]], [R], density=RHO, kn=KN, ks=KN, mu=0.5)
    p.omega[0] = omega0
    p.velocities[0] = (-omega0 * (R - overlap), 0.0)  # rolling without slip (counter-clockwise: to -x)
    w = Walls()
    w.add("bottom", (0.0, 0.0), (0.0, 1.0), kn=kw, ks=kw, mu=0.5)
    sim = Simulation(p, w, local_damping=0.0, gravity=(0.0, -g), rolling_friction=mu_r)
    return p, sim, g


@pytest.mark.parametrize("mu_r", [0.05, 0.2])
def test_rolling_disk_decelerates_at_the_limit_moment(mu_r):
    omega0 = 50.0
    p, sim, g = _rolling_disk(mu_r, omega0)
    rate = mu_r * g / (1.5 * R)  # rad/s^2, from (I + m r^2) omega' = -mu_r r m g with I = m r^2 / 2
    stop = omega0 / rate
    t, om = [], []
    while sim.time < 0.8 * stop:
        sim.run(20)
        t.append(sim.time)
        om.append(p.omega[0])
    t, om = np.array(t), np.array(om)
    late = t > 0.2 * stop  # after the rolling spring reached its limit
    slope = np.polyfit(t[late], om[late], 1)[0]
    assert slope == pytest.approx(-rate, rel=1e-2)
    # still rolling without slip, v = -omega r, up to the stick-phase oscillation of the
    # (undamped) shear spring
    assert abs(p.velocities[0, 0] + p.omega[0] * R) < 1e-2 * omega0 * R
    # without damping, the energy lost is booked as (rolling) friction and the balance closes
    e = sim.energy_balance()
    lost = 0.5 * (MASS + 0.5 * MASS) * (omega0 * R) ** 2 - (e["kinetic"])
    assert e["friction"] == pytest.approx(lost, rel=2e-2)
    assert abs(e["total"] - 0.75 * MASS * (omega0 * R) ** 2) < 1e-3 * lost


def test_rolling_disk_stops_and_is_held():
    omega0 = 20.0
    p, sim, g = _rolling_disk(0.2, omega0)
    sim.local_damping = 0.7  # let the rolling spring's elastic rebound die out
    stop = omega0 / (0.2 * g / (1.5 * R))
    sim.run(int(3 * stop / sim.dt))
    assert abs(p.omega[0]) < 1e-3 * omega0
    assert abs(p.velocities[0, 0]) < 1e-3 * omega0 * R
    # without rolling resistance the same disk would still roll at omega0
    q, free, _ = _rolling_disk(0.0, omega0)
    free.run(int(stop / free.dt))
    assert q.omega[0] == pytest.approx(omega0, rel=1e-3)


def _held_pair(mu_r: float, beta_r: float = 1.0):
    overlap = 2e-5
    # a disk of radius R and one of R/2, centres 1.5 R - overlap apart
    p = Particles.from_arrays([[0.0, 0.0], [1.5 * R - overlap, 0.0]], [R, 0.5 * R], density=RHO,
                              kn=KN, ks=KN, mu=0.5)
    p.fixed[:] = FIX_ALL
    return p, Simulation(p, local_damping=0.0, rolling_friction=mu_r, rolling_stiffness=beta_r)


def test_relative_rotation_loads_the_rolling_spring_up_to_its_limit():
    mu_r, beta_r = 0.1, 2.0
    p, sim = _held_pair(mu_r, beta_r)
    c = sim.contacts
    fn = KN / 2 * 2e-5  # series stiffness KN/2, overlap 2e-5
    rr = R * 0.5 * R / (1.5 * R)
    kr = beta_r * (KN / 2) * rr**2
    limit = mu_r * rr * fn
    w = 1e-2 * limit / kr / sim.dt  # rad/s: reaches the limit in 100 steps
    p.omega[1] = w
    sim.run(50)
    assert c.fn[0] == pytest.approx(fn, rel=1e-9)
    assert c.pair_mr[0] == pytest.approx(-kr * w * 50 * sim.dt, rel=1e-9)  # elastic: -k_r (theta_j - theta_i)
    # the rolling moment acts as equal and opposite couples on top of the shear force's moments:
    # tq_i = -arm_i fs - M, tq_j = -arm_j fs + M
    arm_i, arm_j = R - 1e-5, 0.5 * R - 1e-5
    fs = c.fs[0]
    assert c.tq_i[0] == pytest.approx(-arm_i * fs - c.pair_mr[0], rel=1e-9)
    assert c.tq_j[0] == pytest.approx(-arm_j * fs + c.pair_mr[0], rel=1e-9)
    sim.run(200)
    assert c.pair_mr[0] == pytest.approx(-limit, rel=1e-12)  # fully mobilised, stays at the limit


def test_rigid_rotation_loads_no_rolling_moment():
    p, sim = _held_pair(0.1)
    step = 0.5 * math.pi / 2000
    cs, sn = math.cos(step), math.sin(step)
    for _ in range(2000):
        rel = p.positions - p.positions.mean(axis=0)
        turned = np.column_stack([cs * rel[:, 0] - sn * rel[:, 1], sn * rel[:, 0] + cs * rel[:, 1]])
        p.velocities[:] = (turned - rel) / sim.dt
        p.omega[:] = sn / sim.dt
        sim.run(1)
    c = sim.contacts
    assert c.fn[0] > 0
    assert c.pair_mr[0] == 0.0


def test_rolling_off_changes_nothing():
    """mu_r = 0 (the default) skips the rolling kernels: same trajectory bit for bit whatever
    the rolling stiffness factor."""
    a = _rolling_disk(0.0, 30.0)[1]
    b = _rolling_disk(0.0, 30.0)[1]
    b.rolling_stiffness = 5.0
    a.run(3000)
    b.run(3000)
    assert np.array_equal(a.particles.positions, b.particles.positions)
    assert np.array_equal(a.particles.omega, b.particles.omega)
    assert not np.any(a.contacts.wall_mr)
