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
import time
from pathlib import Path

import numpy as np

from . import checkpoint as ck
from . import config as C
from .stages import base, generate, homogenize, load, membrane_init, seat

#: stage name -> module with start(sim, cfg, rng) and advance(sim, cfg, state, cycles)
STAGES = {"generate": generate, "seat": seat, "membrane-init": membrane_init, "homogenize": homogenize,
          "load": load}
ORDER = list(C.STAGES)

#: the first stage that reads each config section; a branch may change only sections whose
#: first reader comes after the stage it branches from
FIRST_USE = {"name": None, "stages": None, "specimen": "generate", "particles": "generate",
             "walls": "generate", "engine": "generate", "generate": "generate", "servo": "seat",
             "boundary": "membrane-init", "loading": "load"}

#: keys read by an earlier stage than their section's first reader, when ``condition(cfg)`` holds
KEY_FIRST_USE = {
    "servo.confining_stress": ("generate", lambda cfg: cfg.generate.seating_stress is None,
                               "generate installs the mean servo stress when generate.seating_stress is unset"),
    "servo.vertical_stress": ("generate", lambda cfg: cfg.generate.seating_stress is None,
                              "generate installs the mean servo stress when generate.seating_stress is unset"),
    "loading.strain_limit": ("membrane-init", lambda cfg: cfg.boundary.mode == "velocity",
                             "membrane-init sizes the boundary-ball columns of the velocity mode so that "
                             "neighbours touch at the strain limit"),
}

MODE_STAGES = C.MODE_STAGES
AVAILABLE_MODES = ("rigid", "stress", "velocity")

CHUNK_CYCLES = 2000
RUN_FILE = "run.h5"


class RunError(RuntimeError):
    """A run cannot start or continue (bad directory, unknown stage, refused branch...)."""


def run_file(run_dir: Path) -> Path:
    return Path(run_dir) / RUN_FILE


def log(run_dir: Path, message: str) -> None:
    stamp = _dt.datetime.now().isoformat(timespec="seconds")
    with open(Path(run_dir) / "log.txt", "a") as fh:
        fh.write(f"{stamp} {message}\n")


def check_stages(cfg) -> None:
    unknown = [s for s in cfg.stages if s not in STAGES]
    if unknown:
        raise RunError(f"stages = {cfg.stages}: {unknown} not available in this version of biax; "
                       f"available: {list(STAGES)}")
    positions = [ORDER.index(s) for s in cfg.stages]
    if positions != sorted(positions) or len(set(positions)) != len(positions):
        raise RunError(f"stages = {cfg.stages}: stages must be listed once each, in the order {ORDER}")
    mode = cfg.boundary.mode
    if mode not in AVAILABLE_MODES and any(s in cfg.stages for s in ("membrane-init", "homogenize", "load")):
        raise RunError(f"boundary.mode = {mode!r} is not available in this version of biax; "
                       f"available: {list(AVAILABLE_MODES)}")
    needs = MODE_STAGES[mode]
    extra = [s for s in ("membrane-init", "homogenize") if s in cfg.stages and s not in needs]
    if extra:
        raise RunError(f"stages = {list(cfg.stages)}: {extra} not used with boundary.mode = {mode!r} "
                       f"(it loads with {list(needs) or 'the lateral walls'} before load)")
    if "load" in cfg.stages:
        before = cfg.stages[: cfg.stages.index("load")]
        missing = [s for s in ("seat", *needs) if s not in before]
        if missing:
            raise RunError(f"stages = {list(cfg.stages)}: load with boundary.mode = {mode!r} needs {missing} "
                           f"before it")


def create(run_dir: Path, cfg, overwrite: bool = False) -> Path:
    """Make the run directory with its run.h5, config.toml and log."""
    check_stages(cfg)
    run_dir = Path(run_dir)
    path = run_file(run_dir)
    if path.exists() and not overwrite:
        raise RunError(f"{run_dir} holds a run already; use `biax resume {run_dir}` or choose another -o")
    run_dir.mkdir(parents=True, exist_ok=True)
    text = C.config_to_toml(cfg)
    ck.create_run(path, text, overwrite=overwrite)
    (run_dir / "config.toml").write_text(text)
    log(run_dir, f"created run, stages {cfg.stages}")
    return path


def load_config(run_dir: Path):
    path = run_file(run_dir)
    return C.config_from_toml_text(ck.read_config_toml(path))


