"""Band detection that holds up (biaxcli.report.band.detect) on synthetic shear-strain fields
planted on a node grid with noise: two crossing bands are both found and reported as an X, two
bands meeting at a point as a V, one band as count 1; the primary band is the one of largest
contrast, not the first found."""

from __future__ import annotations

import math

import numpy as np
import pytest

from biaxcli.report import band as B
from biaxcli.report import fields as F

D = 1e-3          # m, the thickness unit
H = 0.5 * D       # node spacing (the report's: w / 2 with w = D)
NX, NY = 81, 161  # a 40 d x 80 d specimen


def grid():
    return F.Grid(0.0, 0.0, H, H, NX, NY)


def field(bands, background=0.02, noise=0.004, seed=0):
    """Background + noise + for each (direction deg, thickness m (FWHM), amplitude, point (x, y) m,
    half: None | +1 | -1 (the band only where t > 0 / t < 0 along it from the point)) a Gaussian
    profile across the line."""
    xs, ys = grid().nodes()
    X, Y = np.meshgrid(xs, ys)
    g = background + noise * np.random.default_rng(seed).standard_normal(X.shape)
    for direction, thickness, amp, (px, py), half in bands:
        a = math.radians(direction)
        s = -math.sin(a) * (X - px) + math.cos(a) * (Y - py)
        t = math.cos(a) * (X - px) + math.sin(a) * (Y - py)
        on = np.ones(X.shape) if half is None else 0.5 * (1 + np.tanh(half * t / (2 * D)))
        g += amp * on * np.exp(-0.5 * (s / (thickness / 2.3548)) ** 2)
    return g


CENTRE = (20 * D, 40 * D)


def detect(g):
    return B.detect(grid(), g, np.ones(g.shape, dtype=bool), D, D)


def test_two_crossing_bands_with_noise_are_both_found_as_an_x():
    g = field([(60.0, 6 * D, 0.15, CENTRE, None), (122.0, 6 * D, 0.12, CENTRE, None)], seed=3)
    found = detect(g)
    assert found["count"] == 2
    dirs = sorted(b["direction_deg"] for b in found["bands"])
    assert dirs == pytest.approx([60.0, 122.0], abs=1.5)
    assert found["direction_deg"] == pytest.approx(60.0, abs=1.5)  # the stronger one is the primary
    assert found["pattern"] == "X" and found["cross"] is True and found["conjugate"] is True
    assert found["intersection"]["x"] == pytest.approx(CENTRE[0], abs=1.5 * D)
    assert found["intersection"]["y"] == pytest.approx(CENTRE[1], abs=1.5 * D)
    assert found["angle_between_deg"] == pytest.approx(62.0, abs=2.0)
    for b in found["bands"]:
        assert b["thickness_m"] == pytest.approx(6 * D, rel=0.25)


def test_a_single_band_gives_count_one():
    found = detect(field([(58.0, 6 * D, 0.15, CENTRE, None)], seed=4))
    assert found["count"] == 1 and found["pattern"] == "single" and found["cross"] is False
    assert found["conjugate"] is False and found["intersection"] is None


def test_two_bands_meeting_at_a_point_are_a_v():
    """Two half-bands going up from one point near the bottom platen: they meet, they do not
    cross.  (The second arm is measured on the nodes left once the first band's are removed,
    which cuts it at the apex: its direction is found within 7 deg, the first's within 1.5; an
    apex high in the specimen, with a band-free region below it as wide as the V, reads as a
    horizontal step instead: docs/report.md.)"""
    apex = (20 * D, 12 * D)
    g = field([(60.0, 6 * D, 0.15, apex, +1), (120.0, 6 * D, 0.15, apex, +1)], seed=5)
    found = detect(g)
    assert found["count"] == 2 and found["conjugate"] is True
    assert found["pattern"] == "V" and found["cross"] is False
    assert found["bands"][0]["direction_deg"] == pytest.approx(60.0, abs=1.5)
    assert found["bands"][1]["direction_deg"] == pytest.approx(120.0, abs=7.0)
    assert found["intersection"]["y"] == pytest.approx(apex[1], abs=3 * D)


