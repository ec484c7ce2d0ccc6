"""Direction errors of planted V and Y arms over an ensemble of noise seeds (the planted fields of
biaxcli.report.band_fields, judged on many fields, not one): for each planted pattern, the median
and 80th percentile of |found - planted| (deg) of each band and the fraction of seeds where both
lie within 2 deg.  For a pattern of two bands, the same for each band planted alone on the same
noise draws (the other's amplitude set to 0, so that the field's random numbers are unchanged):
the error an arm has without the other band, the floor a fit at the meeting point can reach.

    PYTHONPATH=$PWD NUMBA_NUM_THREADS=1 nice -n 19 python3 scripts/band_arms.py V Y
"""

from __future__ import annotations

import sys

import numpy as np

from biaxcli.report import band_fields as BF

D = 1e-3                       # the kernel width and mean diameter (m)
APEX = (25 * D, 1 * D)         # on the bottom platen, mid-width
CENTRE = (25 * D, 45 * D)
PATTERNS = {
    "V": ([(58.0, 1.0, APEX, +1), (122.0, 0.9, APEX, +1)], [58.0, 122.0]),
    "Y": ([(55.0, 1.0, CENTRE, None), (125.0, 0.8, CENTRE, -1)], [55.0, 125.0]),
    "X": ([(58.0, 1.0, CENTRE, None), (122.0, 0.8, CENTRE, None)], [58.0, 122.0]),
    "half": ([(58.0, 1.0, APEX, +1)], [58.0]),
    "single": ([(58.0, 1.0, CENTRE, None)], [58.0]),
}


def errors(found, truth):
    """|direction - planted| (deg) of the band found nearest each planted one (99 when none)."""
    return [99.0 if not found["bands"] else BF.angle_error(BF.nearest(found, tr)["direction_deg"], tr)
            for tr in truth]


def table(name, e):
    print(f"{name} (seeds 20-35): median error {np.round(np.median(e, axis=0), 2).tolist()} deg, "
          f"80th percentile {np.round(np.percentile(e, 80, axis=0), 2).tolist()}, "
          f"all within 2 deg in {np.mean(np.all(e <= 2, axis=1)):.0%}", flush=True)


def main():
    seeds = range(20, 36)
    for kind in sys.argv[1:] or ["V", "Y"]:
        bands, truth = PATTERNS[kind]
        table(kind, np.array([errors(BF.detect(BF.field(bands, seed=s)), truth) for s in seeds]))
        if len(bands) > 1:
            alone = [[errors(BF.detect(BF.field([b if j == i else (b[0], 0.0, *b[2:]) for j, b in enumerate(bands)],
                                              seed=s)), [tr])[0] for i, tr in enumerate(truth)] for s in seeds]
            table(f"{kind}, each band alone", np.array(alone))


if __name__ == "__main__":
    main()
