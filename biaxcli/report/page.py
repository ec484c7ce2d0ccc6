"""``biax report DIR``: writes ``DIR/report/`` -- summary.json, the figures, the data files and
``report.md``, the page that puts them together.  Works on a partial run: it writes what the run
has and lists only that (the page says what is missing).
"""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path

import numpy as np

from .. import checkpoint as ck
from .. import safefile
from ..errors import UsageError
from ..checkpoint import run_file
from ..pipeline import load_config
from . import band as B
from . import fields as F
from . import rate
from .analysis import Analysis, Options, analyse
from ..engine import fabric as FB
from .data import frame_from_checkpoint, load_frames
from .movie import write_movie
from .summary import dilatancy_angles, friction_angle, summarize, DILATANCY_MIN_ROWS, DILATANCY_WINDOW

REPORT_DIR = "report"
#: the colour scales of the coarse-grained maps are set by the nodes more than this many kernel
#: widths inside the specimen's edge: nearer, the kernel takes in the void outside (solid fraction
#: low, void ratio high) and a corner's few nodes would set the scale
SCALE_MARGIN_WIDTHS = 2.0
#: every file the report writes; those left from an earlier report are removed first, so the
#: directory holds only what this report found
REPORT_FILES = ("summary.json", "report.md", "history_load.csv", "cells_end.csv", "cell_history.csv", "fields.npz",
                "stress_strain.png", "confinement.png", "stress_path.png", "force_chains.png", "displacement.png", "rotations.png",
                "shear_strain.png", "void_ratio.png", "stress_fields.png", "cells.png", "band.png", "cell_history.png",
                "fabric.png", "fabric_roses.png", "movie.mp4", "movie.gif")
_BRANCH_RE = re.compile(r"branched from (.+?) at the end of ")


# -- branch families -------------------------------------------------------------------------------
def _parent(run_dir: Path) -> Path | None:
    log = Path(run_dir) / "log.txt"
    if not log.exists():
        return None
    for line in log.read_text(errors="replace").splitlines():
        m = _BRANCH_RE.search(line)
        if m:
            return Path(m.group(1))
    return None


def _root(run_dir: Path) -> Path:
    seen = set()
    cur = Path(run_dir).resolve()
    while cur not in seen:
        seen.add(cur)
        parent = _parent(cur)
        if parent is None:
            break
        parent = parent if parent.is_absolute() else (Path.cwd() / parent)
        cur = parent.resolve()
    return cur


def family(run_dir: Path) -> list[Path]:
    """The runs of ``run_dir``'s branch family: run directories beside it (and beside the run
    the family was branched from) that branch, through ``biax branch``, from the same first run.
    The run itself comes first."""

    me = Path(run_dir).resolve()
    root = _root(me)
    out = [me]
    for parent in {me.parent, root.parent}:
        for d in sorted(parent.iterdir()):
            if d.is_dir() and d.resolve() != me and run_file(d).exists() and _root(d) == root:
                out.append(d.resolve())
    return out


