"""The statistics of a family of runs: shear bands and the macro response as distributions.

One trajectory of a granular specimen is chaotic (a change of rounding can turn one band into
two), so what a study reports is the distribution over statistically equivalent specimens (runs
that differ in ``generate.seed``, say).  :func:`collect` reads the finished runs of any set of
directories (run directories, or a sweep's directory: its ``runs/``), :func:`statistics` gives
the distributions, :func:`write` the files of ``biax report --ensemble``:

* the band count (how many runs have 0, 1, 2 bands), pattern (single, cross, meet, parallel, apart)
  and shape (X, Y, V), the wedges (a V meeting at a platen) and the half-bands;
* the inclination from sigma_3 (the horizontal, :func:`band.inclination`), of the primary band
  of each run and of all bands: mean, sample standard deviation (ddof 1), extremes;
* the thickness in d50 (:func:`d50`) and in mean diameters;
* the peak and residual friction angle and the dilatancy angle (:mod:`.summary`): a run whose
  value is None (no peak reached, no residual) is counted with its reason, never averaged;
* each run's Mohr-Coulomb 45 + phi/2, Roscoe 45 + psi/2 and Arthur et al. 45 + (phi + psi)/4
  angles (:func:`summary.band_angles`; Vardoulakis & Sulem 1995, ch. 4), and where each band falls
  between its own run's Roscoe and Mohr-Coulomb angles: t = (theta - Roscoe) / (MC - Roscoe), 0 at
  Roscoe, 1 at Mohr-Coulomb, 1/2 at Arthur (Arthur's angle is the mean of the other two);
* the stress-strain curves (the summary's smoothing) on a common axial-strain axis, up to the
  shortest run's end: mean and standard deviation at each strain.

The statistics are pure functions of :class:`Member` records, so they can be checked on
fabricated ones; the figures are drawn by :func:`figure_bands`, :func:`figure_inclinations`
and :func:`figure_curves` (matplotlib, imported when drawn).  Keys: ``docs/report.md``
("Ensembles").
"""

from __future__ import annotations

import csv
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import band as B
from .. import safefile
from ..checkpoint import run_file
from ..errors import BiaxError
from ..pipeline import status
from .analysis import end_analysis
from .summary import friction_angle, moving_average, smoothing_window, summarize

#: the inclination histogram's bin width, deg
HIST_BIN_DEG = 2.5
#: points of the common axial-strain axis of the mean curves
CURVE_POINTS = 201
#: a second band whose contrast over the primary's is below this multiple of
#: :data:`band.SECONDARY_CONTRAST`, or a left-out candidate above it over this factor, is near the
#: threshold (its run's band count hangs on it)
NEAR_THRESHOLD = 1.5
#: the output files of :func:`write` (figures only when drawn)
FILES = ("ensemble.json", "ensemble.md", "ensemble_runs.csv", "ensemble_curves.csv", "ensemble_bands.png",
         "ensemble_inclinations.png", "ensemble_stress_strain.png", "ensemble_fields.png")
#: colour scale of the fields mosaic: these percentiles of the inside nodes of all runs together
FIELD_PERCENTILES = (2.0, 98.0)
#: the theories, as (key in the summary's shear_band, label)
THEORIES = (("mohr_coulomb_deg", "Mohr-Coulomb 45 + φ/2"), ("arthur_deg", "Arthur 45 + (φ + ψ)/4"),
            ("roscoe_deg", "Roscoe 45 + ψ/2"))


@dataclass
class Member:
    """One finished run of the family: ``name``, ``summary`` (:func:`summary.summarize`),
    ``d50`` (m, :func:`d50`; None when unknown), ``history`` (the load series), ``bounds`` (x0,
    x1, y0, y1 of the specimen at the end of load, m), ``weak_zone`` ((x, y) as fractions of
    the specimen's box and the radius in m; None without one), ``field`` (the field the band
    detection read: {"x" [nx] m, "y" [ny] m, "shear" [ny, nx] 1, "inside" [ny, nx] bool,
    "grid" (its :class:`fields.Grid`), "mean_diameter" m, "width" m: the kernel's}; None without a
    load)."""

    name: str
    summary: dict
    d50: float | None = None
    history: dict = field(default_factory=dict)
    bounds: tuple | None = None
    weak_zone: tuple | None = None
    field: dict | None = None


# ------------------------------------------------------------------------------------------------
# statistics (no I/O)


