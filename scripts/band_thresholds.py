"""The band detector's thresholds from planted fields alone (no real run).

Fields are those of biaxcli.report.band_fields (log-normal strain noise, median 0.012, log sd
0.78, correlated over 1.2 w; bands Gaussian across, 10 w FWHM, log sd 0.35 scatter; w = d =
1 mm, a 50 w x 90 w specimen of width W).  Three parts, each a table:

``search``: for each search level SEARCH_SIGMAS k (background + k sigma,
biaxcli.report.band._background), over noise-only fields and fields with one planted band (half
of them half-bands from a platen, amplitude ``--amp``): the largest run score in background
sigmas (x nodes) that noise alone holds and its length / W, the smallest a planted band holds
(MIN_RUN_SIGMAS must lie between, with a margin) -- and, with the whole detector at that k, the
noise fields where it finds a band and the planted fields where it finds exactly the one band
(within 5 deg).

``extent``: for each EXTENT_LEVEL, half-bands planted with one end inside the specimen (the other
at a platen or membrane; direction 50-130 deg, amplitude 1, a real band's): the bias of the end
found there, along the band, against the planted end (where the planted band's amplitude is half
its value, its taper's midpoint: the same half-height rule as the FWHM thickness), positive when
the found end falls short of it.  Criterion: EXTENT_LEVEL is the level whose mean bias over the
seeds is nearest 0.

``length``: segments (10 w thick, amplitude ``--seg-amp``; from a point on the bottom platen into
the specimen, the arm of a wedge that stops short of the membrane, or with ``--segments inside``
both ends inside) of several lengths,
with the length filter off (MIN_LENGTH_WIDTHS = 0): the fraction located (a band whose segment
passes within a planted thickness of the segment's midpoint), the fraction found (located, and
its direction within 10 deg: read as a band along its direction, not as a blob at a random angle;
also given within 5 deg) and their found length; noise-only
fields with the filter off, and at the chosen value: the fraction holding a segment.  Criterion:
MIN_LENGTH_WIDTHS is the shortest planted length found in >= 90 % of the seeds (a candidate
shorter than that is reported only by chance of the draw: it would make the count depend on the
seed, not on the specimen), provided noise-only fields give <= 5 % false segments at it.

    PYTHONPATH=$PWD NUMBA_NUM_THREADS=1 nice -n 19 python3 scripts/band_thresholds.py
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from biaxcli.report import band as B
from biaxcli.report import band_fields as BF

D = 1e-3          # the kernel width and mean diameter (m)
H = 0.5 * D       # node spacing
W = (BF.NX - 1) * H   # the specimen's width (m)
CENTRE = (25 * D, 45 * D)
RECALL = 0.9      # the length criterion's recall
FALSE = 0.05      # and its largest fraction of noise-only fields with a segment
MATCH_DEG = 5.0   # a found band within this of the planted direction is the planted one
# the length part's match: a segment's direction read within this (a blob as long as it is thick
# reads at a random angle, within 10 deg one time in nine; a band segment along its direction)
SEGMENT_MATCH_DEG = 10.0


def run_stats(g, k):
    """(score / sigma, length / width) of the strongest run at level background + k sigma."""
    xs, ys = BF.grid(D).nodes()
    X, Y = np.meshgrid(xs, ys)
    x, y, gg = X.ravel(), Y.ravel(), g.ravel()
    background, sigma = B._background(gg)
    window = max(1, int(round(B.MIN_THICKNESS_WIDTHS * D / H)))
    gap = max(1, int(round(B.GAP_WIDTHS * D / H)))
    alpha, sc, t0, t1, score = B._search(x, y, gg, background + k * sigma, H, window, gap)
    if not math.isfinite(score):
        return 0.0, 0.0
    return score / sigma, (t1 - t0) / W


def planted(i, amp):
    """(field, direction) of one planted band: a full band (even i) or a half-band from the bottom
    platen (odd i), its direction and offset from the field's seed."""
    rng = np.random.default_rng(1000 + i)
    direction = float(rng.uniform(50.0, 130.0))
    if i % 2 == 0:
        point = (CENTRE[0] + rng.uniform(-8, 8) * D, CENTRE[1] + rng.uniform(-15, 15) * D)
        return BF.field([(direction, amp, point, None)], seed=2000 + i), direction
    return BF.field([(direction, amp, (rng.uniform(15, 35) * D, 1 * D), +1)], seed=2000 + i), direction


