"""Shear-band detection from a local shear-strain field (physics only, no I/O).

The field is the coarse-grained maximum shear strain gamma on a node grid
(:func:`biaxcli.report.fields.cg_fields`, spacing h = w / 2 for a kernel width w), inside the
specimen.  A band is a straight strip where gamma is larger than around it; it may run from
boundary to boundary, or be a half-band that ends at a platen, at a membrane or at another band
(the V of a wedge at a platen, the branch of a Y).  So the search is over segments, not lines:

1. background (:func:`_background`): the median and sigma of the strain outside the bands, read
   from the 10th and 25th percentiles of the nodes as those of a normal distribution (bands can
   hold half the nodes); the search level is that median + :data:`SEARCH_SIGMAS` sigma; both
   re-read from the nodes left after a band's footprint is removed (the first band's flanks lift
   the quantiles: an X's second band was measured against a sigma five times the noise's);
2. search (:func:`_search`): for every direction (:data:`ANGLE_STEP` deg, then
   :data:`ANGLE_REFINE` around the best), the nodes binned h across and h along the lines, summed
   across a strip of :data:`MIN_THICKNESS_WIDTHS` w (the thinnest band); along each strip the
   run of stations holding the most strain above the level (Kadane's maximum subarray,
   :func:`_runs`), which may not cross more than :data:`GAP_WIDTHS` w below the level (the
   kernel's FWHM: a shorter dip is not resolved) -- so two arms of a V, or an arm and a strained
   platen zone, are not bridged into one line.  A run holding less than :data:`MIN_RUN_SIGMAS`
   background sigmas x nodes is noise: none is detected;
3. measure (:func:`_candidate`): the profile across the run's stretch only (a half-band is not
   diluted by the rest of its line): thickness = full width at half height above the profile's
   median, centre midway between those points; the extent along the line where the centre strip
   holds strain above median + :data:`EXTENT_LEVEL` x the peak's excess (with the same gap rule):
   the band's end points; the direction refined by a straight-line fit through the centre line
   over that extent, repeated until the direction settles within :data:`ANGLE_REFINE` (at most
   :data:`REFINE_PASSES` passes); once two bands are found that touch, their centre lines
   are refitted jointly (:func:`_refit_arms`, :func:`_refit_joint`): each node's strain shared
   between the two in proportion to each band's Gaussian model there, each stretch reaching the
   meeting point, a Theil-Sen slope through the station centroids -- near that point the other
   band's strain otherwise pulls each line toward the other;
4. accept: localised (peak over median above :data:`LOCALISATION_RATIO` x median), at least
   :data:`MIN_THICKNESS_WIDTHS` w thick, else the search stops.  A run shorter than
   :data:`MIN_LENGTH_WIDTHS` of the specimen's width (a corner strip, or a blob too short for its
   direction to be read), or whose profile does not
   fall below half height on one side (a strip along a platen or membrane, whose other flank is
   the boundary), is not a band: the lines through it are left out of the next searches.  A band's
   footprint (its segment widened by a thickness each way) is removed and the search repeated,
   up to :data:`MAX_BANDS` bands of :data:`MAX_CANDIDATES` candidates;
5. the bands are ranked by contrast (peak over median of the profile over the band's stretch,
   minus 1): the **primary band is the one of largest contrast**; a further band must reach
   :data:`SECONDARY_CONTRAST` of it;
6. each end is classified (:func:`_end_kinds`: "platen", "membrane", "band", "inside") and two
   bands form a :func:`pattern`: ``cross`` (X), ``meet`` (Y or V, with ``wedge`` a V at a
   platen), ``parallel`` or ``apart``.

Thresholds and where they come from.  The thresholds are read from planted fields only (no real
run): :mod:`biaxcli.report.band_fields` (known bands on the log-normal strain noise measured on
the band study's runs); ``scripts/band_thresholds.py`` prints the tables, copied with the command
into docs/report.md, "Band detection":

* MIN_RUN_SIGMAS = 5000: 3.6 times the largest run that noise alone holds (1,401 at
  SEARCH_SIGMAS = 6, 30 noise fields) and 2.2 times below the weakest planted band's (10,860;
  30 bands of a quarter of the real bands' amplitude);
* SEARCH_SIGMAS = 6: not decided by the sweep -- over k = 3-8 the noise/planted separation of the
  runs grows slowly (6.1 to 8.5 times) and the detector's count on those fields does not change
  (no noise field with a band, the same planted fields with their one band at every k); the
  lower-quartile sigma under-reads a log-normal's upper tail (7.5 % of noise nodes lie above 6
  sigma), hence more than 3;
* EXTENT_LEVEL = 0.35: of 0.15-0.5, the level at which the end of a planted half-band ending
  inside the specimen is found with the least mean bias over 30 seeds (+0.04 w; 0.25 read it
  0.56 w too far out), against the planted end where its amplitude is half (the FWHM rule);
* MIN_LENGTH_WIDTHS = 0.5: the shortest planted segment (from a platen into the specimen, a
  wedge's arm that stops short; 10 w thick, a real band's amplitude) whose direction is read
  within 10 deg in at least 90 % of 30 seeds (0.45: 83 %), noise-only fields giving no segment at
  it: a shorter candidate is a blob as much as a band, its inclination a draw of the noise;
* GAP_WIDTHS = 2.35, the Gaussian kernel's FWHM (a shorter dip is not resolved);
  MIN_THICKNESS_WIDTHS = 2 (a peak narrower than the kernel's own spread is an artefact);
  LOCALISATION_RATIO = 1 (the peak at least twice its profile's median).

:func:`thresholds` runs the detection with other values (how a count depends on one: the band
study page detects its runs again at each threshold's neighbours, docs/shear-bands.md).

The thickness is resolved for bands wider than about three kernel widths; a thinner band reads
as about 2.4 kernel widths (the FWHM of the kernel itself).  The inclination is reported from
the minor principal stress direction, which is horizontal in the biaxial test (sigma_3 = the
confining stress, along x): inclination = alpha folded into [0, 90] deg.
"""

