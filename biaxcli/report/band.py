"""Shear-band detection from a local shear-strain field (physics only, no I/O).

The field is the coarse-grained maximum shear strain gamma on a node grid
(:func:`biaxcli.report.fields.cg_fields`), inside the specimen.  A band is a straight strip where
gamma is larger than around it, so (a discrete Radon transform):

1. for each direction alpha of a candidate band line (0 to 180 deg, counter-clockwise from +x,
   every :data:`ANGLE_STEP` deg, refined to :data:`ANGLE_REFINE` deg), bin the nodes by their
   distance s = n . x across the line (n = (-sin alpha, cos alpha), bins of one node spacing) and
   take the mean gamma per bin: the profile P_alpha(s).  Bins crossing less than
   :data:`MIN_BIN_FRACTION` of the fullest bin's nodes (corners) are left out;
2. the band's direction is first the alpha whose profile is sharpest (largest mean square about
   its median: a line along the band collects the band's strain, any other direction smears
   it), then refined by a straight-line fit through the band's centre line (:func:`_refine`,
   :data:`REFINE_PASSES` passes);
3. its thickness is the full width of the peak at half its height above the median (linear
   interpolation between bins), its centre line midway between those half-height points (a
   wide band's profile is flat-topped, so its maximum is a poor centre);
4. it is a band (localised) when that peak exceeds the profile's median by
   :data:`LOCALISATION_RATIO` times the median and by :data:`NOISE_SIGMAS` robust standard
   deviations (1.4826 MAD) of the profile, and is at least :data:`MIN_THICKNESS_WIDTHS` kernel
   widths thick; else none is detected, a valid answer;
5. the nodes of the band (|s - s_centre| < thickness) are removed and steps 1-4 repeated, for a
   conjugate band, up to :data:`MAX_BANDS`; the bands found are ranked by contrast (peak over
   median, minus 1), the **primary band is the one of largest contrast** (not the first found:
   the sharpest profile can be a wide, weaker band), and a further band must reach
   :data:`SECONDARY_CONTRAST` of the primary's contrast;
6. two bands form a pattern (:func:`pattern`): ``conjugate`` when they lean to opposite sides
   of the vertical; they ``cross`` when their centre lines meet inside the specimen and each
   band's strain continues past that point on both sides (an X), they ``meet`` (a V or Y) when
   the lines meet inside but at least one band stops there, and are ``parallel`` when the lines
   do not meet inside the specimen.

The thickness is resolved for bands wider than about three kernel widths; a thinner band reads
as about 2.4 kernel widths (the FWHM of the kernel itself).  The inclination is reported from
the minor principal stress direction, which is horizontal in the biaxial test (sigma_3 = the
confining stress, along x): inclination = alpha folded into [0, 90] deg.
"""

from __future__ import annotations

import math

import numpy as np

ANGLE_STEP = 0.5
ANGLE_REFINE = 0.05
MIN_BIN_FRACTION = 0.3
LOCALISATION_RATIO = 1.0
NOISE_SIGMAS = 5.0
MAX_BANDS = 2
#: a peak narrower than this many kernel widths is not a band: the kernel alone spreads a line of
#: strain over 2.35 widths (its FWHM), so a narrower peak is an artefact (a specimen edge, a node row)
MIN_THICKNESS_WIDTHS = 2.0
#: a further band must reach this fraction of the first band's contrast (peak over median - 1)
SECONDARY_CONTRAST = 0.2
#: passes of the centre-line fit that refines the direction (:func:`_refine`)
REFINE_PASSES = 2
#: an arm of a band past the intersection of two bands: the nodes within half a thickness of the
#: centre line, from one thickness past the intersection (clear of the other band) to the edge;
#: it is there when the mean strain along it reaches this fraction of the band's half-height
#: level above the background (the FWHM level, med + excess / 2) and it is at least
#: ARM_MIN_THICKNESSES thicknesses long
ARM_LEVEL = 1.0
ARM_MIN_THICKNESSES = 1.0
#: a band crosses the specimen: the length of its strip inside the specimen (its nodes within
#: half a thickness of the centre line, times the node area, over the thickness) is at least this
#: many specimen widths (the inside nodes' x extent).  A shorter strip is a corner (where a platen
#: meets the membrane the strain concentrates over a few diameters, and the short lines there
#: have a high mean): it is skipped and the search goes on
MIN_LENGTH_WIDTHS = 1.0
#: candidates examined (bands and skipped corner strips)
MAX_CANDIDATES = 4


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
    def walk(step):
        j = k
        while True:
            nxt = j + step
            if nxt < 0 or nxt >= mean.size or not valid[nxt]:
                return s[j]
            if mean[nxt] < level:
                t = (mean[j] - level) / (mean[j] - mean[nxt])
                return s[j] + t * (s[nxt] - s[j])
            j = nxt
    return walk(-1), walk(1)


