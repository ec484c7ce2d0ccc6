"""Reading a run for the report: the states of the load stage as frames (no computation).

A :class:`Frame` is one state of the assembly: particles, walls and contacts as the engine's
structs, from a checkpoint (full state) or a load snapshot (what :mod:`.snapshots` records; the
particles' constant properties come from the checkpoint before loading).  The frames of a run:

* ``start``: the end checkpoint of the stage before ``load`` (the displacement reference);
* ``snapshots``: the load snapshots in step order;
* ``end``: the load's end checkpoint, or its latest partial one in a run cut mid-load.

Any of them may be missing in a partial run (None / empty).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .. import checkpoint as ck
from .. import config as C
from ..checkpoint import run_file
from ..engine import Contacts, Particles, Walls


@dataclass
class Frame:
    """One state: ``label`` ("start", "snapshot", "end", "partial"), ``step_count``, ``time`` (s),
    ``eps_y`` (vertical strain of the load, None when unknown), the engine structs and the
    thickness t (m)."""

    label: str
    step_count: int
    time: float
    eps_y: float | None
    particles: Particles
    walls: Walls
    contacts: Contacts
    thickness: float

    @property
    def platens(self) -> tuple[float, float] | None:
        w = self.walls
        if "bottom" not in w.names or "top" not in w.names:
            return None
        return float(w.point[w.index("bottom"), 1]), float(w.point[w.index("top"), 1])


def touching_contacts(n: int, walls: int, pair_i, pair_j, pair_force, pair_fn, pair_fs, wall_p, wall_w,
                      wall_force, wall_fn) -> Contacts:
    """A :class:`Contacts` holding only touching contacts and their forces (for the
    measurements; not a neighbour list to step with): ``pair_force`` [m, 2] the force on j,
    ``wall_force`` [k, 2] the force on the particle, normal forces ``pair_fn`` [m], ``wall_fn`` [k]."""
    m, k = len(pair_i), len(wall_p)
    pair_out = np.zeros((m, 4))
    pair_out[:, :2] = pair_force
    wall_out = np.zeros((k, 4))
    wall_out[:, :2] = wall_force
    wall_out[:, 3] = wall_fn
    i32 = lambda a: np.asarray(a, dtype=np.int32)
    return Contacts(pair_i=i32(pair_i), pair_j=i32(pair_j), row_ptr=np.zeros(n + 1, dtype=np.int32),
                    col_ptr=np.zeros(n + 1, dtype=np.int32), col_pair=np.zeros(0, dtype=np.int32),
                    pair_par=np.zeros((m, 3)), fs=np.asarray(pair_fs, dtype=float), pair_out=pair_out,
                    pair_fn=np.asarray(pair_fn, dtype=float), wall_p=i32(wall_p), wall_w=i32(wall_w),
                    wall_ptr=np.zeros(n + 1, dtype=np.int32), wall_par=np.zeros((k, 3)), wall_fs=np.zeros(k),
                    wall_out=wall_out, ref_positions=np.zeros((n, 2)), ref_wall_points=np.zeros((walls, 2)))


def frame_from_checkpoint(path: Path, name: str, label: str, eps_y: float | None = None) -> Frame:
    sim, _, _, info = ck.load_checkpoint(path, name=name)
    return Frame(label, int(info["step_count"]), float(info["time"]), eps_y, sim.particles, sim.walls,
                 sim.contacts, float(sim.thickness))


def frame_from_snapshot(snap: dict, template: Frame) -> Frame:
    """A frame from a load snapshot; radii, masses and walls' other properties from
    ``template`` (the same particles, e.g. the start frame)."""
    p = replace(template.particles, positions=np.asarray(snap["positions"], dtype=float),
                velocities=np.asarray(snap["velocities"], dtype=float), theta=np.asarray(snap["theta"], dtype=float),
                omega=np.asarray(snap["omega"], dtype=float),
                external_force=np.asarray(snap["external_force"], dtype=float))
    w = replace(template.walls, point=np.asarray(snap["wall_point"], dtype=float),
                normal=np.asarray(snap["wall_normal"], dtype=float))
    c = touching_contacts(p.n, w.count, snap["pair_i"], snap["pair_j"], snap["pair_force"], snap["pair_fn"],
                          snap["pair_fs"], snap["wall_p"], snap["wall_w"], snap["wall_force"], snap["wall_fn"])
    eps = snap.get("eps_y")
    return Frame("snapshot", int(snap["step_count"]), float(snap["time"]), None if eps is None else float(eps),
                 p, w, c, template.thickness)


@dataclass
class RunFrames:
    """What a run has for the local fields (each piece may be missing)."""

    cfg: C.Config
    records: dict
    history: dict
    start: Frame | None
    snapshots: list
    end: Frame | None
    specimen_count: int | None

    def specimen(self, frame: Frame) -> np.ndarray:
        return specimen_mask(frame.particles.n, self.specimen_count)


def specimen_count(records: dict) -> int | None:
    """The specimen's particle count, from generate's record (None before generate ends)."""
    gen = records.get("generate", {})
    return int(gen["particles"]) if "particles" in gen else None


def specimen_mask(n: int, count: int | None) -> np.ndarray:
    """[n] bool: the specimen's particles, the first ``count`` (the boundary balls of the velocity
    mode, appended after them by membrane-init, left out); all when ``count`` is None."""
    k = n if count is None else min(count, n)
    return np.arange(n) < k


def _eps_at(history: dict, step: int) -> float | None:
    h = history.get("load", {})
    if "cycle" not in h or h["cycle"].size == 0:
        return None
    return float(np.interp(step, h["cycle"], h["eps_y"]))


def load_frames(run_dir: Path, snapshots: bool = True) -> RunFrames:
    """The frames of the run in ``run_dir`` (module docstring)."""

    path = run_file(Path(run_dir))
    cfg = C.config_from_toml_text(ck.read_config_toml(path), stored=True)
    records = ck.read_stages(path)
    history = ck.read_history(path)
    cks = ck.list_checkpoints(path)
    start = end = None
    snaps: list = []
    if "load" in cfg.stages and cfg.stages.index("load") > 0:
        before = cfg.stages[cfg.stages.index("load") - 1]
        ends = [c for c in cks if c["stage"] == before and c["label"] == ck.END]
        if ends:
            start = frame_from_checkpoint(path, ends[-1]["name"], "start", 0.0)
        mine = [c for c in cks if c["stage"] == "load"]
        done = [c for c in mine if c["label"] == ck.END]
        last = done[-1] if done else (mine[-1] if mine else None)
        if last is not None:
            end = frame_from_checkpoint(path, last["name"], "end" if done else "partial",
                                        _eps_at(history, last["step_count"]))
        if snapshots and start is not None:
            snaps = [frame_from_snapshot(s, start) for s in ck.read_snapshots(path, "load")]
            if end is not None:  # a cut run may hold snapshots past its last checkpoint
                snaps = [s for s in snaps if s.step_count <= end.step_count]
    return RunFrames(cfg, records, history, start, snaps, end, specimen_count(records))
