#!/usr/bin/env python3
"""What an OpenMP worker's wait costs: the parallel regions' wake-ups, for several spin counts.

    python3 scripts/omp_wait.py [--spins 0,1000,10000,30000] [--run RUN_DIR --cycles N]

For each spin count (libgomp's ``GOMP_SPINCOUNT``, read when libgomp loads, so each count runs in a
fresh process; 0 is ``OMP_WAIT_POLICY=PASSIVE``'s wait) it prints:

1. the extra time per parallel region on two threads against one, with a serial gap of ~1, ~5,
   ~30 and ~300 us between regions (a tiny region, so the figure is the wake-up alone): a worker
   that has gone to sleep must be woken, which on a virtual machine costs tens of microseconds;
   and how long an idle worker spins before it sleeps (CPU ms after one region, the main thread
   asleep);
2. with ``--run`` (a ``configs/shear-band.toml`` run, or any run whose stage before ``load`` has
   completed): N cycles of the load stage in memory on two threads, branched after that stage
   (wall and CPU seconds, and the process's voluntary and involuntary context switches: each sleep
   of a worker is one voluntary switch, a count the host's pace does not move), then the same on
   one thread.

3. with ``--scan 2000,10000,20000``: the median time of a control interval's position scan
   (``membranes.position_scan``, serial) and of the same scan as a parallel reduction, on two
   threads, each called after a 0.5-ms sleep as between two engine calls: whether a pass over the
   particles pays for the wake-up of its parallel region.

The figures are costs, not tests; wall times mean something only on an otherwise idle machine
(docs/engine.md, "Shared cores and the thread count").
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

_REGIONS = r"""
import time, numba, numpy as np
from numba import njit, prange

@njit(parallel=True)
def region(a):
    for i in prange(a.shape[0]):
        a[i] += 1.0

@njit
def loop(a, n, gap):
    s = 0.0
    for _ in range(n):
        region(a)
        for k in range(gap):
            s += (k ^ 7) * 1e-9
    return s

a = np.zeros(2)
numba.set_num_threads(2)
loop(a, 10, 10)
out = []
for gap in (0, 4000, 30000, 300000):
    per = {1: [], 2: []}
    for _ in range(3):
        for th in (1, 2):
            numba.set_num_threads(th)
            t0 = time.perf_counter()
            loop(a, 2000, gap)
            per[th].append((time.perf_counter() - t0) / 2000 * 1e6)
    t1, t2 = sorted(per[1])[1], sorted(per[2])[1]
    out.append(f"gap {t1:6.1f} us: +{t2 - t1:5.1f} us")
# how long an idle worker spins before it sleeps: the process's CPU time over a region and a long
# sleep, less the region (run with the count; the main thread sleeps, so the rest is the worker)
numba.set_num_threads(2)
time.sleep(0.2)
c0 = time.process_time()
for _ in range(20):
    region(a)
    time.sleep(0.1)
out.append(f"idle worker's spin {(time.process_time() - c0) / 20 * 1e3:.2f} ms CPU")
print("  ".join(out))
"""

_SCANS = r"""
import math, sys, time, numba, numpy as np
from numba import njit, prange
from biaxcli.stages.membranes import position_scan  # the library's (serial) scan

@njit(parallel=True)
def parallel_scan(pos, ref, specimen):
    # the same result as position_scan by count / max / min reductions
    bad = 0
    worst = 0.0
    lo, hi = math.inf, -math.inf
    for p in prange(pos.shape[0]):
        x, y = pos[p, 0], pos[p, 1]
        bad += not (math.isfinite(x) and math.isfinite(y))
        dx = x - ref[p, 0]
        dy = y - ref[p, 1]
        worst = max(worst, dx * dx + dy * dy)
        if specimen[p]:
            lo = min(lo, x)
            hi = max(hi, x)
    return bad == 0, math.sqrt(worst), lo, hi