from __future__ import annotations

import math
from contextlib import contextmanager

import numpy as np
from numba import njit

ANGLE_STEP = 1.0
ANGLE_REFINE = 0.1
MIN_BIN_FRACTION = 0.3
SEARCH_SIGMAS = 6.0
LOCALISATION_RATIO = 1.0
MAX_BANDS = 2
MIN_THICKNESS_WIDTHS = 2.0
SECONDARY_CONTRAST = 0.2
REFINE_PASSES = 12
MIN_LENGTH_WIDTHS = 0.5
MAX_CANDIDATES = 6
MIN_RUN_SIGMAS = 5000.0
GAP_WIDTHS = 2.35
EXTENT_LEVEL = 0.35

#: the module constants :func:`thresholds` may set
THRESHOLDS = ("SEARCH_SIGMAS", "MIN_RUN_SIGMAS", "MIN_LENGTH_WIDTHS", "EXTENT_LEVEL", "SECONDARY_CONTRAST",
              "LOCALISATION_RATIO", "MIN_THICKNESS_WIDTHS", "GAP_WIDTHS")


@contextmanager
def thresholds(**values):
    """Within the block, :func:`detect` runs with these thresholds (names of :data:`THRESHOLDS`)
    in place of the module's (restored after; one process, not thread-safe): how a count
    depends on a threshold, on planted fields (scripts/band_thresholds.py) or on stored runs
    (:func:`biaxcli.report.ensemble.recount`)."""
    unknown = sorted(set(values) - set(THRESHOLDS))
    if unknown:
        raise ValueError(f"band.thresholds: {', '.join(unknown)} not one of {', '.join(THRESHOLDS)}")
    old = {k: globals()[k] for k in values}
    globals().update(values)
    try:
        yield
    finally:
        globals().update(old)


def profile(x: np.ndarray, y: np.ndarray, g: np.ndarray, alpha_deg: float, h: float):
    """Mean of ``g`` across lines of direction ``alpha_deg``: (s bin centres [b] m, means [b],
    valid [b] bool); points x, y, g [k], bins of width ``h`` (m)."""
    a = math.radians(alpha_deg)
    s = -math.sin(a) * x + math.cos(a) * y
    lo = s.min()
    b = np.floor((s - lo) / h).astype(np.int64)
    nb = int(b.max()) + 1
    cnt = np.bincount(b, minlength=nb)
    tot = np.bincount(b, weights=g, minlength=nb)
    valid = cnt >= MIN_BIN_FRACTION * cnt.max()
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = tot / cnt
    return lo + (np.arange(nb) + 0.5) * h, mean, valid


def _score(mean: np.ndarray, valid: np.ndarray) -> tuple[float, int, float, float]:
    """(peak - median, index of the peak, median, robust sigma) of a profile's valid bins."""
    v = mean[valid]
    if v.size < 5:
        return -math.inf, -1, math.nan, math.nan
    med = float(np.median(v))
    sigma = 1.4826 * float(np.median(np.abs(v - med)))
    k = int(np.flatnonzero(valid)[np.argmax(v)])
    return float(mean[k]) - med, k, med, sigma


def _half_width(s: np.ndarray, mean: np.ndarray, valid: np.ndarray, k: int, level: float) -> tuple[float, float]:
    """(left, right) s where the profile falls below ``level`` on each side of bin ``k``
    (linear interpolation; the last valid bin where it never does)."""
    return _flanks(s, mean, valid, k, level)[:2]


def _flanks(s, mean, valid, k, level) -> tuple[float, float, bool]:
    """(left, right, closed) of :func:`_half_width`; ``closed``: the profile falls below ``level``
    on both sides (False when one side runs to the profile's end: a strip along the specimen's
    edge, whose other flank is the boundary itself)."""
    def walk(step):
        j = k
        while True:
            nxt = j + step
            if nxt < 0 or nxt >= mean.size or not valid[nxt]:
                return s[j], False
            if mean[nxt] < level:
                t = (mean[j] - level) / (mean[j] - mean[nxt])
                return s[j] + t * (s[nxt] - s[j]), True
            j = nxt
    (left, lc), (right, rc) = walk(-1), walk(1)
    return left, right, lc and rc


def clip_line(point, direction, bounds):
    """End points [(x, y), (x, y)] of the line through ``point`` along ``direction`` inside the
    rectangle ``bounds = (x0, x1, y0, y1)`` (None when it misses it)."""
    (px, py), (dx, dy) = point, direction
    x0, x1, y0, y1 = bounds
    lo, hi = -math.inf, math.inf
    for p, d, a, b in ((px, dx, x0, x1), (py, dy, y0, y1)):
        if abs(d) < 1e-15:
            if not a <= p <= b:
                return None
            continue
        t0, t1 = sorted(((a - p) / d, (b - p) / d))
        lo, hi = max(lo, t0), min(hi, t1)
    if lo > hi:
        return None
    return [[float(px + lo * dx), float(py + lo * dy)], [float(px + hi * dx), float(py + hi * dy)]]


