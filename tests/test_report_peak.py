"""Peak and residual honesty (biaxcli.report.summary.macro) on fabricated load histories: a
test that ends while hardening has no peak, one that stops just past the peak has no residual,
one that goes far past it and levels off has both; the reasons say which rule decided."""

from __future__ import annotations

import math

import numpy as np
import pytest

from biaxcli.report import summary as S

S3 = 1e5  # Pa, confining stress


def history(eps_end: float, q_of_eps, rows: int = 400, noise: float = 0.0, seed: int = 0) -> dict:
    """A load history with eps_y from 0 to ``eps_end`` (negative) and q = ``q_of_eps(|eps_y|)``
    (Pa), constant sigma_3, eps_x = -eps_y / 2 (so eps_v = eps_y / 2), and optional relative noise
    on the platen stress."""
    ey = np.linspace(0.0, eps_end, rows)
    q = np.asarray(q_of_eps(-ey), dtype=float)
    q = q * (1.0 + noise * np.random.default_rng(seed).standard_normal(rows))
    ex = -0.5 * ey
    return {"eps_y": ey, "eps_x": ex, "eps_v": ex + ey, "deviatoric": q, "sigma_y_platen": q + S3,
            "sigma_x_applied": np.full(rows, S3), "sigma_x_measured": np.full(rows, S3)}


def hardening(e):  # rises to the end: no peak
    return 3 * S3 * (1 - np.exp(-e / 0.005))


def peak_then_soft(e, e_peak=0.01, soft=0.01):
    """A peak of 3 S3 at e_peak, softening to 2 S3 over ``soft`` of strain past it, then flat."""
    rise = 3 * S3 * np.sin(0.5 * np.pi * np.minimum(e / e_peak, 1.0))
    t = np.clip((e - e_peak) / soft, 0.0, 1.0)
    return np.where(e <= e_peak, rise, 3 * S3 - S3 * (3 * t ** 2 - 2 * t ** 3))


def test_hardening_to_the_end_reports_no_peak():
    m = S.macro(history(-0.03, hardening), S3)
    assert m["peak_reached"] is False and "no peak reached" in m["peak_reason"]
    assert m["eps_y_at_deviatoric_max"] == pytest.approx(-0.03, rel=0.02)
    assert m["deviatoric_max"] == pytest.approx(hardening(0.03), rel=0.01)
    for key in ("peak_deviatoric_stress", "eps_y_at_peak", "eps_v_at_peak", "phi_peak_deg", "phi_residual_deg",
                "dilatancy_angle_at_peak_deg"):
        assert m[key] is None, key
    assert m["residual_reason"] == "no peak reached"
    assert m["phi_max_deg"] == pytest.approx(math.degrees(math.asin(hardening(0.03) / (hardening(0.03) + 2 * S3))),
                                             abs=0.2)


def test_plateau_within_two_percent_is_no_peak():
    """A rise to a plateau with a 1 % bump: the largest q is not at the end, but q never falls 2 %."""
    q = lambda e: 3 * S3 * (1 - np.exp(-e / 0.002)) * (1 + 0.01 * np.exp(-((e - 0.02) / 0.003) ** 2))
    m = S.macro(history(-0.04, q), S3)
    assert m["peak_reached"] is False and "falls only" in m["peak_reason"]
    assert m["peak_deviatoric_stress"] is None


def test_test_ending_just_past_the_peak_gives_a_peak_but_no_residual():
    """Peak at 1 %, test to 1.3 %: below 2 x the peak strain."""
    m = S.macro(history(-0.013, peak_then_soft), S3)
    assert m["peak_reached"] is True and m["peak_reason"] is None
    assert m["eps_y_at_peak"] == pytest.approx(-0.01, abs=3e-4)
    assert m["peak_deviatoric_stress"] == pytest.approx(3 * S3, rel=0.01)
    assert m["phi_peak_deg"] == pytest.approx(math.degrees(math.asin(3 / 5)), abs=0.2)  # q = 3 s3
    assert m["phi_residual_deg"] is None and "too soon after the peak" in m["residual_reason"]


