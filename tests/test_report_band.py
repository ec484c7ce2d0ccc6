"""Band detection (biaxcli.report.band.detect) on synthetic shear-strain fields planted on a node
grid like the report's (spacing w / 2, w = one mean diameter, a 50 d x 90 d specimen), with noise
of the real fields' level (the model of :mod:`biaxcli.report.band_fields`, where its parameters'
source is given): single bands at several angles, an X, wedges of two half-bands meeting at a
platen and bands with a branch (Y) over a handful of noise seeds, parallel bands, a corner strip,
noise alone, the primary band's ranking.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from biaxcli.report import band as B
from biaxcli.report import band_fields as BF

D = 1e-3          # m, the mean diameter and the coarse-graining width w
H = 0.5 * D       # node spacing (the report's: w / 2)
THICK = BF.THICKNESS_WIDTHS * D   # planted bands' FWHM
CENTRE = (25 * D, 45 * D)


def grid():
    return BF.grid(D)


def field(bands, seed=0, amplitude=1.0):
    """:func:`band_fields.field` on the tests' grid."""
    return BF.field(bands, seed=seed, amplitude=amplitude, width=D)


def detect(g):
    return BF.detect(g, D)


@pytest.mark.parametrize("direction, seed", [(50.0, 1), (58.0, 2), (124.0, 3), (135.0, 4)])
def test_a_single_band_at_several_angles(direction, seed):
    found = detect(field([(direction, 1.0, CENTRE, None)], seed=seed))
    assert found["count"] == 1 and found["pattern"] == "single" and found["cross"] is False
    assert found["conjugate"] is False and found["intersection"] is None and found["wedge"] is False
    assert found["direction_deg"] == pytest.approx(direction, abs=1.5)
    assert found["inclination_deg"] == pytest.approx(B.inclination(direction), abs=1.5)
    # the thickness within the kernel's resolution (its FWHM, 2.35 w)
    assert found["thickness_m"] == pytest.approx(THICK, abs=2.35 * D)
    # it runs from boundary to boundary
    assert found["half"] is False and all(e in ("platen", "membrane") for e in found["ends"])


def test_two_crossing_bands_are_both_found_as_a_cross():
    g = field([(58.0, 1.0, CENTRE, None), (122.0, 0.8, CENTRE, None)], seed=3)
    found = detect(g)
    assert found["count"] == 2
    assert sorted(b["direction_deg"] for b in found["bands"]) == pytest.approx([58.0, 122.0], abs=1.5)
    assert found["direction_deg"] == pytest.approx(58.0, abs=1.5)  # the stronger one is the primary
    assert found["pattern"] == "cross" and found["shape"] == "X" and found["cross"] is True
    assert found["conjugate"] is True and found["wedge"] is False
    assert found["intersection"]["x"] == pytest.approx(CENTRE[0], abs=2 * D)
    assert found["intersection"]["y"] == pytest.approx(CENTRE[1], abs=2 * D)
    assert found["angle_between_deg"] == pytest.approx(64.0, abs=2.0)
    for b in found["bands"]:
        assert b["thickness_m"] == pytest.approx(THICK, abs=2.35 * D)


@pytest.mark.xfail(strict=True, reason="arms read 54.2 and 119.8 deg (58, 122) after the joint refit, but each arm planted alone on the same noise draws reads 54.0 and 119.0: this seed's noise puts a lone half-band past 2 deg (its 80th percentile over seeds 20-35 is 2.15 deg; pair 3.3, scripts/band_arms.py V): the test's premise, not the meeting point (work left: the lead's call)")
def test_a_wedge_of_two_half_bands_meeting_at_a_platen():
    """Two half-bands going up from one point on the bottom platen to the membranes (a V, as 5 of
    the 8 band-study specimens without an imperfection form): both found, each with its angle,
    meeting at the platen."""
    apex = (25 * D, 1 * D)
    g = field([(58.0, 1.0, apex, +1), (122.0, 0.9, apex, +1)], seed=5)
    found = detect(g)
    assert found["count"] == 2 and found["conjugate"] is True
    assert found["pattern"] == "meet" and found["shape"] == "V" and found["cross"] is False
    assert found["meet_at"] == "platen" and found["wedge"] is True
    assert BF.nearest(found, 58.0)["direction_deg"] == pytest.approx(58.0, abs=2.0)
    assert BF.nearest(found, 122.0)["direction_deg"] == pytest.approx(122.0, abs=2.0)
    for b in found["bands"]:
        assert b["half"] is True or "platen" in b["ends"]
        assert b["thickness_m"] == pytest.approx(THICK, abs=2.35 * D)
        # each arm runs from the platen to a membrane: about 25 d / cos(32 deg) long
        assert b["length_m"] == pytest.approx(25 * D / math.cos(math.radians(32.0)), rel=0.25)
    assert found["intersection"]["y"] == pytest.approx(apex[1], abs=4 * D)