def inclination(alpha_deg: float) -> float:
    """A band direction (deg, [0, 180) from +x) as its inclination from the horizontal minor
    principal stress direction, [0, 90] deg."""
    a = alpha_deg % 180.0
    return a if a <= 90.0 else 180.0 - a




@njit(cache=True)
def _runs(tot, cnt, level, gap):
    """For each row i of station sums ``tot`` [ns, nt] and node counts ``cnt`` [ns, nt]: the
    contiguous run of stations j0..j1 that maximises sum(tot - level cnt), the strain above
    ``level`` that the run holds (Kadane's maximum-subarray scan), where the run may not cross
    more than ``gap`` stations in a row below ``level`` (two bands in line, or a band and a strained
    platen zone, are not bridged); empty stations (outside the specimen, or another band's
    footprint) are skipped.  Returns (score [ns], j0 [ns], j1 [ns]); -inf, -1, -1 for a row with
    no node."""
    ns, nt = tot.shape
    score = np.full(ns, -np.inf)
    j0 = np.full(ns, -1, dtype=np.int64)
    j1 = np.full(ns, -1, dtype=np.int64)
    for i in range(ns):
        run = 0.0
        start = -1
        below = 0
        for j in range(nt):
            if cnt[i, j] == 0:
                continue
            v = tot[i, j] - level * cnt[i, j]
            below = below + 1 if v < 0.0 else 0
            if start < 0 or run <= 0.0 or below > gap:
                run = v
                start = j
                if below > gap:
                    below = 0
                    run = 0.0
                    start = -1
                    continue
            else:
                run += v
            if run > score[i]:
                score[i] = run
                j0[i] = start
                j1[i] = j
    return score, j0, j1


def _axes(alpha_deg: float):
    a = math.radians(alpha_deg)
    return (math.cos(a), math.sin(a)), (-math.sin(a), math.cos(a))


def _coords(x, y, alpha_deg):
    """(s across, t along) the lines of direction ``alpha_deg`` (m)."""
    (dx, dy), (nx, ny) = _axes(alpha_deg)
    return nx * x + ny * y, dx * x + dy * y


def _strongest_run(x, y, g, alpha, level, h, window, gap, excluded=()):
    """(score, s centre m, t0 m, t1 m) of the strongest run along the lines of direction
    ``alpha``: nodes binned h x h across (s) and along (t), summed across ``window`` bins, the
    run of stations holding the most strain above ``level`` (:func:`_runs`)."""
    s, t = _coords(x, y, alpha)
    s0, t0 = s.min(), t.min()
    i = np.floor((s - s0) / h).astype(np.int64)
    j = np.floor((t - t0) / h).astype(np.int64)
    ns, nt = int(i.max()) + 1, int(j.max()) + 1
    tot = np.bincount(i * nt + j, weights=g, minlength=ns * nt).reshape(ns, nt)
    cnt = np.bincount(i * nt + j, minlength=ns * nt).reshape(ns, nt).astype(np.float64)
    if ns > window:   # sums over `window` bins across: a strip of the thinnest band's width
        ct = np.cumsum(np.vstack([np.zeros((1, nt)), tot]), axis=0)
        cc = np.cumsum(np.vstack([np.zeros((1, nt)), cnt]), axis=0)
        tot, cnt = ct[window:] - ct[:-window], cc[window:] - cc[:-window]
    score, j0, j1 = _runs(tot, cnt, level, gap)
    w = min(window, ns)
    centres = s0 + (np.arange(score.size) + 0.5 * w) * h
    (_, _), (nx, ny) = _axes(alpha)
    for a, (px, py), half_s, half_a in excluded:   # lines through a strip that was not a band
        if abs((alpha - a + 90.0) % 180.0 - 90.0) <= half_a:
            score[np.abs(centres - (nx * px + ny * py)) <= half_s] = -np.inf
    k = int(np.argmax(score))
    if not np.isfinite(score[k]) or score[k] <= 0:
        return -math.inf, 0.0, 0.0, 0.0
    return float(score[k]), float(centres[k]), t0 + j0[k] * h, t0 + (j1[k] + 1) * h


def _search(x, y, g, level, h, window, gap, excluded=()):
    """(alpha deg, s centre, t0, t1, score) of the strongest run over all directions: a scan
    every :data:`ANGLE_STEP` deg, then every :data:`ANGLE_REFINE` deg around the best."""
    def scan(angles):
        return max((_strongest_run(x, y, g, a, level, h, window, gap, excluded) + (float(a),) for a in angles),
                   key=lambda r: r[0])
    best = scan(np.arange(0.0, 180.0, ANGLE_STEP))
    # not wrapped to [0, 180): the stretch t0-t1 is along this alpha's own t axis
    best = scan(np.arange(best[4] - ANGLE_STEP, best[4] + ANGLE_STEP + 1e-9, ANGLE_REFINE))
    score, sc, t0, t1, alpha = best
    return alpha, sc, t0, t1, score


