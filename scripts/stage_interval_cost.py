#!/usr/bin/env python3
"""Where the load stage's time per control interval goes, outside and inside the engine.

    python3 scripts/stage_interval_cost.py RUN_DIR [--cycles N] [--threads K] [--repeats R]

RUN_DIR as for ``scripts/pipeline_overhead.py`` (a run whose stage before ``load`` completed; it
is branched into a temporary directory, never written).  The script runs N cycles of
``load.advance`` in memory R times with the stage loop's callbacks timed one by one
(``base.drive`` wrapped: the control, the engine call, the observation, the samples, what
follows them), then, on the same state, the engine alone (``Simulation.run`` of N steps in one
call) and the engine in 10-step calls with nothing between them.  It prints microseconds per
control interval (wall, and CPU time of this process: both threads' at 2 threads), the medians of
the repeats.  The wall figures mean something only on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numba

from biaxcli import checkpoint as ck
from biaxcli import pipeline
from biaxcli.stages import base, load


def _clock():
    return time.perf_counter(), time.process_time()


class Timed:
    """Wall and CPU seconds per named part, summed over one stretch."""

    def __init__(self):
        self.parts = defaultdict(lambda: [0.0, 0.0])

    def wrap(self, name, f):
        if f is None:
            return None

        def timed(*a, **k):
            w0, c0 = _clock()
            try:
                return f(*a, **k)
            finally:
                w1, c1 = _clock()
                self.parts[name][0] += w1 - w0
                self.parts[name][1] += c1 - c0
        return timed


def _timed_drive(timer: Timed, real_drive):
    def drive(sim, cfg, cycles, series, sample, *, control=None, observe=None, after=None, due=None):
        run = sim.run
        sim.run = timer.wrap("engine (sim.run, 10 steps)", run)
        try:
            return real_drive(sim, cfg, cycles, series, timer.wrap("sample (history row)", sample),
                              control=timer.wrap("control (platens, membrane, damping frame)", control),
                              observe=timer.wrap("observe (counters, blow-up check)", observe),
                              after=timer.wrap("after (snapshot check)", after), due=due)
        finally:
            del sim.run  # back to the class's method
    return drive


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--cycles", type=int, default=3000)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    numba.set_num_threads(args.threads)
    cfg0 = pipeline.load_config(args.run_dir)
    stages = list(cfg0.stages)
    before = stages[stages.index("load") - 1]
    work = Path(tempfile.mkdtemp(prefix="biax-interval-"))
    try:
        d = work / "branch"
        pipeline.branch(args.run_dir, before, [], d)
        path = pipeline.run_file(d)
        pipeline.execute(d, max_cycles=200)  # JIT warm-up, and a first load checkpoint
        name = ck.list_checkpoints(path)[-1]["name"]
        cfg = pipeline.load_config(d)
        intervals = args.cycles // base.CONTROL_INTERVAL
        rows = defaultdict(list)
        real_drive = base.drive
        for _ in range(args.repeats):
            staged, state, *_ = ck.load_checkpoint(path, name=name)
            load.advance(staged, cfg, state, 100)  # warm
            timer = Timed()
            base.drive = _timed_drive(timer, real_drive)
            try:
                w0, c0 = _clock()
                load.advance(staged, cfg, state, args.cycles)
                w1, c1 = _clock()
            finally:
                base.drive = real_drive
            total = (w1 - w0, c1 - c0)
            inside = [0.0, 0.0]
            for k, (w, c) in timer.parts.items():
                rows[k].append((w, c))
                inside[0] += w
                inside[1] += c
            rows["stage loop's own (drive, rows)"].append((total[0] - inside[0], total[1] - inside[1]))
            rows["= stage loop (load.advance)"].append(total)
            sim, *_ = ck.load_checkpoint(path, name=name)
            sim.run(100)
            w0, c0 = _clock()
            sim.run(args.cycles)
            w1, c1 = _clock()
            rows["engine alone, one call"].append((w1 - w0, c1 - c0))
            sim, *_ = ck.load_checkpoint(path, name=name)
            sim.run(100)
            w0, c0 = _clock()
            for _ in range(intervals):
                sim.run(base.CONTROL_INTERVAL)
            w1, c1 = _clock()
            rows["engine alone, 10-step calls"].append((w1 - w0, c1 - c0))
        n = staged.particles.n
        print(f"{n} particles, {args.cycles} cycles ({intervals} control intervals) per stretch, "
              f"{args.threads} thread(s), threading layer {numba.threading_layer()}, {args.repeats} repeats")
        print(f"{'part':46s} {'wall us/interval':>17s} {'CPU us/interval':>16s}")
        for k, v in rows.items():
            w = statistics.median(x for x, _ in v) / intervals * 1e6
            c = statistics.median(y for _, y in v) / intervals * 1e6
            print(f"{k:46s} {w:17.1f} {c:16.1f}")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