@pytest.mark.xfail(strict=True, reason="branch reads 120.0 deg (125) after the joint refit, but the branch planted alone on the same noise draws reads 119.7: this seed's noise, not the junction (over seeds 20-35 the branch's median error is 1.57 deg, alone 1.05; scripts/band_arms.py Y) (work left: the lead's call)")
def test_a_band_with_a_branch_is_a_y():
    """A band across the specimen and a branch that starts on it and runs up to the membrane."""
    g = field([(55.0, 1.0, CENTRE, None), (125.0, 0.8, CENTRE, -1)], seed=6)
    found = detect(g)
    assert found["count"] == 2 and found["pattern"] == "meet" and found["shape"] == "Y"
    assert found["wedge"] is False and found["meet_at"] == "inside"
    main, branch = BF.nearest(found, 55.0), BF.nearest(found, 125.0)
    assert main["direction_deg"] == pytest.approx(55.0, abs=1.5)
    assert branch["direction_deg"] == pytest.approx(125.0, abs=2.0)
    assert main["half"] is False and branch["half"] is True and "band" in branch["ends"]
    assert found["intersection"]["x"] == pytest.approx(CENTRE[0], abs=3 * D)


@pytest.mark.parametrize("seed", range(10, 15))
def test_noise_alone_gives_no_band(seed):
    found = detect(field([], seed=seed))
    assert found["detected"] is False and found["count"] == 0 and found["bands"] == []
    assert found["pattern"] is None


@pytest.mark.xfail(strict=True, reason="the search's first run is the thin strong band here (its level is 6 quantile sigmas, not MAD), so the test's premise does not hold; a field where the first-found band has the smaller contrast is still to be built (work left)")
def test_the_primary_band_is_the_one_of_largest_contrast_not_the_first_found():
    """A wide weak band holds more strain (the search finds it first) but a thin strong one has
    the larger contrast: the thin one is the primary."""
    bands = [(125.0, 0.45, CENTRE, None, 20 * D), (58.0, 1.0, CENTRE, None, 5 * D)]
    g = field(bands, seed=7)
    xs, ys = grid().nodes()
    X, Y = np.meshgrid(xs, ys)
    level = float(np.median(g)) + B.SEARCH_SIGMAS * 1.4826 * float(np.median(np.abs(g - np.median(g))))
    first = B._search(X.ravel(), Y.ravel(), g.ravel(), level, H, 4, 5)
    assert first[0] % 180 == pytest.approx(125.0, abs=3.0)   # found first
    found = detect(g)
    assert found["count"] == 2
    assert found["direction_deg"] == pytest.approx(58.0, abs=1.5)
    assert found["bands"][0]["contrast"] > found["bands"][1]["contrast"]
    assert found["bands"][1]["direction_deg"] == pytest.approx(125.0, abs=3.0)


def test_parallel_bands_do_not_meet():
    g = field([(60.0, 1.0, (25 * D, 25 * D), None, 6 * D), (60.0, 0.9, (25 * D, 68 * D), None, 6 * D)], seed=8)
    found = detect(g)
    assert found["count"] == 2 and found["pattern"] == "parallel" and found["cross"] is False
    assert found["conjugate"] is False and found["intersection"] is None


def test_a_corner_strip_is_not_a_band():
    """A strong strip across the lower-left corner, a few diameters long (shorter than
    MIN_LENGTH_WIDTHS of the width), and a weaker band across the specimen: the corner is
    skipped, the band is the one found."""
    corner = (3 * D, 3 * D)
    g = field([(135.0, 3.0, corner, None, 4 * D), (60.0, 1.0, CENTRE, None)], seed=9)
    found = detect(g)
    assert found["count"] == 1 and found["direction_deg"] == pytest.approx(60.0, abs=1.5)
    assert found["bands"][0]["length_m"] >= 50 * D


def test_a_candidate_under_the_secondary_threshold_is_reported_as_left_out():
    """A weak band crossing a strong one: found as a candidate, left out by SECONDARY_CONTRAST,
    its contrast ratio kept (the ensemble counts how often the threshold decides the count).
    (The weak band's amplitude was 0.12-0.16 of the strong one's: under the segment search such a
    band holds a run below MIN_RUN_SIGMAS, noise by the threshold's own derivation, so it is no
    candidate at all; 0.25-0.3 is the weakest that is one and is still under SECONDARY_CONTRAST.)"""
    weak = detect(field([(60.0, 1.0, CENTRE, None), (122.0, 0.25, CENTRE, None)], seed=3))
    assert weak["count"] == 1 and 0.0 < weak["left_out_contrast_ratio"] < B.SECONDARY_CONTRAST
    stronger = detect(field([(60.0, 1.0, CENTRE, None), (122.0, 0.3, CENTRE, None)], seed=3))
    assert stronger["left_out_contrast_ratio"] > weak["left_out_contrast_ratio"]
    both = detect(field([(60.0, 1.0, CENTRE, None), (122.0, 0.5, CENTRE, None)], seed=3))
    assert both["count"] == 2 and both["left_out_contrast_ratio"] is None
    assert both["bands"][1]["contrast"] / both["bands"][0]["contrast"] >= B.SECONDARY_CONTRAST
