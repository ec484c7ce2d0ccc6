"""The statistics of a family of runs (biaxcli.report.ensemble) on fabricated summaries with known
answers, `biax report --ensemble` on tiny runs made here, and the band study's spec generation
(scripts/band_study.py)."""

from __future__ import annotations

import importlib.util
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from biaxcli import pipeline
from biaxcli import config as C
from biaxcli.cli.main import app
from biaxcli.report import ensemble as E
from biaxcli.report.summary import band_angles

ROOT = Path(__file__).resolve().parents[1]
QUICK = ROOT / "configs" / "quick.toml"
runner = CliRunner()

ANGLES = [50.0, 52.0, 54.0, 56.0, 58.0, 60.0, 62.0, 64.0]   # the primary bands' inclinations
D50 = 1e-3


def fake_band(inclination: float, thickness_d50: float, rising: bool = True, contrast: float = 1.0) -> dict:
    direction = inclination if rising else 180.0 - inclination
    return {"inclination_deg": inclination, "direction_deg": direction, "thickness_m": thickness_d50 * D50,
            "thickness_d": thickness_d50 * 0.9, "position": {"x": 0.05, "y": 0.1}, "contrast": contrast}


def fake_member(k: int, phi=40.0, psi=10.0, peak=True, residual=30.0, second=None) -> E.Member:
    bands = [fake_band(ANGLES[k], 8.0 + k)]
    if second is not None:
        bands.append(fake_band(second, 10.0, rising=False, contrast=0.25))
    sb = {"count": len(bands), "bands": bands, "pattern": "single" if len(bands) == 1 else "X",
          "conjugate": len(bands) == 2, "cross": len(bands) == 2,
          "angle_between_deg": None if second is None else 180.0 - ANGLES[k] - second}
    sb.update(band_angles(phi, psi))
    summary = {"phi_max_deg": phi, "phi_peak_deg": phi if peak else None,
               "peak_reason": None if peak else "no peak reached: the deviator is at its largest at the end of the test",
               "phi_residual_deg": residual, "residual_reason": None if residual is not None else "the test ends too soon",
               "dilatancy_angle_deg": psi, "shear_band": sb}
    return E.Member(f"run{k}", summary, D50, bounds=(0.0, 0.1, 0.0, 0.2))


@pytest.fixture
def family() -> list[E.Member]:
    """8 runs, inclinations 50..64 deg, thickness 8..15 d50, phi 40 / psi 10 (MC 65, Roscoe 50,
    Arthur 57.5); runs 6 and 7 reach no peak (phi_peak None) and have no residual; run 3 has a
    second band at 58 deg."""
    out = [fake_member(k, peak=k < 6, residual=30.0 + k if k < 6 else None, second=58.0 if k == 3 else None)
           for k in range(8)]
    out[5].summary["phi_peak_deg"] = 46.0    # a peak larger than the rest: it must enter the mean
    return out


def test_statistics_give_the_known_mean_sd_and_counts(family):
    st = E.statistics(family)
    assert st["runs"] == 8
    p = st["inclination_primary_deg"]
    assert p["n"] == 8 and p["mean"] == pytest.approx(57.0)
    assert p["sd"] == pytest.approx(math.sqrt(168.0 / 7.0))          # sum of squares 168, ddof 1
    allb = st["inclination_all_deg"]
    assert allb["n"] == 9 and allb["mean"] == pytest.approx((sum(ANGLES) + 58.0) / 9)
    assert st["band_count"] == {"1": 7, "2": 1}
    assert st["pattern"] == {"X": 1, "single": 7}
    assert (st["two_bands"], st["conjugate"], st["cross"]) == (1, 1, 1)
    assert st["second_contrast_ratio"]["mean"] == pytest.approx(0.25) and st["near_threshold"] == 1
    t = st["thickness_primary_d50"]
    assert t["mean"] == pytest.approx(11.5) and t["sd"] == pytest.approx(np.std(np.arange(8.0, 16.0), ddof=1))
    th = st["theories"]
    assert th["mohr_coulomb_deg"]["mean"] == pytest.approx(65.0) and th["roscoe_deg"]["mean"] == pytest.approx(50.0)
    assert th["arthur_deg"]["mean"] == pytest.approx(57.5) and th["arthur_deg"]["sd"] == pytest.approx(0.0)
    # histogram over 50..65 in 2.5 deg bins: 50 52 | 54 | 56 | 58 58 | 60 62 | 64
    assert st["histogram"]["edges"] == [50.0, 52.5, 55.0, 57.5, 60.0, 62.5, 65.0]
    assert st["histogram"]["counts"] == [2, 1, 1, 2, 2, 1]
    # every band between its run's Roscoe (t = 0) and Mohr-Coulomb (t = 1) angles
    bt = st["between"]
    assert (bt["below_roscoe"], bt["between"], bt["above_mohr_coulomb"]) == (0, 9, 0)
    assert bt["t"]["mean"] == pytest.approx(((sum(ANGLES) + 58.0) / 9 - 50.0) / 15.0)
    # nearest: 50 52 -> Roscoe; 54 56 58 60 58 -> Arthur (57.5); 62 64 -> Mohr-Coulomb (65)
    assert bt["nearest"] == {"arthur_deg": 5, "mohr_coulomb_deg": 2, "roscoe_deg": 2}