def d50(radius) -> float:
    """The median grain diameter by solid area, m: the diameter below which the disks hold half
    the solid area (the 2-D analogue of the sieve's d50 by mass, grains of one density and
    thickness), linear between the sorted disks' cumulative fractions."""
    d = np.sort(2.0 * np.asarray(radius, dtype=float))
    cum = np.cumsum(d ** 2)
    frac = (cum - 0.5 * d ** 2) / cum[-1]    # the mid-point of each disk's share
    return float(np.interp(0.5, frac, d))


def describe(values) -> dict:
    """{n, mean, sd (sample, ddof 1; None below 2 values), min, max, median} of the finite
    values (None entries left out by the caller); all None but n = 0 for none."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    out = {"n": int(v.size), "mean": None, "sd": None, "min": None, "max": None, "median": None}
    if v.size:
        out.update(mean=float(v.mean()), min=float(v.min()), max=float(v.max()), median=float(np.median(v)))
        if v.size > 1:
            out["sd"] = float(v.std(ddof=1))
    return out


def _counted(members: list[Member], key: str, reason_key: str | None) -> dict:
    """:func:`describe` of a summary key over the runs that have it, with ``missing`` (the count
    of runs where it is None) and ``reasons`` {reason: count} (from ``reason_key``)."""
    vals = [m.summary.get(key) for m in members]
    out = describe(vals)
    out["missing"] = sum(v is None for v in vals)
    reasons: dict = {}
    for m, v in zip(members, vals):
        if v is None:
            r = (m.summary.get(reason_key) if reason_key else None) or "not measured"
            reasons[r] = reasons.get(r, 0) + 1
    out["reasons"] = reasons
    return out


def _bands(m: Member) -> list[dict]:
    return list((m.summary.get("shear_band") or {}).get("bands") or [])


def band_rows(m: Member) -> list[dict]:
    """Each band of the run with its thickness in d50 and its place between the run's own
    theories: ``inclination_deg``, ``thickness_d``, ``thickness_d50``, ``t`` ((theta - Roscoe) /
    (MC - Roscoe), None when an angle is missing or MC = Roscoe), ``nearest`` (the theory key
    nearest to theta), ``primary`` (the first band)."""
    sb = m.summary.get("shear_band") or {}
    mc, ro = sb.get("mohr_coulomb_deg"), sb.get("roscoe_deg")
    out = []
    for k, b in enumerate(_bands(m)):
        th = b["inclination_deg"]
        t = (th - ro) / (mc - ro) if mc is not None and ro is not None and mc != ro else None
        near = [(abs(th - sb[key]), key) for key, _ in THEORIES if sb.get(key) is not None]
        out.append({"inclination_deg": th, "thickness_d": b.get("thickness_d"),
                    "thickness_d50": b["thickness_m"] / m.d50 if m.d50 and b.get("thickness_m") is not None else None,
                    "t": t, "nearest": min(near)[1] if near else None, "primary": k == 0})
    return out


def histogram(values, width: float = HIST_BIN_DEG, extra=()) -> dict:
    """Counts of ``values`` in bins of ``width`` aligned on its multiples, spanning the values
    and the points ``extra`` (the theories, so that they fall on the axis): {edges, counts}."""
    v = np.asarray([x for x in values if x is not None], dtype=float)
    span = np.concatenate([v, np.asarray([x for x in extra if x is not None], dtype=float)])
    if span.size == 0:
        return {"edges": [], "counts": []}
    lo = math.floor(span.min() / width) * width
    hi = max(math.ceil(span.max() / width) * width, lo + width)
    edges = lo + width * np.arange(int(round((hi - lo) / width)) + 1)
    counts, _ = np.histogram(v, bins=edges)
    return {"edges": [float(e) for e in edges], "counts": [int(c) for c in counts]}


def mean_curves(histories: list[dict], points: int = CURVE_POINTS) -> dict | None:
    """The runs' curves on a common axial strain axis -eps_y (0 to the shortest run's end,
    ``points`` values): the deviator q (Pa) and the volumetric strain eps_v as the summary smooths
    them (:func:`summary.smoothing_window`), the mobilised friction angle (deg) from the smoothed
    stresses; for each ``*_mean`` and ``*_sd`` (ddof 1; None for one run) [points], linear
    interpolation between a run's rows.  None without a usable history."""
    curves = []
    for h in histories:
        if not h or "eps_y" not in h or np.asarray(h["eps_y"]).size < 2:
            continue
        w = smoothing_window(h["eps_y"].size)
        x = np.maximum.accumulate(-np.asarray(h["eps_y"], dtype=float))   # the platens only close
        q = moving_average(h["deviatoric"], w)
        phi = friction_angle(moving_average(h["sigma_y_platen"], w), moving_average(h["sigma_x_applied"], w))
        curves.append((x, {"q": q, "phi": phi, "eps_v": moving_average(h["eps_v"], w)}))
    if not curves:
        return None
    end = min(float(x[-1]) for x, _ in curves)
    axis = np.linspace(0.0, end, points)
    out: dict = {"axial_strain": axis, "runs": len(curves)}
    for key in ("q", "phi", "eps_v"):
        stack = np.array([np.interp(axis, x, c[key]) for x, c in curves])
        out[f"{key}_mean"] = stack.mean(axis=0)
        out[f"{key}_sd"] = stack.std(axis=0, ddof=1) if len(curves) > 1 else None
        out[f"{key}_runs"] = stack
    return out


