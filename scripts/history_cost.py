"""The cost of recording one chunk's history against the size of the run file (docs/robustness.md,
"History storage"): before, the driver appended each chunk's rows to the run file (a rewrite of
the whole file, ``checkpoint.append_history``); now it keeps them in memory (``pipeline._Pending``)
and writes them with the next checkpoint.

    PYTHONPATH=. python3 scripts/history_cost.py [--sizes-mb 1 10 100] [--repeats 5]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from biaxcli import checkpoint as ck
from biaxcli import pipeline

SERIES = ("cycle", "eps_y", "deviatoric", "sigma_x", "sigma_y", "volumetric")
ROWS = 200  # one chunk's rows (a sample every 10 steps of a 2,000-cycle chunk)


def rows() -> dict:
    return {k: np.random.default_rng(0).random(ROWS) for k in SERIES}


def grow(path: Path, megabytes: float) -> None:
    """Pad the run file with a snapshot of ``megabytes`` of float64 (the size, not the content, matters)."""
    n = int(megabytes * 2**20 / 8)
    ck.append_snapshots(path, "pad", [{"step_count": 0, "positions": np.zeros(n)}])


def median(f, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes-mb", type=float, nargs="+", default=[1, 10, 100])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    print(f"{'file MB':>8} {'append to file (s)':>19} {'in memory (s)':>14}")
    for mb in args.sizes_mb:
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "run.h5"
            ck.create_run(path, "x = 1\n")
            grow(path, mb)
            size = path.stat().st_size / 2**20
            before = median(lambda: ck.append_history(path, "load", rows()), args.repeats)
            pending = pipeline._Pending(path, "load")
            report = SimpleNamespace(history=rows(), snapshots=[])
            after = median(lambda: pending.add(report), args.repeats)
            print(f"{size:8.1f} {before:19.4f} {after:14.2e}")


if __name__ == "__main__":
    main()