def _energy(mean: np.ndarray, valid: np.ndarray) -> float:
    """Sharpness of a profile: the mean square of its valid bins about their median."""
    v = mean[valid]
    return float(np.mean((v - np.median(v)) ** 2)) if v.size >= 5 else -math.inf


def _best_direction(x, y, g, h):
    """(alpha deg, score) of the sharpest profile: a coarse scan over [0, 180), then a fine one."""
    def scan(angles):
        scores = [(_energy(*profile(x, y, g, a, h)[1:]), a) for a in angles]
        return max(scores)
    best, alpha = scan(np.arange(0.0, 180.0, ANGLE_STEP))
    fine = np.arange(alpha - ANGLE_STEP, alpha + ANGLE_STEP + 1e-9, ANGLE_REFINE) % 180.0
    best, alpha = scan(fine)
    return float(alpha), float(best)


def _refine(x, y, g, alpha, s_centre, thickness, background, h) -> float:
    """The band's direction (deg) from its centre line: along the band, in stations one
    thickness long (at least 4 node spacings), the centroid across it of the strain above the
    background within a thickness of the centre; a weighted straight-line fit through the
    centroids of the stations whose window lies wholly in the specimen (the ends, cut by its
    edges, left out) turns ``alpha`` by its slope.  (The profile's peak alone is flat within about
    thickness / length of the true direction.)"""
    a = math.radians(alpha)
    t = math.cos(a) * x + math.sin(a) * y
    s = -math.sin(a) * x + math.cos(a) * y
    near = np.abs(s - s_centre) < thickness
    w = np.where(near, np.maximum(g - background, 0.0), 0.0)
    if not np.any(w > 0):
        return alpha
    step = max(thickness, 4.0 * h)
    st = np.floor((t - t.min()) / step).astype(np.int64)
    W = np.bincount(st, weights=w)
    # only stations whose window lies wholly in the specimen: one cut by its edge (the band's
    # ends) loses nodes on one side and pulls the centroid sideways
    nodes = np.bincount(st, weights=near.astype(float))
    keep = (nodes >= 0.95 * nodes.max()) & (W > 0)
    if np.count_nonzero(keep) < 3:
        return alpha
    with np.errstate(invalid="ignore", divide="ignore"):
        tc = np.bincount(st, weights=w * t)[keep] / W[keep]
        sc = np.bincount(st, weights=w * s)[keep] / W[keep]
    wk = W[keep]
    tm, sm = np.average(tc, weights=wk), np.average(sc, weights=wk)
    slope = float(np.sum(wk * (tc - tm) * (sc - sm)) / np.sum(wk * (tc - tm) ** 2))
    return (alpha + math.degrees(math.atan(slope))) % 180.0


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
    median of the profile, minus 1), ``line`` (the centre line's end points in the grid),
    ``bands``: the same for each band found (largest contrast first), ``left_out_contrast_ratio``
    (the contrast over the primary's of the strongest candidate that :data:`SECONDARY_CONTRAST`
    left out; None when none was), and the :func:`pattern` of
    the first two (``pattern``, ``conjugate``, ``cross``, ``intersection``,
    ``angle_between_deg``).
    """
    xs, ys = grid.nodes()
    X, Y = np.meshgrid(xs, ys)
    ok = inside & np.isfinite(shear)
    x, y, g = X[ok], Y[ok], shear[ok]
    h = min(grid.dx, grid.dy)
    cx, cy = 0.5 * (xs[0] + xs[-1]), 0.5 * (ys[0] + ys[-1])
    bounds = (xs[0], xs[-1], ys[0], ys[-1])
    bands = []
    keep = np.ones(x.size, dtype=bool)
    span = float(x.max() - x.min()) if x.size else 0.0
    for _ in range(MAX_CANDIDATES):
        if len(bands) == MAX_BANDS or np.count_nonzero(keep) < 25:
            break
        xk, yk, gk = x[keep], y[keep], g[keep]
        alpha, _ = _best_direction(xk, yk, gk, h)
        for it in range(REFINE_PASSES + 1):
            s, mean, valid = profile(xk, yk, gk, alpha, h)
            excess, k, med, sigma = _score(mean, valid)
            if k < 0 or not (excess > LOCALISATION_RATIO * med and excess > NOISE_SIGMAS * sigma):
                break
            left, right = _half_width(s, mean, valid, k, med + 0.5 * excess)
            thickness = float(right - left)
            sk = 0.5 * (left + right)
            if it < REFINE_PASSES:
                alpha = _refine(xk, yk, gk, alpha, sk, thickness, med, h)
        if k < 0 or not (excess > LOCALISATION_RATIO * med and excess > NOISE_SIGMAS * sigma):
            break
        if thickness < MIN_THICKNESS_WIDTHS * width:
            break
        a = math.radians(alpha)
        sb = -math.sin(a) * x + math.cos(a) * y
        length = np.count_nonzero(np.abs(sb - sk) <= 0.5 * thickness) * h * h / thickness
        if length < MIN_LENGTH_WIDTHS * span:  # a corner strip, not a band: skip it, search on
            keep &= np.abs(sb - sk) > max(thickness, h)
            continue
        # every band's contrast on the profile of all nodes, so that the bands' contrasts compare
        contrast = _full_contrast(x, y, g, alpha, sk, thickness, h)
        direction, normal = (math.cos(a), math.sin(a)), (-math.sin(a), math.cos(a))
        off = sk - (normal[0] * cx + normal[1] * cy)
        point = (cx + off * normal[0], cy + off * normal[1])
        bands.append({"inclination_deg": inclination(alpha), "direction_deg": float(alpha % 180.0),
                      "thickness_m": thickness, "thickness_d": thickness / mean_diameter,
                      "position": {"x": float(point[0]), "y": float(point[1])}, "offset_m": float(off),
                      "contrast": float(contrast) if math.isfinite(contrast) else None,
                      "line": clip_line(point, direction, bounds), "_level": med + 0.5 * excess,
                      "_contrast": contrast, "length_m": float(length)})
        keep &= np.abs(sb - sk) > max(thickness, h)
    # the primary band is the one of largest contrast; the others must reach a fraction of it
    bands.sort(key=lambda b: -b["_contrast"])
    ratios = [b["_contrast"] / bands[0]["_contrast"] for b in bands[1:]] \
        if bands and 0 < bands[0]["_contrast"] < math.inf else []
    left_out = [r for r in ratios if r < SECONDARY_CONTRAST]
    bands = [b for b in bands if b["_contrast"] >= SECONDARY_CONTRAST * bands[0]["_contrast"]] if bands else []
    pat = pattern(bands, x, y, g, bounds)
    for b in bands:
        del b["_level"], b["_contrast"]
    out = {"detected": bool(bands), "count": len(bands)}
    first = bands[0] if bands else {}
    for key in ("inclination_deg", "direction_deg", "thickness_m", "thickness_d", "position", "offset_m",
                "contrast", "line"):
        out[key] = first.get(key)
    out["bands"] = bands
    # how near the count came to another: the strongest candidate the secondary threshold left out
    out["left_out_contrast_ratio"] = float(max(left_out)) if left_out else None
    out.update(pat)
    return out


def _full_contrast(x, y, g, alpha, s_centre, thickness, h) -> float:
    """The contrast of the band of direction ``alpha`` (deg) centred at ``s_centre`` in the
    profile over all nodes: the largest bin within half a thickness of the centre over the
    profile's median, minus 1 (a band found after another's nodes were removed is measured on
    the same nodes as the first, so their contrasts compare)."""
    s, mean, valid = profile(x, y, g, alpha, h)
    med = float(np.median(mean[valid]))
    near = valid & (np.abs(s - s_centre) <= max(0.5 * thickness, h))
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


def _arms(b: dict, x, y, g, at, clear: float) -> int:
    """How many arms (0-2) of band ``b`` continue past the point ``at`` on its centre line: the
    nodes within half a thickness of the line, from ``clear`` (m, clear of the other band) past
    ``at`` on each side, whose mean strain reaches :data:`ARM_LEVEL` of the band's half-height
    level, along at least :data:`ARM_MIN_THICKNESSES` thicknesses."""
    a = math.radians(b["direction_deg"])
    t = math.cos(a) * (x - at[0]) + math.sin(a) * (y - at[1])
    s = -math.sin(a) * (x - at[0]) + math.cos(a) * (y - at[1])
    w = b["thickness_m"]
    near = np.abs(s) <= 0.5 * w
    count = 0
    for side in (t > clear, t < -clear):
        sel = near & side
        if np.count_nonzero(sel) and np.ptp(t[sel]) >= ARM_MIN_THICKNESSES * w and \
                float(np.mean(g[sel])) >= ARM_LEVEL * b["_level"]:
            count += 1
    return count


def pattern(bands: list, x, y, g, bounds) -> dict:
    """The pattern of the (up to two) strongest bands: ``pattern`` ("single", "X": two bands
    crossing, each continuing past the intersection; "V": two bands meeting, at least one
    stopping there; "parallel": centre lines that do not meet inside the specimen; None with no
    band), ``conjugate`` (two bands leaning to opposite sides of the vertical, one rising to the
    right and one to the left), ``cross`` (the X), ``intersection`` {"x", "y"} (m, inside the
    specimen, else None) and ``angle_between_deg`` (the acute angle between the two lines)."""
    out = {"pattern": None, "conjugate": None, "cross": None, "intersection": None, "angle_between_deg": None}
    if not bands:
        return out
    if len(bands) == 1:
        out.update(pattern="single", conjugate=False, cross=False)
        return out
    b1, b2 = bands[0], bands[1]
    d = abs(b1["direction_deg"] - b2["direction_deg"]) % 180.0
    out["angle_between_deg"] = float(min(d, 180.0 - d))
    out["conjugate"] = bool((b1["direction_deg"] - 90.0) * (b2["direction_deg"] - 90.0) < 0)
    at = _intersection(b1, b2)
    x0, x1, y0, y1 = bounds
    if at is None or not (x0 <= at[0] <= x1 and y0 <= at[1] <= y1):
        out.update(pattern="parallel", cross=False)
        return out
    out["intersection"] = {"x": float(at[0]), "y": float(at[1])}
    # along one band, the other covers |t| < (its thickness / sin + this thickness / tan) / 2
    sin = max(math.sin(math.radians(out["angle_between_deg"])), 0.3)
    clear = (b1["thickness_m"] + b2["thickness_m"]) / sin
    crosses = _arms(b1, x, y, g, at, clear) == 2 and _arms(b2, x, y, g, at, clear) == 2
    out.update(pattern="X" if crosses else "V", cross=bool(crosses))
    return out