def statistics(members: list[Member]) -> dict:
    """The distributions of the family (module docstring) as a JSON-ready dict."""
    n = len(members)
    sbs = [m.summary.get("shear_band") or {} for m in members]
    count: dict = {}
    pattern: dict = {}
    for sb in sbs:
        c = "not measured" if sb.get("count") is None else str(sb["count"])
        count[c] = count.get(c, 0) + 1
        p = sb.get("pattern") or "none"
        pattern[p] = pattern.get(p, 0) + 1
    rows = [band_rows(m) for m in members]
    every = [b for r in rows for b in r]
    primary = [r[0] for r in rows if r]
    ts = [b["t"] for b in every if b["t"] is not None]
    nearest: dict = {}
    for b in every:
        if b["nearest"] is not None:
            nearest[b["nearest"]] = nearest.get(b["nearest"], 0) + 1
    two = [sb for sb in sbs if (sb.get("count") or 0) >= 2]
    ratios = [sb["bands"][1]["contrast"] / sb["bands"][0]["contrast"] for sb in two
              if sb["bands"][0].get("contrast") and sb["bands"][1].get("contrast") is not None]
    left = [sb["left_out_contrast_ratio"] for sb in sbs if sb.get("left_out_contrast_ratio") is not None]
    return {
        "runs": n,
        "band_count": dict(sorted(count.items())),
        "pattern": dict(sorted(pattern.items())),
        "conjugate": sum(bool(sb.get("conjugate")) for sb in two),
        "cross": sum(bool(sb.get("cross")) for sb in two),
        "shape": {k: sum(sb.get("shape") == k for sb in two) for k in ("X", "Y", "V")},
        "wedge": sum(bool(sb.get("wedge")) for sb in two),
        "half_bands": sum(bool(b.get("half")) for sb in sbs for b in (sb.get("bands") or [])),
        # bands within NEAR_THRESHOLD of the shortest band the detection takes (its length hangs on it)
        "near_length": sum(b.get("length_m") is not None and b["length_m"] < NEAR_THRESHOLD * B.MIN_LENGTH_WIDTHS *
                           (m.bounds[1] - m.bounds[0]) for m in members if m.bounds for b in _bands(m)),
        "two_bands": len(two),
        "angle_between_deg": describe(sb.get("angle_between_deg") for sb in two),
        "second_contrast_ratio": describe(ratios),
        "left_out_contrast_ratio": describe(left),
        "near_threshold": sum(r < NEAR_THRESHOLD * B.SECONDARY_CONTRAST for r in ratios)
        + sum(r > B.SECONDARY_CONTRAST / NEAR_THRESHOLD for r in left),
        "inclination_primary_deg": describe(b["inclination_deg"] for b in primary),
        "inclination_all_deg": describe(b["inclination_deg"] for b in every),
        "thickness_primary_d50": describe(b["thickness_d50"] for b in primary),
        "thickness_all_d50": describe(b["thickness_d50"] for b in every),
        "thickness_all_d": describe(b["thickness_d"] for b in every),
        "d50_m": describe(m.d50 for m in members),
        "phi_peak_deg": _counted(members, "phi_peak_deg", "peak_reason"),
        "phi_max_deg": _counted(members, "phi_max_deg", None),
        "phi_residual_deg": _counted(members, "phi_residual_deg", "residual_reason"),
        "dilatancy_angle_deg": _counted(members, "dilatancy_angle_deg", None),
        "theories": {key: describe(sb.get(key) for sb in sbs) for key, _ in THEORIES},
        "between": {"t": describe(ts), "bands": len(ts),
                    "below_roscoe": sum(t < 0.0 for t in ts), "between": sum(0.0 <= t <= 1.0 for t in ts),
                    "above_mohr_coulomb": sum(t > 1.0 for t in ts), "nearest": dict(sorted(nearest.items()))},
        "histogram": histogram([b["inclination_deg"] for b in every],
                               extra=[describe(sb.get(k) for sb in sbs)["mean"] for k, _ in THEORIES]),
    }