def test_test_past_twice_the_peak_strain_but_still_softening_gives_no_residual():
    """Peak at 1 %, softening over 2 % more, test to 2.2 %: past 2 x the peak strain, but the
    friction angle still falls steeply across the last 10 %."""
    m = S.macro(history(-0.022, lambda e: peak_then_soft(e, soft=0.02)), S3)
    assert m["peak_reached"] is True
    assert m["phi_residual_deg"] is None and "still changing" in m["residual_reason"]


def test_test_far_past_the_peak_and_levelled_off_gives_the_residual():
    m = S.macro(history(-0.04, peak_then_soft, noise=0.01, seed=4), S3)
    assert m["peak_reached"] is True and m["residual_reason"] is None
    assert m["phi_residual_deg"] == pytest.approx(math.degrees(math.asin(2 / 4)), abs=0.3)  # q = 2 s3
    assert m["eps_y_at_peak"] == pytest.approx(-0.01, abs=1e-3)


def test_stress_strain_figure_marks_the_summary_peak(monkeypatch, tmp_path):
    """The figure's peak dot is the summary's (smoothed) peak, not the highest raw row; the
    smoothed curve and the friction-angle panel are drawn."""
    from biaxcli.report import figures as G

    h = history(-0.04, peak_then_soft, noise=0.03, seed=7)
    h["deviatoric"][150] = 4 * S3  # a raw spike above the peak, before it
    h["sigma_y_platen"] = h["deviatoric"] + S3
    m = S.macro(h, S3)
    drawn = {}
    monkeypatch.setattr(G, "_save", lambda fig, path: drawn.setdefault("fig", fig))
    G.stress_strain([("run", h)], tmp_path / "ss.png")
    a1, a2, a3 = drawn["fig"].axes
    dots = [ln for ln in a1.get_lines() if ln.get_marker() == "o"]
    assert len(dots) == 1
    x, y = dots[0].get_xdata()[0], dots[0].get_ydata()[0]
    assert x == pytest.approx(-100 * m["eps_y_at_peak"]) and y == pytest.approx(m["peak_deviatoric_stress"] / 1e6)
    assert y < h["deviatoric"].max() / 1e6
    smooth = S.moving_average(h["deviatoric"], S.smoothing_window(h["eps_y"].size)) / 1e6
    assert any(np.allclose(ln.get_ydata(), smooth) for ln in a1.get_lines())
    assert "friction angle" in a2.get_ylabel() and "dilation" in a3.get_ylabel()
    phi = [ln for ln in a2.get_lines() if len(ln.get_xdata()) == h["eps_y"].size][0].get_ydata()
    assert np.nanmax(phi) == pytest.approx(m["phi_max_deg"])


def test_inertial_number_mean_largest_and_the_quasi_static_flag():
    h = history(-0.04, peak_then_soft)
    h["inertial_number"] = np.linspace(1e-5, 3e-4, h["eps_y"].size)
    m = S.macro(h, S3)
    assert m["inertial_number_mean"] == pytest.approx(1.55e-4) and m["inertial_number_max"] == pytest.approx(3e-4)
    assert m["quasi_static"] is True and m["quasi_static_note"] is None and m["inertial_number_limit"] == 1e-3
    h["inertial_number"][-100:] = 2e-3  # a fast end of the test
    m = S.macro(h, S3)
    assert m["quasi_static"] is False and m["inertial_number_max"] == pytest.approx(2e-3)
    assert "not quasi-static" in m["quasi_static_note"] and "0.001" in m["quasi_static_note"]
    del h["inertial_number"]  # a history without the series
    m = S.macro(h, S3)
    assert m["quasi_static"] is None and m["inertial_number_mean"] is None and m["quasi_static_note"]