def _extent(x, y, g, alpha, s_centre, thickness, level, h, gap):
    """(t0, t1) m: the run along the band's centre strip (its nodes within half a thickness of
    the centre line, stations of one node spacing) that holds the most strain above ``level``
    (the band's half-height level): where the band starts and ends along its line."""
    s, t = _coords(x, y, alpha)
    near = np.abs(s - s_centre) <= max(0.5 * thickness, h)
    if not np.any(near):
        return None
    tn = t[near]
    lo = tn.min()
    j = np.floor((tn - lo) / h).astype(np.int64)
    tot = np.bincount(j, weights=g[near])[None, :]
    cnt = np.bincount(j).astype(np.float64)[None, :]
    score, j0, j1 = _runs(tot, cnt, level, gap)
    if not score[0] > 0:
        return None
    return lo + j0[0] * h, lo + (j1[0] + 1) * h


def _refine(x, y, g, alpha, s_centre, thickness, background, h, t0, t1, line=False, share=None, robust=False):
    """The band's direction (deg) from its centre line between t0 and t1 along it: in stations
    one thickness long (at least 4 node spacings), the centroid across it of the strain above
    the background within a thickness of the centre; a weighted straight-line fit through the
    centroids of the stations whose window lies wholly in the specimen (the ends, cut by its
    edges, left out) turns ``alpha`` by its slope.  (The profile's peak alone is flat within about
    thickness / length of the true direction.)  ``share`` [k]: the fraction of each node's strain
    that is this band's (where two bands meet, :func:`_refit_joint`); ``robust``: the slope is
    Theil-Sen's (:func:`_theil_sen`) instead of least squares'.  With ``line``: (alpha, s centre
    of the fitted line in the new direction's axes)."""
    s, t = _coords(x, y, alpha)
    near = (np.abs(s - s_centre) < 0.5 * thickness) & (t >= t0) & (t <= t1)
    same = (alpha, s_centre) if line else alpha
    w = np.where(near, np.maximum(g - background, 0.0), 0.0)
    if share is not None:
        w = w * share
    if not np.any(w > 0):
        return same
    # stations of 4 node spacings: stations a thickness long left a half-band only 2-3 wholly
    # inside the specimen, whose centroids' scatter turned the fit by 1-2 deg
    step = 4.0 * h
    st = np.floor((t - t.min()) / step).astype(np.int64)
    W = np.bincount(st, weights=w)
    # only stations whose window lies wholly in the specimen: one cut by its edge (the band's
    # ends) loses nodes on one side and pulls the centroid sideways
    nodes = np.bincount(st, weights=near.astype(float))
    keep = (nodes >= 0.95 * nodes.max()) & (W > 0)
    if np.count_nonzero(keep) < 3:
        return same
    tc = np.bincount(st, weights=w * t)[keep] / W[keep]
    sc = np.bincount(st, weights=w * s)[keep] / W[keep]
    wk = W[keep]
    tm, sm = np.average(tc, weights=wk), np.average(sc, weights=wk)
    den = float(np.sum(wk * (tc - tm) ** 2))
    if not den > 0:
        return same
    # the line goes through the weighted centroid; its slope from the stations
    slope = _theil_sen(tc, sc) if robust else float(np.sum(wk * (tc - tm) * (sc - sm)) / den)
    new = alpha + math.degrees(math.atan(slope))   # not wrapped: t0, t1 keep their sense
    if not line:
        return new
    (dx, dy), (nx, ny) = _axes(alpha)
    (_, _), (mx, my) = _axes(new)
    px, py = tm * dx + sm * nx, tm * dy + sm * ny   # the fitted line's centroid (m)
    return new, mx * px + my * py


def _theil_sen(t, s) -> float:
    """The Theil-Sen slope of the points (t [k], s [k]): the median of the slopes of all pairs
    (Sen 1968, J. Am. Stat. Assoc. 63: 1379); one station pulled aside by the other band, or by
    the noise, turns it less than a least-squares slope."""
    i, j = np.triu_indices(t.size, 1)
    dt = t[j] - t[i]
    ok = np.abs(dt) > 0
    return float(np.median((s[j] - s[i])[ok] / dt[ok]))


def _measure(x, y, g, alpha, t0, t1, h):
    """The profile across the lines of direction ``alpha`` of the nodes between t0 and t1 along
    them (the band's stretch: a half-band is not diluted by the rest of its line): None when it
    has no peak, else (excess, med, sigma, thickness, s centre, closed: both flanks
    inside, :func:`_flanks`)."""
    s, t = _coords(x, y, alpha)
    sel = (t >= t0) & (t <= t1)
    if np.count_nonzero(sel) < 25:
        return None
    sb, mean, valid = profile(x[sel], y[sel], g[sel], alpha, h)
    excess, k, med, sigma = _score(mean, valid)
    if k < 0:
        return None
    left, right, closed = _flanks(sb, mean, valid, k, med + 0.5 * excess)
    return excess, med, sigma, float(right - left), 0.5 * (left + right), closed


def _background(g) -> tuple[float, float]:
    """(median, sigma) of the strain outside the bands, from the lower quartile of the nodes only
    (bands can hold half the nodes, which would lift a plain median): the 10th and 25th
    percentiles read as those of a normal distribution, sigma = (P25 - P10) / 0.6071 and median =
    P25 + 0.6745 sigma."""
    p10, p25 = np.percentile(g, [10.0, 25.0])
    sigma = float(p25 - p10) / 0.6071
    return float(p25) + 0.6745 * sigma, sigma