def search_part(a):
    print(f"\n## search: {a.fields} noise-only fields (seeds 100-), {a.fields} planted (amplitude {a.amp}, "
          "half of them half-bands)")
    print("| k | noise nodes above the level | noise: largest run (sigma x nodes) | its length / W | "
          "planted: smallest run | shortest / W | smallest / largest | detector: noise fields with a band | "
          "planted fields with the one band |")
    print("|---|---|---|---|---|---|---|---|---|")
    noise_fields = [BF.field([], seed=100 + i) for i in range(a.fields)]
    bands = [planted(i, a.amp) for i in range(a.fields)]
    for k in (float(v) for v in a.levels.split(",")):
        above = []
        for g in noise_fields:
            background, sigma = B._background(g.ravel())
            above.append(float(np.mean(g > background + k * sigma)))
        noise = [run_stats(g, k) for g in noise_fields]
        runs = [run_stats(g, k) for g, _ in bands]
        with B.thresholds(SEARCH_SIGMAS=k):
            false = sum(BF.detect(g)["count"] > 0 for g in noise_fields)
            one = 0
            for g, direction in bands:
                f = BF.detect(g)
                one += f["count"] == 1 and BF.angle_error(f["direction_deg"], direction) <= MATCH_DEG
        nmax = max(s for s, _ in noise)
        print(f"| {k:g} | {np.mean(above):.1%} | {nmax:,.0f} | {max(ln for _, ln in noise):.2f} | "
              f"{min(s for s, _ in runs):,.0f} | {min(ln for _, ln in runs):.2f} | "
              f"{min(s for s, _ in runs) / max(nmax, 1e-300):.1f} | {false} of {a.fields} | "
              f"{one} of {a.fields} |", flush=True)


def half_inside(i):
    """(field, direction, end point, sense) of a half-band whose end lies inside the specimen."""
    rng = np.random.default_rng(3000 + i)
    direction = float(rng.uniform(50.0, 130.0))
    end = (CENTRE[0] + rng.uniform(-7, 7) * D, CENTRE[1] + rng.uniform(-15, 15) * D)
    sense = 1 if i % 2 == 0 else -1
    return BF.field([(direction, 1.0, end, sense)], seed=4000 + i), direction, end, sense


def end_bias(found, direction, end, sense):
    """(t of the found end nearest the planted end) - (planted end), m, along the planted band's
    sense (+: the found end lies inside the planted band, short of its end); None when not found."""
    b = BF.nearest(found, direction)
    if b is None or BF.angle_error(b["direction_deg"], direction) > MATCH_DEG:
        return None
    a = math.radians(direction)
    u = sense * np.array([math.cos(a), math.sin(a)])     # from the end into the band
    ts = [float((np.asarray(p) - end) @ u) for p in b["line"]]
    return min(ts, key=abs)


def extent_part(a):
    levels = [float(v) for v in a.extent_levels.split(",")]
    cases = [half_inside(i) for i in range(a.fields)]
    print(f"\n## extent: {a.fields} half-bands ending inside (seeds 4000-), amplitude 1")
    print("| EXTENT_LEVEL | found | end bias, mean ± sd (w) | median (w) |")
    print("|---|---|---|---|")
    best = None
    for lv in levels:
        with B.thresholds(EXTENT_LEVEL=lv):
            bias = [end_bias(BF.detect(g), d, e, s) for g, d, e, s in cases]
        b = np.array([v for v in bias if v is not None]) / D
        print(f"| {lv:g} | {b.size} of {len(cases)} | {b.mean():+.2f} ± {b.std(ddof=1):.2f} | "
              f"{np.median(b):+.2f} |", flush=True)
        if best is None or abs(b.mean()) < best[1]:
            best = (lv, abs(b.mean()))
    print(f"criterion (mean bias nearest 0): EXTENT_LEVEL = {best[0]:g}")
    return best[0]


def segment(i, length, amp, kind="platen"):
    """(field, direction, midpoint) of a segment of ``length`` (m): from a point on the bottom
    platen into the specimen (``kind`` "platen", the arm of a wedge that stops short of the
    membrane), or wholly inside it ("inside")."""
    rng = np.random.default_rng(5000 + i)
    direction = float(rng.uniform(50.0, 130.0))
    if kind == "inside":
        mid = (CENTRE[0] + rng.uniform(-5, 5) * D, CENTRE[1] + rng.uniform(-15, 15) * D)
    else:
        a = math.radians(direction)
        foot = (rng.uniform(15, 35) * D, 1 * D)
        mid = (foot[0] + 0.5 * length * math.cos(a), foot[1] + 0.5 * length * math.sin(a))
    return BF.field([BF.Planted(direction, amp, mid, length=length)], seed=6000 + i), direction, mid


