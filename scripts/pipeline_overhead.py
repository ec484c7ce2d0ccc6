#!/usr/bin/env python3
"""What the load stage costs over the bare engine, on the same particles with the same features.

    python3 scripts/pipeline_overhead.py RUN_DIR [--cycles N] [--threads K | --threads 1,2] [--repeats R]
                                         [--parts] [--no-pipeline]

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

Each stretch's line ends with the host's steal during it (s of CPU on this process's cores,
:mod:`biaxcli.cpustat`; "n/a" without /proc/stat): a stretch the hypervisor took time from is
slower for a reason outside this machine.

``--threads 1,2`` (a comma list) compares thread counts (issue 21 item 7, docs/engine.md, "Measuring
what a second thread gives"): in each repeat the stage loop and then the engine run once on every
count, each on its own copy of the same checkpointed state, the order of the counts reversed every
other repeat; it prints per repeat each count's time over the first count's (wall, and CPU) with
the steal of each stretch, and their medians.  The pipeline stretch then runs once per repeat with
the largest count as the ceiling of the driver's own thread choice (as a real run would), or not at
all with ``--no-pipeline`` (each repeat then starts from the same checkpoint).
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

from biaxcli import bench, cpustat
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


PIPE, LOOP, ENGINE = "pipeline (load stage)", "stage loop (in memory)", "engine alone"


def _ratios(times, stretch, counts) -> dict[int, list[tuple[float, float]]]:
    """Per count k: each repeat's (wall, CPU) time of ``stretch`` on k over that on the first count."""
    first = times[stretch, counts[0]]
    return {k: [(w / w0, c / c0) for (w, c), (w0, c0) in zip(times[stretch, k], first)] for k in counts}


def _print_alternating(times, steal, counts, repeats, n, cycles, pipeline_ceiling) -> None:
    """The report of a ``--threads 1,2`` run: each stretch per count, then per repeat the ratios of
    the stage loop and the engine on each count to the first count, with the steal of each stretch."""
    listed = ",".join(map(str, counts))
    print(f"{n} particles, {cycles} cycles per stretch, threads {listed} alternating within each repeat "
          f"(the order reversed every other repeat), threading layer {numba.threading_layer()}; pipeline stretch: "
          + (f"at most {pipeline_ceiling} threads, the driver's thread choice within" if pipeline_ceiling else "skipped"))
    engine = {k: statistics.median(w for w, _ in times[ENGINE, k]) for k in counts}
    for (stretch, k), v in times.items():
        wall, cpu = statistics.median(w for w, _ in v), statistics.median(c for _, c in v)
        label = f"{stretch}, {'ceiling' if stretch == PIPE else 'threads'} {k}:"
        versus = "" if stretch == PIPE else f"  wall over the engine on {k}: {wall / engine[k]:.2f}"
        print(f"{label:36s} wall {wall:6.1f}, CPU {cpu:6.1f} ns per particle-step  "
              f"[wall {', '.join(f'{w:.1f}' for w, _ in v)}]{versus}")
    loop, eng = _ratios(times, LOOP, counts), _ratios(times, ENGINE, counts)
    first = counts[0]
    for r in range(repeats):
        order = counts if r % 2 == 0 else counts[::-1]
        parts = [f"{name} " + ", ".join(f"{k}/{first} {rat[k][r][0]:.2f} (CPU {rat[k][r][1]:.2f})"
                                       for k in counts[1:])
                 for name, rat in (("stage loop", loop), ("engine", eng))]
        st = "; ".join(f"{name} " + ", ".join(cpustat.fmt(steal[stretch, k][r]) for k in order)
                       for name, stretch in (("stage loop", LOOP), ("engine", ENGINE)))
        print(f"repeat {r + 1} (order {','.join(map(str, order))}): {'; '.join(parts)}; steal s in run order: {st}")
    for name, rat in (("stage loop", loop), ("engine", eng)):
        print(f"median over {repeats} repeats, {name}: " + ", ".join(
            f"{k}/{first} wall {statistics.median(w for w, _ in rat[k]):.2f} "
            f"(CPU {statistics.median(c for _, c in rat[k]):.2f})" for k in counts[1:]))


