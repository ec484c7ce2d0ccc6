"""``biax export``: particles and contacts of a stage's state as VTK (legacy ASCII PolyData, which
ParaView opens directly) or CSV.

Files written into the output directory, for a stage ``<stage>``:

* ``<stage>_particles.vtk``: one vertex per particle at its centre (z = 0) with point data
  ``radius`` (m; ParaView: Glyph filter, sphere, scale by radius), ``velocity`` (m/s, z = 0),
  ``omega`` (rad/s), ``rotation`` (theta, rad), ``force`` (N, z = 0), ``moment`` (N m),
  ``external_force`` (N), ``specimen`` (1, 0 for the boundary balls of the velocity mode);
* ``<stage>_contacts.vtk``: one line per touching ball-ball contact between the two centres,
  cell data ``fn`` (normal force, N), ``fs`` (shear force, N), ``force`` (force on j, N);
* the same as ``<stage>_particles.csv`` (id, x, y, radius, vx, vy, omega, theta, fx, fy, moment,
  ext_fx, ext_fy, specimen) and ``<stage>_contacts.csv`` (i, j, fn, fs, fx, fy, xc, yc: the
  contact point of Eq. 3, m).

With ``snapshots`` (stage ``load``) the load's snapshots are written too, as
``load_particles_<k>.vtk`` / ``load_contacts_<k>.vtk`` (k = 000, 001, ...; ParaView reads the
numbered files as one time series) or the CSV equivalents.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import checkpoint as ck
from ..engine import measure
from .data import Frame, frame_from_checkpoint, load_frames, specimen_count, specimen_mask

FORMATS = ("vtk", "csv")


class ExportError(ValueError):
    """A bad request (unknown stage, format, nothing to export); the message names the option."""


def _particle_columns(frame: Frame, specimen: np.ndarray) -> dict:
    p = frame.particles
    return {"radius": p.radius, "velocity": p.velocities, "omega": p.omega, "rotation": p.theta, "force": p.force,
            "moment": p.moment, "external_force": p.external_force, "specimen": specimen.astype(np.int64)}


def _touching(frame: Frame):
    c = frame.contacts
    on = c.pair_fn > 0
    return on, c


def _vec3(a: np.ndarray) -> np.ndarray:
    return np.column_stack([a, np.zeros(a.shape[0])])


def _vtk_array(lines: list, name: str, a: np.ndarray) -> None:
    if a.ndim == 2:
        lines.append(f"VECTORS {name} double")
        lines.extend(" ".join(f"{v:.17g}" for v in row) for row in _vec3(a))
    else:
        kind = "int" if a.dtype.kind in "iub" else "double"
        lines.append(f"SCALARS {name} {kind} 1")
        lines.append("LOOKUP_TABLE default")
        lines.extend((f"{int(v)}" if kind == "int" else f"{v:.17g}") for v in a)


def write_vtk(frame: Frame, specimen: np.ndarray, particles_path: Path, contacts_path: Path, title: str) -> None:
    """The particles as vertices and the touching contacts as lines (module docstring)."""
    p = frame.particles
    n = p.n
    pts = [f"{x:.17g} {y:.17g} 0" for x, y in p.positions]
    head = ["# vtk DataFile Version 3.0", title[:250], "ASCII", "DATASET POLYDATA", f"POINTS {n} double", *pts]
    lines = head + [f"VERTICES {n} {2 * n}", *(f"1 {i}" for i in range(n)), f"POINT_DATA {n}"]
    for name, a in _particle_columns(frame, specimen).items():
        _vtk_array(lines, name, np.asarray(a))
    particles_path.write_text("\n".join(lines) + "\n")
    on, c = _touching(frame)
    i, j = c.pair_i[on], c.pair_j[on]
    m = int(i.size)
    lines = head + [f"LINES {m} {3 * m}", *(f"2 {a} {b}" for a, b in zip(i, j)), f"CELL_DATA {m}"]
    _vtk_array(lines, "fn", c.pair_fn[on])
    _vtk_array(lines, "fs", c.fs[on])
    _vtk_array(lines, "force", c.pair_out[on, :2])
    contacts_path.write_text("\n".join(lines) + "\n")


def write_csv(frame: Frame, specimen: np.ndarray, particles_path: Path, contacts_path: Path) -> None:
    """The particles and the touching contacts as CSV tables (module docstring)."""
    p = frame.particles
    cols = [np.arange(p.n), p.positions[:, 0], p.positions[:, 1], p.radius, p.velocities[:, 0], p.velocities[:, 1],
            p.omega, p.theta, p.force[:, 0], p.force[:, 1], p.moment, p.external_force[:, 0],
            p.external_force[:, 1], specimen.astype(int)]
    header = "id,x,y,radius,vx,vy,omega,theta,fx,fy,moment,ext_fx,ext_fy,specimen"
    fmt = ["%d"] + ["%.17g"] * 12 + ["%d"]
    np.savetxt(particles_path, np.column_stack(cols), delimiter=",", header=header, comments="", fmt=fmt)
    on, c = _touching(frame)
    nrm, overlap = measure.pair_geometry(p, c)
    i = c.pair_i[on]
    xc = p.positions[i] + (p.radius[i] - 0.5 * overlap[on])[:, None] * nrm[on]
    cols = [i, c.pair_j[on], c.pair_fn[on], c.fs[on], c.pair_out[on, 0], c.pair_out[on, 1], xc[:, 0], xc[:, 1]]
    np.savetxt(contacts_path, np.column_stack(cols), delimiter=",", header="i,j,fn,fs,fx,fy,xc,yc", comments="",
               fmt=["%d", "%d"] + ["%.17g"] * 6)


def _write(frame: Frame, specimen, out: Path, stem_p: str, stem_c: str, fmt: str, title: str) -> list[Path]:
    pp, cp = out / f"{stem_p}.{fmt}", out / f"{stem_c}.{fmt}"
    if fmt == "vtk":
        write_vtk(frame, specimen, pp, cp, title)
    else:
        write_csv(frame, specimen, pp, cp)
    return [pp, cp]


def export(run_dir: Path, stage: str, fmt: str, out: Path, snapshots: bool = False) -> list[Path]:
    """Write the state at the end of ``stage`` (its latest checkpoint when it has no end one)
    into the directory ``out`` (created); returns the files written."""
    from ..pipeline import run_file

    if fmt not in FORMATS:
        raise ExportError(f"--format {fmt!r}: allowed {', '.join(FORMATS)}")
    path = run_file(Path(run_dir))
    cks = ck.list_checkpoints(path)
    mine = [c for c in cks if c["stage"] == stage]
    if not mine:
        have = sorted({c["stage"] for c in cks}, key=[c["stage"] for c in cks].index)
        raise ExportError(f"--stage {stage!r}: no checkpoint of that stage in {run_dir} "
                          f"(stages with one: {', '.join(have) or 'none'})")
    if snapshots and stage != "load":
        raise ExportError(f"--snapshots: only the load stage has snapshots, not {stage!r}")
    ends = [c for c in mine if c["label"] == ck.END]
    chosen = ends[-1] if ends else mine[-1]
    frame = frame_from_checkpoint(path, chosen["name"], chosen["label"])
    count = specimen_count(ck.read_stages(path))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    title = f"biax stage {stage} ({chosen['label']}) step {chosen['step_count']}"
    files = _write(frame, specimen_mask(frame.particles.n, count), out, f"{stage}_particles", f"{stage}_contacts",
                   fmt, title)
    if snapshots:
        for k, s in enumerate(load_frames(run_dir).snapshots):
            files += _write(s, specimen_mask(s.particles.n, count), out, f"load_particles_{k:03d}",
                            f"load_contacts_{k:03d}", fmt, f"biax load snapshot {k} step {s.step_count}")
    return files