def recount(members: list[Member], settings: list[dict]) -> list[dict]:
    """The band counts of the members' stored fields detected again with other thresholds: for
    each setting (a dict of :data:`band.THRESHOLDS` names to values, :func:`band.thresholds`),
    {"setting", "band_count" (as :func:`statistics`'), "changed": runs whose count differs from
    their summary's}.  Members without a field are left out."""
    have = [m for m in members if m.field is not None]
    out = []
    for setting in settings:
        count: dict = {}
        changed = 0
        with B.thresholds(**setting):
            for m in have:
                f = m.field
                c = B.detect(f["grid"], f["shear"], f["inside"], f["mean_diameter"], f["width"])["count"]
                count[str(c)] = count.get(str(c), 0) + 1
                changed += c != (m.summary.get("shear_band") or {}).get("count")
        out.append({"setting": dict(setting), "band_count": dict(sorted(count.items())), "changed": changed})
    return out


# ------------------------------------------------------------------------------------------------
# reading the runs


def find_runs(paths) -> tuple[list[Path], list[str]]:
    """The run directories named by ``paths``: a run directory itself; a sweep's directory (its
    ``runs/*``); or a folder of run directories (its children that hold a run file).  Returns
    (directories in the order given, children sorted; notes for paths that hold none)."""

    dirs: list[Path] = []
    notes = []
    for p in map(Path, paths):
        if run_file(p).exists():
            found = [p]
        else:
            root = p / "runs" if (p / "runs").is_dir() else p
            found = sorted(d for d in root.iterdir() if run_file(d).exists()) if root.is_dir() else []
        if not found:
            notes.append(f"{p}: no run directory there")
        dirs += [d for d in found if d not in dirs]
    return dirs, notes


def read_member(run_dir: Path, options=None) -> Member | str:
    """The :class:`Member` of a finished run, or why it is skipped (a str): a partial run (not all
    its configured stages completed), a failed one (its ``failed.json``), an unreadable one."""

    run_dir = Path(run_dir)
    try:
        rows = status(run_dir)
    except (BiaxError, OSError, ValueError) as exc:   # a damaged run file, a config this biax refuses
        return f"{run_dir}: skipped, not readable: {exc}"
    done = [r["stage"] for r in rows if r["completed"]]
    if len(done) < len(rows):
        failed = run_dir / "failed.json"
        why = f"; failed: {json.loads(failed.read_text()).get('error', '?')}" if failed.exists() else ""
        return (f"{run_dir}: skipped, a partial run ({len(done)} of {len(rows)} stages completed: "
                f"{', '.join(done) or 'none'}{why})")
    a = end_analysis(run_dir, options)
    summary = summarize(run_dir, band=a.band)
    fr = a.frames
    size = None
    if fr.end is not None:
        size = d50(fr.end.particles.radius[fr.specimen(fr.end)])
    lo = fr.cfg.loading
    zone = None
    if lo.weak_zone_friction != 1.0 and a.mean_diameter is not None:
        zone = (lo.weak_zone_x, lo.weak_zone_y, lo.weak_zone_radius * a.mean_diameter)
    shear = None
    if a.cg is not None:
        xs, ys = a.cg_grid.nodes()
        shear = {"x": xs, "y": ys, "shear": a.cg["shear"], "inside": a.cg["inside"],
                 "grid": a.cg_grid, "mean_diameter": a.mean_diameter,
                 "width": a.options.cg_width * a.mean_diameter}
    return Member(run_dir.name, summary, size, fr.history.get("load", {}), a.bounds, zone, shear)


def collect(paths, options=None, log=None) -> tuple[list[Member], list[str]]:
    """The finished runs under ``paths`` (:func:`find_runs`) as members, and one line per path
    or run left out; ``log(line)`` is called before each run is read."""
    dirs, notes = find_runs(paths)
    members, read = [], []
    for d in dirs:
        if log is not None:
            log(f"reading {d}")
        m = read_member(d, options)
        if isinstance(m, str):
            notes.append(m)
        else:
            members.append(m)
            read.append(d.resolve())
    names = [m.name for m in members]
    if len(set(names)) < len(names):  # runs of two sweeps (runs/seed=1 in each): named by their paths
        root = Path(os.path.commonpath([str(d) for d in read]))
        for m, d in zip(members, read):
            m.name = d.relative_to(root).as_posix()
    return members, notes


# ------------------------------------------------------------------------------------------------
# text