def _localised(m) -> bool:
    """The stretch's profile peaks above its median by :data:`LOCALISATION_RATIO` times it."""
    excess, med, sigma = m[0], m[1], m[2]
    return excess > LOCALISATION_RATIO * med


def _candidate(x, y, g, noise, level, h, width, excluded=()):
    """One candidate band in the nodes x, y, g: the strongest run (:func:`_search`), then
    passes of measure (:func:`_measure` over its stretch), extent at its half-height
    (:func:`_extent`) and direction (:func:`_refine`) until the direction moves less than
    :data:`ANGLE_REFINE` (at most :data:`REFINE_PASSES`).  None when the search finds
    no run or its profile is not localised; else a dict of alpha, s, t0, t1, thickness, the
    profile's excess, median and sigma."""
    window = max(1, int(round(MIN_THICKNESS_WIDTHS * width / h)))
    gap = max(1, int(round(GAP_WIDTHS * width / h)))
    alpha, sk, t0, t1, score = _search(x, y, g, level, h, window, gap, excluded)
    if not score > MIN_RUN_SIGMAS * noise:
        return None
    def settle(alpha, t0, t1):
        """Measure over the stretch, then its extent: (excess, med, sigma, thickness, s, closed,
        t0, t1), None when the profile is not localised or holds no run."""
        m = _measure(x, y, g, alpha, t0, t1, h)
        if m is None or not _localised(m):
            return None
        ext = _extent(x, y, g, alpha, m[4], m[3], m[1] + EXTENT_LEVEL * m[0], h, gap)
        return None if ext is None else (*m, *ext)

    r = settle(alpha, t0, t1)
    for _ in range(REFINE_PASSES):
        if r is None:
            return None
        # each pass recovers only part of the error (the strip of a thickness cuts a band that
        # leans across it), so passes go on until the direction settles within ANGLE_REFINE
        last, alpha = alpha, _refine(x, y, g, alpha, r[4], r[3], r[1], h, r[6], r[7])
        r = settle(alpha, r[6], r[7])
        if abs(alpha - last) < ANGLE_REFINE:
            break
    if r is None:
        return None
    excess, med, sigma, thickness, sk, closed, t0, t1 = r
    return {"alpha": alpha, "s": sk, "t0": t0, "t1": t1, "thickness": thickness, "excess": excess, "med": med,
            "sigma": sigma, "closed": closed}


def _inside_at(grid, inside, px, py) -> bool:
    """Whether the node nearest (px, py) is in the grid and inside the specimen."""
    i = int(round((px - grid.x0) / grid.dx))
    j = int(round((py - grid.y0) / grid.dy))
    return 0 <= i < grid.nx and 0 <= j < grid.ny and bool(inside[j, i])


def _boundary(grid, inside, end, direction, reach, ylim):
    """What the band's end at ``end`` meets going on along ``direction`` (unit, outward) for
    ``reach`` (m): "platen" or "membrane" when it leaves the specimen within that (a platen when
    the point where it leaves is within ``reach`` of the inside nodes' lowest or highest y,
    ``ylim``), else None."""
    h = min(grid.dx, grid.dy)
    for r in np.arange(0.0, reach + 0.5 * h, 0.5 * h):
        px, py = end[0] + r * direction[0], end[1] + r * direction[1]
        if not _inside_at(grid, inside, px, py):
            return "platen" if py <= ylim[0] + reach or py >= ylim[1] - reach else "membrane"
    return None


def _segment_distance(p, a, b) -> float:
    """Distance from point p to the segment a-b (m)."""
    p, a, b = (np.asarray(v, dtype=float) for v in (p, a, b))
    ab = b - a
    den = float(ab @ ab)
    u = 0.0 if den == 0 else min(1.0, max(0.0, float((p - a) @ ab) / den))
    return float(np.linalg.norm(p - (a + u * ab)))


def _end_kinds(bands, grid, inside, ylim) -> None:
    """Each band's ``ends``: what each end of its ``line`` meets: "platen", "membrane" (it
    reaches the specimen's boundary within one thickness), "band" (it is within the two
    thicknesses of another band's centre segment: their footprints overlap) or "inside" (a
    free end); and ``half`` (it does not run from boundary to boundary)."""
    for b in bands:
        (ax_, ay), (bx, by) = b["line"]
        d = np.array([bx - ax_, by - ay])
        d = d / max(np.linalg.norm(d), 1e-300)
        kinds = []
        for end, out in (((ax_, ay), -d), ((bx, by), d)):
            kind = _boundary(grid, inside, end, out, b["thickness_m"], ylim)
            if kind is None and any(_segment_distance(end, *o["line"]) <= b["thickness_m"] + o["thickness_m"]
                                    for o in bands if o is not b):
                kind = "band"
            kinds.append(kind or "inside")
        b["ends"] = kinds
        b["half"] = not all(k in ("platen", "membrane") for k in kinds)   # and :func:`pattern`'s arms


def empty_result() -> dict:
    """:func:`detect`'s result for a field without a band: every key, none set."""
    return {"detected": False, "count": 0, **{k: None for k in BAND_KEYS}, "bands": [],
            "left_out_contrast_ratio": None, **pattern([], None)}