def _rng_restore(cfg, rng_state):
    rng = np.random.default_rng(cfg.generate.seed)
    if rng_state:
        rng.bit_generator.state = rng_state
    return rng


def _starting_point(path: Path, cfg, stage: str):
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
    # what earlier stages established (e.g. seat's reference dimensions) travels on, prefixed
    state.update({k if "." in k else f"{before}.{k}": v for k, v in prev_state.items()})
    return sim, state, rng


def execute(run_dir: Path, progress=None, max_cycles: int | None = None, checkpoint_seconds: float = 300.0) -> bool:
    """Run (or continue) every unfinished stage of the run in ``run_dir``.

    ``max_cycles`` stops the run after about that many cycles in this call, with a partial
    checkpoint (for time-sliced batch jobs); returns True when all stages are complete.
    """
    run_dir = Path(run_dir)
    path = run_file(run_dir)
    cfg = load_config(run_dir)
    check_stages(cfg)
    records = ck.read_stages(path)
    budget = max_cycles
    for stage in cfg.stages:
        if records.get(stage, {}).get("completed"):
            continue
        if budget is not None and budget <= 0:
            log(run_dir, f"{stage}: not started (cycle budget spent)")
            return False
        module = STAGES[stage]
        sim, state, rng = _starting_point(path, cfg, stage)
        prior = records.get(stage, {})
        steps0 = sim.step_count - int(prior.get("steps", 0))
        wall0 = time.perf_counter() - float(prior.get("wall_time", 0.0))
        log(run_dir, f"{stage}: starting at step {sim.step_count}")
        last_save = time.perf_counter()
        while True:
            chunk = CHUNK_CYCLES if budget is None else max(min(CHUNK_CYCLES, budget), 1)
            try:
                report = module.advance(sim, cfg, state, chunk)
            except base.StageError as exc:
                log(run_dir, f"{stage}: failed: {exc}")
                raise
            if report.history and len(next(iter(report.history.values()))):
                ck.append_history(path, stage, report.history)
            if progress is not None:
                progress(stage, report, sim)
            if budget is not None:
                budget -= report.cycles
            if report.done:
                break
            if budget is not None and budget <= 0:
                ck.save_checkpoint(path, sim, stage, f"step{sim.step_count:012d}", state, rng.bit_generator.state)
                ck.mark_stage(path, stage, False, sim.step_count - steps0, time.perf_counter() - wall0)
                log(run_dir, f"{stage}: paused at step {sim.step_count} (cycle budget spent)")
                return False
            if time.perf_counter() - last_save > checkpoint_seconds:
                ck.save_checkpoint(path, sim, stage, f"step{sim.step_count:012d}", state, rng.bit_generator.state)
                last_save = time.perf_counter()
        wall = time.perf_counter() - wall0
        ck.save_checkpoint(path, sim, stage, "end", state, rng.bit_generator.state)
        summary = {k: v for k, v in report.summary.items() if isinstance(v, (int, float))}
        ck.mark_stage(path, stage, True, sim.step_count - steps0, wall, **summary)
        log(run_dir, f"{stage}: completed at step {sim.step_count} in {wall:.1f} s {json.dumps(summary)}")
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


def first_use(cfg, key: str) -> tuple[str | None, str, str]:
    """(first stage that reads ``key`` in this config, the key or section it goes by, why) for
    the branch rule."""
    if key in KEY_FIRST_USE:
        stage, condition, reason = KEY_FIRST_USE[key]
        if condition(cfg):
            return stage, key, f" ({reason})"
    section = key.split(".", 1)[0]
    return FIRST_USE.get(section), section, ""


def branch(run_dir: Path, from_stage: str, overrides: list[str], new_dir: Path) -> Path:
    """A new run that starts from the end of ``from_stage`` of ``run_dir`` with changed parameters
    for the later stages.  A change to a section that ``from_stage`` or an earlier stage read is
    refused, with the reason."""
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
            raise RunError(f"--set {item}: `{subject}` is first used by stage {first}{why}, which the branch "
                           f"reuses from {run_dir} (it ran up to {from_stage}); branch from an earlier stage "
                           f"or start a new run")
    new_cfg = C.config_with_overrides(cfg, overrides)
    path = create(new_dir, new_cfg)
    ck.copy_checkpoints(run_file(run_dir), path, cfg.stages[: upto + 1])
    log(new_dir, f"branched from {run_dir} at the end of {from_stage} with {overrides}")
    return path