def _pm(d: dict, spec: str = ".3g") -> str:
    """``mean ± sd (n)`` of a :func:`describe` dict; "—" for none."""
    if not d or not d.get("n"):
        return "—"
    sd = f" ± {d['sd']:{spec}}" if d.get("sd") is not None else ""
    return f"{d['mean']:{spec}}{sd} (n = {d['n']})"


def _counts(d: dict) -> str:
    return ", ".join(f"{k}: {v}" for k, v in d.items()) or "—"


def _missing(d: dict, what: str) -> str:
    if not d.get("missing"):
        return ""
    reasons = "; ".join(f"{v} × {k}" for k, v in d["reasons"].items())
    return f"; {d['missing']} run(s) without {what} ({reasons})"


def summary_table(st: dict) -> list[str]:
    """The family's statistics as Markdown table lines (quantity, value)."""
    th = st["theories"]
    bt = st["between"]
    rows = [
        ("runs", str(st["runs"])),
        ("band count (runs with 0 / 1 / 2 bands)", _counts(st["band_count"])),
        ("pattern", _counts(st["pattern"])),
        ("two-band runs: conjugate / crossing (X)", f"{st['conjugate']} / {st['cross']} of {st['two_bands']}"),
        ("two-band runs: X / Y / V", " / ".join(str(st["shape"][k]) for k in ("X", "Y", "V"))),
        ("wedges (a V meeting at a platen)", str(st["wedge"])),
        ("half-bands (an arm of a V, a Y's branch, a band ending inside)", str(st["half_bands"])),
        ("angle between two bands (deg)", _pm(st["angle_between_deg"])),
        ("second band's contrast over the primary's", _pm(st["second_contrast_ratio"], ".2f")),
        ("left-out candidate's contrast over the primary's", _pm(st["left_out_contrast_ratio"], ".2f")),
        (f"runs whose count the threshold ({B.SECONDARY_CONTRAST:g}) decides", str(st["near_threshold"])),
        ("inclination from σ3, primary band (deg)", _pm(st["inclination_primary_deg"])),
        ("inclination from σ3, all bands (deg)", _pm(st["inclination_all_deg"])),
        ("thickness, primary band (d50)", _pm(st["thickness_primary_d50"])),
        ("thickness, all bands (d50)", _pm(st["thickness_all_d50"])),
        ("thickness, all bands (mean diameters)", _pm(st["thickness_all_d"])),
        ("peak friction angle φ_peak (deg)", _pm(st["phi_peak_deg"]) + _missing(st["phi_peak_deg"], "a peak")),
        ("largest mobilised friction angle φ_max (deg)", _pm(st["phi_max_deg"])),
        ("residual friction angle (deg)", _pm(st["phi_residual_deg"]) + _missing(st["phi_residual_deg"], "a residual")),
        ("dilatancy angle ψ (deg)", _pm(st["dilatancy_angle_deg"]) + _missing(st["dilatancy_angle_deg"], "ψ")),
    ]
    rows += [(f"{label} (deg, each run's φ_max, ψ)", _pm(th[key])) for key, label in THEORIES]
    rows += [("bands' place t = (θ − Roscoe)/(MC − Roscoe), own run's angles", _pm(bt["t"], ".2f")),
             ("bands below Roscoe / between / above MC",
              f"{bt['below_roscoe']} / {bt['between']} / {bt['above_mohr_coulomb']} of {bt['bands']}"),
             ("nearest theory (bands)", _counts(bt["nearest"]))]
    return ["| quantity | value |", "| --- | --- |", *[f"| {a} | {_cell(b)} |" for a, b in rows]]


def _cell(text: str) -> str:
    """A Markdown table cell: its own bars escaped (a reason may quote |eps_y|)."""
    return str(text).replace("|", "\\|")


def _f(x, spec: str = ".3g") -> str:
    return "—" if x is None else f"{x:{spec}}"


RUN_COLUMNS = ("run", "bands", "pattern", "inclinations_deg", "thickness_d50", "phi_peak_deg", "phi_max_deg",
               "phi_residual_deg", "dilatancy_angle_deg", "mohr_coulomb_deg", "roscoe_deg", "arthur_deg")


def run_rows(members: list[Member]) -> list[dict]:
    """One row per run (:data:`RUN_COLUMNS`); the bands' values joined by spaces."""
    out = []
    for m in members:
        s, sb, br = m.summary, m.summary.get("shear_band") or {}, band_rows(m)
        out.append({"run": m.name, "bands": sb.get("count"), "pattern": sb.get("pattern"),
                    "inclinations_deg": " ".join(f"{b['inclination_deg']:.1f}" for b in br),
                    "thickness_d50": " ".join(_f(b["thickness_d50"], ".1f") for b in br),
                    **{k: s.get(k) for k in RUN_COLUMNS[5:9]}, **{k: sb.get(k) for k in RUN_COLUMNS[9:]}})
    return out