#: the keys of the primary band copied to the top level of :func:`detect`'s result
BAND_KEYS = ("inclination_deg", "direction_deg", "thickness_m", "thickness_d", "position", "offset_m", "contrast",
             "line", "length_m", "ends", "half")


def detect(grid, shear: np.ndarray, inside: np.ndarray, mean_diameter: float, width: float) -> dict:
    """Shear bands in the field ``shear`` [ny, nx] on the nodes of ``grid`` (a
    :class:`fields.Grid`), over the nodes where ``inside`` [ny, nx] is True; ``width`` (m) is
    the coarse-graining width of the field, ``mean_diameter`` (m) the thickness unit.

    Returns ``detected`` (bool), ``count``, and for the primary band (the largest contrast; None
    when none):
    ``inclination_deg`` (from the horizontal, the minor principal stress direction, [0, 90]),
    ``direction_deg`` (the line's direction, [0, 180) counter-clockwise from +x: below 90 it
    rises to the right), ``thickness_m``, ``thickness_d`` (in mean diameters), ``position``
    {"x", "y"} (m, the point of the centre line nearest the grid's centre), ``offset_m`` (that
    point's signed distance from the grid centre along the band normal), ``contrast`` (peak over
    median of the profile along its stretch, minus 1), ``line`` (the end points of the band's
    centre segment, m), ``length_m`` (its length), ``ends`` (what each end of ``line`` meets:
    "platen", "membrane", "band" or "inside"), ``half`` (not boundary to boundary);
    ``bands``: the same for each band found (largest contrast first), ``left_out_contrast_ratio``
    (the contrast over the primary's of the strongest candidate that :data:`SECONDARY_CONTRAST`
    left out; None when none was), and the :func:`pattern` of the first two.
    """
    xs, ys = grid.nodes()
    X, Y = np.meshgrid(xs, ys)
    ok = inside & np.isfinite(shear)
    x, y, g = X[ok], Y[ok], shear[ok]
    if x.size < 25:
        return empty_result()
    h = min(grid.dx, grid.dy)
    cx, cy = 0.5 * (xs[0] + xs[-1]), 0.5 * (ys[0] + ys[-1])
    # the specimen's width: the median over the grid's rows of the inside nodes' extent (a bulge
    # or a notch at the membrane moves it little)
    rows = np.count_nonzero(ok, axis=1)
    span = float(np.median(rows[rows > 0])) * grid.dx
    found, excluded = [], []
    keep = np.ones(x.size, dtype=bool)
    for _ in range(MAX_CANDIDATES):
        if len(found) == MAX_BANDS or np.count_nonzero(keep) < 25:
            break
        # the background of the nodes left: a band found and removed no longer lifts it
        background, sigma = _background(g[keep])
        level = background + SEARCH_SIGMAS * sigma
        c = _candidate(x[keep], y[keep], g[keep], sigma, level, h, width, excluded)
        if c is None or c["thickness"] < MIN_THICKNESS_WIDTHS * width:
            break
        alpha, sk, t0, t1, thickness = c["alpha"], c["s"], c["t0"], c["t1"], c["thickness"]
        (dx, dy), (nx, ny) = _axes(alpha)
        length = t1 - t0
        if length < MIN_LENGTH_WIDTHS * span or not c["closed"]:
            # a corner strip (short) or a strip along a platen or membrane (one flank is the
            # boundary): not a band; the lines through it are left out of the next searches
            tm = 0.5 * (t0 + t1)
            excluded.append((alpha, (tm * dx + sk * nx, tm * dy + sk * ny), thickness,
                             max(ANGLE_STEP, math.degrees(math.atan2(2.0 * thickness, length)))))
            continue
        s, t = _coords(x, y, alpha)
        # the band's footprint: its centre segment widened by a thickness each way (removed before
        # the next search, so that the next candidate is another band)
        keep &= ~((np.abs(s - sk) <= max(thickness, h)) & (t >= t0 - thickness) & (t <= t1 + thickness))
        found.append(c)
    _refit_arms(found, x, y, g, h)
    bands = []
    for c in found:
        alpha, sk, t0, t1, thickness = c["alpha"], c["s"], c["t0"], c["t1"], c["thickness"]
        (dx, dy), (nx, ny) = _axes(alpha)
        contrast = _stretch_contrast(x, y, g, alpha, sk, thickness, h, t0, t1)
        off = sk - (nx * cx + ny * cy)
        point = (cx + off * nx, cy + off * ny)
        line = [[float(tt * dx + sk * nx), float(tt * dy + sk * ny)] for tt in (t0, t1)]
        if math.cos(math.radians(alpha - alpha % 180.0)) < 0:   # listed along direction_deg
            line.reverse()
        bands.append({"inclination_deg": inclination(alpha), "direction_deg": float(alpha % 180.0),
                      "thickness_m": thickness, "thickness_d": thickness / mean_diameter,
                      "position": {"x": float(point[0]), "y": float(point[1])}, "offset_m": float(off),
                      "contrast": float(contrast) if math.isfinite(contrast) else None, "line": line,
                      "length_m": float(t1 - t0), "_contrast": contrast})
    # the primary band is the one of largest contrast; the others must reach a fraction of it
    bands.sort(key=lambda b: -b["_contrast"])
    ratios = [b["_contrast"] / bands[0]["_contrast"] for b in bands[1:]] \
        if bands and 0 < bands[0]["_contrast"] < math.inf else []
    left_out = [r for r in ratios if r < SECONDARY_CONTRAST]
    bands = [b for b in bands if b["_contrast"] >= SECONDARY_CONTRAST * bands[0]["_contrast"]] if bands else []
    for b in bands:
        del b["_contrast"]
    _end_kinds(bands, grid, ok, (float(y.min()), float(y.max())))
    out = {"detected": bool(bands), "count": len(bands)}
    first = bands[0] if bands else {}
    for key in BAND_KEYS:
        out[key] = first.get(key)
    out["bands"] = bands
    # how near the count came to another: the strongest candidate the secondary threshold left out
    out["left_out_contrast_ratio"] = float(max(left_out)) if left_out else None
    out.update(pattern(bands, (xs[0], xs[-1], ys[0], ys[-1])))
    return out