def test_runs_without_a_peak_are_counted_with_their_reason_not_averaged(family):
    st = E.statistics(family)
    peak = st["phi_peak_deg"]
    assert peak["n"] == 6 and peak["missing"] == 2
    assert peak["mean"] == pytest.approx((5 * 40.0 + 46.0) / 6)       # the six with a peak, only
    assert list(peak["reasons"].values()) == [2] and "no peak reached" in next(iter(peak["reasons"]))
    res = st["phi_residual_deg"]
    assert res["n"] == 6 and res["missing"] == 2 and res["mean"] == pytest.approx(32.5)
    assert res["reasons"] == {"the test ends too soon": 2}
    table = "\n".join(E.summary_table(st))
    assert "2 run(s) without a peak (2 × no peak reached" in table
    rows = "\n".join(E.run_table(family))
    assert rows.count("| — | 40.0 |") == 2                           # phi_peak shown as missing, phi_max kept


def test_a_band_outside_the_theories_and_no_band():
    below = fake_member(0)
    below.summary["shear_band"]["bands"][0]["inclination_deg"] = 45.0   # below Roscoe's 50
    none = fake_member(1)
    none.summary["shear_band"].update(count=0, bands=[], pattern=None)
    st = E.statistics([below, none])
    assert st["band_count"] == {"0": 1, "1": 1} and st["pattern"] == {"none": 1, "single": 1}
    assert st["between"]["below_roscoe"] == 1 and st["between"]["t"]["mean"] == pytest.approx(-5.0 / 15.0)
    assert st["inclination_all_deg"]["n"] == 1 and st["inclination_all_deg"]["sd"] is None


def test_d50_is_by_area():
    assert E.d50(np.full(50, 0.5e-3)) == pytest.approx(1e-3)
    # 100 small disks and one of 100 times the diameter: the big one holds ~99 % of the area
    d = E.d50(np.concatenate([np.full(100, 0.5), [50.0]]))
    assert 90.0 < d <= 100.0


def _history(end: float, q: float, rows: int = 60) -> dict:
    ey = -np.linspace(0.0, end, rows)
    s3 = np.full(rows, 1e6)
    return {"eps_y": ey, "deviatoric": np.full(rows, q), "sigma_y_platen": s3 + q, "sigma_x_applied": s3,
            "eps_v": np.full(rows, q / 1e8)}


def test_mean_curves_on_the_common_strain_axis():
    qs = [1e6, 2e6, 4e6]
    c = E.mean_curves([_history(0.05, qs[0]), _history(0.03, qs[1]), _history(0.04, qs[2]), {}])
    assert c["runs"] == 3 and c["axial_strain"][-1] == pytest.approx(0.03)   # the shortest run's end
    assert np.allclose(c["q_mean"], np.mean(qs)) and np.allclose(c["q_sd"], np.std(qs, ddof=1))
    phi = np.degrees(np.arcsin(np.array(qs) / (2e6 + np.array(qs))))
    assert np.allclose(c["phi_mean"], phi.mean()) and np.allclose(c["eps_v_sd"], np.std(qs, ddof=1) / 1e8)
    assert E.mean_curves([{}]) is None


def test_figures_and_markdown_of_fabricated_members(family, tmp_path):
    for m in family:
        m.history = _history(0.04, 1e6 + 1e5 * len(m.name))
    st = E.statistics(family)
    assert E.figure_bands(family, tmp_path / "b.png", "t").stat().st_size > 0
    assert E.figure_inclinations(family, st, tmp_path / "i.png", "t").stat().st_size > 0
    assert E.figure_curves(E.mean_curves([m.history for m in family]), tmp_path / "c.png", "t").stat().st_size > 0
    md = E.markdown(st, family, ["x: skipped, a partial run"], {"b.png": "bands"}, "T")
    assert "- x: skipped, a partial run" in md and "![bands](b.png)" in md
    json.dumps(E.plain(st), allow_nan=False)


# -- real runs -------------------------------------------------------------------------------------


def _quick_run(d: Path, seed: int, execute: bool = True) -> Path:
    pipeline.create(d, C.config_with_overrides(C.load_config(QUICK), [f"generate.seed = {seed}"]))
    if execute:
        assert pipeline.execute(d)
    return d
