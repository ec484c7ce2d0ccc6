"""biax from Python (a script, a notebook): run a config, open a run, read its history as arrays,
its particle snapshots and its summary, without the CLI (docs/api.md).

A thin layer over :mod:`biaxcli.pipeline` (running), :mod:`biaxcli.checkpoint` (the run file)
and :mod:`biaxcli.report` (frames, summary); it sits above them, beside the sweep.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable

import numpy as np

from . import checkpoint as ck
from . import config as C
from . import pipeline
from .errors import CheckpointError
from .report import data, summary


def run(config, out, *, overrides: Iterable[str] = (), overwrite: bool = False,
        max_cycles: int | None = None, progress=None) -> "Run":
    """Run the stages of ``config`` (a TOML path or a :class:`biaxcli.config.Config`) into the new
    run directory ``out`` and return it as a :class:`Run`.

    ``overrides``: ``"key=value"`` strings, as ``--set`` takes; ``overwrite`` replaces a run
    already in ``out``; ``max_cycles`` pauses after about that many cycles (``Run.resume``
    continues); ``progress(stage, report, sim)`` is called after each chunk of cycles.  Bad input
    raises :class:`biaxcli.errors.ConfigError`, a failed run :class:`biaxcli.errors.RunFailure`.
    """
    cfg = C.load_config(config) if isinstance(config, (str, Path)) else config
    cfg = C.config_with_overrides(cfg, list(overrides))
    pipeline.create(Path(out), cfg, overwrite=overwrite)
    r = Run(out)
    r.resume(max_cycles=max_cycles, progress=progress)
    return r


def open(run_dir) -> "Run":  # noqa: A001 (api.open reads as the verb it is)
    """The run in ``run_dir`` (a directory holding ``run.h5``); a CheckpointError if there is none."""
    return Run(run_dir)


class Run:
    """A run directory: its config, stage records, history, snapshots and summary.

    Reads go to the run file each time (a run still going shows its latest state), except the
    particle frames, which are read once by :meth:`snapshot` and kept.
    """

    def __init__(self, run_dir):
        self.dir = Path(run_dir)
        self.file = ck.run_file(self.dir)
        if not self.file.exists():
            raise CheckpointError(f"{self.dir}: no {self.file.name} here; is this a biax run directory?")
        self._frames = None

    def __repr__(self) -> str:
        return f"Run({str(self.dir)!r})"

    @property
    def config(self) -> C.Config:
        """The resolved config the run was made with."""
        return pipeline.load_config(self.dir)

    def resume(self, *, max_cycles: int | None = None, progress=None) -> bool:
        """Continue from the last checkpoint (a finished run returns at once); True when every
        stage has completed, False when paused by ``max_cycles``."""
        self._frames = None
        return pipeline.execute(self.dir, progress=progress, max_cycles=max_cycles)

    def stages(self) -> list[dict]:
        """One dict per configured stage: ``stage``, ``completed``, ``steps``, ``wall_time`` (s)
        and the stage's summary figures (as ``biax status --json``)."""
        return pipeline.status(self.dir)

    def history(self, stage: str = "load") -> dict[str, np.ndarray]:
        """The stage's time series, ``{series: 1-D array}`` of equal length, one row per
        recorded cycle (columns and units: docs/checkpoint-schema.md)."""
        return ck.read_history(self.file, stage)

    def _load_frames(self) -> data.RunFrames:
        if self._frames is None:
            self._frames = data.load_frames(self.dir)
        return self._frames

    def snapshot_count(self) -> int:
        """How many particle snapshots the load took (``loading.snapshots``)."""
        return len(self._load_frames().snapshots)

    def snapshot(self, i: int) -> data.Frame:
        """The load's ``i``-th particle snapshot (negative counts from the end) as a
        :class:`biaxcli.report.data.Frame`: ``step_count``, ``time`` (s), ``eps_y``,
        ``particles`` (``positions [n, 2]`` m, ``radius [n]`` m, ``velocities [n, 2]`` m/s, ...),
        ``walls`` and ``contacts``; an IndexError past the last."""
        snaps = self._load_frames().snapshots
        if not -len(snaps) <= i < len(snaps):
            raise IndexError(f"snapshot {i}: {self.dir} has {len(snaps)} load snapshots")
        return snaps[i]

    def end(self, stage: str | None = None):
        """The engine :class:`biaxcli.engine.Simulation` at the end of ``stage`` (default: the last
        checkpoint), ready to be stepped further from Python (docs/engine.md)."""
        return ck.load_checkpoint(self.file, stage=stage)[0]

    def summary(self) -> dict:
        """The content of ``summary.json`` (keys, units and definitions: docs/report.md), computed
        from the run file; a partial run gives None where a piece is missing."""
        return summary.summarize(self.dir)
