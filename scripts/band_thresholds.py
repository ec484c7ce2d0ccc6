"""The band detector's search thresholds from the synthetic noise model alone (no real run).

Fields are those of biaxcli.report.band_fields (its noise model: log-normal strain, median 0.012,
log sd 0.78, correlated over 1.2 w; bands Gaussian across, 10 w FWHM, log sd 0.35 scatter).
For each search level SEARCH_SIGMAS k (background + k sigma, biaxcli.report.band._background)
it prints, over noise-only fields and over fields with one planted band (half of them
half-bands from a platen, amplitude AMP, below the real bands' 0.8-1.1):

* the largest run score in background sigmas (x nodes) that noise alone holds, and its length
  over the specimen's width: MIN_RUN_SIGMAS must lie above the first with a margin, and
  MIN_LENGTH_WIDTHS above the second;
* the smallest run score of a planted band: the margin between the two is the detection's.

    PYTHONPATH=$PWD NUMBA_NUM_THREADS=1 nice -n 19 python3 scripts/band_thresholds.py --fields 12
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from biaxcli.report import band as B
from biaxcli.report import band_fields as BF

D = 1e-3          # the kernel width and mean diameter (m)
H = 0.5 * D       # node spacing
CENTRE = (25 * D, 45 * D)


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
    return score / sigma, (t1 - t0) / (BF.NX * H)


def planted(i, amp):
    """One planted band: a full band (even i) or a half-band from the bottom platen (odd i), its
    direction and offset from the field's seed."""
    rng = np.random.default_rng(1000 + i)
    direction = float(rng.uniform(50.0, 130.0))
    if i % 2 == 0:
        point = (CENTRE[0] + rng.uniform(-8, 8) * D, CENTRE[1] + rng.uniform(-15, 15) * D)
        return BF.field([(direction, amp, point, None)], seed=2000 + i)
    return BF.field([(direction, amp, (rng.uniform(15, 35) * D, 1 * D), +1)], seed=2000 + i)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--fields", type=int, default=12, help="noise-only and planted fields each")
    ap.add_argument("--levels", default="3,4,6,8", help="SEARCH_SIGMAS values")
    ap.add_argument("--amp", type=float, default=0.5, help="planted bands' amplitude (strain)")
    a = ap.parse_args()
    print(f"{a.fields} noise-only fields (seeds 100-), {a.fields} planted (amplitude {a.amp}, half of them half-bands)")
    print("k | noise: nodes above the level | max run (sigma) | max length/W | planted: min run (sigma) | "
          "min length/W | min/max run")
    for k in (float(v) for v in a.levels.split(",")):
        above = []
        for i in range(a.fields):
            g = BF.field([], seed=100 + i).ravel()
            background, sigma = B._background(g)
            above.append(float(np.mean(g > background + k * sigma)))
        noise = [run_stats(BF.field([], seed=100 + i), k) for i in range(a.fields)]
        bands = [run_stats(planted(i, a.amp), k) for i in range(a.fields)]
        nmax = max(s for s, _ in noise)
        lmax = max(ln for _, ln in noise)
        pmin = min(s for s, _ in bands)
        plmin = min(ln for _, ln in bands)
        print(f"{k:g} | {np.mean(above):.2%} | {nmax:,.0f} | {lmax:.2f} | {pmin:,.0f} | {plmin:.2f} | "
              f"{pmin / max(nmax, 1e-300):.1f}", flush=True)


if __name__ == "__main__":
    main()
