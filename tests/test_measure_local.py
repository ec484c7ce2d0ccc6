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
