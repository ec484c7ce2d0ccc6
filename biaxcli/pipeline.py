"""The pipeline driver: runs stages in order, checkpoints to HDF5, records history, reports progress.

A run directory holds ``run.h5`` (checkpoints, history, stage records, the resolved config),
``config.toml`` (the resolved config, for people) and ``log.txt``.  The driver knows nothing of
rich or typer: progress goes through a callback ``progress(stage, report, sim)``.

Resuming: the driver starts each unfinished stage from the newest checkpoint that belongs to it
(a partial one written mid-stage) or else from the end checkpoint of the stage before it.  A
stage advances in whole control intervals and samples history on step counts, so where the run
was cut does not change its trajectory: a resumed run ends with the same arrays as an
uninterrupted one.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import shutil
import signal
import threading
import time
import traceback
from pathlib import Path

import numba
import numpy as np

from . import checkpoint as ck
from . import config as C
from . import cpustat, guard, lock, safefile
from .errors import Interrupted, RunError, RunFailure  # defined in errors, importable here
from .stages import base, generate, homogenize, load, membrane_init, registry, seat

#: stage name -> module with start(sim, cfg, rng) and advance(sim, cfg, state, cycles), in pipeline
#: order; each module declares itself (``STAGE``, :mod:`biaxcli.stages.registry`)
STAGES = {m.STAGE.name: m for m in sorted((generate, seat, membrane_init, homogenize, load),
                                          key=lambda m: registry.NAMES.index(m.STAGE.name))}
ORDER = list(registry.NAMES)
#: the branch rule: the first stage that reads a config key (from the stages' declarations)
first_use = registry.first_use

CHUNK_CYCLES = 2000
#: a chunk is also cut to about this many seconds (from the pace of the last one), so that on
#: large specimens a signal, the blow-up check and a progress update come at least this often:
#: a SIGTERM's checkpoint then lands within a batch scheduler's usual 30 s grace (Slurm's KillWait
#: default); a chunk's history rows stay in memory until the next checkpoint (:class:`_Pending`),
#: so a short chunk costs no file write
CHUNK_SECONDS = 15.0
#: first guess of the seconds per cycle and particle, before a chunk has been timed: the engine's
#: one-thread cost (docs/engine.md, "Cost") with room for the stages' per-interval Python work
PACE_GUESS = 2e-7
RUN_FILE = ck.RUN_FILE
LOG_FILE = "log.txt"
CONFIG_FILE = "config.toml"
#: what a run directory holds that biax wrote (``--overwrite`` removes these and nothing else):
#: the run file and its temporary, the config and log, the report, diagnostic checkpoints
WRITTEN = (RUN_FILE, RUN_FILE + ".tmp", CONFIG_FILE, LOG_FILE, "report", "diagnostic_*.h5")
#: signals that stop a run with a checkpoint of the current step (SIGHUP: the terminal closed)
STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))


run_file = ck.run_file  # the run directory's run.h5 (checkpoint code; re-exported for callers)


def log(run_dir: Path, message: str) -> None:
    """Append a line to the run's log.txt; best effort (a full disk must not turn the real
    error into a failure to log it)."""
    stamp = _dt.datetime.now().isoformat(timespec="seconds")
    try:
        with safefile.append(Path(run_dir) / LOG_FILE) as fh:  # a planted link is refused (ELOOP)
            fh.write(f"{stamp} {message}\n")
    except OSError:
        pass


def check_stages(cfg) -> None:
    unknown = [s for s in cfg.stages if s not in STAGES]
    if unknown:
        raise RunError(f"stages = {cfg.stages}: {unknown} not available in this version of biax; "
                       f"available: {list(STAGES)}")
    positions = [ORDER.index(s) for s in cfg.stages]
    if positions != sorted(positions) or len(set(positions)) != len(positions):
        raise RunError(f"stages = {cfg.stages}: stages must be listed once each, in the order {ORDER}")
    mode = cfg.boundary.mode
    if mode not in registry.MODES:
        raise RunError(f"boundary.mode = {mode!r} is not available in this version of biax; "
                       f"available: {list(registry.MODES)}")
    needs = registry.MODE_STAGES[mode]
    extra = [s for s in cfg.stages if mode not in registry.BY_NAME[s].modes]
    if extra:
        raise RunError(f"stages = {list(cfg.stages)}: {extra} not used with boundary.mode = {mode!r} "
                       f"(it loads with {list(needs) or 'the lateral walls'} before load)")
    if "load" in cfg.stages:
        before = cfg.stages[: cfg.stages.index("load")]
        missing = [s for s in ("seat", *needs) if s not in before]
        if missing:
            raise RunError(f"stages = {list(cfg.stages)}: load with boundary.mode = {mode!r} needs {missing} "
                           f"before it")


def _written_by_biax(run_dir: Path) -> list[Path]:
    """The entries of ``run_dir`` that biax wrote (:data:`WRITTEN`), links included as links."""
    out = []
    for pattern in WRITTEN:
        out += sorted(run_dir.glob(pattern)) if "*" in pattern else [run_dir / pattern]
    return [p for p in out if p.exists() or p.is_symlink()]


def _clear(run_dir: Path) -> None:
    """Remove what an earlier run wrote in ``run_dir`` (never through a link, nothing else)."""
    for p in _written_by_biax(run_dir):
        if p.is_dir() and not p.is_symlink() and p.name != "report":
            raise RunError(f"{p}: is a directory, which biax did not write; remove or rename it yourself")
        try:
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()
        except OSError as exc:
            raise RunError(f"{p}: cannot remove it for --overwrite: {exc.strerror or exc}") from None


def create(run_dir: Path, cfg, overwrite: bool = False) -> Path:
    """Make the run directory with its run.h5, config.toml and log.

    The directory must be new or empty, or hold a run (then ``overwrite`` replaces it); a
    non-empty directory that holds no run is refused unless ``overwrite``, which removes only
    what biax writes there (:data:`WRITTEN`), so a user's own files are never replaced."""
    check_stages(cfg)
    C.check_resources(cfg)
    run_dir = Path(run_dir)
    path = run_file(run_dir)
    if (path.exists() or path.is_symlink()) and not overwrite:
        raise RunError(f"{run_dir} holds a run already; use `biax resume {run_dir}`, choose another -o, or pass "
                       f"--overwrite to replace it")
    if run_dir.exists() and not run_dir.is_dir():
        raise RunError(f"{run_dir}: exists and is not a directory")
    if not overwrite and run_dir.is_dir() and any(p.name != lock.LOCK_FILE for p in run_dir.iterdir()):
        raise RunError(f"{run_dir}: the directory is not empty and holds no biax run; choose a new or empty -o, "
                       f"or pass --overwrite (which removes only the files biax writes: "
                       f"{', '.join(WRITTEN)})")
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RunError(f"{run_dir}: cannot create the run directory: {exc.strerror or exc}") from None
    text = C.config_to_toml(cfg)
    with _locked(run_dir):  # --overwrite must not replace the file of a run in progress
        if overwrite:
            _clear(run_dir)
        ck.create_run(path, text, overwrite=overwrite)
        try:
            safefile.write_text(run_dir / CONFIG_FILE, text)
        except OSError as exc:
            raise RunError(f"{run_dir}: cannot write {CONFIG_FILE}: {exc.strerror or exc}") from None
    log(run_dir, f"created run, stages {cfg.stages}")
    return path


