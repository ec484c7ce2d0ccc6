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


#: the noise seeds of the V and Y ensembles: a fixed range, after scripts/band_arms.py's 20-35
ENSEMBLE_SEEDS = range(40, 46)


def signed_error(found_deg, planted_deg, other_deg):
    """found - planted (deg, modulo 180), positive toward the other band's direction ``other_deg``
    (a pull of one line toward the other where they meet reads positive)."""
    toward = 1.0 if (other_deg - planted_deg) % 180.0 < 90.0 else -1.0
    return toward * ((found_deg - planted_deg + 90.0) % 180.0 - 90.0)


def pair_and_alone(bands, seed):
    """(the detection of the pair, [each band's signed error in the pair], [the same band's
    signed error planted alone on the same noise draws: the other's amplitude 0, so the field's
    random numbers are unchanged])."""
    truth = [b[0] for b in bands]
    found = detect(field(bands, seed=seed))
    pair, alone = [], []
    for i, (p, o) in enumerate(zip(truth, truth[::-1])):
        pair.append(signed_error(BF.nearest(found, p)["direction_deg"], p, o) if found["bands"] else math.nan)
        lone = detect(field([b if j == i else (b[0], 0.0, *b[2:]) for j, b in enumerate(bands)], seed=seed))
        alone.append(signed_error(BF.nearest(lone, p)["direction_deg"], p, o) if lone["bands"] else math.nan)
    return found, pair, alone


def assert_no_added_bias(pair, alone):
    """Over the seeds, for each band: the mean of (pair - alone) signed errors lies within two
    standard errors of the lone band's own scatter, 2 sd(alone) / sqrt(n) (sd over the seeds of the
    lone band's signed error; n seeds).  The rule: the joint fit may move an arm by what one
    arm's fit scatters anyway against this noise, not systematically beyond the precision with
    which n lone draws fix their own mean.  And each band's angle in the pair: the median over the
    seeds of |error| within ARM_TOLERANCE."""
    pair, alone = np.asarray(pair), np.asarray(alone)
    n = pair.shape[0]
    for k in range(pair.shape[1]):
        tol = 2.0 * float(np.std(alone[:, k], ddof=1)) / math.sqrt(n)
        shift = float(np.mean(pair[:, k] - alone[:, k]))
        assert abs(shift) <= tol, (k, shift, tol, pair[:, k], alone[:, k])
        assert float(np.median(np.abs(pair[:, k]))) <= ARM_TOLERANCE, (k, pair[:, k])


#: deg: the bound the single-draw V and Y tests had on each arm, held here by the seeds' median
ARM_TOLERANCE = 2.0


def test_wedges_of_two_half_bands_meeting_at_a_platen():
    """Two half-bands going up from one point on the bottom platen to the membranes (a V, as most
    of the band study's specimens without an imperfection form), over ENSEMBLE_SEEDS: on every
    seed both are found, as a V meeting at the platen (a wedge), not crossing, each arm on its
    side (one rising to the right, one to the left); over the seeds the joint fit adds no bias
    beyond a lone arm's scatter (:func:`assert_no_added_bias`)."""
    apex = (25 * D, 1 * D)
    bands = [(58.0, 1.0, apex, +1), (122.0, 0.9, apex, +1)]
    pair, alone = [], []
    for seed in ENSEMBLE_SEEDS:
        found, p, a = pair_and_alone(bands, seed)
        assert found["count"] == 2 and found["conjugate"] is True, seed
        assert found["pattern"] == "meet" and found["shape"] == "V" and found["cross"] is False, seed
        assert found["meet_at"] == "platen" and found["wedge"] is True, seed
        assert BF.nearest(found, 58.0)["direction_deg"] < 90.0 < BF.nearest(found, 122.0)["direction_deg"], seed
        assert all(b["half"] is True for b in found["bands"]), seed
        assert found["intersection"]["y"] == pytest.approx(apex[1], abs=THICK), seed
        pair.append(p)
        alone.append(a)
    assert_no_added_bias(pair, alone)


def test_bands_with_a_branch_are_a_y():
    """A band across the specimen and a branch that starts on it and runs up to the membrane, over
    ENSEMBLE_SEEDS: on every seed a Y meeting inside, not crossing, the main band whole and the
    branch a half-band ending on it, each on its side; over the seeds the joint fit adds no bias
    beyond the lone band's scatter (:func:`assert_no_added_bias`)."""
    bands = [(55.0, 1.0, CENTRE, None), (125.0, 0.8, CENTRE, -1)]
    pair, alone = [], []
    for seed in ENSEMBLE_SEEDS:
        found, p, a = pair_and_alone(bands, seed)
        assert found["count"] == 2 and found["pattern"] == "meet" and found["shape"] == "Y", seed
        assert found["cross"] is False and found["wedge"] is False and found["meet_at"] == "inside", seed
        main, branch = BF.nearest(found, 55.0), BF.nearest(found, 125.0)
        assert main is not branch and main["direction_deg"] < 90.0 < branch["direction_deg"], seed
        assert main["half"] is False and branch["half"] is True and "band" in branch["ends"], seed
        pair.append(p)
        alone.append(a)
    assert_no_added_bias(pair, alone)


@pytest.mark.parametrize("seed", range(10, 15))
def test_noise_alone_gives_no_band(seed):
    found = detect(field([], seed=seed))
    assert found["detected"] is False and found["count"] == 0 and found["bands"] == []
    assert found["pattern"] is None


def test_the_primary_band_is_the_one_of_largest_contrast_not_the_first_found():
    """A long weak band (amplitude 0.4, from platen to platen) holds more strain above the search
    level than a short strong one beside it (amplitude 1, 5 w thick, 0.6 W long, parallel), so
    the search finds the long one first (a run's score grows with its length, a contrast does
    not); the short one has the larger contrast: it is the primary, the long one second."""
    long_band = (75.0, 0.4, (35 * D, 45 * D), None)
    short = BF.Planted(75.0, 1.0, (12 * D, 45 * D), thickness=5 * D, length=30 * D)
    g = field([long_band, short], seed=7)
    xs, ys = grid().nodes()
    X, Y = np.meshgrid(xs, ys)
    background, sigma = B._background(g.ravel())
    first = B._candidate(X.ravel(), Y.ravel(), g.ravel(), sigma, background + B.SEARCH_SIGMAS * sigma, H, D)
    assert first["t1"] - first["t0"] > 80 * D   # the long band is found first
    found = detect(g)
    assert found["count"] == 2 and found["pattern"] == "parallel"
    primary, second = found["bands"]
    assert primary["length_m"] == pytest.approx(30 * D, abs=THICK) and second["length_m"] > 80 * D
    assert primary["contrast"] > second["contrast"] > B.SECONDARY_CONTRAST * primary["contrast"]
    assert found["direction_deg"] == pytest.approx(75.0, abs=3.0)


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
