"""Flexible lateral membrane: which disks a confining pressure acts on, and how hard.

This is the geometry of the "stress-controlled" soft boundary of Gómez & Lizcano (SOFT
BOUNDARY ALGORITHM): the lateral walls are replaced by forces on the boundary particles of
each side, in proportion to their share of the specimen height (their "relative height"
h_k / h).  Here the boundary particles and their heights are found by a *rolling probe*.

The probe
---------
The membrane of one side spans the height between the platens, ``y_bottom .. y_top``, cut
into ``ns`` horizontal slices of equal height ``dy`` (:func:`slice_grid`: ``ns = ceil(H /
slice_height)``, ``dy = H / ns <= slice_height``).  Slice ``s`` covers ``[y_bottom + s dy,
y_bottom + (s + 1) dy)``; its centre is ``y_s = y_bottom + (s + 0.5) dy``.

For each slice a probe disk of radius ``rp`` with its centre at height ``y_s`` comes in
horizontally from outside (from x = -inf moving +x for the left membrane, ``side = -1``;
from x = +inf moving -x for the right one, ``side = +1``) and stops at the first disk it
touches.  With ``R_p = rp + r_p`` the probe centre touches disk ``p`` (only if
``|y_s - y_p| < R_p``) at

    left:  x_c = x_p - sqrt(R_p^2 - (y_s - y_p)^2)      (the disk minimising x_c wins)
    right: x_c = x_p + sqrt(R_p^2 - (y_s - y_p)^2)      (the disk maximising x_c wins)

The winner is on the membrane at that slice.  Ties (equal x_c, bit for bit) go to the lower
particle index.  The probe moves at constant height, so it enters a gap between two disks
only if the band 2 rp high it sweeps is free: a gap narrower than ``2 rp`` is bridged and
nothing behind it is reached ("no particle leaks through"); a notch or hole wider than that
lets the probe reach the disks behind it, over the height where it fits (gap - 2 rp).  A
slice no disk reaches (above a short column, say) has no winner and carries no force; the
caller can compare ``height.sum()`` with ``y_top - y_bottom``.  Features thinner than ``dy``
can fall between two slice centres, and a particle's force changes in steps of ``sigma t dy``
as the winners change, so ``dy`` is a small fraction of ``r_min``: the default is the config's
``boundary.slice_factor`` (r_min / 16, :data:`SLICE_FACTOR`), fine enough that frictionless
specimens settle under the membranes (docs/config.md, ``slice_factor``).

What each boundary particle gets
--------------------------------
The probe-centre locus ``x = g(y)`` (``g(y) = x_p -+ sqrt(R_p^2 - (y - y_p)^2)`` of the
winner) is taken as the membrane line; its normals are the particles' contact normals (from
the probe centre to the disk centre).  A pressure ``sigma`` on a line pushes each piece of it
with ``sigma t n dl``, and for the left side ``n dl = (dy, -g'(y) dy)``: whatever the shape,
the horizontal part is exactly ``sigma t dy`` per slice and the vertical part is ``sigma t``
times the horizontal extent of the piece.  So, in the frame of the left side (x mirrored for
the right one; vertical parts are the same in both):

* slice ``s`` won by ``p`` gives ``p`` the exact pressure on ``p``'s locus in the slice,
  ``sigma t (dy, g_p(y_lo) - g_p(y_hi))`` (``y_lo, y_hi`` the slice edges; ``g_p`` clamped to
  ``x_p`` where ``|y - y_p| >= R_p``, so the vertical part of one slice is at most ``sigma t
  R_p`` even where the probe only grazes a disk and ``n_y / n_x`` is unbounded);
* where the winner changes from ``a`` (below) to ``b`` (above) at a slice edge ``y``, the
  membrane line steps horizontally from ``g_a(y)`` to ``g_b(y)``; that step is pressed by
  ``sigma t (0, g_a(y) - g_b(y))`` onto the disk further out there (smaller g: the lower one
  when the membrane steps inward into a pocket, pushed down; the upper one under an
  overhang, pushed up).  Where the switch is smooth this is the O(dy) discretisation
  mismatch; where the probe enters a hole it is the real pressure on the hole's lip.

Summed over the slices each particle wins, this gives:

* ``height[k] = h_k`` = (number of slices won) x dy, m: the tributary height ("external
  height" of the paper); ``sum(h_k)`` = the covered height.
* ``normal[k] = n_k`` = the unit vector along that summed pressure force: the direction the
  membrane pushes the particle (inward, ``n_x > 0`` on the left, ``< 0`` on the right).  It is
  the average of the slice normals weighted by the membrane arc length ``dl = dy / |n_x|``
  each carries (plus the steps), not by ``dy``, because that is how pressure adds up; the two
  agree on a flat column (horizontal by symmetry).
* force ``F_k = sigma t h_k n_k / |n_k,x|`` (:func:`membrane_forces`), i.e. exactly the summed
  pressure: horizontal part ``+- sigma t h_k``, vertical part ``sigma t v_k``.

Force convention, and why: the horizontal component is exact (``sigma t h_k``), not the
magnitude.  The total horizontal force on a side is then ``sigma t sum(h_k) = sigma t (y_top -
y_bottom)`` whenever every slice is covered, on a flat column and on a rough, bumpy membrane
alike, which is what a membrane under pressure exerts on the specimen and what the
confining-stress servo measures against (sigma_x = F_x / (t H)); it also keeps the force of
each particle proportional to its relative height, as the paper's CONTROL AND MONITORING asks.
Pushing along ``n_k`` with magnitude ``sigma t h_k`` instead would give ``sigma t sum(h_k
|n_k,x|)``, short of ``sigma t H`` by a roughness-dependent fraction.  The vertical parts
telescope: over a covered side they sum to exactly ``sigma t (g_first(y_bottom) -
g_last(y_top))`` (the first and last winners' loci at the platens; zero for a vertical
membrane, the pressure's push along an inclined one), at no extra cost.  A caller that wants
the paper's horizontal-only confining forces can use column 0 of the result alone.

Cost
----
O(n + ns) per call, serial, no sort (:func:`_membrane_kernel`):

1. one pass over the radii (r_min, r_max); one pass binning the centres by slice row
   (bin = the slice whose band holds y_p) keeping the outermost x per bin;
2. an upper bound UB_s on each slice's answer from the outermost disk of the bins within
   ``Q`` rows (``(Q + 1/2) dy <= 0.75 (rp + r_min)``, so that disk surely reaches the slice and
   stops the probe at least ``sqrt((rp + r_min)^2 - ((Q + 1/2) dy)^2)`` in front of its
   centre), O(ns Q), and its running max over the ``2K + 1`` rows a disk can reach
   (``K = ceil((rp + r_max) / dy) + 1``, van Herk / Gil-Werman, O(ns));
3. one pass over the disks: a disk whose closest possible stop ``x_p - R_p`` lies behind every
   bound it could beat is skipped; the others (about the outer one to two layers of the
   specimen) are tried on each slice they reach (about ``2 R_p / dy`` of them);
4. O(ns) to collect the winners.

The pruning is exact (a bound is never below the true answer; a 1e-9 R slack covers rounding),
so the result equals the brute-force O(n ns) search bit for bit (tests/test_membrane.py).

Timings against the brute-force search (measured once, no script): docs/engine.md, section
"Membrane detection".
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..config.schema import BoundaryConfig

__all__ = ["SLICE_FACTOR", "slice_grid", "membrane", "membrane_forces", "probe_stops"]

#: default slice height over the smallest radius: the config's ``boundary.slice_factor``, so that a
#: caller that passes no height gets what a run gets (coarser slices keep frictionless specimens
#: from settling: their forces jump in steps of sigma t dy)
SLICE_FACTOR: float = BoundaryConfig.model_fields["slice_factor"].default

#: fraction of (rp + r_min) that the bound of step 2 may reach from a slice centre
_REACH = 0.75

#: rows per group in the bound of step 2 (:func:`_probe_kernel`)
_GROUP = 4


def slice_grid(y_bottom: float, y_top: float, slice_height: float) -> tuple[int, float]:
    """Number of probe slices and their height: ``ns = ceil(H / slice_height)``, ``dy = H / ns``.

    Slice ``s`` has its centre at ``y_bottom + (s + 0.5) * dy`` (computed in that order).
    """
    height = float(y_top) - float(y_bottom)
    if not height > 0.0:
        raise ValueError(f"y_top ({y_top}) must be above y_bottom ({y_bottom})")
    if not slice_height > 0.0:
        raise ValueError(f"slice_height must be positive, got {slice_height}")
    ns = max(1, int(math.ceil(height / float(slice_height) - 1e-9)))
    return ns, height / ns


@njit(cache=True)
def _min_max(a):
    """(min, max) of a non-empty 1-D array; four independent chains, so
    that the comparisons need not wait on each other (docs/engine.md, "Membrane detection")."""
    n = a.shape[0]
    l0 = l1 = l2 = l3 = a[0]
    h0 = h1 = h2 = h3 = a[0]
    m = n - n % 4
    for i in range(0, m, 4):
        l0 = min(l0, a[i])
        l1 = min(l1, a[i + 1])
        l2 = min(l2, a[i + 2])
        l3 = min(l3, a[i + 3])
        h0 = max(h0, a[i])
        h1 = max(h1, a[i + 1])
        h2 = max(h2, a[i + 2])
        h3 = max(h3, a[i + 3])
    for i in range(m, n):
        l0 = min(l0, a[i])
        h0 = max(h0, a[i])
    return min(min(l0, l1), min(l2, l3)), max(max(h0, h1), max(h2, h3))


@njit(cache=True)
def _probe_kernel(pos, radius, flip, y0, ns, dy, rp):
    """Steps 1-3 of the module's cost section, in the frame ``x' = flip * x`` where the probe
    comes from x' = -inf: for each slice s (centre y0 + (s + 1/2) dy), the probe centre's stop
    ``best [ns]`` (x', inf where no disk is reached) and the disk it stops at ``hit [ns]`` (-1)."""
    n = radius.shape[0]
    best = np.full(ns, np.inf)
    hit = np.full(ns, -1, dtype=np.int64)
    if n == 0:
        return best, hit

    # 1. radius range and the outermost x' per row bin c = floor((y - y0) / dy), c in [-K, ns + K)
    r_lo, r_hi = _min_max(radius)
    big_r_min = rp + r_lo
    big_r_max = rp + r_hi
    K = int(math.ceil(big_r_max / dy)) + 1  # a disk of bin c reaches slices c-K+1 .. c+K-1 only
    nb = ns + 2 * K
    inv_dy = 1.0 / dy
    t_lo = y0 - K * dy  # bin c + K = int((y - t_lo) / dy); disks outside [0, nb) reach no slice
    row_min = np.full(nb, np.inf)
    for p in range(n):
        t = (pos[p, 1] - t_lo) * inv_dy
        if not (t >= 0.0 and t < nb):  # (NaN fails too)
            continue
        c = int(t)
        row_min[c] = min(row_min[c], flip * pos[p, 0])  # branchless: cheaper than a random branch

    # 2. upper bound of each slice's answer; bins within Q rows hold disks that surely reach it
    ub = np.full(ns, np.inf)
    Q = int(math.floor(_REACH * big_r_min / dy - 0.5))
    if Q >= 0:
        ahead = np.empty(Q + 1)
        for q in range(Q + 1):
            d = (q + 0.5) * dy
            ahead[q] = math.sqrt(big_r_min * big_r_min - d * d)
        # rows q = g G .. g G + G - 1 in groups of G (the last partial group row by row): the
        # outermost disk of a group's G rows, with the stop of the group's farthest row, is a
        # bound too, a little looser; it takes a G-th of the row-by-row work, which was ~2/3 of a
        # detection at 10k disks (docs/engine.md, "Where the load stage's interval goes")
        G = _GROUP
        full = (Q + 1) // G
        if full > 0:
            grouped = np.empty(nb - G + 1)  # grouped[b] = min(row_min[b .. b + G - 1])
            for b in range(nb - G + 1):
                v = row_min[b]
                for k in range(1, G):
                    v = min(v, row_min[b + k])
                grouped[b] = v
            for g in range(full):
                a = ahead[g * G + G - 1]
                up, down = K + g * G, K - g * G - G + 1
                for s in range(ns):
                    ub[s] = min(ub[s], min(grouped[s + up], grouped[s + down]) - a)
        for q in range(full * G, Q + 1):  # q outer: the inner loop has no carried dependence
            a = ahead[q]
            for s in range(ns):
                ub[s] = min(ub[s], min(row_min[s + K - q], row_min[s + K + q]) - a)
        # slack: a rounding error must not make the bound cut off the true winner
        slack = 1e-9 * big_r_max
        for s in range(ns):
            ub[s] += slack + 1e-15 * abs(ub[s])
    # running max of ub over the 2K+1 slices around each bin: window of bin b (= c + K) is
    # slices [c - K, c + K] = padded [b, b + 2K] with padded[j] = ub[j - 2K] (-inf outside)
    L = 2 * K + 1
    npad = nb + 2 * K
    padded = np.full(npad, -np.inf)
    padded[2 * K:2 * K + ns] = ub
    pre = np.empty(npad)  # max from the start of the block of length L to j
    suf = np.empty(npad)  # max from j to the end of its block
    for start in range(0, npad, L):
        end = min(start + L, npad)
        run = -np.inf
        for j in range(start, end):
            run = max(run, padded[j])
            pre[j] = run
        run = -np.inf
        for j in range(end - 1, start - 1, -1):
            run = max(run, padded[j])
            suf[j] = run

    # 3. candidates: the disks that could stop the probe in front of some bound they reach
    thr = np.empty(nb)
    for b in range(nb):
        thr[b] = max(suf[b], pre[b + 2 * K])
    for p in range(n):
        yp = pos[p, 1]
        t = (yp - t_lo) * inv_dy
        if not (t >= 0.0 and t < nb):
            continue
        xp = flip * pos[p, 0]
        rr = rp + radius[p]
        if xp - rr > thr[int(t)]:
            continue
        s0 = max(0, int(math.floor((yp - rr - y0) / dy - 0.5)) - 1)
        s1 = min(ns - 1, int(math.ceil((yp + rr - y0) / dy - 0.5)) + 1)
        r2 = rr * rr
        for s in range(s0, s1 + 1):
            d = y0 + (s + 0.5) * dy - yp
            q = r2 - d * d
            if q > 0.0:
                f = xp - math.sqrt(q)
                if f < best[s]:
                    best[s] = f
                    hit[s] = p

    return best, hit


@njit(cache=True)
def _membrane_kernel(pos, radius, flip, y0, ns, dy, rp):
    """The rolling probe in the frame ``x' = flip * x`` where the probe comes from x' = -inf.

    Returns (index [b] int64 in order of the first slice won, count [b] int64 slices won,
    vy [b] float64, m: the vertical pressure push per unit sigma t, i.e. the sum over its slices
    of g(y_lo) - g(y_hi) on its own locus plus the steps assigned to it).
    """
    n = radius.shape[0]
    best, hit = _probe_kernel(pos, radius, flip, y0, ns, dy, rp)
    if n == 0:
        return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64), np.empty(0)

    # 4. winners in the order of the first slice each wins, their slice counts and vertical push
    slot = np.empty(n, dtype=np.int64)  # read only where set below
    for s in range(ns):
        if hit[s] >= 0:
            slot[hit[s]] = -1
    index = np.empty(ns, dtype=np.int64)
    m = 0
    for s in range(ns):
        p = hit[s]
        if p >= 0 and slot[p] < 0:
            slot[p] = m
            index[m] = p
            m += 1
    count = np.zeros(m, dtype=np.int64)
    vy = np.zeros(m)
    prev = -1
    for s in range(ns):
        p = hit[s]
        if p < 0:
            prev = -1
            continue
        k = slot[p]
        count[k] += 1
        rr = rp + radius[p]
        r2 = rr * rr
        y_lo = y0 + s * dy
        d_lo = y_lo - pos[p, 1]
        d_hi = y0 + (s + 1) * dy - pos[p, 1]
        # the slice's piece of p's own locus: g(y_lo) - g(y_hi), g = x' - sqrt(max(R^2 - d^2, 0))
        sq_lo = math.sqrt(max(r2 - d_lo * d_lo, 0.0))
        vy[k] += math.sqrt(max(r2 - d_hi * d_hi, 0.0)) - sq_lo
        if prev >= 0 and prev != p:
            # winner changes at y_lo: the horizontal step of the membrane line between the two
            # loci presses on the disk further out there (smaller g), up or down
            ra = rp + radius[prev]
            da = y_lo - pos[prev, 1]
            g_a = flip * pos[prev, 0] - math.sqrt(max(ra * ra - da * da, 0.0))
            g_b = flip * pos[p, 0] - sq_lo
            if g_a <= g_b:
                vy[slot[prev]] += g_a - g_b
            else:
                vy[k] += g_a - g_b
        prev = p
    return index[:m].copy(), count, vy