def config_note(run_dir: Path) -> str | None:
    """What ``biax resume`` says about the files behind the run, one line each, or None: that
    ``config.toml`` no longer holds the config stored in run.h5 (it was edited by hand: resume
    always uses the stored one), and that the imported packing (``generate.from``) changed or is
    gone (:func:`packing_note`)."""
    run_dir = Path(run_dir)
    notes = [n for n in (_edited_note(run_dir), packing_note(run_dir)) if n]
    return "\n".join(notes) or None


def packing_note(run_dir: Path) -> str | None:
    """One line when the packing file the run imported (``generate.from``) no longer has the
    stored SHA-256 or cannot be read: a generate stage that has to start again refuses it; one that
    has started keeps the packing it imported (its checkpoints hold it); None otherwise."""
    try:
        cfg = load_config(run_dir)
    except (C.ConfigError, ck.CheckpointError):
        return None
    source = getattr(cfg.generate, "from")
    if source is None:
        return None
    try:
        digest = C.files.file_sha256(Path(source).read_bytes())
    except OSError as exc:
        what = f"cannot be read ({exc.strerror or exc})"
    else:
        if digest == cfg.generate.from_sha256:
            return None
        what = f"changed since the run read it (SHA-256 now {digest}, stored {cfg.generate.from_sha256})"
    return (f"note: the imported packing {source} {what}; this run keeps the packing its generate stage "
            f"imported, a generate stage that starts again refuses the file, and a new run reads it anew")


def _edited_note(run_dir: Path) -> str | None:
    mine = run_dir / CONFIG_FILE
    try:
        if safefile.is_link(mine) or not mine.is_file():
            return None
        edited = mine.read_text(errors="replace")
    except OSError:
        return None
    stored = ck.read_config_toml(run_file(run_dir))
    if edited == stored:
        return None
    try:
        C.config_from_toml_text(stored, stored=True)
    except C.ConfigError:
        return None  # the stored config itself is broken: the run's own error says so

    return (f"note: {mine} differs from the config stored in {run_file(run_dir)}; the stored config is used "
            f"(to change parameters, `biax branch {run_dir} --from STAGE --set KEY=VALUE -o NEW`)")


