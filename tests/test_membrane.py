"""Tests of the rolling-probe membrane (biaxcli.engine.membrane).

Small closed-form scenes (columns, notches, gaps, an inclined column) check the geometry and
the force convention against hand-derived answers; random packings check the pruned O(n)
kernel against a brute-force O(n * slices) search written here from the definition, bit for
bit; a mirror image checks that left and right are the same algorithm.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from biaxcli.config import BoundaryConfig
from biaxcli.engine.membrane import SLICE_FACTOR, membrane, membrane_forces, probe_stops, slice_grid

R = 1.0e-3  # m
SIGMA = 1.0e6  # Pa
THICK = 0.05  # m


# ---------------------------------------------------------------------------------------------
# reference: the definition, brute force over every (slice, disk)
# ---------------------------------------------------------------------------------------------

def reference(pos, rad, side, y_bottom, y_top, rp, slice_height):
    """(index, height, normal) from the brute-force search of every disk on every slice."""
    ns, dy = slice_grid(y_bottom, y_top, slice_height)
    flip = -float(side)
    xs = flip * pos[:, 0]
    y = pos[:, 1]
    rr = rp + rad
    r2 = rr * rr
    ys = y_bottom + (np.arange(ns) + 0.5) * dy
    hit = np.full(ns, -1, dtype=np.int64)
    for a in range(0, ns, 64):
        d = ys[a:a + 64, None] - y[None, :]
        q = r2[None, :] - d * d
        f = np.where(q > 0.0, xs[None, :] - np.sqrt(np.maximum(q, 0.0)), np.inf)
        j = np.argmin(f, axis=1)  # first index among equal minima
        m = f[np.arange(f.shape[0]), j]
        hit[a:a + 64] = np.where(np.isfinite(m), j, -1)
    def g(p, yy):  # probe-centre locus of disk p, clamped to x' beyond its reach
        d = yy - y[p]
        return xs[p] - math.sqrt(max(r2[p] - d * d, 0.0))

    order, count, vy = [], {}, {}
    for s in range(ns):
        p = int(hit[s])
        if p < 0:
            continue
        if p not in count:
            order.append(p)
            count[p] = 0
            vy[p] = 0.0
        count[p] += 1
        y_lo, y_hi = y_bottom + s * dy, y_bottom + (s + 1) * dy
        vy[p] += g(p, y_lo) - g(p, y_hi)  # pressure on its own locus in the slice
        a = int(hit[s - 1]) if s > 0 else -1
        if a >= 0 and a != p:  # step of the membrane line: pushes the disk further out
            jump = g(a, y_lo) - g(p, y_lo)
            vy[a if g(a, y_lo) <= g(p, y_lo) else p] += jump
    index = np.array(order, dtype=np.int64)
    height = np.array([count[p] for p in order], dtype=np.int64) * dy
    v = np.array([vy[p] for p in order])
    norm = np.hypot(height, v)
    normal = np.column_stack([flip * height / norm, v / norm]) if len(order) else np.empty((0, 2))
    return index, height, normal, hit


def envelope(pos, rad, side, rp, y):
    """Probe-centre position g(y) of the membrane line at height y (brute force)."""
    flip = -float(side)
    rr = rp + rad
    q = rr * rr - (y - pos[:, 1]) ** 2
    return flip * np.min(np.where(q > 0, flip * pos[:, 0] - np.sqrt(np.maximum(q, 0.0)), np.inf))


# ---------------------------------------------------------------------------------------------
# packings
# ---------------------------------------------------------------------------------------------

@njit(cache=True)
def _relax(pos, rad, x0, x1, y0, y1, iters):
    """Push overlapping disks apart (half the overlap each, per sweep) inside a box."""
    n = rad.shape[0]
    cell = 2.0 * rad.max()
    nx = int((x1 - x0) / cell) + 1
    ny = int((y1 - y0) / cell) + 1
    disp = np.zeros((n, 2))
    nxt = np.empty(n, dtype=np.int64)
    for _ in range(iters):
        head = np.full(nx * ny, -1, dtype=np.int64)
        for p in range(n):
            cx = min(max(int((pos[p, 0] - x0) / cell), 0), nx - 1)
            cy = min(max(int((pos[p, 1] - y0) / cell), 0), ny - 1)
            c = cy * nx + cx
            nxt[p] = head[c]
            head[c] = p
        disp[:] = 0.0
        for p in range(n):
            cx = min(max(int((pos[p, 0] - x0) / cell), 0), nx - 1)
            cy = min(max(int((pos[p, 1] - y0) / cell), 0), ny - 1)
            for gy in range(max(cy - 1, 0), min(cy + 2, ny)):
                for gx in range(max(cx - 1, 0), min(cx + 2, nx)):
                    q = head[gy * nx + gx]
                    while q >= 0:
                        if q > p:
                            dx = pos[q, 0] - pos[p, 0]
                            dy = pos[q, 1] - pos[p, 1]
                            dist = math.sqrt(dx * dx + dy * dy)
                            ov = rad[p] + rad[q] - dist
                            if ov > 0.0 and dist > 0.0:
                                ux = dx / dist
                                uy = dy / dist
                                disp[p, 0] -= 0.5 * ov * ux
                                disp[p, 1] -= 0.5 * ov * uy
                                disp[q, 0] += 0.5 * ov * ux
                                disp[q, 1] += 0.5 * ov * uy
                        q = nxt[q]
        for p in range(n):
            pos[p, 0] = min(max(pos[p, 0] + disp[p, 0], x0 + rad[p]), x1 - rad[p])
            pos[p, 1] = min(max(pos[p, 1] + disp[p, 1], y0 + rad[p]), y1 - rad[p])
    return pos


def dense_packing(n, seed, fraction=0.84, aspect=2.0, iters=150):
    """Random polydisperse disks (r_max / r_min = 1.66) relaxed in a box W x aspect W at ~fraction."""
    rng = np.random.default_rng(seed)
    rad = rng.uniform(R, 1.66 * R, n)
    width = math.sqrt(np.pi * np.sum(rad**2) / fraction / aspect)
    height = aspect * width
    pos = np.column_stack([rng.uniform(0, width, n), rng.uniform(0, height, n)])
    pos = _relax(pos, rad, 0.0, width, 0.0, height, iters)
    return pos, rad, width, height


def rough_specimen(n, seed):
    """A dense packing cut along wavy, random lines on both sides: pockets, bumps, overhangs."""
    pos, rad, width, height = dense_packing(n, seed)
    rng = np.random.default_rng(seed + 1)
    y = pos[:, 1] / height
    left = 0.12 * width + 0.04 * width * np.sin(2 * np.pi * (5 * y + rng.uniform()))
    right = 0.88 * width + 0.04 * width * np.sin(2 * np.pi * (7 * y + rng.uniform()))
    keep = (pos[:, 0] > left + rng.uniform(-2 * R, 2 * R, len(y))) & (pos[:, 0] < right)
    pos, rad = pos[keep], rad[keep]
    return pos, rad, float((pos[:, 1] - rad).min()), float((pos[:, 1] + rad).max())


def column(n, x=0.0, y0=0.0, r=R):
    return np.column_stack([np.full(n, x), y0 + r * (2 * np.arange(n) + 1)]), np.full(n, r)


def total_force(pos, rad, side, yb, yt, rp, dy):
    index, height, normal = membrane(pos, rad, side, yb, yt, rp, dy)
    return membrane_forces(index, height, normal, SIGMA, THICK, len(rad)).sum(axis=0)


# ---------------------------------------------------------------------------------------------
# 1. flat column
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("rp", [0.5 * R, R, 2.0 * R])
@pytest.mark.parametrize("side", [-1, 1])
def test_flat_column_every_disk_on_membrane(side, rp):
    n = 12
    pos, rad = column(n)
    yt = 2 * R * n
    dy = R / 4
    index, height, normal = membrane(pos, rad, side, 0.0, yt, rp, dy)
    np.testing.assert_array_equal(index, np.arange(n))  # bottom to top
    assert abs(height.sum() - yt) < 1e-12  # every slice is covered
    np.testing.assert_allclose(height, 2 * R, atol=dy + 1e-15)
    np.testing.assert_allclose(normal[:, 0], -side, atol=1e-9)  # +x on the left, -x on the right
    np.testing.assert_allclose(normal[:, 1], 0.0, atol=1e-9)
    force = membrane_forces(index, height, normal, SIGMA, THICK, n)
    assert force.shape == (n, 2)
    np.testing.assert_allclose(force.sum(axis=0), [-side * SIGMA * THICK * yt, 0.0], atol=1e-6)
    np.testing.assert_allclose(force[:, 0], -side * SIGMA * THICK * height, rtol=1e-12)


def test_forces_add_into_out_and_zero_elsewhere():
    pos, rad = column(6)
    pos = np.vstack([pos, pos + [2 * R, 0.0], pos + [4 * R, 0.0]])  # three columns
    rad = np.concatenate([rad, rad, rad])
    out = np.zeros((18, 2))
    for side in (-1, 1):
        index, height, normal = membrane(pos, rad, side, 0.0, 12 * R, R, R / 4)
        membrane_forces(index, height, normal, SIGMA, THICK, 18, out=out)
    np.testing.assert_allclose(out[:6, 0], SIGMA * THICK * 2 * R, rtol=1e-9)
    np.testing.assert_allclose(out[12:, 0], -SIGMA * THICK * 2 * R, rtol=1e-9)
    assert np.all(out[6:12] == 0.0)
    np.testing.assert_allclose(out.sum(axis=0), 0.0, atol=1e-6)  # the two sides balance


def test_uncovered_slices_carry_no_force():
    pos, rad = column(5)  # 10 R high, membrane 16 R: the top 6 R - rp is out of reach
    index, height, _ = membrane(pos, rad, -1, 0.0, 16 * R, R, R / 4)
    assert abs(height.sum() - 11 * R) <= R / 4 + 1e-15
    assert abs(total_force(pos, rad, -1, 0.0, 16 * R, R, R / 4)[0] - SIGMA * THICK * height.sum()) < 1e-6


# ---------------------------------------------------------------------------------------------
# 2. buried disks and notches
# ---------------------------------------------------------------------------------------------

def test_second_column_behind_is_buried():
    a, ra = column(8, x=0.0)
    b, rb = column(8, x=2 * R)
    pos, rad = np.vstack([a, b]), np.concatenate([ra, rb])
    left, _, _ = membrane(pos, rad, -1, 0.0, 16 * R, R, R / 4)
    right, _, _ = membrane(pos, rad, +1, 0.0, 16 * R, R, R / 4)
    np.testing.assert_array_equal(left, np.arange(8))
    np.testing.assert_array_equal(right, np.arange(8, 16))


@pytest.mark.parametrize("rp, reached", [(0.8 * R, True), (1.2 * R, False)])
def test_notch_reached_only_by_a_narrower_probe(rp, reached):
    # the middle disk of a column is pushed back 3 R: the notch in front of it is 2 R high
    pos, rad = column(9)
    pos[4, 0] = 3 * R
    dy = R / 40
    index, height, normal = membrane(pos, rad, -1, 0.0, 18 * R, rp, dy)
    assert (4 in index) == reached
    if reached:
        k = int(np.flatnonzero(index == 4)[0])
        # the probe clears the neighbours (centres 2 R away) where |y - y_4| <= 2 R - (R + rp)
        assert abs(height[k] - 2 * (R - rp)) <= 2 * dy
        assert abs(normal[k, 1]) < 1e-9 and normal[k, 0] > 0.999
    assert abs(height.sum() - 18 * R) < 1e-12  # all slices still covered, nothing leaks


# ---------------------------------------------------------------------------------------------
# 3. a hole through the outer layer
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("side", [-1, 1])
@pytest.mark.parametrize("gap_over_probe, reached", [(2.4, True), (1.6, False)])
def test_probe_enters_a_hole_wider_than_itself(gap_over_probe, reached, side):
    rp = R
    gap = gap_over_probe * rp  # clear height between the two halves of the outer column
    low, rl = column(5)
    high, rh = column(5, y0=10 * R + gap)
    yg = 10 * R + 0.5 * gap
    inner = np.array([[2 * R, yg - 1.5 * R], [2 * R, yg], [2 * R, yg + 1.5 * R]])
    pos = np.vstack([low, high, inner])
    rad = np.concatenate([rl, rh, np.full(3, R)])
    pos[:, 0] *= -side  # outer column faces the probe on either side
    yt = 20 * R + gap
    dy = R / 40
    index, height, normal = membrane(pos, rad, side, 0.0, yt, rp, dy)
    assert (11 in index) == reached
    assert 10 not in index and 12 not in index  # hidden by the outer column
    assert set(range(10)) <= set(index.tolist())
    if reached:
        k = int(np.flatnonzero(index == 11)[0])
        assert abs(height[k] - (gap - 2 * rp)) <= 2 * dy
        assert abs(normal[k, 0] + side) < 1e-6
    assert abs(height.sum() - yt) < 1e-12


# ---------------------------------------------------------------------------------------------
# force convention on a slanted membrane
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("theta", [0.2, 0.5])
@pytest.mark.parametrize("rp", [0.5 * R, 2 * R])
def test_inclined_column_pressure_resultant(theta, rp):
    # equal touching disks along a line leaning theta from vertical: the pressure on the probe
    # locus g(y) has resultant sigma t (H, g(y_bottom) - g(y_top)) (negative: pushes down),
    # steps where the winner changes included
    n = 20
    k = np.arange(n)
    pos = np.column_stack([k * 2 * R * math.sin(theta), R + k * 2 * R * math.cos(theta)])
    rad = np.full(n, R)
    yb, yt = pos[0, 1], pos[-1, 1]
    fx, fy = total_force(pos, rad, -1, yb, yt, rp, R / 4) / (SIGMA * THICK)
    assert abs(fx - (yt - yb)) < 1e-12 * (yt - yb)  # horizontal part exact, not |F| = sigma t h
    expected = envelope(pos, rad, -1, rp, yb) - envelope(pos, rad, -1, rp, yt)
    assert expected < -0.15 * (yt - yb)
    assert abs(fy - expected) < 1e-9 * abs(expected)  # the slices' pieces telescope


# ---------------------------------------------------------------------------------------------
# 4. random packings against the brute force
# ---------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def rough():
    return rough_specimen(3000, seed=7)


@pytest.mark.parametrize("side", [-1, 1])
@pytest.mark.parametrize("rp_scale, dy_scale", [(1.0, 0.25), (0.3, 0.25), (2.5, 0.1), (1.0, 3.5)])
def test_random_dense_packing_matches_brute_force(rough, side, rp_scale, dy_scale):
    pos, rad, yb, yt = rough
    rp = rp_scale * rad.mean()
    dy = dy_scale * rad.min()
    index, height, normal = membrane(pos, rad, side, yb, yt, rp, dy)
    ref_index, ref_height, ref_normal, hit = reference(pos, rad, side, yb, yt, rp, dy)
    np.testing.assert_array_equal(index, ref_index)
    np.testing.assert_array_equal(height, ref_height)
    np.testing.assert_allclose(normal, ref_normal, rtol=0, atol=1e-12)
    assert np.all(hit >= 0)  # dense: every slice is covered ...
    fx = total_force(pos, rad, side, yb, yt, rp, dy)[0]
    # ... so F_x = sigma t H on a rough membrane too
    assert abs(fx + side * SIGMA * THICK * (yt - yb)) < 1e-9 * SIGMA * THICK * (yt - yb)
    assert np.all(normal[:, 0] * side < 0)
    assert len(index) > (yt - yb) / (2 * rad.max()) / 2
    # the membrane follows the wavy cut: its particles are not all in one vertical layer
    x = pos[index, 0]
    assert x.max() - x.min() > 4 * rad.mean()


@pytest.mark.parametrize("side", [-1, 1])
def test_random_dilute_gas_matches_brute_force(side):
    # deep penetration, empty rows and slices no disk reaches: the pruning's worst case
    rng = np.random.default_rng(3)
    n = 1500
    rad = rng.uniform(R, 3 * R, n)
    pos = np.column_stack([rng.uniform(0, 0.4, n), rng.uniform(0, 0.4, n) ** 2 / 0.4])
    for rp, dy in [(R, R / 4), (0.2 * R, 0.3 * R), (5 * R, R)]:
        index, height, normal = membrane(pos, rad, side, -0.01, 0.41, rp, dy)
        ref_index, ref_height, ref_normal, hit = reference(pos, rad, side, -0.01, 0.41, rp, dy)
        np.testing.assert_array_equal(index, ref_index)
        np.testing.assert_array_equal(height, ref_height)
        np.testing.assert_allclose(normal, ref_normal, rtol=0, atol=1e-12)
        assert np.any(hit < 0) and np.any(hit >= 0)


def test_many_small_random_scenes_match_brute_force():
    # few disks per row make the pruning bounds tight: a bound half a row too optimistic fails here
    rng = np.random.default_rng(11)
    for _ in range(200):
        n = int(rng.integers(3, 150))
        rad = R * rng.uniform(1.0, rng.choice([1.0, 1.66, 4.0]), n)
        height = rng.uniform(5, 60) * R
        pos = np.column_stack([rng.uniform(0, rng.choice([0.05, 1.0, 5.0, 20.0]) * R, n),
                               rng.uniform(0, height, n)])
        rp = R * rng.choice([0.1, 0.5, 1.0, 3.0])
        dy = R * rng.choice([0.05, 0.25, 1.0, 2.5])
        yb, yt = rng.uniform(-2, 1) * R, height + rng.uniform(-1, 2) * R
        for side in (-1, 1):
            index, h, normal = membrane(pos, rad, side, yb, yt, rp, dy)
            ref_index, ref_h, ref_normal, _ = reference(pos, rad, side, yb, yt, rp, dy)
            np.testing.assert_array_equal(index, ref_index)
            np.testing.assert_array_equal(h, ref_h)
            np.testing.assert_allclose(normal, ref_normal, rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------------------------
# 5. mirror symmetry
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("side", [-1, 1])
def test_probe_stops_are_the_brute_force_first_touch(rough, side):
    """probe_stops (the columns of the velocity mode are placed with it): at each height the
    probe centre stops where the brute-force envelope says, bit for bit, and NaN beyond reach."""
    pos, rad, yb, yt = rough
    rp, spacing = 0.5 * rad.min(), 0.37 * rad.min()
    count = int((yt - yb) / spacing) + 20  # runs past the top: the last heights reach nothing
    y0 = yb + 0.5 * spacing
    x = probe_stops(pos, rad, side, y0, spacing, count, rp)
    ys = (y0 - 0.5 * spacing) + (np.arange(count) + 0.5) * spacing
    want = np.array([envelope(pos, rad, side, rp, y) for y in ys])
    reached = np.isfinite(want)
    assert 0 < np.count_nonzero(~reached) < count
    np.testing.assert_array_equal(np.isnan(x), ~reached)
    np.testing.assert_array_equal(x[reached], want[reached])


def test_mirror_swaps_left_and_right(rough):
    pos, rad, yb, yt = rough
    mirror = pos * [-1.0, 1.0]
    rp, dy = rad.mean(), rad.min() / 4
    for side in (-1, 1):
        a = membrane(pos, rad, side, yb, yt, rp, dy)
        b = membrane(mirror, rad, -side, yb, yt, rp, dy)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
        np.testing.assert_array_equal(a[2] * [-1.0, 1.0], b[2])
    left, right = membrane(pos, rad, -1, yb, yt, rp, dy)[0], membrane(pos, rad, 1, yb, yt, rp, dy)[0]
    assert len(set(left.tolist()) & set(right.tolist())) == 0  # a wide specimen: different disks


# ---------------------------------------------------------------------------------------------
# API edges
# ---------------------------------------------------------------------------------------------

def test_slice_grid_and_arguments():
    assert slice_grid(0.0, 1.0, 0.25) == (4, 0.25)
    ns, dy = slice_grid(0.0, 1.0, 0.3)
    assert ns == 4 and dy == 0.25
    pos, rad = column(4)
    with pytest.raises(ValueError):
        membrane(pos, rad, 0, 0.0, 8 * R)
    with pytest.raises(ValueError):
        membrane(pos, rad, -1, 8 * R, 0.0)
    with pytest.raises(ValueError):
        membrane(pos[:, :1], rad, -1, 0.0, 8 * R)
    index, height, normal = membrane(pos, rad, -1, 0.0, 8 * R)  # defaults: rp = mean r, dy = SLICE_FACTOR r_min
    np.testing.assert_array_equal(index, np.arange(4))
    assert abs(height.sum() - 8 * R) < 1e-12
    empty = membrane(np.empty((0, 2)), np.empty(0), 1, 0.0, 1.0, 0.1, 0.1)
    assert empty[0].shape == (0,) and empty[1].shape == (0,) and empty[2].shape == (0, 2)


def test_default_slice_height_is_the_configs(rough):
    """A caller that passes no slice height gets what a run gets: the config's
    ``boundary.slice_factor`` times r_min (r_min / 16), not the coarser r_min / 4 under which
    frictionless specimens never settle (docs/config.md, slice_factor)."""
    assert SLICE_FACTOR == BoundaryConfig().slice_factor == 1.0 / 16.0
    pos, rad, yb, yt = rough
    rp = float(rad.mean())
    default = membrane(pos, rad, -1, yb, yt, rp)
    explicit = membrane(pos, rad, -1, yb, yt, rp, BoundaryConfig().slice_factor * float(rad.min()))
    coarse = membrane(pos, rad, -1, yb, yt, rp, 0.25 * float(rad.min()))
    for a, b in zip(default, explicit):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(default[1], coarse[1])