def _print_parts(parts, counts, intervals, repeats) -> None:
    """``--parts``: microseconds per control interval, a wall and a CPU column per count."""
    print(f"per control interval ({intervals} per stretch), median of {repeats}:")
    head = "".join(f" {'wall us':>9s} {'CPU us':>9s}" if len(counts) == 1 else
                   f" {f'wall us {k}':>11s} {f'CPU us {k}':>11s}" for k in counts)
    print(f"  {'part':44s}{head}")
    width = 9 if len(counts) == 1 else 11
    for name in parts[counts[0]]:
        cells = "".join(f" {statistics.median(w for w, _ in parts[k][name]) / intervals * 1e6:{width}.1f} "
                        f"{statistics.median(c for _, c in parts[k][name]) / intervals * 1e6:{width}.1f}"
                        for k in counts)
        print(f"  {name:44s}{cells}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--cycles", type=int, default=5000, help="cycles per timed stretch")
    ap.add_argument("--threads", default="1", help="numba threads: one count, or a comma list (1,2) whose counts "
                    "alternate within each repeat on copies of the same state")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--parts", action="store_true", help="also time the stage loop part by part")
    ap.add_argument("--no-pipeline", action="store_true", help="skip the pipeline stretch (each repeat then "
                    "starts from the same checkpoint)")
    args = ap.parse_args(argv)
    try:
        threads = bench.parse_threads(args.threads)
    except ValueError as exc:
        ap.error(str(exc))
    counts = [threads] if isinstance(threads, int) else threads
    numba.set_num_threads(max(counts))  # the pipeline stretch's ceiling: its thread choice picks within it
    before = _stage_before_load(args.run_dir)
    work = Path(tempfile.mkdtemp(prefix="biax-overhead-"))
    try:
        d = work / "branch"
        pipeline.branch(args.run_dir, before, [], d)
        path = pipeline.run_file(d)
        pipeline.execute(d, max_cycles=200)  # JIT warm-up, and a first load checkpoint
        sim, *_ = ck.load_checkpoint(path, name=_last_checkpoint(path))
        for k in counts:  # each count's thread pool started
            numba.set_num_threads(k)
            sim.run(20)
        n = sim.particles.n
        cfg = pipeline.load_config(d)
        times = defaultdict(list)  # (stretch, count) -> [(wall, CPU) ns per particle-step] per repeat
        steal = defaultdict(list)  # (stretch, count) -> [host steal s, or None] per repeat
        parts = {k: defaultdict(list) for k in counts}

        def timed(key, f):
            s0 = cpustat.read()
            w0, c0 = time.perf_counter(), time.process_time()
            f()
            scale = 1e9 / (args.cycles * n)
            times[key].append(((time.perf_counter() - w0) * scale, (time.process_time() - c0) * scale))
            steal[key].append(cpustat.steal_between(s0, cpustat.read()))

        for r in range(args.repeats):
            order = counts if r % 2 == 0 else counts[::-1]
            name = _last_checkpoint(path)  # pruned by the next pause
            sims = {k: ck.load_checkpoint(path, name=name)[0] for k in counts}
            staged = {k: ck.load_checkpoint(path, name=name)[:2] for k in counts}
            copies = {k: [ck.load_checkpoint(path, name=name) for _ in range(2)] for k in counts} if args.parts else None
            if not args.no_pipeline:
                numba.set_num_threads(max(counts))
                timed((PIPE, max(counts)), lambda: pipeline.execute(d, max_cycles=args.cycles))
            for k in order:
                numba.set_num_threads(k)
                timed((LOOP, k), lambda: load.advance(staged[k][0], cfg, staged[k][1], args.cycles))
            for k in order:
                numba.set_num_threads(k)
                timed((ENGINE, k), lambda: sims[k].run(args.cycles))
            for k in order if args.parts else ():
                numba.set_num_threads(k)
                _parts_stretch(copies[k], cfg, args.cycles, parts[k])
        if len(counts) == 1:
            _print_single(times, steal, counts[0], args, n)
        else:
            _print_alternating(times, steal, counts, args.repeats, n, args.cycles,
                               None if args.no_pipeline else max(counts))
        if args.parts:
            intervals = args.cycles // base.CONTROL_INTERVAL
            for k in counts:
                parts[k]["engine alone in one call"] = [(w * args.cycles * n * 1e-9, c * args.cycles * n * 1e-9)
                                                        for w, c in times[ENGINE, k]]
            _print_parts(parts, counts, intervals, args.repeats)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return 0


def _print_single(times, steal, k, args, n) -> None:
    """The report of one thread count: each stretch's medians and its ratio to the engine, then
    the host's steal during each stretch."""
    print(f"{n} particles, {args.cycles} cycles per stretch, {k} thread(s), "
          f"threading layer {numba.threading_layer()}")
    med = {s: (statistics.median(w for w, _ in v), statistics.median(c for _, c in v)) for (s, _), v in times.items()}
    engine = med[ENGINE]
    for (s, _), v in times.items():
        print(f"{s + ':':24s} wall {med[s][0]:6.1f}, CPU {med[s][1]:6.1f} ns per particle-step  "
              f"[wall {', '.join(f'{w:.1f}' for w, _ in v)}]  ratio to the engine: wall "
              f"{med[s][0] / engine[0]:.2f}, CPU {med[s][1] / engine[1]:.2f}")
    print("host steal during each stretch, s per repeat: " + "; ".join(
        f"{s} {', '.join(cpustat.fmt(x) for x in v)}" for (s, _), v in steal.items()))


if __name__ == "__main__":
    sys.exit(main())
