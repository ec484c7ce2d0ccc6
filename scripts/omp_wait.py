#!/usr/bin/env python3
"""What an OpenMP worker's wait costs: the parallel regions' wake-ups, for several spin counts.

    python3 scripts/omp_wait.py [--spins 0,1000,10000,30000] [--run RUN_DIR --cycles N]

For each spin count (libgomp's ``GOMP_SPINCOUNT``, read when libgomp loads, so each count runs in a
fresh process; 0 is ``OMP_WAIT_POLICY=PASSIVE``'s wait) it prints:

1. the extra time per parallel region on two threads against one, with a serial gap of ~1, ~5,
   ~30 and ~300 us between regions (a tiny region, so the figure is the wake-up alone): a worker
   that has gone to sleep must be woken, which on a virtual machine costs tens of microseconds;
2. with ``--run`` (a ``configs/shear-band.toml`` run, or any run whose stage before ``load`` has
   completed): N cycles of the load stage in memory on two threads, branched after that stage
   (wall and CPU seconds, and the process's voluntary and involuntary context switches: each sleep
   of a worker is one voluntary switch, a count the host's pace does not move), then the same on
   one thread.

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
    args = ap.parse_args(argv)
    scripts = os.path.dirname(os.path.abspath(__file__))
    for spins in (int(s) for s in args.spins.split(",")):
        print(f"GOMP_SPINCOUNT={spins}: per region, 2 threads over 1:  {_run(_REGIONS, spins)}")
        if args.run:
            # the values go in as arguments: a text substitution would also hit a path holding RUN
            print(_run(_STAGE, spins, scripts, args.run, str(args.cycles)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