def found_segment(found, direction, mid, match=None):
    """The found band matching a planted segment (its segment within a planted thickness of the
    midpoint; with ``match``, its direction within that many deg), None when none does."""
    for b in found["bands"]:
        if (match is None or BF.angle_error(b["direction_deg"], direction) <= match) and \
                B._segment_distance(mid, *b["line"]) <= BF.THICKNESS_WIDTHS * D:
            return b
    return None


def length_part(a, extent):
    lengths = [float(v) for v in a.lengths.split(",")]
    print(f"\n## length: segments ({a.segments}) of amplitude {a.seg_amp} (seeds 6000-), {a.fields} per length, "
          f"EXTENT_LEVEL = {extent:g}, length filter off")
    print(f"| planted length / W | located (any direction) | found (within {SEGMENT_MATCH_DEG:g} deg) | "
          f"within {MATCH_DEG:g} deg | found length / W, mean ± sd |")
    print("|---|---|---|---|---|")
    chosen = None
    noise = [BF.field([], seed=100 + i) for i in range(a.fields)]
    with B.thresholds(MIN_LENGTH_WIDTHS=0.0, EXTENT_LEVEL=extent):
        for ln in lengths:
            cases = [segment(i, ln * W, a.seg_amp, a.segments) for i in range(a.fields)]
            founds = [BF.detect(g) for g, _, _ in cases]
            located = sum(found_segment(f, d, m) is not None for f, (_, d, m) in zip(founds, cases))
            got = [found_segment(f, d, m, SEGMENT_MATCH_DEG) for f, (_, d, m) in zip(founds, cases)]
            tight = sum(found_segment(f, d, m, MATCH_DEG) is not None for f, (_, d, m) in zip(founds, cases))
            lens = np.array([b["length_m"] for b in got if b is not None]) / W
            recall = lens.size / a.fields
            sd = f" ± {lens.std(ddof=1):.2f}" if lens.size > 1 else ""
            print(f"| {ln:g} | {located} of {a.fields} | {lens.size} of {a.fields} | {tight} of {a.fields} | "
                  f"{lens.mean() if lens.size else math.nan:.2f}{sd} |", flush=True)
            if chosen is None and recall >= RECALL:
                chosen = ln
        off = [BF.detect(g) for g in noise]
    longest = max((b["length_m"] for f in off for b in f["bands"]), default=0.0) / W
    print(f"noise-only fields, filter off: {sum(f['count'] > 0 for f in off)} of {a.fields} with a segment "
          f"(longest {longest:.2f} W)")
    if chosen is None:
        print(f"criterion: no planted length reached {RECALL:.0%}")
        return None
    with B.thresholds(MIN_LENGTH_WIDTHS=chosen, EXTENT_LEVEL=extent):
        false = sum(BF.detect(g)["count"] > 0 for g in noise)
    ok = false / a.fields <= FALSE
    print(f"noise-only fields at MIN_LENGTH_WIDTHS = {chosen:g}: {false} of {a.fields} with a segment "
          f"({'<=' if ok else '>'} {FALSE:.0%})")
    print(f"criterion (shortest found in >= {RECALL:.0%}, noise <= {FALSE:.0%}): MIN_LENGTH_WIDTHS = "
          f"{chosen if ok else 'not met'}")
    return chosen


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--fields", type=int, default=30, help="fields (seeds) per row")
    ap.add_argument("--parts", default="search,extent,length", help="which tables")
    ap.add_argument("--levels", default="3,4,5,6,8", help="SEARCH_SIGMAS values")
    ap.add_argument("--amp", type=float, default=0.25, help="search part: planted bands' amplitude (strain)")
    ap.add_argument("--extent-levels", default="0.15,0.2,0.25,0.3,0.35,0.4,0.45,0.5", help="EXTENT_LEVEL values")
    ap.add_argument("--lengths", default="0.15,0.2,0.25,0.3,0.35,0.4,0.45,0.5,0.6", help="segment lengths / W")
    ap.add_argument("--segments", default="platen", choices=("platen", "inside"),
                    help="length part: segments from the bottom platen, or wholly inside")
    ap.add_argument("--seg-amp", type=float, default=1.0, help="length part: segments' amplitude (strain)")
    a = ap.parse_args()
    parts = a.parts.split(",")
    if "search" in parts:
        search_part(a)
    extent = extent_part(a) if "extent" in parts else B.EXTENT_LEVEL
    if "length" in parts:
        length_part(a, extent)


if __name__ == "__main__":
    main()