def test_the_primary_band_is_the_one_of_largest_contrast_not_the_first_found():
    """A wide weak band has the sharper profile (it is found first) but a thin strong one has
    the larger contrast: the thin one is the primary."""
    g = field([(125.0, 14 * D, 0.09, CENTRE, None), (58.0, 4 * D, 0.14, CENTRE, None)], seed=6)
    # the wide band's profile is the sharper (what the search finds first)
    xs, ys = grid().nodes()
    X, Y = np.meshgrid(xs, ys)
    e_wide = B._energy(*B.profile(X.ravel(), Y.ravel(), g.ravel(), 125.0, H)[1:])
    e_thin = B._energy(*B.profile(X.ravel(), Y.ravel(), g.ravel(), 58.0, H)[1:])
    assert e_wide > e_thin
    found = detect(g)
    assert found["count"] == 2
    assert found["direction_deg"] == pytest.approx(58.0, abs=1.5)
    assert found["bands"][0]["contrast"] > found["bands"][1]["contrast"]
    # a band 14 d wide across a specimen 40 d wide: its direction is defined within a few degrees
    assert found["bands"][1]["direction_deg"] == pytest.approx(125.0, abs=3.0)


def test_parallel_bands_do_not_meet():
    g = field([(60.0, 5 * D, 0.15, (20 * D, 25 * D), None), (60.0, 5 * D, 0.13, (20 * D, 55 * D), None)], seed=7)
    found = detect(g)
    assert found["count"] == 2 and found["pattern"] == "parallel" and found["cross"] is False
    assert found["conjugate"] is False


def test_a_corner_strip_is_not_a_band():
    """A strong strip across the lower-left corner only (shorter than the specimen's width) and a
    weaker band across the specimen: the corner is skipped, the band is the one found."""
    corner = (8 * D, 8 * D)
    g = field([(135.0, 8 * D, 0.5, corner, None), (60.0, 6 * D, 0.12, CENTRE, None)], seed=8)
    xs, ys = grid().nodes()
    X, Y = np.meshgrid(xs, ys)
    a = math.radians(135.0)
    s = -math.sin(a) * (X - corner[0]) + math.cos(a) * (Y - corner[1])
    assert np.count_nonzero(np.abs(s) <= 4 * D) * H * H / (8 * D) < 40 * D  # the strip is short
    found = detect(g)
    assert found["count"] == 1 and found["direction_deg"] == pytest.approx(60.0, abs=1.5)
    assert found["bands"][0]["length_m"] >= 40 * D


def test_a_candidate_under_the_secondary_threshold_is_reported_as_left_out():
    """A weak band crossing a strong one: found as a candidate, left out by SECONDARY_CONTRAST,
    its contrast ratio kept (the ensemble counts how often the threshold decides the count)."""
    weak = detect(field([(60.0, 6 * D, 0.3, CENTRE, None), (122.0, 6 * D, 0.08, CENTRE, None)], seed=3))
    assert weak["count"] == 1 and 0.0 < weak["left_out_contrast_ratio"] < B.SECONDARY_CONTRAST
    stronger = detect(field([(60.0, 6 * D, 0.3, CENTRE, None), (122.0, 6 * D, 0.1, CENTRE, None)], seed=3))
    assert stronger["left_out_contrast_ratio"] > weak["left_out_contrast_ratio"]
    both = detect(field([(60.0, 6 * D, 0.3, CENTRE, None), (122.0, 6 * D, 0.15, CENTRE, None)], seed=3))
    assert both["count"] == 2 and both["left_out_contrast_ratio"] is None
    assert both["bands"][1]["contrast"] / both["bands"][0]["contrast"] >= B.SECONDARY_CONTRAST
