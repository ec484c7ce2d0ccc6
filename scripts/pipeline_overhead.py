#!/usr/bin/env python3
"""What the load stage costs over the bare engine, on the same particles with the same features.

    python3 scripts/pipeline_overhead.py RUN_DIR [--cycles N] [--threads K] [--repeats R]

RUN_DIR is a run whose stage before ``load`` has completed (e.g. ``biax run configs/shear-band.toml
-o runs/sb --set loading.strain_limit=-0.001``, or any finished run).  The script branches it
after that stage into a temporary directory and then, R times, alternating:

1. **pipeline**: ``pipeline.execute`` of the load stage for N more cycles (``--max-cycles``), i.e.
   everything a real run does: controls every interval, membrane detection, samples, snapshots,
   history appends and the checkpoint at the pause;
2. **stage loop**: the same N cycles of ``load.advance`` on the state of that stretch's start, in
   memory: what a long run costs between its checkpoints (written every 300 s), without the
   pause's checkpoint, which a short stretch over-weights;
3. **engine**: the same state advanced N steps by ``Simulation.run`` alone (one call; rebuilds
   included), with the features as the stage set them (rolling resistance, membrane forces held
   at their last values, damping and its frame).

It prints each in ns per particle-step (wall time, and CPU time of this process, which other
processes on a shared machine disturb less), their medians and the ratios to the engine.  The
JIT is warmed first.  The wall figures mean something only on an otherwise idle machine; they
are not tests.

``--parts`` adds, in each repeat, two more stretches on the same state: the stage loop with each
of ``base.drive``'s callbacks timed (the control, the engine call, the observation, the samples,
what follows them, and the loop's own rest), and the engine alone in 10-step calls with nothing
between them (what a call costs beyond its steps), and prints them in microseconds per control
interval (docs/engine.md, "Where the load stage's interval goes").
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


def _stage_before_load(run_dir: Path) -> str:
    cfg = pipeline.load_config(run_dir)
    stages = list(cfg.stages)
    if "load" not in stages:
        sys.exit(f"{run_dir}: its stages {stages} do not include load")
    before = stages[stages.index("load") - 1]
    records = ck.read_stages(pipeline.run_file(run_dir))
    if not records.get(before, {}).get("completed"):
        sys.exit(f"{run_dir}: stage {before} has not completed")
    return before


def _last_checkpoint(path: Path) -> str:
    return ck.list_checkpoints(path)[-1]["name"]


def _clock() -> tuple[float, float]:
    return time.perf_counter(), time.process_time()


class _Parts:
    """Wall and CPU seconds per part of the stage loop, summed over one stretch."""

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

    def drive(self, real_drive):
        """``base.drive`` with its callbacks and the engine call timed."""
        def drive(sim, cfg, cycles, series, sample, *, control=None, observe=None, after=None, due=None):
            sim.run = self.wrap("engine call (sim.run, 10 steps)", type(sim).run.__get__(sim))
            try:
                return real_drive(sim, cfg, cycles, series, self.wrap("sample (history row)", sample),
                                  control=self.wrap("control (platens, membrane, damping frame)", control),
                                  observe=self.wrap("observe (counters, blow-up check)", observe),
                                  after=self.wrap("after (snapshot check)", after), due=due)
            finally:
                del sim.run  # back to the class's method
        return drive


def _parts_stretch(copies, cfg, cycles, rows) -> None:
    """One stretch of the stage loop part by part, then the engine in 10-step calls (--parts), on
    two copies of the stretch's start (``ck.load_checkpoint``'s tuples)."""
    (staged, state, *_), (sim, *_) = copies
    timer, real_drive = _Parts(), base.drive
    base.drive = timer.drive(real_drive)
    try:
        w0, c0 = _clock()
        load.advance(staged, cfg, state, cycles)
        w1, c1 = _clock()
    finally:
        base.drive = real_drive
    inside = [sum(w for w, _ in timer.parts.values()), sum(c for _, c in timer.parts.values())]
    for k, v in timer.parts.items():
        rows[k].append(tuple(v))
    rows["the loop's own rest (drive, rows)"].append((w1 - w0 - inside[0], c1 - c0 - inside[1]))
    rows["= stage loop"].append((w1 - w0, c1 - c0))
    w0, c0 = _clock()
    for _ in range(cycles // base.CONTROL_INTERVAL):
        sim.run(base.CONTROL_INTERVAL)
    w1, c1 = _clock()
    rows["engine alone in 10-step calls"].append((w1 - w0, c1 - c0))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--cycles", type=int, default=5000, help="cycles per timed stretch")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--parts", action="store_true", help="also time the stage loop part by part")
    args = ap.parse_args(argv)
    numba.set_num_threads(args.threads)
    before = _stage_before_load(args.run_dir)
    work = Path(tempfile.mkdtemp(prefix="biax-overhead-"))
    try:
        d = work / "branch"
        pipeline.branch(args.run_dir, before, [], d)
        path = pipeline.run_file(d)
        pipeline.execute(d, max_cycles=200)  # JIT warm-up, and a first load checkpoint
        sim, *_ = ck.load_checkpoint(path, name=_last_checkpoint(path))
        sim.run(20)
        n = sim.particles.n
        cfg = pipeline.load_config(d)
        times = {"pipeline (load stage)": [], "stage loop (in memory)": [], "engine alone": []}
        parts = defaultdict(list)

        def timed(name, f):
            w0, c0 = time.perf_counter(), time.process_time()
            f()
            scale = 1e9 / (args.cycles * n)
            times[name].append(((time.perf_counter() - w0) * scale, (time.process_time() - c0) * scale))

        for _ in range(args.repeats):
            name = _last_checkpoint(path)  # pruned by the next pause
            sim, *_ = ck.load_checkpoint(path, name=name)
            staged, state, *_ = ck.load_checkpoint(path, name=name)
            copies = [ck.load_checkpoint(path, name=name) for _ in range(2)] if args.parts else None
            timed("pipeline (load stage)", lambda: pipeline.execute(d, max_cycles=args.cycles))
            timed("stage loop (in memory)", lambda: load.advance(staged, cfg, state, args.cycles))
            timed("engine alone", lambda: sim.run(args.cycles))
            if args.parts:
                _parts_stretch(copies, cfg, args.cycles, parts)
        print(f"{n} particles, {args.cycles} cycles per stretch, {args.threads} thread(s), "
              f"threading layer {numba.threading_layer()}")
        med = {k: (statistics.median(w for w, _ in v), statistics.median(c for _, c in v)) for k, v in times.items()}
        engine = med["engine alone"]
        for k, v in times.items():
            print(f"{k + ':':24s} wall {med[k][0]:6.1f}, CPU {med[k][1]:6.1f} ns per particle-step  "
                  f"[wall {', '.join(f'{w:.1f}' for w, _ in v)}]  ratio to the engine: wall "
                  f"{med[k][0] / engine[0]:.2f}, CPU {med[k][1] / engine[1]:.2f}")
        if parts:
            intervals = args.cycles // base.CONTROL_INTERVAL
            parts["engine alone in one call"] = [(w * args.cycles * n * 1e-9, c * args.cycles * n * 1e-9)
                                                 for w, c in times["engine alone"]]
            print(f"per control interval ({intervals} per stretch), median of {args.repeats}:")
            print(f"  {'part':44s} {'wall us':>9s} {'CPU us':>9s}")
            for k, v in parts.items():
                print(f"  {k:44s} {statistics.median(w for w, _ in v) / intervals * 1e6:9.1f} "
                      f"{statistics.median(c for _, c in v) / intervals * 1e6:9.1f}")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