def membrane(positions, radius, side: int, y_bottom: float, y_top: float,
             probe_radius: float | None = None, slice_height: float | None = None):
    """Boundary particles of one lateral membrane (module docstring for the definitions).

    Parameters
    ----------
    positions : [n, 2] float64, m.   radius : [n] float64, m.
    side : -1 for the left membrane (probe from x = -inf), +1 for the right one.
    y_bottom, y_top : m, the platens; the membrane spans this height.
    probe_radius : m, default the mean radius; gaps narrower than twice this are bridged.
    slice_height : m, default ``SLICE_FACTOR * r_min`` (r_min / 16, the config's
        ``boundary.slice_factor``); the slices are made to tile the height exactly (:func:`slice_grid`).

    Returns
    -------
    index : [b] int64, the boundary particles, bottom to top (by the lowest slice each wins).
    height : [b] float64, m, tributary heights (slices won x dy); sum <= y_top - y_bottom.
    normal : [b, 2] float64, unit, the direction the membrane pushes each (inward).
    """
    pos = np.ascontiguousarray(positions, dtype=np.float64)
    rad = np.ascontiguousarray(radius, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 2 or rad.shape != (pos.shape[0],):
        raise ValueError(f"positions must be [n, 2] and radius [n], got {pos.shape} and {rad.shape}")
    if side not in (-1, 1):
        raise ValueError(f"side must be -1 (left) or +1 (right), got {side}")
    n = rad.shape[0]
    if probe_radius is None:
        probe_radius = float(rad.mean()) if n else 0.0
    if slice_height is None:
        slice_height = SLICE_FACTOR * float(rad.min()) if n else float(y_top) - float(y_bottom)
    if not probe_radius >= 0.0:
        raise ValueError(f"probe_radius must be >= 0, got {probe_radius}")
    ns, dy = slice_grid(y_bottom, y_top, slice_height)
    flip = -float(side)  # left: x' = x; right: x' = -x (an exact mirror)
    index, count, vy = _membrane_kernel(pos, rad, flip, float(y_bottom), ns, dy, float(probe_radius))
    height = count * dy
    norm = np.hypot(height, vy)
    normal = np.empty((index.shape[0], 2))
    normal[:, 0] = flip * height / norm
    normal[:, 1] = vy / norm
    return index, height, normal


def membrane_forces(index, height, normal, sigma: float, thickness: float, n: int,
                    out: np.ndarray | None = None) -> np.ndarray:
    """External forces [n, 2] (N) of a pressure ``sigma`` (Pa) on one membrane of thickness t (m).

    ``F_k = sigma t h_k n_k / |n_k,x|``: horizontal part exactly ``sigma t h_k`` inward, vertical
    part the pressure on the membrane's slant; zero for the other particles.  With ``out``
    the forces are added into it (so both membranes can share one ``external_force``).
    """
    index = np.asarray(index, dtype=np.int64)
    height = np.asarray(height, dtype=np.float64)
    normal = np.asarray(normal, dtype=np.float64)
    if out is None:
        out = np.zeros((n, 2))
    elif out.shape != (n, 2):
        raise ValueError(f"out must be [{n}, 2], got {out.shape}")
    if index.size:
        scale = (float(sigma) * float(thickness)) * height / np.abs(normal[:, 0])
        out[index] += scale[:, None] * normal
    return out


def probe_stops(positions, radius, side: int, y_first: float, spacing: float, count: int,
                probe_radius: float) -> np.ndarray:
    """Where a probe disk of radius ``probe_radius`` coming in horizontally from ``side`` (-1:
    from x = -inf, +1: from x = +inf) at each of the heights y_first + i spacing, i < count,
    first touches a disk: the probe centre's x [count] (m, zero overlap), NaN where it reaches
    none.  The same search as :func:`membrane` (O(n + count)), with the heights as slice centres."""
    pos = np.ascontiguousarray(positions, dtype=np.float64)
    rad = np.ascontiguousarray(radius, dtype=np.float64)
    flip = -float(side)
    best, _ = _probe_kernel(pos, rad, flip, float(y_first) - 0.5 * spacing, int(count), float(spacing),
                            float(probe_radius))
    return np.where(np.isfinite(best), flip * best, np.nan)