def _refit_arms(found, x, y, g, h) -> None:
    """For two candidates (dicts of :func:`_candidate`) that touch (their lines meet within the
    sum of their thicknesses beyond both stretches), their centre lines refitted jointly
    (:func:`_refit_joint`): near the point where they meet the other band's strain lies in each
    one's strip and pulled its direction by a few degrees.  In place: alpha, s, t0 and t1 (the
    end points projected on the new line)."""
    if len(found) < 2:
        return
    b1, b2 = found[0], found[1]
    at = _line_intersection(b1["alpha"], b1["s"], b2["alpha"], b2["s"])
    if at is None:
        return
    reach = b1["thickness"] + b2["thickness"]
    for b in (b1, b2):
        (dx, dy), _ = _axes(b["alpha"])
        if not b["t0"] - reach <= dx * at[0] + dy * at[1] <= b["t1"] + reach:
            return   # they do not touch
    _refit_joint(b1, b2, x, y, g, h)


def _band_model(b, x, y, t0, t1):
    """The model of band ``b`` (a dict of :func:`_candidate`) at the nodes x, y [k]: its excess
    times a Gaussian across its centre line of FWHM its thickness, zero beyond t0-t1 (m) along it."""
    s, t = _coords(x, y, b["alpha"])
    sd = b["thickness"] / 2.3548
    return np.where((t >= t0) & (t <= t1), b["excess"] * np.exp(-0.5 * ((s - b["s"]) / sd) ** 2), 0.0)


def _refit_joint(b1, b2, x, y, g, h) -> None:
    """The two touching bands' centre lines fitted jointly: each node's strain shared between
    the two in proportion to each band's model there (:func:`_band_model`, an EM step of a
    two-ridge mixture), then each line refitted (:func:`_refine`, Theil-Sen slope) on its share
    over its stretch extended to the meeting point, and again until both directions settle
    (at most :data:`REFINE_PASSES`).  In place: alpha, s, t0, t1 of ``b1`` and ``b2``.  Where the bands meet, the other band's
    strain no longer pulls a line toward it, and no part of the arm is left out."""
    bands = (b1, b2)
    ends = []
    for b in bands:
        (dx, dy), (nx, ny) = _axes(b["alpha"])
        ends.append([(tt * dx + b["s"] * nx, tt * dy + b["s"] * ny) for tt in (b["t0"], b["t1"])])
    for _ in range(REFINE_PASSES):
        # each stretch reaches the meeting point: the second band's was found on the nodes left
        # after the first's footprint, so it stops short of it by about a thickness
        at = _line_intersection(b1["alpha"], b1["s"], b2["alpha"], b2["s"])
        if at is None:
            return
        spans = []
        for b in bands:
            (dx, dy), _ = _axes(b["alpha"])
            ta = dx * at[0] + dy * at[1]
            spans.append((min(b["t0"], ta), max(b["t1"], ta)))
        m = [_band_model(b, x, y, *sp) for b, sp in zip(bands, spans)]
        tot = m[0] + m[1]
        share = [np.divide(mi, tot, out=np.zeros_like(tot), where=tot > 0) for mi in m]
        moved = 0.0
        for b, e, sh, (t0, t1) in zip(bands, ends, share, spans):
            last = b["alpha"]
            alpha, sk = _refine(x, y, g, b["alpha"], b["s"], b["thickness"], b["med"], h, t0, t1,
                                line=True, share=sh, robust=True)
            (dx, dy), _ = _axes(alpha)
            t0, t1 = sorted(dx * px + dy * py for px, py in e)
            b.update(alpha=alpha, s=sk, t0=t0, t1=t1)
            moved = max(moved, abs(alpha - last))
        if moved < ANGLE_REFINE:
            break


def _line_intersection(a1, s1, a2, s2):
    """(x, y) m where the lines {n(a) . p = s} of directions a1, a2 (deg) meet; None if parallel."""
    (_, _), n1 = _axes(a1)
    (_, _), n2 = _axes(a2)
    m = np.array([n1, n2])
    if abs(np.linalg.det(m)) < 1e-9:
        return None
    return np.linalg.solve(m, [s1, s2])