# -- data files --------------------------------------------------------------------------------------
def _write_csv(path: Path, header: list, rows) -> Path:
    with safefile.replacing(path, newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for r in rows:
            w.writerow([("" if (isinstance(v, float) and not math.isfinite(v)) else v) for v in r])
    return path


def history_csv(history: dict, path: Path) -> Path:
    """The load series with the mobilised friction angle and the dilatancy angle (deg) added."""
    h = dict(history)
    h["phi_mobilised_deg"] = friction_angle(h["sigma_y_platen"], h["sigma_x_applied"])
    n = h["eps_y"].size
    h["dilatancy_deg"] = dilatancy_angles(h["eps_v"], h["eps_y"], h["eps_x"],
                                          max(DILATANCY_MIN_ROWS, int(DILATANCY_WINDOW * n)))
    keys = list(h)
    return _write_csv(path, keys, zip(*(h[k].tolist() for k in keys)))


def _cell_rows(grid: F.Grid, cells: dict, in_band):
    cx, cy = grid.centres()
    s1, s3 = F.principal(cells["stress"])
    for iy in range(grid.ny):
        for ix in range(grid.nx):
            st, e = cells["stress"][iy, ix], cells.get("strain")
            yield [ix, iy, cx[ix], cy[iy], int(cells["count"][iy, ix]), st[0, 0], st[1, 1], st[0, 1],
                   s1[iy, ix], s3[iy, ix], cells["porosity"][iy, ix], cells["void_ratio"][iy, ix],
                   cells["coordination"][iy, ix],
                   *((e[iy, ix, 0, 0], e[iy, ix, 1, 1], e[iy, ix, 0, 1], cells["shear"][iy, ix],
                      cells["volumetric"][iy, ix]) if e is not None else (math.nan,) * 5),
                   int(bool(in_band[iy, ix])) if in_band is not None else ""]


CELL_HEADER = ["ix", "iy", "x_m", "y_m", "particles", "sigma_xx_pa", "sigma_yy_pa", "sigma_xy_pa", "sigma_1_pa",
               "sigma_3_pa", "porosity", "void_ratio", "coordination", "eps_xx", "eps_yy", "eps_xy",
               "max_shear_strain", "volumetric_strain", "in_band"]


# -- the report --------------------------------------------------------------------------------------
def _fmt(v, spec: str = ".4g", scale: float = 1.0, unit: str = "") -> str:
    if v is None:
        return "—"
    v = v if scale == 1.0 else v * scale
    return f"{v:{spec}}{(' ' + unit) if unit else ''}"


def _inside_outside(a: Analysis):
    """Mean q = sigma_1 - sigma_3 and void ratio of the interior cells inside / outside the band,
    per snapshot."""
    if not a.history or a.in_band is None:
        return None
    res = {"eps_y": [], "in": {"q": [], "void_ratio": []}, "out": {"q": [], "void_ratio": []}}
    # the outer ring of cells takes in void beyond the specimen's rough boundary: left out
    interior = F.interior(np.ones(a.in_band.shape, dtype=bool), 1)
    for h in a.history:
        c = h["cells"]
        s1, s3 = F.principal(c["stress"])
        q = s1 - s3
        res["eps_y"].append(h["eps_y"])
        for key, sel in (("in", a.in_band), ("out", ~a.in_band)):
            ok = sel & interior & (c["count"] > 0)
            res[key]["q"].append(float(np.nanmean(q[ok])) if np.any(ok) else math.nan)
            res[key]["void_ratio"].append(float(np.nanmean(c["void_ratio"][ok])) if np.any(ok) else math.nan)
    if not np.any(a.in_band & interior):
        res["in"] = None
    return res


def rose_states(frames, summary: dict) -> list:
    """(label, rose bins, fitted forms) at the start of loading, the peak (the load snapshot
    nearest the summary's peak strain, when there is a peak) and the end, for
    :func:`figures.fabric_roses`; the states the run lacks are left out."""
    picks = [("start", frames.start)]
    peak = summary.get("eps_y_at_peak")
    if peak is not None and frames.snapshots:
        picks.append(("peak", min(frames.snapshots, key=lambda f: abs((f.eps_y or 0.0) - peak))))
    picks.append(("end", frames.end))
    theta = np.linspace(0.0, 2.0 * np.pi, 361)
    out = []
    for label, f in picks:
        if f is None:
            continue
        p, c, mask = f.particles, f.contacts, frames.specimen(f)
        net = FB.of_state(p, c, mask)
        if net.contacts == 0:
            continue
        eps = "" if f.eps_y is None else f", −ε_y {abs(100 * f.eps_y):.2f} %"
        fit = {"theta": theta, **FB.fourier_forms(net, theta), "a": net.a, "a_n": net.a_n, "a_t": net.a_t}
        out.append((label + eps, FB.rose(p.positions, c.pair_i, c.pair_j, c.pair_out[:, :2], c.pair_fn, mask), fit))
    return out


def write_report(run_dir: Path, options: Options | None = None, compare: list | None = None,
                 figures: bool = True, movie: str | None = None) -> dict:
    """Write ``run_dir/report/``; returns {"dir", "summary", "files": [names written]}.
    ``compare``: other run directories whose macro curves join the stress-strain figure.
    ``movie``: also the movie of the load (:mod:`.movie`), in that format (``auto``, ``mp4``,
    ``gif``); None: no movie."""
    from . import figures as G  # matplotlib: loaded only when figures are drawn

    run_dir = Path(run_dir)
    opt = options or Options()
    opt.check()
    out = run_dir / REPORT_DIR
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise UsageError(f"{out}: is {'a symbolic link' if out.is_symlink() else 'not a directory'}; biax writes the "
                         f"report only into a directory of its own there (remove or rename {out.name})")
    out.mkdir(exist_ok=True)
    for name in REPORT_FILES:
        (out / name).unlink(missing_ok=True)
    written: dict = {}
    frames = load_frames(run_dir)
    a = analyse(run_dir, opt, frames)
    summary = summarize(run_dir, band=a.band)
    summary["options"] = {"cell_size_d": opt.cell_size, "cg_width_d": opt.cg_width, "kernel": opt.kernel}
    hist = frames.history.get("load", {})
    has_hist = bool(hist) and hist.get("eps_y", np.zeros(0)).size > 0
    others = []  # (run directory, its load history) of the family
    for other in compare or []:
        try:
            others.append((Path(other), ck.read_history(run_file(other)).get("load", {})))
        except ck.CheckpointError:
            continue
    # does a slower platen change the peak (rate.py)?  [] unless the family holds two velocities
    records = [rate.record(run_dir.name, load_config(run_dir), summary=summary)]
    summary["rate_dependence"] = rate.check(records + [rate.record(d.name, load_config(d), history=h)
                                                       for d, h in others])

    def fig(name, caption, fn, *args, **kw):
        if figures:
            fn(*args, out / name, **kw)
            written[name] = caption

    if has_hist:
        written["history_load.csv"] = "load time series with phi_mobilised_deg and dilatancy_deg"
        history_csv(hist, out / "history_load.csv")
        curves = [(run_dir.name, hist)] + [(d.name, h) for d, h in others]
        fig("stress_strain.png", "Deviatoric stress (raw and smoothed, the summary's peak marked), mobilised "
            "friction angle and volumetric strain against the axial strain"
            + (f" ({len(curves)} runs)" if len(curves) > 1 else ""), G.stress_strain, curves)
        target = summary.get("confining_stress_target")
        if target:
            fig("stress_path.png", f"Stress path ({summary['loading_path']}): q against p, q against the axial "
                "strain (loading and unloading rows), and σ3 applied (with Δu = σ3,0 − σ3 for constant_volume)",
                G.stress_path, hist, summary, target)
        if target and "sigma_x_inertia" in hist:  # runs written since the force-balance series exist
            fig("confinement.png", "Confining stress inside (the central full-height strip) against the target, "
                "split by the strip's force balance into what the boundary, the damping and the particles' "
                "inertia contribute; dashed: +-2 %", G.confinement, hist, target)
        if "fabric_anisotropy" in hist:  # runs written since the fabric series exist
            fig("fabric.png", "Fabric and force network over the load: the anisotropies of the contact normals (a), "
                "normal forces (a_n) and tangential forces (a_t) (Rothenburg & Bathurst 1989); the stress-force-"
                "fabric relation (a + a_n + a_t)/2 against q/p; the strong network's shares (forces above the "
                "mean, Radjai et al. 1998); the coordination with rattlers out", G.fabric_history, hist)
    roses = rose_states(frames, summary) if figures else []
    if roses:
        fig("fabric_roses.png", "Rose diagrams of the contact normals, mean normal force and mean tangential force "
            "(bars: the contacts in 10° bins, each normal counted both ways; red: the second-order Fourier forms "
            "of Rothenburg & Bathurst 1989 with the fitted a, a_n, a_t)", G.fabric_roses, roses)
    if movie is not None:
        made = write_movie(frames, out / "movie", movie)
        if made is not None:
            written[made.name] = (f"movie of the load: force chains at each state beside the stress-strain curve "
                                  f"({made.suffix[1:].upper()})")

    end, start = frames.end, frames.start
    chain_frame = end
    if chain_frame is None:  # a run without load: the force chains of its latest state
        cks = ck.list_checkpoints(run_file(run_dir))
        if cks:
            chain_frame = frame_from_checkpoint(run_file(run_dir), cks[-1]["name"], cks[-1]["label"])
    if chain_frame is not None:
        p, c = chain_frame.particles, chain_frame.contacts
        bounds = F.specimen_bounds(p.positions, p.radius, chain_frame.platens)  # boundary balls too
        stage = "load" if chain_frame is end else ck.list_checkpoints(run_file(run_dir))[-1]["stage"]
        fig("force_chains.png", f"Force chains ({stage}, {chain_frame.label}); line width proportional to the "
            "normal force", G.force_chains, p.positions, p.radius, c.pair_i, c.pair_j, c.pair_fn, bounds,
            title=f"Force chains ({stage})")

    if a.cg is not None:
        p = end.particles
        mask = frames.specimen(end)
        pos, rad = p.positions[mask], p.radius[mask]
        disp = (p.positions - start.particles.positions)[mask]
        rot = (p.theta - start.particles.theta)[mask]
        cg, grid, inside = a.cg, a.cg_grid, a.cg["inside"]
        fig("displacement.png", "Particle displacements over the load", G.displacement, pos, rad, disp, a.bounds)
        fig("rotations.png", "Particle rotations over the load", G.rotations, pos, rad, rot, a.bounds)
        margin = int(round(SCALE_MARGIN_WIDTHS * F.CG_NODES_PER_WIDTH))
        scale = (f"colour scales: percentiles {G.ROBUST_PERCENTILES[0]:g} to {G.ROBUST_PERCENTILES[1]:g} of the "
                 f"nodes more than {SCALE_MARGIN_WIDTHS:g} w inside the specimen's edge; beyond them the end colours")
        fig("shear_strain.png", "Coarse-grained finite strain over the load: max shear strain (Biot, λ1 − λ2 of "
            "the principal stretches), volumetric strain (area change det F − 1, + dilation) and particle rotation, "
            f"detected bands dashed; {scale}", G.field_maps, grid,
            [(100 * cg["shear"], G.SHEAR_LABEL, "magma", False),
             (100 * cg["volumetric"], G.VOLUMETRIC_LABEL, "RdBu_r", True),
             (np.degrees(cg["rotation"]), "rotation (deg, ccw +)", "RdBu_r", True)], inside, a.bounds,
            title=f"Local strain ({opt.kernel}, w = {opt.cg_width:g} d)", band=a.band, margin=margin, note=scale)
        fig("void_ratio.png", f"Coarse-grained local void ratio at the end of load; {scale} (the edge nodes take "
            "in the void outside the specimen)", G.field_maps, grid,
            [(cg["void_ratio"], "void ratio", "cividis", False)], inside, a.bounds, title="Local void ratio",
            band=a.band, margin=margin, note=f"scale: percentiles {G.ROBUST_PERCENTILES[0]:g} to "
            f"{G.ROBUST_PERCENTILES[1]:g} of the nodes\nmore than {SCALE_MARGIN_WIDTHS:g} w inside the edge")
        s = cg["stress"]
        s1, s3 = F.principal(s)
        fig("stress_fields.png", f"Coarse-grained stress at the end of load (compression positive); {scale}",
            G.field_maps, grid, [(s[..., 0, 0] / 1e6, "σ_xx (MPa)", "viridis", False),
                                 (s[..., 1, 1] / 1e6, "σ_yy (MPa)", "viridis", False),
                                 (s[..., 0, 1] / 1e6, "σ_xy (MPa)", "RdBu_r", True),
                                 ((s1 - s3) / 1e6, "σ1 − σ3 (MPa)", "inferno", False)], inside, a.bounds,
            title="Local stress", band=a.band, margin=margin, note=scale)
        fig("cells.png", f"Measurement cells of {opt.cell_size:g} d: shear strain, void ratio, coordination, "
            f"σ1 − σ3; colour scales: percentiles {G.ROBUST_PERCENTILES[0]:g} to {G.ROBUST_PERCENTILES[1]:g} of "
            "the interior cells (the outer ring left out)", G.cell_maps, a.cell_grid, a.cells, a.bounds)
        # shear strain at each particle: the nearest node
        ix = np.clip(np.rint((pos[:, 0] - grid.x0) / grid.dx).astype(int), 0, grid.nx - 1)
        iy = np.clip(np.rint((pos[:, 1] - grid.y0) / grid.dy).astype(int), 0, grid.ny - 1)
        prof = None
        if a.band.get("detected"):
            xs, ys = grid.nodes()
            X, Y = np.meshgrid(xs, ys)
            ok = inside & np.isfinite(cg["shear"])
            b0 = a.band["bands"][0]
            sb, mean, valid = B.profile(X[ok], Y[ok], cg["shear"][ok], b0["direction_deg"], min(grid.dx, grid.dy))
            centre = -np.sin(np.radians(b0["direction_deg"])) * 0.5 * (xs[0] + xs[-1]) + \
                np.cos(np.radians(b0["direction_deg"])) * 0.5 * (ys[0] + ys[-1])
            prof = (sb[valid] - centre, mean[valid])
        fig("band.png", "The detected shear band over the specimen, and the shear-strain profile across it; "
            + scale.replace("nodes", "particles at nodes"), G.band_figure, pos, rad, cg["shear"][iy, ix], a.band,
            prof, a.bounds, scale_mask=F.interior(inside, margin)[iy, ix])
        written["cells_end.csv"] = "measurement cells at the end of load"
        _write_csv(out / "cells_end.csv", CELL_HEADER, _cell_rows(a.cell_grid, a.cells, a.in_band))
        xs, ys = grid.nodes()
        with safefile.replacing(out / "fields.npz", "wb") as fh:
            np.savez_compressed(fh, x=xs, y=ys, inside=inside, solid_fraction=cg["solid_fraction"],
                                void_ratio=cg["void_ratio"], stress=cg["stress"], displacement=cg["displacement"],
                                gradient=cg["gradient"], strain=cg["strain"], shear=cg["shear"],
                                volumetric=cg["volumetric"], rotation=cg["rotation"], width=cg["width"])
        written["fields.npz"] = "coarse-grained fields on the node grid (x [nx], y [ny], fields [ny, nx, ...])"

    io = _inside_outside(a)
    if a.history:
        rows = []
        for k, h in enumerate(a.history):
            for r in _cell_rows(h["grid"], h["cells"], a.in_band):
                rows.append([k, h["step_count"], h["eps_y"], *r])
        _write_csv(out / "cell_history.csv", ["snapshot", "step_count", "eps_y", *CELL_HEADER], rows)
        written["cell_history.csv"] = f"measurement cells at each of the {len(a.history)} load snapshots"
        if io is not None:
            macro = (hist["eps_y"], hist["deviatoric"]) if has_hist else None
            what = "inside and outside the band" if io["in"] is not None else "(no band: all interior cells)"
            fig("cell_history.png", f"Mean σ1 − σ3 and void ratio of the measurement cells {what} over the load "
                "(the outer ring of cells left out: it takes in void beyond the specimen's edge)",
                G.cell_history, io["eps_y"], io["in"], io["out"], macro, title=f"Measurement cells {what}")

    safefile.write_text(out / "summary.json", json.dumps(summary, indent=2, allow_nan=False) + "\n")
    written = {"summary.json": "the numbers (keys: docs/report.md)", **written}
    safefile.write_text(out / "report.md", page(summary, written, a))
    written["report.md"] = "this page"
    return {"dir": out, "summary": summary, "files": list(written)}


def grading_table(g: dict) -> list[str]:
    """The grain sizes by mass, requested against generated (summary ``grading``)."""
    req, gen = g.get("requested") or {}, g.get("generated") or {}
    if not req and not gen:
        return []
    L = ["## Grain sizes (by mass)", "", f"Size distribution `{g['kind']}`; percent passing by mass (2-D: disk area x "
         f"density x thickness).", "", "| | requested | generated |", "|---|---|---|"]
    for k in ("d10", "d50", "d60"):
        L.append(f"| {k} | {_fmt(req.get(k), '.4g', 1e3, 'mm')} | {_fmt(gen.get(k), '.4g', 1e3, 'mm')} |")
    L += [f"| Cu = d60 / d10 | {_fmt(req.get('Cu'), '.3f')} | {_fmt(gen.get('Cu'), '.3f')} |", ""]
    return L


def _path_section(s: dict) -> list[str]:
    """The loading path's lines of the page (none for the paper's constant sigma_3 without loops)."""
    kind = s.get("loading_path")
    if kind in (None, "constant_sigma3") and "loops" not in s:
        return []
    L = [f"## Loading path: {kind}", "", "| quantity | value |", "|---|---|",
         f"| p, q at the start | {_fmt(s['p_start'], '.4g', 1e-6)}, {_fmt(s['q_start'], '.4g', 1e-6, 'MPa')} |",
         f"| p, q at the end | {_fmt(s['p_end'], '.4g', 1e-6)}, {_fmt(s['q_end'], '.4g', 1e-6, 'MPa')} |"]
    if kind == "constant_p":
        L.append(f"| p error, largest / mean | {_fmt(s['p_error_max'], '.2f', 100, '%')} / "
                 f"{_fmt(s['p_error_mean'], '.2f', 100, '%')} (p0 {_fmt(s['p_target'], '.4g', 1e-6, 'MPa')}) |")
    if kind == "constant_volume":
        L += [f"| largest area change | {_fmt(s['area_change_max'], '.2e')} |",
              f"| pore-pressure change Δu = σ3,0 − σ3 at the end (largest, smallest) | "
              f"{_fmt(s['pore_pressure_change_end'], '.4g', 1e-6, 'MPa')} ({_fmt(s['pore_pressure_change_max'], '.4g', 1e-6)}"
              f", {_fmt(s['pore_pressure_change_min'], '.4g', 1e-6)}) |"]
    for k, lp in enumerate(s.get("loops") or [], start=1):
        L.append(f"| loop {k}: reversal at ε_y, q; closure; E_unload / E_loading | "
                 f"{_fmt(lp['eps_y_reversal'], '.3f', 100, '%')}, {_fmt(lp['q_reversal'], '.4g', 1e-6, 'MPa')}; "
                 f"{_fmt(lp['closure'], '.2f', 100, '%')}; {_fmt(lp['E_unload'], '.4g', 1e-6)} / "
                 f"{_fmt(lp['E_loading'], '.4g', 1e-6, 'MPa')} |")
    return L + [""]


def page(summary: dict, written: dict, a: Analysis) -> str:
    """The Markdown page of the report."""
    s = summary
    L = [f"# biax report: {s['run']}", "",
         f"Run directory `{s['run_dir']}`, boundary mode `{s['boundary_mode']}`, biax {s['biax_version']}. "
         f"{'All stages completed.' if s['complete'] else 'A partial run: this page shows what exists.'}", "",
         "## Stages", "", "| stage | completed | steps | wall time (s) |", "|---|---|---|---|"]
    for st in s["stages_configured"]:
        L.append(f"| {st} | {'yes' if st in s['stages_completed'] else 'no'} | {s['steps'].get(st, 0):,} | "
                 f"{_fmt(s['wall_time_s'].get(st), '.1f')} |")
    L += ["", "## Macro response", "", "| quantity | value |", "|---|---|",
          f"| particles | {_fmt(s['particles'], 'd')} |",
          f"| porosity after generate | {_fmt(s['porosity_after_generate'], '.4f')} |",
          f"| peak deviatoric stress q | {_fmt(s['peak_deviatoric_stress'], '.4g', 1e-6, 'MPa')} |",
          f"| vertical strain at peak | {_fmt(s['eps_y_at_peak'], '.3f', 100, '%')} |",
          f"| peak friction angle φ | {_fmt(s['phi_peak_deg'], '.2f', 1, '°')} |",
          f"| largest q of the test (smoothed) | {_fmt(s['deviatoric_max'], '.4g', 1e-6, 'MPa')} at "
          f"{_fmt(s['eps_y_at_deviatoric_max'], '.3f', 100, '%')} |",
          f"| largest mobilised friction angle | {_fmt(s['phi_max_deg'], '.2f', 1, '°')} |",
          f"| residual friction angle | {_fmt(s['phi_residual_deg'], '.2f', 1, '°')} |",
          f"| dilatancy angle ψ (max) | {_fmt(s['dilatancy_angle_deg'], '.2f', 1, '°')} |",
          f"| E50 | {_fmt(s['E50'], '.4g', 1e-6, 'MPa')} |",
          f"| largest confining-stress error inside | {_fmt(s['confining_stress_error_max'], '.2f', 100, '%')} |",
          f"| final vertical strain | {_fmt(s['eps_y_final'], '.3f', 100, '%')} |",
          f"| inertial number I, mean / largest | {_fmt(s['inertial_number_mean'], '.2g')} / "
          f"{_fmt(s['inertial_number_max'], '.2g')} (quasi-static below {s['inertial_number_limit']:g}) |", ""]
    L += grading_table(s["grading"])
    notes = [f"**{r[0].upper() + r[1:]}**: the peak values are not given." for r in [s.get("peak_reason")] if r]
    if s.get("peak_reached") and s.get("residual_reason"):
        notes.append(f"**No residual**: {s['residual_reason']}.")
    if s.get("quasi_static") is False:
        notes.append(f"**Warning, {s['quasi_static_note']}.**")
    L += [n + "\n" for n in notes]
    L += _path_section(s)
    L += rate.markdown(s.get("rate_dependence") or [])
    sb = s["shear_band"]
    L += ["## Shear band", ""]
    if sb.get("detected"):
        shape = {"single": "one band", "cross": "two bands crossing (an X)",
                 "meet": "two bands meeting (a " + str(sb.get("shape")) + (", a wedge at a platen" if sb.get("wedge") else "")
                 + ")", "parallel": "two bands that do not meet", "apart": "two bands apart"}.get(
                     sb.get("pattern"), f"{sb['count']} band(s)")
        L += [f"{shape[0].upper() + shape[1:]}{', conjugate' if sb.get('conjugate') else ''}, detected in the "
              f"{sb.get('field', 'local shear strain')}"
              f"{'; the primary band (below) is the one of largest contrast' if sb['count'] > 1 else ''}.", "",
              "| quantity | value |", "|---|---|",
              f"| inclination from σ3 (horizontal) | {_fmt(sb['inclination_deg'], '.1f', 1, '°')} |",
              f"| thickness | {_fmt(sb['thickness_d'], '.1f', 1, 'mean diameters')} ({_fmt(sb['thickness_m'], '.3g', 1e3, 'mm')}) |",
              f"| centre point (x, y) | ({_fmt(sb['position']['x'], '.2f', 1e3)}, {_fmt(sb['position']['y'], '.2f', 1e3)}) mm |"]
        for k, b in enumerate(sb["bands"][1:], start=2):
            L.append(f"| band {k}: inclination, direction, thickness, contrast | {_fmt(b['inclination_deg'], '.1f', 1, '°')}"
                     f", {_fmt(b['direction_deg'], '.1f', 1, '°')}, {_fmt(b['thickness_d'], '.1f', 1, 'd')}, "
                     f"{_fmt(b['contrast'], '.3g')} (primary {_fmt(sb['contrast'], '.3g')}) |")
        if sb.get("intersection"):
            L.append(f"| bands meet at (x, y), angle between | ({sb['intersection']['x'] * 1e3:.2f}, "
                     f"{sb['intersection']['y'] * 1e3:.2f}) mm, {_fmt(sb['angle_between_deg'], '.1f', 1, '°')}; "
                     f"{'they cross' if sb['cross'] else 'they do not cross'} |")
    elif sb.get("detected") is False:
        L += [f"No band detected in the {sb.get('field', 'local shear strain')}.", "", "| quantity | value |",
              "|---|---|"]
    else:
        L += [f"Not analysed: {sb.get('reason', 'no load state')}.", "", "| quantity | value |", "|---|---|"]
    L += [f"| Mohr-Coulomb 45 + φ/2 | {_fmt(sb['mohr_coulomb_deg'], '.1f', 1, '°')} |",
          f"| Roscoe 45 + ψ/2 | {_fmt(sb['roscoe_deg'], '.1f', 1, '°')} |",
          f"| Arthur 45 + (φ + ψ)/4 | {_fmt(sb['arthur_deg'], '.1f', 1, '°')} |", ""]
    fab = s.get("fabric") or {}
    if any(v is not None for point in fab.values() for v in point.values()):
        L += ["## Fabric and force network", "",
              "Rothenburg & Bathurst's anisotropies, the strong network (normal forces above the mean) and the "
              "mechanical coordination (rattlers, particles with fewer than 2 contacts, removed iteratively); "
              "definitions in `docs/report.md`.", "", "| quantity | start | peak | end |", "|---|---|---|---|"]
        for key in FB.SERIES:
            spec = ".1f" if key.endswith("_deg") else ".0f" if key == "fabric_contacts" else ".3f"
            L.append(f"| {key} | " + " | ".join(_fmt(fab[p_][key], spec) for p_ in ("start", "peak", "end")) + " |")
        L.append("")
    figs = [n for n in written if n.endswith(".png")]
    if figs:
        L += ["## Figures", ""]
        for n in figs:
            L += [f"### {written[n]}", "", f"![{n}]({n})", ""]
    L += ["## Files", ""] + [f"- `{n}`: {d}" for n, d in written.items() if not n.endswith(".png")]
    missing = []
    if not s["load_completed"]:
        missing.append("the load stage has not completed: macro values are over the rows recorded so far"
                       if s["load_rows"] else "no load history: no macro response")
    if a.cg is None:
        missing.append("no load state: no local fields, band or displacement figures")
    elif not a.history:
        missing.append("no load snapshots (loading.snapshots = 0 or a run from before they existed): no cell "
                       "history")
    if missing:
        L += ["", "## Not in this report", ""] + [f"- {m}" for m in missing]
    L += ["", "Definitions of every number: `docs/report.md` of biax.", ""]
    return "\n".join(L)
