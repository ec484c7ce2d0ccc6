"""``summary.json``: the numbers of a run, from its run file, as one JSON-serialisable dict.

:func:`summarize` is the stable entry point (the sweep codes against it).  Every key is
documented, with its unit, definition and source, in ``docs/report.md``.  A partial run gives the
keys it can: a value that needs a piece the run does not have yet is ``None`` (JSON null), never
an exception.  Errors of the run file itself (missing, not a biax run, corrupted) raise
:class:`biaxcli.checkpoint.CheckpointError`.

Conventions (as in the load stage): stresses compression positive, strains compression negative;
sigma_1 = the platen stress ``sigma_y_platen``, sigma_3 = the confining stress applied by the
lateral boundary ``sigma_x_applied``; eps_1 = eps_y, eps_3 = eps_x.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .. import __version__
from .. import checkpoint as ck
from .. import config as C
from ..checkpoint import run_file
from ..config.grading import grading_of
from ..engine import measure
from ..engine.fabric import SERIES as FABRIC_SERIES
from .analysis import band_from_run
from .data import load_frames, specimen_mask

#: the fraction of the load's vertical-strain range at its end over which the residual friction
#: angle is averaged
RESIDUAL_FRACTION = 0.1
#: a peak is reached when the smoothed deviator falls at least this fraction of its maximum after
#: it (and the maximum is not within the last smoothing window): a maximum at the end of the test
#: is a hardening or plateau response, not a peak
PEAK_DROP = 0.02
#: a residual needs the test to go past the peak by at least the peak strain again:
#: |eps_y_final| >= RESIDUAL_STRAIN_FACTOR |eps_y_at_peak| (the softening of dense granular
#: specimens spans a few times the peak strain, so a test that stops sooner reads a point on the
#: softening branch, not the residual)
RESIDUAL_STRAIN_FACTOR = 2.0
#: ... and the smoothed friction angle to have levelled off over the residual window: its
#: least-squares change across the window below this, deg
RESIDUAL_MAX_DRIFT_DEG = 1.0
#: the inertial number I = |d eps / dt| d sqrt(rho / p) below which a test is quasi-static (GDR
#: MiDi 2004, "On dense granular flows", Eur. Phys. J. E 14: the quasi-static regime I < 1e-3)
INERTIAL_LIMIT = 1e-3
#: the fraction of the history's rows in the centred moving average of the stresses before their
#: peaks are taken
PEAK_SMOOTHING = 0.02
#: the fraction of the history's rows in the moving window of the dilatancy-rate fit (at least
#: DILATANCY_MIN_ROWS rows)
DILATANCY_WINDOW = 0.1
DILATANCY_MIN_ROWS = 5


def _finite(x) -> float | None:
    """A plain float, or None for a missing / non-finite value (JSON has no NaN)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def friction_angle(sigma_1, sigma_3) -> np.ndarray:
    """Mobilised friction angle, deg: asin((s1 - s3) / (s1 + s3)) (Mohr-Coulomb, cohesionless),
    elementwise on arrays in Pa (compression positive)."""
    s1, s3 = np.asarray(sigma_1, dtype=float), np.asarray(sigma_3, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = (s1 - s3) / (s1 + s3)
    return np.degrees(np.arcsin(np.clip(ratio, -1.0, 1.0)))


def dilatancy_angles(eps_v, eps_1, eps_3, window: int) -> np.ndarray:
    """Dilatancy angle, deg, at each row: psi = asin(-d eps_v / d gamma) with gamma = eps_1 -
    eps_3 (Vermeer & de Borst 1984; plane strain), the rate from a least-squares line of eps_v
    against gamma over ``window`` rows centred on the row (NaN where gamma does not change).  The
    formula reads the same with compression positive or negative (both eps_v and gamma change
    sign): dilation gives psi > 0."""
    ev, g = np.asarray(eps_v, dtype=float), np.asarray(eps_1, dtype=float) - np.asarray(eps_3, dtype=float)
    n = ev.shape[0]
    out = np.full(n, np.nan)
    half = max(window // 2, 1)
    for k in range(n):  # post-processing over the history rows (tens to thousands)
        lo, hi = max(0, k - half), min(n, k + half + 1)
        gg, ee = g[lo:hi], ev[lo:hi]
        if hi - lo < 2 or np.ptp(gg) <= 0:
            continue
        gc = gg - gg.mean()
        slope = float(gc @ (ee - ee.mean()) / (gc @ gc))
        out[k] = math.degrees(math.asin(min(1.0, max(-1.0, -slope))))
    return out


def moving_average(a, window: int) -> np.ndarray:
    """Centred moving average of ``a`` [n] over ``window`` rows (odd; shrinking at the ends)."""
    a = np.asarray(a, dtype=float)
    half = max(int(window) // 2, 0)
    if half == 0 or a.size == 0:
        return a.copy()
    c = np.concatenate([[0.0], np.cumsum(a)])
    k = np.arange(a.size)
    lo, hi = np.maximum(k - half, 0), np.minimum(k + half + 1, a.size)
    return (c[hi] - c[lo]) / (hi - lo)


def secant_modulus_50(eps_y, q, q_peak: float | None = None) -> float | None:
    """E50, Pa: the secant modulus at half the peak deviator, (q_peak - q_0) / 2 over |eps_y| at
    the first row where q - q_0 reaches half of q_peak - q_0 (linear interpolation between rows);
    q_0 the first row's deviator, eps_y measured from the start of loading (so it starts near 0);
    ``q_peak`` default the largest q.  None when the deviator never rises."""
    e, q = np.asarray(eps_y, dtype=float), np.asarray(q, dtype=float)
    if q.size < 2:
        return None
    k_peak = int(np.argmax(q)) if q_peak is None else int(np.argmax(q >= q_peak)) if np.any(q >= q_peak) else -1
    if k_peak < 0:
        return None
    dq = q - q[0]
    half = 0.5 * ((q[k_peak] if q_peak is None else q_peak) - q[0])
    if not half > 0:
        return None
    k = int(np.argmax(dq[: k_peak + 1] >= half))
    if k == 0:
        eps50 = abs(e[0])
    else:
        t = (half - dq[k - 1]) / (dq[k] - dq[k - 1])
        eps50 = abs(e[k - 1] + t * (e[k] - e[k - 1]))
    return None if eps50 <= 0 else half / eps50


def peak_and_residual(eps_y, q_smooth, phi_smooth, window: int) -> dict:
    """Whether the test reached a peak and went far enough past it for a residual (the rules of
    :data:`PEAK_DROP`, :data:`RESIDUAL_STRAIN_FACTOR`, :data:`RESIDUAL_MAX_DRIFT_DEG`).

    ``eps_y`` [n] the vertical strain from the start of loading (negative), ``q_smooth`` [n] the
    smoothed deviator, ``phi_smooth`` [n] the mobilised friction angle (deg) from the smoothed
    stresses, ``window`` the smoothing window (rows).  Returns ``k`` (the row of the largest
    smoothed deviator), ``peak_reached`` (bool), ``peak_reason`` (None or why not),
    ``phi_residual_deg`` (None when there is no residual) and ``residual_reason``."""
    ey, qs, phi = (np.asarray(a, dtype=float) for a in (eps_y, q_smooth, phi_smooth))
    n = qs.size
    k = int(np.argmax(qs))
    out = {"k": k, "peak_reached": False, "peak_reason": None, "phi_residual_deg": None, "residual_reason": None}
    drop = (qs[k] - float(np.min(qs[k:]))) / qs[k] if qs[k] > 0 else 0.0
    if k >= n - max(window // 2, 1) or drop < PEAK_DROP:
        out["peak_reason"] = ("no peak reached: the deviator is at its largest at the end of the test"
                              if k >= n - max(window // 2, 1) else
                              f"no peak reached: the deviator falls only {100 * drop:.2g} % after its maximum "
                              f"(a peak needs {100 * PEAK_DROP:g} %)")
        out["residual_reason"] = "no peak reached"
        return out
    out["peak_reached"] = True
    eps_peak, eps_end = abs(float(ey[k])), abs(float(ey[-1]))
    if eps_end < RESIDUAL_STRAIN_FACTOR * eps_peak:
        out["residual_reason"] = (f"the test ends too soon after the peak: |eps_y_final| = {100 * eps_end:.3g} % < "
                                  f"{RESIDUAL_STRAIN_FACTOR:g} x |eps_y_at_peak| = "
                                  f"{100 * RESIDUAL_STRAIN_FACTOR * eps_peak:.3g} %")
        return out
    span = float(ey[0] - ey[-1])
    tail = (ey <= ey[-1] + RESIDUAL_FRACTION * span) & np.isfinite(phi)
    if np.count_nonzero(tail) < 2 or np.ptp(ey[tail]) <= 0:
        out["residual_reason"] = "too few rows at the end of the test"
        return out
    e, f = ey[tail], phi[tail]
    ec = e - e.mean()
    drift = abs(float(ec @ (f - f.mean()) / (ec @ ec))) * float(np.ptp(e))
    if drift > RESIDUAL_MAX_DRIFT_DEG:
        out["residual_reason"] = (f"the friction angle is still changing at the end of the test: {drift:.2g} deg "
                                  f"across the last {100 * RESIDUAL_FRACTION:g} % of the strain "
                                  f"(> {RESIDUAL_MAX_DRIFT_DEG:g} deg)")
        return out
    out["phi_residual_deg"] = _finite(np.mean(f))
    return out


def macro(history: dict, confining_target: float | None) -> dict:
    """Macro response of the load stage's history (``load.SERIES``) as summary keys."""
    keys = ("load_rows", "eps_y_final", "peak_reached", "peak_reason", "deviatoric_max", "eps_y_at_deviatoric_max",
            "phi_max_deg", "peak_deviatoric_stress", "eps_y_at_peak", "eps_v_at_peak",
            "phi_peak_deg", "phi_residual_deg", "residual_reason", "dilatancy_angle_deg",
            "dilatancy_angle_at_peak_deg", "E50", "confining_stress_error_max", "confining_stress_error_mean",
            "confining_stress_bias", "confining_stress_applied_bias", "confining_stress_target", "inertial_number_mean", "inertial_number_max", "inertial_number_limit",
            "quasi_static", "quasi_static_note")
    out: dict = dict.fromkeys(keys)
    out["fabric"] = fabric_points(history, None)
    out["confining_stress_target"] = _finite(confining_target)
    out["inertial_number_limit"] = INERTIAL_LIMIT
    if not history or "deviatoric" not in history or history["deviatoric"].size == 0:
        out["load_rows"] = 0
        out["peak_reason"] = out["residual_reason"] = "no load history"
        return out
    h = history
    q, ey, ex, ev = h["deviatoric"], h["eps_y"], h["eps_x"], h["eps_v"]
    n = int(q.size)
    out["load_rows"] = n
    out["eps_y_final"] = _finite(ey[-1])
    # the platen stress fluctuates (elastic waves): peaks of the smoothed series
    window = smoothing_window(n)
    qs = moving_average(q, window)
    phi = friction_angle(moving_average(h["sigma_y_platen"], window), moving_average(h["sigma_x_applied"], window))
    pr = peak_and_residual(ey, qs, phi, window)
    k = pr["k"]
    out["deviatoric_max"] = _finite(qs[k])
    out["eps_y_at_deviatoric_max"] = _finite(ey[k])
    out["phi_max_deg"] = _finite(np.nanmax(phi)) if np.any(np.isfinite(phi)) else None
    out["peak_reached"], out["peak_reason"] = pr["peak_reached"], pr["peak_reason"]
    out["phi_residual_deg"], out["residual_reason"] = pr["phi_residual_deg"], pr["residual_reason"]
    psi = dilatancy_angles(ev, ey, ex, max(DILATANCY_MIN_ROWS, int(DILATANCY_WINDOW * n)))
    if np.any(np.isfinite(psi)):
        out["dilatancy_angle_deg"] = _finite(np.nanmax(psi))
    if pr["peak_reached"]:
        out["peak_deviatoric_stress"] = out["deviatoric_max"]
        out["eps_y_at_peak"] = out["eps_y_at_deviatoric_max"]
        out["eps_v_at_peak"] = _finite(ev[k])
        out["phi_peak_deg"] = out["phi_max_deg"]
        if np.any(np.isfinite(psi)):
            out["dilatancy_angle_at_peak_deg"] = _finite(psi[k])
    out["E50"] = _finite(secant_modulus_50(ey, q, qs[k]))
    out["fabric"] = fabric_points(h, k if pr["peak_reached"] else None)
    out.update(quasi_static(h.get("inertial_number")))
    if confining_target:
        err = np.abs(h["sigma_x_measured"] - confining_target) / confining_target
        out["confining_stress_error_max"] = _finite(np.max(err))
        out["confining_stress_error_mean"] = _finite(np.mean(err))
        # signed: how far the mean confinement over the load is off (a servo that lags is biased)
        out["confining_stress_bias"] = _finite(np.mean(h["sigma_x_measured"]) / confining_target - 1.0)
        out["confining_stress_applied_bias"] = _finite(np.mean(h["sigma_x_applied"]) / confining_target - 1.0)
    return out


def pq(history: dict) -> tuple[np.ndarray, np.ndarray]:
    """(p, q) [n] Pa of the load rows: p = (sigma_1 + sigma_3) / 2, q = sigma_1 - sigma_3, with
    sigma_1 the platen stress and sigma_3 the stress the lateral boundary applies."""
    s1, s3 = np.asarray(history["sigma_y_platen"], dtype=float), np.asarray(history["sigma_x_applied"], dtype=float)
    return 0.5 * (s1 + s3), s1 - s3


def loops(history: dict) -> list[dict]:
    """The unload-reload loops of a load history with a ``direction`` series (the axial programs
    of ``loading.unload_at`` and ``loading.cycles``), one dict per unloading branch, from the rows:

    ``eps_y_reversal``/``q_reversal`` at the last loading row before it (Pa); ``eps_y_unloaded``/
    ``q_unloaded`` at its last row; ``q_return``, q where the reloading passes ``eps_y_reversal``
    again (linear between rows; None if it never does) and ``closure`` = q_return / q_reversal - 1;
    ``E_unload`` = (q_reversal - q_unloaded) / |eps_y_reversal - eps_y_unloaded|, the unloading
    branch's secant modulus, against ``E_loading``, the secant of the loading that led there, from
    the start of the load to the reversal, (q_reversal - q_0) / |eps_y_reversal - eps_y,0| (Pa);
    ``unload_stiffer`` whether E_unload > E_loading."""
    if "direction" not in history or np.asarray(history["direction"]).size < 2:
        return []
    d, e = np.asarray(history["direction"]), np.asarray(history["eps_y"], dtype=float)
    q = pq(history)[1]
    down = np.flatnonzero((d[1:] < 0) & (d[:-1] > 0)) + 1
    out = []
    for k in down:
        up = np.flatnonzero(d[k:] > 0)
        b = k + int(up[0]) - 1 if up.size else d.size - 1
        s = k - 1
        e_loading = _finite((q[s] - q[0]) / abs(e[s] - e[0])) if e[s] != e[0] else None
        du = abs(e[s] - e[b])
        loop = {"eps_y_reversal": _finite(e[s]), "q_reversal": _finite(q[s]), "eps_y_unloaded": _finite(e[b]),
                "q_unloaded": _finite(q[b]), "q_return": None, "closure": None,
                "E_unload": _finite((q[s] - q[b]) / du) if du > 0 else None, "E_loading": e_loading}
        back = np.flatnonzero(e[b + 1:] <= e[s])
        if back.size:
            r = b + 1 + int(back[0])
            t = (e[s] - e[r - 1]) / (e[r] - e[r - 1]) if e[r] != e[r - 1] else 1.0
            loop["q_return"] = _finite(q[r - 1] + t * (q[r] - q[r - 1]))
            loop["closure"] = _finite(loop["q_return"] / q[s] - 1.0) if q[s] else None
        loop["unload_stiffer"] = (None if loop["E_unload"] is None or e_loading is None
                                  else bool(loop["E_unload"] > e_loading))
        out.append(loop)
    return out


def loading_path(history: dict, cfg) -> dict:
    """What ``summary.json`` gives of the loading path (keys in docs/report.md, "Loading path"):
    ``loading_path``, p and q at the start and end of the load, and per path its invariant:
    ``constant_p``: ``p_target`` p0 and ``p_error_max``/``p_error_mean`` (|p / p0 - 1| over the
    rows); ``constant_volume``: ``area_change_max`` (|W H / (W0 H0) - 1| over the rows) and the
    "pore-pressure" change Delta u = sigma_3,0 - sigma_3 at the end, largest and smallest
    (``pore_pressure_change_*``, Pa: positive where the specimen would contract, as an undrained
    test's excess pore pressure with the total lateral stress constant at sigma_3,0); ``loops``
    (:func:`loops`)."""
    lo = cfg.loading
    out: dict = {"loading_path": lo.path, "p_start": None, "q_start": None, "p_end": None, "q_end": None}
    if lo.path == "constant_p":
        out.update(p_target=0.5 * (cfg.servo.confining_stress + cfg.servo.vertical_stress), p_error_max=None,
                   p_error_mean=None)
    if lo.path == "constant_volume":
        out.update(area_change_max=None, pore_pressure_change_end=None, pore_pressure_change_max=None,
                   pore_pressure_change_min=None)
    if lo.unload_at or lo.cycles:
        out["loops"] = []
    if not history or "sigma_y_platen" not in history or history["sigma_y_platen"].size == 0:
        return out
    p, q = pq(history)
    out.update(p_start=_finite(p[0]), q_start=_finite(q[0]), p_end=_finite(p[-1]), q_end=_finite(q[-1]))
    if lo.path == "constant_p":
        err = np.abs(p / out["p_target"] - 1.0)
        out.update(p_error_max=_finite(err.max()), p_error_mean=_finite(err.mean()))
    if lo.path == "constant_volume":
        area = np.asarray(history["width"]) * np.asarray(history["height"])
        a0 = float(history["width"][0]) * float(history["height"][0])
        du = cfg.servo.confining_stress - np.asarray(history["sigma_x_applied"], dtype=float)
        out.update(area_change_max=_finite(np.max(np.abs(area / a0 - 1.0))), pore_pressure_change_end=_finite(du[-1]),
                   pore_pressure_change_max=_finite(du.max()), pore_pressure_change_min=_finite(du.min()))
    if "loops" in out:
        out["loops"] = loops(history)
    return out


def fabric_points(history: dict, peak: int | None) -> dict:
    """The fabric and force-network series (:data:`biaxcli.engine.fabric.SERIES`) at the start
    (first row), the peak (row ``peak``, None without one) and the end (last row) of the load:
    {"start" | "peak" | "end": {series: value}}, every value None where the row or the series is
    missing (runs written before the series existed)."""
    rows = {"start": 0, "peak": peak, "end": -1}
    n = history.get("eps_y", np.zeros(0)).size if history else 0
    out = {}
    for name, k in rows.items():
        out[name] = {key: (_finite(history[key][k]) if n and k is not None and key in history else None)
                     for key in FABRIC_SERIES}
    return out


def indentation(cfg, records: dict) -> dict:
    """``velocity`` mode: the boundary balls' indentation into the specimen (mean and largest,
    :meth:`biaxcli.stages.columns.Columns.indentation`) at the end of membrane-init and of load,
    in boundary-ball radii R_b: ``indentation_<stage>_mean_rb`` / ``_max_rb`` (stage
    ``membrane_init`` or ``load``); None in the other modes or before the stage ended."""
    out = {}
    rb = cfg.boundary.boundary_radius
    for stage in ("membrane-init", "load"):
        rec = records.get(stage, {})
        velocity = cfg.boundary.mode == "velocity" and rec.get("completed")
        for stat in ("mean", "max"):
            v = rec.get(f"indentation_{stat}") if velocity else None
            out[f"indentation_{stage.replace('-', '_')}_{stat}_rb"] = None if v is None else _finite(v / rb)
    return out


def quasi_static(inertial) -> dict:
    """``inertial_number_mean`` / ``_max`` over the load rows of the history's ``inertial_number``
    series (``stages.load.inertial_number``: the platen strain rate, the mean diameter and the
    platen stress), ``quasi_static`` (the largest below :data:`INERTIAL_LIMIT`) and
    ``quasi_static_note`` (the rule, when it is broken); all None without the series."""
    out = {"inertial_number_mean": None, "inertial_number_max": None, "quasi_static": None, "quasi_static_note": None}
    if inertial is None:
        out["quasi_static_note"] = "the load history has no inertial_number series"
        return out
    i = np.asarray(inertial, dtype=float)
    i = i[np.isfinite(i)]
    if i.size == 0:
        return out
    out["inertial_number_mean"], out["inertial_number_max"] = _finite(i.mean()), _finite(i.max())
    out["quasi_static"] = bool(i.max() < INERTIAL_LIMIT)
    if not out["quasi_static"]:
        over = float(np.mean(i >= INERTIAL_LIMIT))
        out["quasi_static_note"] = (f"not quasi-static: the inertial number reaches {i.max():.2g} (mean {i.mean():.2g}), "
                                    f"at or above {INERTIAL_LIMIT:g} (GDR MiDi 2004) in {100 * over:.3g} % of the "
                                    "rows; a slower platen may give a different peak")
    return out


def smoothing_window(rows: int) -> int:
    """Rows (odd) of the centred moving average before peaks are taken (:data:`PEAK_SMOOTHING`)."""
    return max(1, int(PEAK_SMOOTHING * rows)) | 1


def band_angles(phi_deg: float | None, psi_deg: float | None) -> dict:
    """The classical shear-band inclinations, deg from the minor principal stress direction:
    Mohr-Coulomb 45 + phi/2, Roscoe 45 + psi/2, Arthur et al. 45 + (phi + psi)/4 (Vardoulakis &
    Sulem 1995, ch. 4; phi the peak friction angle, psi the dilatancy angle)."""
    return {"mohr_coulomb_deg": None if phi_deg is None else 45.0 + phi_deg / 2.0,
            "roscoe_deg": None if psi_deg is None else 45.0 + psi_deg / 2.0,
            "arthur_deg": None if phi_deg is None or psi_deg is None else 45.0 + (phi_deg + psi_deg) / 4.0}


def grading(cfg, gen: dict) -> dict:
    """The grain sizes by mass, requested (``particles.size_distribution``; None for an imported
    packing, which requests none) against generated (the disks at the end of generate, recorded
    by the stage): d10, d50, d60 in m and Cu = d60 / d10 (:mod:`biaxcli.config.grading`)."""
    imported = cfg is not None and getattr(cfg.generate, "from") is not None
    requested = None if cfg is None or imported else grading_of(cfg.particles).summary()
    generated = {k: _finite(gen.get(f"grading_{k}")) for k in ("d10", "d50", "d60", "Cu")} \
        if "grading_d50" in gen else None
    return {"kind": "imported" if imported else (cfg.particles.size_distribution.kind if cfg else None),
            "requested": requested, "generated": generated}


def barrelling(frames) -> dict:
    """The specimen's barrelling over the load (``frames``: :func:`biaxcli.report.data.load_frames`):
    how much wider it grew at mid-height (the middle third) and at the platens (the disks touching
    them), m (:func:`biaxcli.engine.measure.barrel_widths`), and ``bulge_m``, the first minus the
    second; None values before the load has a state."""
    out = {"mid_widening_m": None, "platen_widening_m": None, "bulge_m": None}
    if frames.start is None or frames.end is None:
        return out
    widths = []
    for f in (frames.start, frames.end):
        mask = specimen_mask(f.particles.n, frames.specimen_count)
        widths.append(measure.barrel_widths(f.particles, *f.platens, subset=mask))
    (m0, e0), (m1, e1) = widths
    out.update(mid_widening_m=_finite(m1 - m0), platen_widening_m=_finite(e1 - e0),
               bulge_m=_finite((m1 - m0) - (e1 - e0)))
    return out


def _stage_table(cfg, records: dict) -> tuple[list, list, dict, dict]:
    configured = list(cfg.stages) if cfg is not None else list(records)
    completed = [s for s in configured if records.get(s, {}).get("completed")]
    wall = {s: _finite(records[s].get("wall_time")) for s in configured if s in records}
    steps = {s: int(records[s].get("steps", 0)) for s in configured if s in records}
    return configured, completed, wall, steps


def summarize(run_dir: Path, *, band: dict | None = None) -> dict:
    """The content of ``summary.json`` for the run in ``run_dir`` (keys: ``docs/report.md``).

    Works on a finished and on a partial run: what needs a missing piece is None.  ``band``: the
    shear-band result of :func:`biaxcli.report.analysis.band_from_run` when the caller has it
    already (the report command); otherwise it is computed here with the default options.
    """

    run_dir = Path(run_dir)
    path = run_file(run_dir)
    cfg = C.config_from_toml_text(ck.read_config_toml(path), stored=True)
    records = ck.read_stages(path)
    history = ck.read_history(path)
    configured, completed, wall, steps = _stage_table(cfg, records)
    gen = records.get("generate", {}) if records.get("generate", {}).get("completed") else {}

    out: dict = {
        "biax_version": __version__,
        "run": cfg.name,
        "run_dir": str(run_dir),
        "boundary_mode": cfg.boundary.mode,
        "stages_configured": configured,
        "stages_completed": completed,
        "complete": len(completed) == len(configured),
        "wall_time_s": wall,
        "steps": steps,
        "particles": int(gen["particles"]) if "particles" in gen else None,
        "porosity_after_generate": _finite(gen.get("porosity_final")),
        "porosity_expansion": _finite(gen.get("porosity")),
        "grading": grading(cfg, gen),
        "load_completed": "load" in completed,
    }
    out.update(macro(history.get("load", {}), cfg.servo.confining_stress))
    out.update(indentation(cfg, records))
    out["barrelling"] = barrelling(load_frames(run_dir, snapshots=False))
    out.update(loading_path(history.get("load", {}), cfg))
    if band is None:

        band = band_from_run(run_dir)
    sb = dict(band)
    sb.update(band_angles(out["phi_max_deg"], out["dilatancy_angle_deg"]))
    out["shear_band"] = sb
    return out