def load_config(run_dir: Path):
    path = run_file(run_dir)
    return C.config_from_toml_text(ck.read_config_toml(path), stored=True)


def _rng_restore(cfg, rng_state):
    rng = np.random.default_rng(cfg.generate.seed)
    if rng_state:
        rng.bit_generator.state = rng_state
    return rng


def starting_point(path: Path, cfg, stage: str):
    """(sim, state, rng) to continue ``stage`` from: its newest partial checkpoint, else the end
    of the stage before it, else nothing (the first stage)."""
    cks = ck.list_checkpoints(path)
    mine = [c for c in cks if c["stage"] == stage and c["label"] != "end"]
    if mine:
        sim, state, rng_state, _ = ck.load_checkpoint(path, name=mine[-1]["name"])
        return sim, state, _rng_restore(cfg, rng_state)
    idx = cfg.stages.index(stage)
    if idx == 0:
        rng = np.random.default_rng(cfg.generate.seed)
        sim, state = STAGES[stage].start(None, cfg, rng)
        return sim, state, rng
    before = cfg.stages[idx - 1]
    sim, prev_state, rng_state, _ = ck.load_checkpoint(path, stage=before)
    rng = _rng_restore(cfg, rng_state)
    sim, state = STAGES[stage].start(sim, cfg, rng)
    base.inherit(state, before, prev_state)
    return sim, state, rng


class _locked:
    """The run-directory lock (:mod:`biaxcli.lock`) as a context; LockError becomes RunError and
    a stale lock taken over is logged."""

    def __init__(self, run_dir: Path):
        self.run_dir = Path(run_dir)

    def __enter__(self):
        try:
            note = lock.acquire(self.run_dir)
        except lock.LockError as exc:
            raise RunError(str(exc)) from None
        if note:
            log(self.run_dir, note)
        return self

    def __exit__(self, *exc):
        lock.release(self.run_dir)


class _Signals:
    """While active, SIGINT / SIGTERM / SIGHUP only set ``received`` (the driver checkpoints and
    stops after the current chunk); a second signal raises KeyboardInterrupt at once (the
    atomic checkpoint writes keep the file intact).  Signals left ignored (``nohup``) stay
    ignored; outside the main thread nothing is installed.

    Re-entrant: the CLI enters :func:`catching_signals` before it reads the config, so that a
    signal during start-up or after the last stage is caught as well, and the driver's own
    ``with _Signals()`` then shares that one instance."""

    active: "_Signals | None" = None

    def __new__(cls):
        return cls.active if cls.active is not None else super().__new__(cls)

    def __init__(self):
        if getattr(self, "depth", 0):
            return
        self.received: int | None = None
        self.previous: dict = {}
        self.depth = 0

    def _handle(self, signum, frame):
        if self.received is not None:
            raise KeyboardInterrupt(f"second signal {signal.Signals(signum).name}")
        self.received = signum

    def __enter__(self):
        self.depth += 1
        if self.depth > 1:
            return self
        _Signals.active = self
        if threading.current_thread() is threading.main_thread():
            for sig in STOP_SIGNALS:
                old = signal.getsignal(sig)
                if old is signal.SIG_IGN:
                    continue
                self.previous[sig] = old
                signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc):
        self.depth -= 1
        if self.depth > 0:
            return
        _Signals.active = None
        for sig, old in self.previous.items():
            signal.signal(sig, old if old is not None else signal.SIG_DFL)
        self.previous = {}


def catching_signals() -> _Signals:
    """``with catching_signals() as sig:`` around a whole command (start-up, the run, the status
    after it): a stop signal only sets ``sig.received``; see :class:`_Signals`."""
    return _Signals()


def stopped(signals: _Signals, run_dir: Path, when: str) -> Interrupted:
    """The Interrupted of a signal received outside a stage (``when``: "before the run started",
    "after the last stage"), nothing to checkpoint."""
    sig = signal.Signals(signals.received).name
    log(run_dir, f"stopped by {sig} {when}")
    return Interrupted(f"stopped by {sig} {when}; the run file holds every completed checkpoint; continue "
                       f"with `biax resume {run_dir}`", signals.received, None)