numba.set_num_threads(2)
rng = np.random.default_rng(0)
out = []
for n in (int(v) for v in sys.argv[1].split(",")):
    pos = rng.random((n, 2))
    ref, spec = pos + 1e-6, rng.random(n) < 0.9
    res = {}
    for name, f in (("serial", position_scan), ("parallel", parallel_scan)):
        f(pos, ref, spec)
        ts = []
        for _ in range(200):
            time.sleep(5e-4)  # the worker falls asleep, as between two engine calls
            t0 = time.perf_counter()
            f(pos, ref, spec)
            ts.append(time.perf_counter() - t0)
        res[name] = sorted(ts)[100] * 1e6
    out.append(f"{n} disks: serial {res['serial']:.1f} us, parallel {res['parallel']:.1f} us")
print("  ".join(out))
"""

_STAGE = r"""
import resource, shutil, sys, tempfile, time
from pathlib import Path
import numba
SCRIPTS, RUN, CYCLES = sys.argv[1], sys.argv[2], int(sys.argv[3])
sys.path.insert(0, SCRIPTS)
from biaxcli import checkpoint as ck, pipeline
from biaxcli.stages import load
import pipeline_overhead as po
run = Path(RUN)
work = Path(tempfile.mkdtemp(prefix="biax-ompwait-"))
try:
    d = work / "branch"
    pipeline.branch(run, po._stage_before_load(run), [], d)
    path = pipeline.run_file(d)
    pipeline.execute(d, max_cycles=200)
    cfg = pipeline.load_config(d)
    name = ck.list_checkpoints(path)[-1]["name"]
    for th in (2, 1):
        numba.set_num_threads(th)
        staged, state, *_ = ck.load_checkpoint(path, name=name)
        load.advance(staged, cfg, state, 100)
        r0 = resource.getrusage(resource.RUSAGE_SELF)
        t0 = time.perf_counter()
        load.advance(staged, cfg, state, CYCLES)
        wall = time.perf_counter() - t0
        r1 = resource.getrusage(resource.RUSAGE_SELF)
        cpu = r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime
        print(f"    load stage, {th} thread(s), {CYCLES} cycles: wall {wall:.2f} s, CPU {cpu:.2f} s, "
              f"context switches {r1.ru_nvcsw - r0.ru_nvcsw} voluntary, {r1.ru_nivcsw - r0.ru_nivcsw} involuntary")
finally:
    shutil.rmtree(work, ignore_errors=True)
"""


def _run(code: str, spins: int, *args: str) -> str:
    """``code`` in a fresh interpreter with ``GOMP_SPINCOUNT=spins`` and ``args`` as its sys.argv[1:]."""
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}
    env["GOMP_SPINCOUNT"] = str(spins)
    done = subprocess.run([sys.executable, "-c", code, *args], env=env, capture_output=True, text=True)
    if done.returncode:
        sys.exit(done.stderr)
    return done.stdout.rstrip()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--spins", default="0,1000,10000,30000", help="comma-separated GOMP_SPINCOUNT values")
    ap.add_argument("--run", help="a run directory whose stage before load has completed")
    ap.add_argument("--cycles", type=int, default=1000)
    ap.add_argument("--scan", help="comma-separated particle counts: a position scan, serial and parallel")
    args = ap.parse_args(argv)
    scripts = os.path.dirname(os.path.abspath(__file__))
    for spins in (int(s) for s in args.spins.split(",")):
        print(f"GOMP_SPINCOUNT={spins}: per region, 2 threads over 1:  {_run(_REGIONS, spins)}")
        if args.run:
            # the values go in as arguments: a text substitution would also hit a path holding RUN
            print(_run(_STAGE, spins, scripts, args.run, str(args.cycles)))
        if args.scan:
            print(f"    position scan on 2 threads after a 0.5-ms sleep (median of 200):  {_run(_SCANS, spins, args.scan)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
