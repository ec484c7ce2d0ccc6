"""Exact area of disks clipped by a rectangle, and the local solid fraction (measure)."""

from __future__ import annotations

import numpy as np
import pytest

from biaxcli.engine import Particles
from biaxcli.engine.measure import disk_area_in_rectangle, local_solid_fraction


def test_disk_area_in_rectangle_known_cases():
    r = 1.0
    pos = np.array([[0.0, 0.0],     # centred in the rectangle, wholly inside
                    [5.0, 0.0],     # centre on the right edge: half inside
                    [5.0, 5.0],     # centre on the corner: a quarter
                    [20.0, 0.0],    # outside
                    [4.5, 0.0]])    # cut by x = 5 at 0.5 from the centre: pi - segment
    rad = np.full(5, r)
    got = disk_area_in_rectangle(pos, rad, (-5.0, 5.0, -5.0, 5.0))
    segment = r**2 * np.arccos(0.5) - 0.5 * np.sqrt(r**2 - 0.25)
    want = [np.pi, np.pi / 2, np.pi / 4, 0.0, np.pi - segment]
    assert got == pytest.approx(want, rel=2e-4, abs=1e-12)
    assert got[0] == np.pi  # a disk wholly inside is exact


def test_local_solid_fraction_of_a_square_lattice():
    """Disks of radius a/2 on a square lattice of spacing a cover pi/4 of any rectangle whose
    edges fall on lattice lines or midway between them."""
    a = 1.0
    g = np.arange(-10, 11) * a
    xy = np.array([(x, y) for x in g for y in g])
    p = Particles.from_arrays(xy, np.full(len(xy), 0.5 * a), density=1.0, kn=1.0, ks=1.0, mu=0.0)
    for region in [(-3.0, 3.0, -2.0, 2.0), (-3.5, 2.5, -1.5, 4.5), (-3.0, 2.5, -2.0, 1.5)]:
        assert local_solid_fraction(p, region) == pytest.approx(np.pi / 4, rel=2e-4)


def test_segment_fraction_in_rectangle_known_cases():
    from biaxcli.engine.measure import segment_fraction_in_rectangle
    a = np.array([[0.0, 0.0], [-2.0, 0.0], [0.0, 0.0], [2.0, 2.0], [-2.0, -2.0], [0.5, 3.0], [0.5, 0.5]])
    b = np.array([[0.5, 0.5], [2.0, 0.0], [4.0, 0.0], [3.0, 3.0], [2.0, 2.0], [0.5, -1.0], [0.5, 0.5]])
    # inside; crossing both x-edges (half); leaving at x = 1 (a quarter); outside; the diagonal
    # through the square (its middle half); vertical entering at y = 1 and leaving at y = -1
    # (half); a point inside
    got = segment_fraction_in_rectangle(a, b, (-1.0, 1.0, -1.0, 1.0))
    assert got == pytest.approx([1.0, 0.5, 0.25, 0.0, 0.5, 0.5, 1.0])


def test_branch_stress_of_a_full_height_strip_equals_the_wall_stress():
    """In equilibrium between frictionless walls, the force across any vertical line is the side
    walls' force, so the branch-weighted stress of a strip over the full height gives sigma_xx =
    F / (H t) to the unbalanced forces (here < 1e-6), wherever the strip's edges cut the disks;
    the whole-particle Love-Weber estimate of the same strip does not (its edge error)."""
    from biaxcli.engine import Simulation
    from biaxcli.scenes import hex_box

    t = 0.1
    p, w, box = hex_box(spread=0.02, seed=2, mu=0.5, wall_mu=0.0, thickness=t)
    sim = Simulation(p, w, local_damping=0.7, thickness=t)
    sim.run(6000)
    assert sim.unbalanced_ratio() < 1e-6
    x0, x1, y0, y1 = box
    sxx_wall = w.force[w.index("right")][0] / ((y1 - y0) * t)
    big = (x0 - 1.0, x1 + 1.0, y0 - 1.0, y1 + 1.0)  # every branch inside: Love-Weber exactly
    assert sim.branch_stresses([big])[0] == pytest.approx(sim.stress(box) * (x1 - x0) * (y1 - y0)
                                                          / ((x1 - x0 + 2.0) * (y1 - y0 + 2.0)), rel=1e-12)
    errors = []
    for lo, hi in ((0.3, 0.7), (0.1, 0.9), (0.45, 0.62)):
        strip = (x0 + lo * (x1 - x0), x0 + hi * (x1 - x0), y0, y1)
        sigma = sim.branch_stresses([strip])[0]
        assert sigma[0, 0] / sxx_wall - 1.0 == pytest.approx(0.0, abs=1e-5)
        errors.append(abs(sim.stress(strip)[0, 0] / sxx_wall - 1.0))
    assert max(errors) > 1e-3  # the whole-particle estimate has an edge error the branch one lacks


@pytest.mark.parametrize("wall_mu", [0.0, 0.5])
def test_strip_force_balance_sums_to_the_strip_stress(wall_mu):
    """Away from equilibrium the strip's sigma_xx is its boundary forces plus its damping forces
    minus its particles' inertia (Newton's second law of the particles left of each line): the
    three parts of measure.strip_force_balance sum to the branch-weighted sigma_xx to rounding,
    in a shaken, damped assembly with gravity, external forces, rough walls and spinning disks;
    the inertia part is not small there, so the identity is not a trivial one."""
    from biaxcli.engine import Simulation
    from biaxcli.scenes import hex_box, shake

    t = 0.1
    p, w, box = hex_box(spread=0.02, seed=3, mu=0.5, wall_mu=wall_mu, thickness=t)
    shake(p, seed=5, speed=0.2)
    rng = np.random.default_rng(9)
    left = p.positions[:, 0] < box[0] + 0.1 * (box[1] - box[0])
    p.external_force[left, 0] = rng.uniform(0.0, 1.0, size=left.sum())  # pushes on the left column
    sim = Simulation(p, w, local_damping=0.3, gravity=(0.3, -9.81), thickness=t)
    sim.run(150)
    x0, x1, y0, y1 = box
    for lo, hi in ((0.3, 0.7), (0.0, 1.0), (0.45, 0.62)):
        strip = (x0 + lo * (x1 - x0), x0 + hi * (x1 - x0), y0, y1)
        sxx = sim.branch_stresses([strip])[0][0, 0]
        boundary, damping, inertia = sim.strip_force_balance(strip)
        assert boundary + damping + inertia == pytest.approx(sxx, rel=1e-9)
        assert abs(inertia) > 1e-2 * abs(sxx) and abs(damping) > 1e-3 * abs(sxx)