def _chunk_cycles(budget: int | None, pace: float) -> int:
    """Cycles of the next ``advance`` call: CHUNK_CYCLES, or fewer so that it takes about
    CHUNK_SECONDS at ``pace`` s per cycle (whole control intervals), or what the budget leaves.
    Where a stage is cut does not change its trajectory (module docstring), so neither does this."""
    chunk = CHUNK_CYCLES
    if pace > 0.0:
        fit = int(CHUNK_SECONDS / pace) // base.CONTROL_INTERVAL * base.CONTROL_INTERVAL
        chunk = min(chunk, max(fit, base.CONTROL_INTERVAL))
    return chunk if budget is None else max(min(chunk, budget), 1)


def _last_good(path: Path) -> str:
    try:
        cks = ck.list_checkpoints(path)
    except ck.CheckpointError as exc:
        return f"the run file cannot be read ({exc})"
    if not cks:
        return f"no checkpoint yet in {path}"
    c = cks[-1]
    return f"last good checkpoint {c['name']} (step {c['step_count']}) in {path}"


def diagnostic_path(run_dir: Path, stage: str, step: int) -> Path:
    """Where the state of a failed stage is written: ``diagnostic_<stage>_step<N>.h5`` beside
    run.h5 (a run file of its own, so it can never replace or prune a good checkpoint)."""
    return Path(run_dir) / f"diagnostic_{stage}_{ck.step_tag(step)}.h5"


def _write_diagnostic(run_dir: Path, sim, stage: str, state: dict, rng, reason: str, problem=None) -> str:
    """Save the failing state beside the run file; returns the clause for the error message."""
    target = diagnostic_path(run_dir, stage, sim.step_count)
    extra = {"diagnostic.reason": reason}
    if problem is not None:
        extra.update({"diagnostic.kind": problem.kind, "diagnostic.quantity": problem.quantity,
                      "diagnostic.particle": problem.particle, "diagnostic.other": problem.other,
                      "diagnostic.value": float(problem.value), "diagnostic.limit": float(problem.limit)})
    try:
        ck.create_run(target, ck.read_config_toml(run_file(run_dir)), overwrite=True)
        ck.save_checkpoint(target, sim, stage, "diagnostic", {**state, **extra}, rng.bit_generator.state,
                           prune=False)
    except Exception as exc:  # the diagnosis must not hide the failure it diagnoses
        return f"no diagnostic checkpoint ({type(exc).__name__}: {exc})"
    return f"diagnostic checkpoint of the failing state: {target}"


def _failure(run_dir: Path, path: Path, sim, stage: str, state: dict, rng, text: str, problem=None) -> str:
    """The full message of a failed stage, after writing its diagnostic checkpoint and logging."""
    message = f"{text}; {_last_good(path)}; {_write_diagnostic(run_dir, sim, stage, state, rng, text, problem)}"
    log(run_dir, f"{stage}: failed: {message}")
    return message


def execute(run_dir: Path, progress=None, max_cycles: int | None = None, checkpoint_seconds: float = 300.0) -> bool:
    """Run (or continue) every unfinished stage of the run in ``run_dir``.

    ``max_cycles`` stops the run after about that many cycles in this call, with a partial
    checkpoint (for time-sliced batch jobs); returns True when all stages are complete.

    Failure handling (ARCHITECTURE.md, "Failure handling"): the run directory is locked for the
    call (:mod:`biaxcli.lock`; a second run refuses with :class:`RunError`); after every chunk the
    state is checked for a blow-up (:mod:`biaxcli.guard`), which stops the run with
    :class:`RunFailure` and a diagnostic checkpoint beside run.h5 (a stage's own failure keeps its
    :class:`~biaxcli.stages.base.StageError`, with the same additions); SIGINT, SIGTERM and SIGHUP
    checkpoint the current step and raise :class:`Interrupted`.
    """
    run_dir = Path(run_dir)
    path = run_file(run_dir)
    cfg = load_config(run_dir)
    check_stages(cfg)
    C.check_resources(cfg)
    ceiling = numba.get_num_threads()  # what the caller allows (numba's start-up count, a test's 1 ...)
    try:
        with _locked(run_dir), _Signals() as signals:
            if signals.received is not None:
                raise stopped(signals, run_dir, "before the run started")
            # the checkpoints of completed stages, histories and snapshots, before anything builds on them
            done = [s for s, r in ck.read_stages(path).items() if r.get("completed")]
            ck.verify_run(path, stages=done)
            return _run_stages(run_dir, path, cfg, signals, progress, max_cycles, checkpoint_seconds, ceiling)
    finally:
        numba.set_num_threads(ceiling)


def _stop(run_dir: Path, signals: _Signals, stage: str, step: int, name: str | None) -> Interrupted:
    sig = signal.Signals(signals.received).name
    where = f"checkpoint {name} written" if name else "at the end of the stage"
    log(run_dir, f"{stage}: stopped by {sig} at step {step} ({where})")
    return Interrupted(f"stopped by {sig} in stage {stage} at step {step}, {where}; continue with "
                       f"`biax resume {run_dir}`", signals.received, name)