def run_table(members: list[Member]) -> list[str]:
    """The per-run table as Markdown lines ("—": None, with the reason in the summary)."""
    head = ["run", "bands", "pattern", "θ from σ3 (deg)", "thickness (d50)", "φ_peak", "φ_max", "φ_res", "ψ",
            "MC", "Roscoe", "Arthur"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in run_rows(members):
        cells = [r["run"], _f(r["bands"], "d"), r["pattern"] or "—", r["inclinations_deg"] or "—",
                 r["thickness_d50"] or "—", *(_f(r[k], ".1f") for k in RUN_COLUMNS[5:])]
        lines.append("| " + " | ".join(map(_cell, cells)) + " |")
    return lines


def markdown(st: dict, members: list[Member], notes: list[str], figures: dict, title: str) -> str:
    """``ensemble.md``: the statistics, the runs left out, the per-run table, the figures."""
    lines = [f"# {title}", "", f"{st['runs']} finished run(s). Definitions: `docs/report.md` (Ensembles); "
             "mean ± sample standard deviation (n values). A run without a value (no peak reached, no residual) "
             "is counted with its reason, not averaged.", ""]
    if notes:
        lines += ["Left out:", "", *[f"- {n}" for n in notes], ""]
    lines += summary_table(st) + ["", "## Runs", "", *run_table(members), ""]
    for name, caption in figures.items():
        lines += [f"![{caption}]({name})", "", caption, ""]
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------------
# figures


def _reference(members: list[Member]) -> Member | None:
    """The run whose outline the bands are drawn over: the median specimen width."""
    with_b = [m for m in members if m.bounds is not None]
    if not with_b:
        return None
    return sorted(with_b, key=lambda m: m.bounds[1] - m.bounds[0])[len(with_b) // 2]


def figure_bands(members: list[Member], path: Path, title: str) -> Path:
    """Every band of every run over one specimen's outline (the run of median width): each band's
    centre line moved with its run's centre onto that outline (its direction kept) and clipped
    to it; primary bands solid, second bands dashed; the weak zones as circles."""
    from .figures import MM, _save, _specimen_axes  # matplotlib: loaded only when figures are drawn
    import matplotlib.pyplot as plt  # matplotlib: loaded only when figures are drawn

    ref = _reference(members)
    fig, ax = plt.subplots(figsize=(4.6, 7.4), layout="constrained")
    if ref is None:
        ax.text(0.5, 0.5, "no run with an end state", ha="center", transform=ax.transAxes)
        return _save(fig, path)
    x0, x1, y0, y1 = ref.bounds
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    ax.add_patch(plt.Rectangle((x0 * MM, y0 * MM), (x1 - x0) * MM, (y1 - y0) * MM, fill=False, color="k", lw=1.2))
    colours = plt.get_cmap("tab10" if len(members) <= 10 else "tab20")
    nb = 0
    for i, m in enumerate(members):
        if m.bounds is None:
            continue
        mx, my = 0.5 * (m.bounds[0] + m.bounds[1]), 0.5 * (m.bounds[2] + m.bounds[3])
        for k, b in enumerate(_bands(m)):
            # the band's centre segment, moved with its run's centre onto the reference outline
            ln = (np.asarray(b["line"]) + [cx - mx, cy - my]) * MM
            ax.plot(ln[:, 0], ln[:, 1], "-" if k == 0 else "--", color=colours(i % colours.N), lw=1.6, alpha=0.8,
                    label=m.name if k == 0 else None)
            nb += 1
        if m.weak_zone is not None:
            fx, fy, r = m.weak_zone
            ax.add_patch(plt.Circle(((x0 + fx * (x1 - x0)) * MM, (y0 + fy * (y1 - y0)) * MM), r * MM, fill=False,
                                    color=colours(i % colours.N), lw=0.8, ls=":"))
    _specimen_axes(ax, ref.bounds)
    ax.set_title(f"{title}\n{nb} band(s) of {len(members)} run(s) over the outline of {ref.name}", fontsize=9)
    if len(members) <= 12 and nb:
        ax.legend(fontsize=6, loc="upper right")
    return _save(fig, path)


def figure_fields(members: list[Member], path: Path, title: str) -> Path:
    """Each run's shear-strain field (the one its band detection read) with the bands it found:
    small multiples on one colour scale (:data:`FIELD_PERCENTILES` of the inside nodes of all the
    runs), so that a pattern the detection does not take for a band is seen too."""
    from .figures import MM, _save  # matplotlib: loaded only when figures are drawn
    import matplotlib.pyplot as plt  # matplotlib: loaded only when figures are drawn

    shown = [m for m in members if m.field is not None]
    cols = min(4, max(1, len(shown)))
    rows = max(1, math.ceil(len(shown) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(2.3 * cols + 0.8, 3.9 * rows), layout="constrained", squeeze=False)
    inside = [m.field["shear"][m.field["inside"] & np.isfinite(m.field["shear"])] for m in shown]
    values = np.concatenate(inside) if inside else np.zeros(0)
    lo, hi = np.percentile(values, FIELD_PERCENTILES) if values.size else (0.0, 1.0)
    image = None
    for ax, m in zip(axes.flat, shown):
        f = m.field
        g = np.where(f["inside"], f["shear"], np.nan)
        image = ax.pcolormesh(f["x"] * MM, f["y"] * MM, 100.0 * g, cmap="magma", vmin=100.0 * lo, vmax=100.0 * hi,
                              shading="nearest", rasterized=True)
        bounds = (f["x"][0], f["x"][-1], f["y"][0], f["y"][-1])
        for k, b in enumerate(_bands(m)):
            ln = np.asarray(b["line"]) * MM   # the band's centre segment, end to end
            ax.plot(ln[:, 0], ln[:, 1], "-" if k == 0 else "--", color="c", lw=1.0)
        n = len(_bands(m))
        shape = (m.summary.get("shear_band") or {}).get("shape")
        ax.set_title(f"{m.name}: {n} band{'s' if n != 1 else ''}{', ' + shape if shape else ''}", fontsize=8)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=6)
    for ax in list(axes.flat)[len(shown):]:
        ax.axis("off")
    if image is not None:
        fig.colorbar(image, ax=axes, shrink=0.6, label="max shear strain (Biot, %)")
    fig.suptitle(f"{title}: each run's shear-strain field, its detected bands in cyan (primary solid, second "
                 f"dashed)\ncolour scale: percentiles {FIELD_PERCENTILES[0]:g} to {FIELD_PERCENTILES[1]:g} of all "
                 "runs' inside nodes", fontsize=8)
    return _save(fig, path)


def figure_inclinations(members: list[Member], st: dict, path: Path, title: str) -> Path:
    """Histogram of the bands' inclinations from sigma_3 (primary and second bands stacked), with
    the family's mean Mohr-Coulomb, Arthur and Roscoe angles as lines and ± one sd as spans."""
    from .figures import _save  # matplotlib: loaded only when figures are drawn
    import matplotlib.pyplot as plt  # matplotlib: loaded only when figures are drawn

    fig, ax = plt.subplots(figsize=(6.4, 4.0), layout="constrained")
    edges = st["histogram"]["edges"]
    rows = [band_rows(m) for m in members]
    first = [r[0]["inclination_deg"] for r in rows if r]
    other = [b["inclination_deg"] for r in rows for b in r[1:]]
    if edges:
        ax.hist([first, other], bins=edges, stacked=True, color=["0.35", "0.7"], edgecolor="k", lw=0.5,
                label=["primary band", "second band"])
    for (key, label), colour in zip(THEORIES, ("tab:red", "tab:purple", "tab:blue")):
        d = st["theories"][key]
        if d["mean"] is None:
            continue
        ax.axvline(d["mean"], color=colour, lw=1.6, label=f"{label}: {_pm(d)}")
        if d["sd"]:
            ax.axvspan(d["mean"] - d["sd"], d["mean"] + d["sd"], color=colour, alpha=0.12)
    ax.set_xlabel("band inclination from σ3 (deg)")
    ax.set_ylabel("bands")
    ax.set_title(f"{title}: {_pm(st['inclination_all_deg'])} deg", fontsize=9)
    ax.yaxis.get_major_locator().set_params(integer=True)
    ax.legend(fontsize=7, loc="upper left")
    return _save(fig, path)


def figure_curves(curves: dict, path: Path, title: str) -> Path:
    """The mean curves (:func:`mean_curves`) ± one sd, each run faint: deviator (MPa), mobilised
    friction angle (deg) and volumetric strain (%, dilation positive) against -eps_y (%)."""
    from .figures import _save  # matplotlib: loaded only when figures are drawn
    import matplotlib.pyplot as plt  # matplotlib: loaded only when figures are drawn

    fig, axes = plt.subplots(3, 1, figsize=(6.4, 8.4), sharex=True, layout="constrained")
    x = 100.0 * curves["axial_strain"]
    for ax, key, scale, label in zip(axes, ("q", "phi", "eps_v"), (1e-6, 1.0, 100.0),
                                     ("deviatoric stress q (MPa)", "mobilised friction angle φ (deg)",
                                      "volumetric strain ε_v (%)\n(+ dilation)")):
        for run in curves[f"{key}_runs"]:
            ax.plot(x, scale * run, color="0.6", lw=0.5, alpha=0.6)
        mean = scale * curves[f"{key}_mean"]
        ax.plot(x, mean, color="k", lw=1.6, label=f"mean of {curves['runs']} run(s)")
        if curves[f"{key}_sd"] is not None:
            sd = scale * curves[f"{key}_sd"]
            ax.fill_between(x, mean - sd, mean + sd, color="tab:blue", alpha=0.3, label="± one sd")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_title(title, fontsize=9)
    axes[0].legend(fontsize=7, loc="lower right")
    axes[-1].set_xlabel("axial strain −ε_y (%)")
    return _save(fig, path)


# ------------------------------------------------------------------------------------------------
# files


def plain(x):
    if isinstance(x, dict):
        return {k: plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return plain(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def write(paths, out: Path, options=None, figures: bool = True, title: str | None = None, log=None) -> dict:
    """Read the finished runs under ``paths`` (:func:`collect`) and write into ``out``:
    ``ensemble.json`` (the statistics, the runs, the runs left out), ``ensemble.md``,
    ``ensemble_runs.csv``, ``ensemble_curves.csv`` and the figures.  Returns {"dir", "statistics",
    "members", "notes", "files"}; ValueError when no finished run is found."""
    members, notes = collect(paths, options, log)
    if not members:
        raise ValueError("no finished run among " + ", ".join(map(str, paths)) +
                         ("" if not notes else ": " + "; ".join(notes)))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for name in FILES:
        (out / name).unlink(missing_ok=True)
    title = title or f"Ensemble of {len(members)} runs"
    st = statistics(members)
    curves = mean_curves([m.history for m in members])
    rows = run_rows(members)
    with safefile.replacing(out / "ensemble_runs.csv", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=RUN_COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows({k: "" if v is None else v for k, v in r.items()} for r in rows)
    written = {}
    if curves is not None:
        keys = ["q", "phi", "eps_v"]
        with safefile.replacing(out / "ensemble_curves.csv", newline="") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(["axial_strain", *(f"{k}_{s}" for k in keys for s in ("mean", "sd"))])
            for i, x in enumerate(curves["axial_strain"]):
                w.writerow([repr(float(x)), *(repr(float(curves[f"{k}_{s}"][i])) if curves[f"{k}_{s}"] is not None
                                              else "" for k in keys for s in ("mean", "sd"))])
    if figures:
        figure_bands(members, out / "ensemble_bands.png", title)
        written["ensemble_bands.png"] = ("All bands of the runs over one specimen's outline (primary solid, second "
                                         "dashed; weak zones dotted)")
        figure_inclinations(members, st, out / "ensemble_inclinations.png", title)
        written["ensemble_inclinations.png"] = ("Band inclinations from σ3, with the mean Mohr-Coulomb, Arthur and "
                                                "Roscoe angles of the runs (± one sd shaded)")
        figure_fields(members, out / "ensemble_fields.png", title)
        written["ensemble_fields.png"] = ("Each run's shear-strain field with the bands detected in it (the "
                                          "detection looks for straight bands; docs/shear-bands.md)")
        if curves is not None:
            figure_curves(curves, out / "ensemble_stress_strain.png", title)
            written["ensemble_stress_strain.png"] = (f"Stress-strain curves: mean ± one sd of {curves['runs']} runs "
                                                     "on a common axial-strain axis, each run in grey")
    doc = {"title": title, "statistics": st, "runs": rows, "left_out": notes,
           "run_dirs": [str(m.name) for m in members],
           "curves": None if curves is None else {k: v for k, v in curves.items() if not k.endswith("_runs")}}
    safefile.write_text(out / "ensemble.json", json.dumps(plain(doc), indent=1, allow_nan=False) + "\n")
    safefile.write_text(out / "ensemble.md", markdown(st, members, notes, written, title))
    files = ["ensemble.json", "ensemble.md", "ensemble_runs.csv"] + \
        (["ensemble_curves.csv"] if curves is not None else []) + list(written)
    return {"dir": out, "statistics": st, "members": members, "notes": notes, "files": files}
