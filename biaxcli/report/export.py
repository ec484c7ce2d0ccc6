"""``biax export``: particles, contacts and the boundary of a stage's state as VTK XML (.vtu
UnstructuredGrid, ASCII, which ParaView, pyvista and meshio read) or CSV.

Files written into the output directory, for a stage ``<stage>``:

* ``<stage>_particles.vtu``: one vertex per particle at its centre (z = 0) with point data
  ``radius`` (m; ParaView: Glyph filter, sphere, scale by radius), ``velocity`` (m/s, z = 0),
  ``omega`` (rad/s), ``rotation`` (theta, rad), ``force`` (N, z = 0), ``moment`` (N m),
  ``external_force`` (N), ``specimen`` (1, 0 for the boundary balls of the velocity mode) and,
  for the load stage, ``displacement`` (m, from the start of loading: the end checkpoint of the
  stage before load);
* ``<stage>_contacts.vtu``: one line per touching ball-ball contact between the two centres,
  cell data ``fn`` (normal force, N), ``fs`` (shear force, N), ``force`` (force on j, N);
* ``<stage>_boundary.vtu``: the walls / platens that take part in contact detection and the
  membranes, as line segments (:func:`boundary_geometry`), cell data ``kind`` (0 wall, 1
  membrane) and ``part`` (the wall's index; the membrane's side, 0 left, 1 right);
* the same as ``<stage>_particles.csv`` (id, x, y, radius, vx, vy, omega, theta, fx, fy, moment,
  ext_fx, ext_fy, specimen) and ``<stage>_contacts.csv`` (i, j, fn, fs, fx, fy, xc, yc: the
  contact point of Eq. 3, m).

With ``snapshots`` (stage ``load``) the load's snapshots are written too, as
``load_<k>_particles.vtu`` / ``_contacts.vtu`` / ``_boundary.vtu`` (k = 000, 001, ...) with
the collections ``load_particles.pvd``, ``load_contacts.pvd``, ``load_boundary.pvd`` (ParaView
opens each as one time series; the time is the simulation time, s), or the CSV equivalents.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import checkpoint as ck
from .. import safefile
from ..checkpoint import run_file
from ..engine import measure
from .data import Frame, frame_from_checkpoint, load_frames, specimen_count, specimen_mask
from .fields import external_arms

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


#: VTK cell types (VTK's vtkCellType.h): a vertex, a line
VTK_VERTEX, VTK_LINE = 1, 3


def _data_array(name: str | None, a: np.ndarray, indent: str = "        ") -> str:
    """One ``<DataArray>`` in ASCII: Float64 / Int64 / UInt8 by the array's kind; [k, 2] arrays
    as 3-component vectors (z = 0)."""
    a = np.asarray(a)
    if a.ndim == 2 and a.shape[1] == 2:
        a = _vec3(a)
    kind = {"f": "Float64", "i": "Int64", "u": "UInt8" if a.dtype.itemsize == 1 else "Int64", "b": "UInt8"}[a.dtype.kind]
    comps = f' NumberOfComponents="{a.shape[1]}"' if a.ndim == 2 else ""
    nm = f' Name="{name}"' if name else ""
    flat = a.ravel()
    text = " ".join(f"{v:.17g}" for v in flat) if kind == "Float64" else " ".join(str(int(v)) for v in flat)
    return f'{indent}<DataArray type="{kind}"{nm}{comps} format="ascii">{text}</DataArray>\n'


def write_vtu(path: Path, points: np.ndarray, cells: list, cell_type: int, point_data: dict | None = None,
              cell_data: dict | None = None) -> Path:
    """A VTK XML UnstructuredGrid (.vtu, ASCII) of ``points`` [n, 2] (m, z = 0) and ``cells``
    (a list of index lists, all of ``cell_type``), with ``point_data`` / ``cell_data`` arrays by
    name ([n] or [n, 2]).  ParaView, pyvista and meshio read it."""
    pts = _vec3(np.asarray(points, dtype=float).reshape(-1, 2))
    conn = np.array([i for c in cells for i in c], dtype=np.int64)
    offsets = np.cumsum([len(c) for c in cells]).astype(np.int64)
    L = ['<?xml version="1.0"?>\n',
         '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" header_type="UInt64">\n',
         "  <UnstructuredGrid>\n", f'    <Piece NumberOfPoints="{len(pts)}" NumberOfCells="{len(cells)}">\n']
    for tag, data in (("PointData", point_data), ("CellData", cell_data)):
        if data:
            L.append(f"      <{tag}>\n")
            L.extend(_data_array(k, v) for k, v in data.items())
            L.append(f"      </{tag}>\n")
    L += ["      <Points>\n", _data_array(None, pts), "      </Points>\n", "      <Cells>\n",
          _data_array("connectivity", conn), _data_array("offsets", offsets),
          _data_array("types", np.full(len(cells), cell_type, dtype=np.uint8)), "      </Cells>\n",
          "    </Piece>\n", "  </UnstructuredGrid>\n", "</VTKFile>\n"]
    safefile.write_text(path, "".join(L))
    return Path(path)


def write_pvd(path: Path, entries: list) -> Path:
    """A ParaView collection (.pvd): ``entries`` = [(time s, file name relative to ``path``)],
    one time series."""
    rows = "".join(f'    <DataSet timestep="{t:.17g}" group="" part="0" file="{f}"/>\n' for t, f in entries)
    safefile.write_text(path, '<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n'
                          f"  <Collection>\n{rows}  </Collection>\n</VTKFile>\n")
    return Path(path)


def boundary_geometry(frame: Frame, specimen: np.ndarray):
    """The specimen's boundary as line segments: (points [k, 2] m, segments [s, 2] int, kind [s]
    int, part [s] int).  ``kind`` 0: a wall or platen taking part in contact detection (``part``
    its wall index), drawn along the wall across the particles' extent; 1: a membrane (``part``
    0 left, 1 right), the polyline from bottom to top through the points where its pressure acts
    (stress mode: x_p - r f / |f| of the particles with an external force,
    :func:`fields.external_arms`) or through the centres of the boundary balls (velocity mode:
    the particles outside the specimen)."""

    p, w = frame.particles, frame.walls
    centre = 0.5 * ((p.positions - p.radius[:, None]).min(axis=0) + (p.positions + p.radius[:, None]).max(axis=0))
    pts, segs, kind, part = [], [], [], []
    for k in range(w.count):
        if w.active.size and not w.active[k]:
            continue
        t = np.array([-w.normal[k, 1], w.normal[k, 0]])
        along = (p.positions - w.point[k]) @ t  # the particles' extent along the wall
        pts += [w.point[k] + float(np.min(along - p.radius)) * t, w.point[k] + float(np.max(along + p.radius)) * t]
        segs.append((len(pts) - 2, len(pts) - 1))
        kind.append(0)
        part.append(k)
    arm, f = external_arms(p)
    loaded = np.any(f != 0.0, axis=1) & specimen
    if np.any(~specimen):   # velocity mode: the boundary balls
        chains = [(~specimen) & (p.positions[:, 0] < centre[0]), (~specimen) & (p.positions[:, 0] >= centre[0])]
        at = p.positions
    else:                   # stress mode: the membrane's pressure points (left pushed to +x)
        chains = [loaded & (f[:, 0] > 0), loaded & (f[:, 0] < 0)]
        at = p.positions + arm
    for side, sel in enumerate(chains):
        idx = np.flatnonzero(sel)
        if idx.size < 2:
            continue
        idx = idx[np.argsort(at[idx, 1], kind="stable")]
        base = len(pts)
        pts += list(at[idx])
        segs += [(base + i, base + i + 1) for i in range(idx.size - 1)]
        kind += [1] * (idx.size - 1)
        part += [side] * (idx.size - 1)
    return (np.array(pts, dtype=float).reshape(-1, 2), np.array(segs, dtype=np.int64).reshape(-1, 2),
            np.array(kind, dtype=np.int64), np.array(part, dtype=np.int64))


def write_vtk(frame: Frame, specimen: np.ndarray, particles_path: Path, contacts_path: Path,
              boundary_path: Path, displacement: np.ndarray | None = None) -> list[Path]:
    """The particles as vertices (with ``displacement`` [n, 2] m as a point field when given),
    the touching contacts as lines, the walls / platens and membranes as lines (module
    docstring), each a .vtu file."""
    p = frame.particles
    data = {k: np.asarray(v) for k, v in _particle_columns(frame, specimen).items()}
    if displacement is not None:
        data["displacement"] = displacement
    write_vtu(particles_path, p.positions, [[i] for i in range(p.n)], VTK_VERTEX, point_data=data)
    on, c = _touching(frame)
    write_vtu(contacts_path, p.positions, [[int(a), int(b)] for a, b in zip(c.pair_i[on], c.pair_j[on])], VTK_LINE,
              cell_data={"fn": c.pair_fn[on], "fs": c.fs[on], "force": c.pair_out[on, :2]})
    pts, segs, kind, part = boundary_geometry(frame, specimen)
    write_vtu(boundary_path, pts, segs.tolist(), VTK_LINE, cell_data={"kind": kind, "part": part})
    return [particles_path, contacts_path, boundary_path]


def write_csv(frame: Frame, specimen: np.ndarray, particles_path: Path, contacts_path: Path) -> None:
    """The particles and the touching contacts as CSV tables (module docstring)."""
    p = frame.particles
    cols = [np.arange(p.n), p.positions[:, 0], p.positions[:, 1], p.radius, p.velocities[:, 0], p.velocities[:, 1],
            p.omega, p.theta, p.force[:, 0], p.force[:, 1], p.moment, p.external_force[:, 0],
            p.external_force[:, 1], specimen.astype(int)]
    header = "id,x,y,radius,vx,vy,omega,theta,fx,fy,moment,ext_fx,ext_fy,specimen"
    fmt = ["%d"] + ["%.17g"] * 12 + ["%d"]
    with safefile.replacing(particles_path) as fh:
        np.savetxt(fh, np.column_stack(cols), delimiter=",", header=header, comments="", fmt=fmt)
    on, c = _touching(frame)
    nrm, overlap = measure.pair_geometry(p, c)
    i = c.pair_i[on]
    xc = p.positions[i] + (p.radius[i] - 0.5 * overlap[on])[:, None] * nrm[on]
    cols = [i, c.pair_j[on], c.pair_fn[on], c.fs[on], c.pair_out[on, 0], c.pair_out[on, 1], xc[:, 0], xc[:, 1]]
    with safefile.replacing(contacts_path) as fh:
        np.savetxt(fh, np.column_stack(cols), delimiter=",", header="i,j,fn,fs,fx,fy,xc,yc", comments="",
                   fmt=["%d", "%d"] + ["%.17g"] * 6)


def _write(frame: Frame, specimen, out: Path, stem: str, fmt: str, displacement=None) -> list[Path]:
    if fmt == "vtk":
        return write_vtk(frame, specimen, out / f"{stem}_particles.vtu", out / f"{stem}_contacts.vtu",
                         out / f"{stem}_boundary.vtu", displacement)
    pp, cp = out / f"{stem}_particles.csv", out / f"{stem}_contacts.csv"
    write_csv(frame, specimen, pp, cp)
    return [pp, cp]


def export(run_dir: Path, stage: str, fmt: str, out: Path, snapshots: bool = False) -> list[Path]:
    """Write the state at the end of ``stage`` (its latest checkpoint when it has no end one)
    into the directory ``out`` (created); returns the files written."""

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
    if out.exists() and not out.is_dir():
        raise ExportError(f"-o {out}: exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    frames = load_frames(run_dir, snapshots=snapshots) if stage == "load" else None
    start = frames.start if frames is not None else None

    def since_loading(f: Frame):
        """Displacement from the start of loading [n, 2] m (load states only)."""
        if start is None or f.particles.n != start.particles.n:
            return None
        return f.particles.positions - start.particles.positions

    files = _write(frame, specimen_mask(frame.particles.n, count), out, stage, fmt, since_loading(frame))
    if snapshots:
        series = {kind: [] for kind in ("particles", "contacts", "boundary")}
        for k, s in enumerate(frames.snapshots):
            written = _write(s, specimen_mask(s.particles.n, count), out, f"load_{k:03d}", fmt, since_loading(s))
            files += written
            if fmt == "vtk":
                for kind, f in zip(series, written):
                    series[kind].append((s.time, f.name))
        if fmt == "vtk":
            files += [write_pvd(out / f"load_{kind}.pvd", entries) for kind, entries in series.items()]
    return files