#: particles per numba thread: below ~1,000 disks per thread a stage's 10-step engine calls are too
#: short for a second thread to pay for its start-up (docs/engine.md, "Thread count").
PARTICLES_PER_THREAD = 1000
#: chunks a stage runs on the chosen thread count before the other is tried again; doubled each
#: time a trial confirms the choice, up to MAX_RETRIAL_CHUNKS, so that a count that keeps losing
#: (e.g. two threads on shared cores) costs a few percent, not a ninth of the run
RETRIAL_CHUNKS = 8
MAX_RETRIAL_CHUNKS = 64
#: pace ratios (more threads / one thread, each from a chunk and its two neighbours) whose median
#: decides; one noisy chunk then cannot flip the choice
RATIO_SAMPLES = 3
#: more threads are chosen only when their median ratio is below 1 - THREAD_MARGIN (they burn k
#: times the CPU, so they must pay clearly); once chosen, they are kept while the ratio is below 1
THREAD_MARGIN = 0.05
#: cores' worth of CPU that other processes may use, beyond the cores a chunk's threads leave
#: free, before the cores count as shared: then the stage runs on one thread and nothing is timed
CONTENTION_SLACK = 0.5


def choose_threads(n: int, ceiling: int) -> int:
    """Numba's thread count for a stage of ``n`` particles: one per PARTICLES_PER_THREAD, at
    least 1, at most ``ceiling`` (the count the caller had set: numba's start-up count, i.e.
    NUMBA_NUM_THREADS or the cores, or what a test or a sweep worker chose).  Sets it and returns
    it.  Results do not depend on the thread count (tests/test_engine.py)."""
    k = thread_count(n, ceiling)
    numba.set_num_threads(k)
    return k