def _stretch_contrast(x, y, g, alpha, s_centre, thickness, h, t0, t1) -> float:
    """The contrast of the band of direction ``alpha`` (deg) centred at ``s_centre`` between t0
    and t1 along it, in the profile of all nodes of that stretch: the largest bin within half a
    thickness of the centre over the profile's median, minus 1 (a band found after another's
    nodes were removed is measured on the same nodes as the first, so their contrasts compare)."""
    s, t = _coords(x, y, alpha)
    sel = (t >= t0) & (t <= t1)
    sb, mean, valid = profile(x[sel], y[sel], g[sel], alpha, h)
    med = float(np.median(mean[valid]))
    near = valid & (np.abs(sb - s_centre) <= max(0.5 * thickness, h))
    if not np.any(near) or not med > 0:
        return math.inf if med <= 0 else 0.0
    return float(np.max(mean[near])) / med - 1.0


def _intersection(b1: dict, b2: dict):
    """(x, y) where the centre lines of two bands meet, None when they are parallel."""
    p1 = np.array([b1["position"]["x"], b1["position"]["y"]])
    p2 = np.array([b2["position"]["x"], b2["position"]["y"]])
    a1, a2 = math.radians(b1["direction_deg"]), math.radians(b2["direction_deg"])
    d1, d2 = np.array([math.cos(a1), math.sin(a1)]), np.array([math.cos(a2), math.sin(a2)])
    m = np.column_stack([d1, -d2])
    if abs(np.linalg.det(m)) < 1e-9:
        return None
    t = np.linalg.solve(m, p2 - p1)
    return p1 + t[0] * d1


def _along(b: dict, at) -> tuple[float, float, float]:
    """(t of ``at``, t0, t1) along band ``b``'s centre line (m, from its ``line``'s first end)."""
    (ax_, ay), (bx, by) = b["line"]
    d = np.array([bx - ax_, by - ay])
    length = float(np.linalg.norm(d))
    return float((np.asarray(at) - (ax_, ay)) @ d) / max(length, 1e-300), 0.0, length


def pattern(bands: list, bounds) -> dict:
    """The pattern of the (up to two) strongest bands (each with ``line`` and ``ends``):
    ``pattern`` ("single"; "cross": two bands crossing, each going on past the point where they
    meet; "meet": two bands that touch where at least one of them ends, a V, a Y or a wedge at a
    platen; "parallel": two bands that do not touch and whose lines do not meet inside the grid
    ``bounds`` (x0, x1, y0, y1); "apart": two that do not touch though their lines meet inside;
    None with no band), ``shape`` ("X", "Y": one goes on past the point, the other ends there,
    "V": both end there; None otherwise), ``meet_at`` (where a V's or Y's meeting point is:
    "platen" or "membrane" when an end there is at that boundary, else "inside"), ``wedge``
    (a V at a platen), ``conjugate`` (two bands leaning to opposite sides of the vertical, one
    rising to the right and one to the left), ``cross`` (the X), ``intersection`` {"x", "y"}
    (m, where the centre lines meet when the bands touch, else None) and ``angle_between_deg``
    (the acute angle between the two lines)."""
    out = {"pattern": None, "shape": None, "meet_at": None, "wedge": None, "conjugate": None, "cross": None,
           "intersection": None, "angle_between_deg": None}
    if not bands:
        return out
    if len(bands) == 1:
        out.update(pattern="single", conjugate=False, cross=False, wedge=False)
        return out
    b1, b2 = bands[0], bands[1]
    d = abs(b1["direction_deg"] - b2["direction_deg"]) % 180.0
    out["angle_between_deg"] = float(min(d, 180.0 - d))
    out["conjugate"] = bool((b1["direction_deg"] - 90.0) * (b2["direction_deg"] - 90.0) < 0)
    out.update(cross=False, wedge=False)
    at = _intersection(b1, b2)
    reach = b1["thickness_m"] + b2["thickness_m"]   # the two footprints overlap within this
    spans = [_along(b, at) for b in (b1, b2)] if at is not None else []
    if at is None or not all(t0 - reach <= t <= t1 + reach for t, t0, t1 in spans):
        x0, x1, y0, y1 = bounds
        inside = at is not None and x0 <= at[0] <= x1 and y0 <= at[1] <= y1
        out["pattern"] = "apart" if inside else "parallel"
        return out
    out["intersection"] = {"x": float(at[0]), "y": float(at[1])}
    # an arm goes on past the point when it reaches beyond the other band's footprint (its
    # thickness either side, over sin of the angle between them) by at least its own thickness
    sin = max(math.sin(math.radians(out["angle_between_deg"])), 0.3)
    arms, near_ends = [], []
    for b, o, (t, t0, t1) in ((b1, b2, spans[0]), (b2, b1, spans[1])):
        clear = o["thickness_m"] / sin + b["thickness_m"]
        arms.append(int(t1 - t > clear) + int(t - t0 > clear))
        near_ends.append(b["ends"][0] if t - t0 < t1 - t else b["ends"][1])
    shape = "X" if min(arms) == 2 else "Y" if max(arms) == 2 else "V"
    for b, a in zip((b1, b2), arms):   # an arm of a V, or a Y's branch, is a half-band
        b["half"] = bool(b["half"] or (shape != "X" and a < 2))
    at_ends = [k for k, a in zip(near_ends, arms) if a < 2]
    meet_at = None if shape == "X" else "platen" if "platen" in at_ends else \
        "membrane" if "membrane" in at_ends else "inside"
    out.update(pattern="cross" if shape == "X" else "meet", shape=shape, meet_at=meet_at, cross=shape == "X",
               wedge=shape == "V" and meet_at == "platen")
    return out