def thread_count(n: int, ceiling: int) -> int:
    """``choose_threads``' count without setting it."""
    return max(1, min(int(ceiling), n // PARTICLES_PER_THREAD))


class _Pending:
    """The history rows and snapshots a stage took since its last checkpoint, kept in memory and
    written to the run file just before the next checkpoint (:meth:`flush`).

    So a sample costs its rows in memory, not a rewrite of the run file (which grows with the
    run); the file is rewritten once more per checkpoint.  A run killed between checkpoints
    loses only rows past its last checkpoint, which the resumed stage takes again anyway
    (:func:`biaxcli.checkpoint.truncate_history`; snapshots are replaced by step).  Storage
    design and measured cost: docs/checkpoint-schema.md, docs/robustness.md."""

    def __init__(self, path: Path, stage: str):
        self.path, self.stage = path, stage
        self.rows: dict[str, list] = {}
        self.snapshots: list = []

    def add(self, report) -> None:
        if report.history and len(next(iter(report.history.values()))):
            for key, value in report.history.items():
                self.rows.setdefault(key, []).append(np.asarray(value, dtype=np.float64).reshape(-1))
        if report.snapshots:
            self.snapshots.extend(report.snapshots)

    def flush(self) -> None:
        if self.rows:
            ck.append_history(self.path, self.stage, {k: np.concatenate(v) for k, v in self.rows.items()})
            self.rows = {}
        if self.snapshots:
            ck.append_snapshots(self.path, self.stage, self.snapshots)
            self.snapshots = []

    def flush_quietly(self) -> None:
        """Flush on the way out of a failed stage: the report of the failure wants the rows, but a
        write failure must not hide the failure itself."""
        try:
            self.flush()
        except Exception:
            pass


class CpuProbe:
    """CPU time of other processes on this process's cores, per chunk: a sign of shared cores.

    Reads the busy time of the cores in this process's affinity set from /proc/stat (Linux,
    :mod:`biaxcli.cpustat`) and subtracts this process's own CPU time (all its threads,
    :func:`time.process_time`).  ``None`` where /proc/stat cannot be read: the thread choice then
    relies on timing alone."""

    STAT = cpustat.STAT

    def __init__(self):
        self.cpus = cpustat.affinity()
        self.last = self._sample()

    def _busy(self) -> float | None:
        """Busy seconds of our cores since boot: user, nice, system, irq, softirq, steal."""
        now = cpustat.read(self.cpus, self.STAT)
        return None if now is None else now.busy

    def _sample(self):
        return time.perf_counter(), time.process_time(), self._busy()

    def others(self) -> float | None:
        """Mean cores' worth of CPU used by other processes since the last call."""
        now = self._sample()
        (w0, own0, busy0), (w1, own1, busy1) = self.last, now
        self.last = now
        if busy0 is None or busy1 is None or w1 <= w0:
            return None
        return max(0.0, (busy1 - busy0) - (own1 - own0)) / (w1 - w0)


class ThreadChooser:
    """Picks a stage's thread count, chunk by chunk: ``choose_threads``' k or 1, whichever is
    faster by timing, and 1 on shared cores.  Only timing picks the count, and results do not
    depend on it (tests/test_engine.py), so a run is the same whatever is chosen.

    Decision logic only: the driver passes each chunk's wall seconds per cycle and the CPU used by
    other processes (:class:`CpuProbe`), so tests inject both (tests/test_pipeline_threads.py).

    * A stage's first chunk is not timed (kernels loaded from the cache, the first rebuild).
    * A pace is compared only with its neighbours: from three consecutive chunks a, b, a on two
      counts, ratio = pace(k) / pace(1) with the a's averaged, so a drift of the stage's work
      per cycle (expansions, band slips, membrane detections) cancels to first order.
    * The first RATIO_SAMPLES ratios come from alternating chunks k, 1, k, 1, k; then the median
      of the last RATIO_SAMPLES decides: k when below 1 - THREAD_MARGIN (below 1 to keep it).
    * The other count is retried every RETRIAL_CHUNKS chunks, the interval doubling (up to
      MAX_RETRIAL_CHUNKS) while trials confirm the choice, reset by a switch or by a trial that
      disagrees with it.
    * When other processes use more than ``cpus - k + CONTENTION_SLACK`` cores during a chunk,
      the cores are shared: the next chunks run on 1 thread, untimed, until that clears (there
      two threads cost more than one: docs/engine.md, "Shared cores").
    * The evidence carries over to the next stage of the same particle count (:meth:`new_stage`).
    """

    def __init__(self, n: int, ceiling: int, cpus: int | None = None, set_threads=numba.set_num_threads):
        self.n = n
        self.counts = sorted({thread_count(n, ceiling), 1}, reverse=True)
        self.set_threads = set_threads  # numba's; a test passes a stand-in
        self.k = self.counts[0]
        self.cpus = cpus if cpus is not None else _cores()
        self.current = 1
        self.best = 1
        self.decided = self.k == 1
        self.ratios: list[float] = []
        self.recent: list[tuple[int, float]] = []  # (count, pace) of the last timed chunks
        self.interval = RETRIAL_CHUNKS
        self.since_trial = 0
        self.contended = False
        self.warm_up = True
        self.chunks = {k: 0 for k in self.counts}

    def new_stage(self) -> None:
        """A new stage starts: its first chunk is untimed, and no ratio spans the two stages."""
        self.warm_up, self.recent = True, []
        self.chunks = {k: 0 for k in self.counts}

    def before_chunk(self) -> int:
        """Set and return the thread count of the next chunk."""
        if self.k == 1 or self.contended:
            self.current = 1
        elif self.warm_up:
            self.current = self.best
        elif not self.decided:  # alternate, k first
            self.current = 1 if self.recent and self.recent[-1][0] == self.k else self.k
        elif self.since_trial >= self.interval:
            self.current, self.since_trial = (1 if self.best == self.k else self.k), 0
        else:
            self.current, self.since_trial = self.best, self.since_trial + 1
        self.set_threads(self.current)
        self.chunks[self.current] += 1
        return self.current

    def after_chunk(self, seconds_per_cycle: float, others: float | None = None) -> str | None:
        """Record the chunk just run (its wall seconds per cycle; other processes' cores' worth of
        CPU meanwhile, None if unknown).  Returns a line for the log when the choice changes."""
        if self.k == 1:
            return None
        shared = others is not None and others > self.cpus - self.k + CONTENTION_SLACK
        untimed, self.warm_up = self.warm_up, False
        news = None
        if shared != self.contended:
            self.contended, self.recent = shared, []
            news = (f"cores shared (other processes used {others:.1f} of {self.cpus}): 1 thread until they are free"
                    if shared else "cores free again")
        if shared or untimed:
            return news
        self.recent = (self.recent + [(self.current, seconds_per_cycle)])[-3:]
        if len(self.recent) < 3:
            return news
        (a, pa), (b, pb), (c, pc) = self.recent
        if a != c or a == b:
            return news
        ratio = pb / (0.5 * (pa + pc)) if b == self.k else 0.5 * (pa + pc) / pb
        self.ratios = (self.ratios + [ratio])[-RATIO_SAMPLES:]
        if not self.decided and len(self.ratios) < RATIO_SAMPLES:
            return news
        median = float(np.median(self.ratios))
        keep = self.decided and self.best == self.k
        choice = self.k if median < (1.0 if keep else 1.0 - THREAD_MARGIN) else 1
        first, self.decided = not self.decided, True
        if first or choice != self.best:
            self.best, self.interval, self.since_trial = choice, RETRIAL_CHUNKS, 0
            return f"threads {choice}: {self.k} threads take {median:.2f}x the time of 1 (median of {len(self.ratios)})"
        # a trial that disagrees with the choice (outvoted so far) is checked again soon
        against = (ratio < (1.0 if keep else 1.0 - THREAD_MARGIN)) != (choice == self.k)
        self.interval = RETRIAL_CHUNKS if against else min(2 * self.interval, MAX_RETRIAL_CHUNKS)
        return news

    def summary(self) -> str:
        """Chunks per thread count in the current stage, for the log."""
        return ", ".join(f"{n} chunk{'' if n == 1 else 's'} on {k} thread{'s' if k > 1 else ''}"
                         for k, n in self.chunks.items())


def _cores() -> int:
    """How many cores this process may run on."""
    cores = cpustat.affinity()
    return len(cores) if cores is not None else (os.cpu_count() or 1)


def _run_stages(run_dir: Path, path: Path, cfg, signals: _Signals, progress, max_cycles, checkpoint_seconds,
                ceiling: int) -> bool:
    records = ck.read_stages(path)
    budget = max_cycles
    threads, probe = None, CpuProbe()  # one chooser per particle count: its evidence spans the stages
    for stage in cfg.stages:
        if records.get(stage, {}).get("completed"):
            continue
        if budget is not None and budget <= 0:
            log(run_dir, f"{stage}: not started (cycle budget spent)")
            return False
        module = STAGES[stage]
        try:
            sim, state, rng = starting_point(path, cfg, stage)
        except base.StageError as exc:
            log(run_dir, f"{stage}: failed: {exc}")
            raise
        except (ck.CheckpointError, C.ConfigError, KeyboardInterrupt, MemoryError):
            raise
        except Exception as exc:  # a bug: no state to keep yet, the traceback in the log
            log(run_dir, f"{stage}: internal error while starting:\n{traceback.format_exc()}")
            raise RunFailure(f"{stage}: internal error while starting the stage: {type(exc).__name__}: {exc} "
                             f"(traceback in {Path(run_dir) / 'log.txt'}); {_last_good(path)}") from exc
        dropped = ck.truncate_history(path, stage, sim.step_count)
        if dropped:  # a run killed between checkpoints had recorded them; they come again
            log(run_dir, f"{stage}: dropped {dropped} history rows past step {sim.step_count} (the run was "
                         f"stopped after its last checkpoint)")
        prior = records.get(stage, {})
        steps0 = sim.step_count - int(prior.get("steps", 0))
        wall0 = time.perf_counter() - float(prior.get("wall_time", 0.0))
        log(run_dir, f"{stage}: starting at step {sim.step_count}")
        unstable = guard.critical_timestep_problem(sim)
        if unstable is not None:
            raise C.ConfigError([unstable.text])
        if threads is None or threads.n != sim.particles.n:
            threads = ThreadChooser(sim.particles.n, ceiling)
        threads.new_stage()
        log(run_dir, f"{stage}: numba threads {' or '.join(map(str, threads.counts))} (the faster by timing) "
                     f"for {sim.particles.n} particles")
        last_save = time.perf_counter()
        pace = PACE_GUESS * max(sim.particles.n, 1)
        max_overlap = guard.overlap_limit(sim)  # generate starts from Eq. 14's deep overlaps
        pending = _Pending(path, stage)
        while True:
            chunk = _chunk_cycles(budget, pace)
            timed = len(threads.counts) > 1  # one count (small specimens, sweep workers): nothing to time
            threads.before_chunk()
            if timed:
                probe.others()  # the CPU of other processes from here
            started = time.perf_counter()
            try:
                report = module.advance(sim, cfg, state, chunk)
                guard.raise_if_blown(sim, stage, max_overlap)
            except guard.BlowUp as exc:
                pending.flush_quietly()
                raise RunFailure(_failure(run_dir, path, sim, stage, state, rng, str(exc), exc.problem)) from None
            except base.StageError as exc:
                # a blow-up is often what keeps a stage from converging: say so first
                blown = guard.check(sim, max_overlap)
                text = str(exc) if blown is None else f"{guard.BlowUp(blown, stage, sim.step_count)} (then: {exc})"
                pending.flush_quietly()
                raise base.StageError(_failure(run_dir, path, sim, stage, state, rng, text, blown)) from None
            except (KeyboardInterrupt, MemoryError):
                raise
            except Exception as exc:  # a bug: keep the state for a diagnosis, the traceback in the log
                log(run_dir, f"{stage}: internal error:\n{traceback.format_exc()}")
                text = (f"{stage}: internal error at step {sim.step_count}: {type(exc).__name__}: {exc} "
                        f"(traceback in {Path(run_dir) / 'log.txt'})")
                pending.flush_quietly()
                raise RunFailure(_failure(run_dir, path, sim, stage, state, rng, text)) from exc
            pace = (time.perf_counter() - started) / max(report.cycles, 1)
            change = threads.after_chunk(pace, probe.others() if timed else None)
            if change is not None:
                log(run_dir, f"{stage}: at step {sim.step_count}, {change}")
            pending.add(report)  # history rows and particle snapshots, written with the next checkpoint
            if progress is not None:
                progress(stage, report, sim)
            if budget is not None:
                budget -= report.cycles
            if report.done:
                break
            if budget is not None and budget <= 0:
                pending.flush()
                ck.save_checkpoint(path, sim, stage, ck.PARTIAL, state, rng.bit_generator.state)
                ck.mark_stage(path, stage, False, sim.step_count - steps0, time.perf_counter() - wall0)
                log(run_dir, f"{stage}: paused at step {sim.step_count} (cycle budget spent)")
                return False
            if signals.received is not None:
                pending.flush()
                name = ck.save_checkpoint(path, sim, stage, ck.PARTIAL, state, rng.bit_generator.state)
                ck.mark_stage(path, stage, False, sim.step_count - steps0, time.perf_counter() - wall0)
                raise _stop(run_dir, signals, stage, sim.step_count, name)
            if time.perf_counter() - last_save > checkpoint_seconds:
                pending.flush()
                ck.save_checkpoint(path, sim, stage, ck.PARTIAL, state, rng.bit_generator.state)
                last_save = time.perf_counter()
        wall = time.perf_counter() - wall0
        pending.flush()
        ck.save_checkpoint(path, sim, stage, "end", state, rng.bit_generator.state)
        summary = {k: v for k, v in report.summary.items() if isinstance(v, (int, float))}
        ck.mark_stage(path, stage, True, sim.step_count - steps0, wall, **summary)
        log(run_dir, f"{stage}: completed at step {sim.step_count} in {wall:.1f} s {json.dumps(summary)}")
        if len(threads.counts) > 1:
            log(run_dir, f"{stage}: {threads.summary()}")
        if signals.received is not None and stage != cfg.stages[-1]:
            raise _stop(run_dir, signals, stage, sim.step_count, None)
    return True


def status(run_dir: Path) -> list[dict]:
    """One row per configured stage: name, completed, steps, wall_time (s), and its summary."""
    cfg = load_config(run_dir)
    records = ck.read_stages(run_file(run_dir))
    rows = []
    for stage in cfg.stages:
        r = dict(records.get(stage, {}))
        rows.append({"stage": stage, "completed": bool(r.pop("completed", False)),
                     "steps": int(r.pop("steps", 0)), "wall_time": float(r.pop("wall_time", 0.0)), **r})
    return rows


def branch(run_dir: Path, from_stage: str, overrides: list[str], new_dir: Path) -> Path:
    """A new run that starts from the end of ``from_stage`` of ``run_dir`` with changed parameters
    for the later stages.  A change to a key that ``from_stage`` or an earlier stage reads
    (:func:`first_use`, from the stages' declarations) is refused, with the reason."""
    run_dir, new_dir = Path(run_dir), Path(new_dir)
    cfg = load_config(run_dir)
    if from_stage not in cfg.stages:
        raise RunError(f"--from {from_stage}: not a stage of this run ({cfg.stages})")
    records = ck.read_stages(run_file(run_dir))
    if not records.get(from_stage, {}).get("completed"):
        raise RunError(f"--from {from_stage}: that stage has not completed in {run_dir}")
    upto = cfg.stages.index(from_stage)
    for item in overrides:
        key = item.split("=", 1)[0].strip()
        first, subject, why = first_use(cfg, key)
        if first is not None and first in ORDER and ORDER.index(first) <= ORDER.index(from_stage):
            before = [s for s in cfg.stages if ORDER.index(s) < ORDER.index(first)]
            # generate comes first: no branch can change what it reads, only a new run
            advice = (f"branch from a stage before {first} (--from {before[-1]}) or start a new run" if before else
                      f"no stage runs before {first}, so start a new run with this change "
                      f"(`biax run CONFIG -o DIR --set {item}`)")
            raise RunError(f"--set {item}: `{subject}` is first used by stage {first}{why}, which the branch "
                           f"reuses from {run_dir} (it ran up to {from_stage}); {advice}")
    new_cfg = C.config_with_overrides(cfg, overrides)
    path = create(new_dir, new_cfg)
    ck.copy_checkpoints(run_file(run_dir), path, cfg.stages[: upto + 1])
    log(new_dir, f"branched from {run_dir} at the end of {from_stage} with {overrides}")
    return path
