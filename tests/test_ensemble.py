"""The statistics of a family of runs (biaxcli.report.ensemble) on fabricated summaries with known
answers, `biax report --ensemble` on tiny runs made here, and the band study's spec generation
(scripts/band_study.py)."""

from __future__ import annotations

import importlib.util
import json
import math
import shutil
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
    a = math.radians(direction)
    line = [[0.05 - 0.05 * math.cos(a), 0.1 - 0.05 * math.sin(a)], [0.05 + 0.05 * math.cos(a), 0.1 + 0.05 * math.sin(a)]]
    return {"inclination_deg": inclination, "direction_deg": direction, "thickness_m": thickness_d50 * D50,
            "thickness_d": thickness_d50 * 0.9, "position": {"x": 0.05, "y": 0.1}, "contrast": contrast,
            "line": line, "length_m": 0.1, "ends": ["platen", "membrane"], "half": False}


def fake_member(k: int, phi=40.0, psi=10.0, peak=True, residual=30.0, second=None) -> E.Member:
    bands = [fake_band(ANGLES[k], 8.0 + k)]
    if second is not None:
        bands.append(fake_band(second, 10.0, rising=False, contrast=0.25))
    sb = {"count": len(bands), "bands": bands, "pattern": "single" if len(bands) == 1 else "cross",
          "shape": None if len(bands) == 1 else "X", "wedge": False,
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
    assert st["pattern"] == {"cross": 1, "single": 7}
    assert st["shape"] == {"X": 1, "Y": 0, "V": 0} and st["wedge"] == 0
    assert (st["two_bands"], st["conjugate"], st["cross"]) == (1, 1, 1)
    assert st["second_contrast_ratio"]["mean"] == pytest.approx(0.25) and st["near_threshold"] == 1
    assert st["left_out_contrast_ratio"]["n"] == 0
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


def test_left_out_candidates_near_the_threshold_are_counted():
    ms = [fake_member(k) for k in range(3)]
    for m, r in zip(ms, (0.05, 0.15, None)):    # 0.15 > 0.2 / 1.5: near; 0.05 is far below
        m.summary["shear_band"]["left_out_contrast_ratio"] = r
    st = E.statistics(ms)
    assert st["left_out_contrast_ratio"]["n"] == 2 and st["near_threshold"] == 1


def test_recount_at_other_thresholds_on_planted_fields():
    """The stored fields detected again (ensemble.recount): at the module's thresholds no count
    changes; a secondary threshold above the second band's contrast ratio takes that band away;
    a run score above what a planted band holds takes every band away; the module's thresholds
    are back after."""
    from biaxcli.report import band as B
    from biaxcli.report import band_fields as BF

    d = 1e-3
    fields = [BF.field([(58.0, 1.0, (25 * d, 45 * d), None)], seed=2),
              BF.field([(58.0, 1.0, (25 * d, 45 * d), None), (122.0, 0.5, (25 * d, 45 * d), None)], seed=3)]
    members = []
    for k, g in enumerate(fields):
        inside = np.ones(g.shape, dtype=bool)
        sb = BF.detect(g, d)
        members.append(E.Member(f"run{k}", {"shear_band": sb}, d, field={
            "shear": g, "inside": inside, "grid": BF.grid(d), "mean_diameter": d, "width": d}))
    assert [m.summary["shear_band"]["count"] for m in members] == [1, 2]
    ratio = members[1].summary["shear_band"]["bands"][1]["contrast"] / members[1].summary["shear_band"]["bands"][0]["contrast"]
    same, fewer, none = E.recount(members, [{}, {"SECONDARY_CONTRAST": min(1.0, 1.2 * ratio)}, {"MIN_RUN_SIGMAS": 1e9}])
    assert same == {"setting": {}, "band_count": {"1": 1, "2": 1}, "changed": 0}
    assert fewer["band_count"] == {"1": 2} and fewer["changed"] == 1
    assert none["band_count"] == {"0": 2} and none["changed"] == 2
    assert B.SECONDARY_CONTRAST == 0.2 and B.MIN_RUN_SIGMAS == 5000.0
    with pytest.raises(ValueError, match="NO_SUCH"):
        with B.thresholds(NO_SUCH=1.0):
            pass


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


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, quick_run):
    """Two finished quick runs (seeds 1 and 2) and a partial one (created, not run), side by side.
    Seed 1 is quick.toml's own, so "a" is a copy of the session's shared run (tests/conftest.py:
    the same run file bit for bit as a run made here with generate.seed = 1)."""
    d = tmp_path_factory.mktemp("family")
    shutil.copytree(quick_run, d / "a")
    return [d / "a", _quick_run(d / "b", 2), _quick_run(d / "partial", 3, execute=False)]


def test_report_ensemble_writes_the_files_and_leaves_out_partial_runs(tiny, tmp_path):
    from biaxcli.report.summary import summarize

    out = tmp_path / "out"
    r = runner.invoke(app, ["report", "--ensemble", *map(str, tiny), "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert "left out:" in r.output and "partial run (0 of 5 stages completed" in r.output
    doc = json.loads((out / "ensemble.json").read_text())
    st = doc["statistics"]
    assert st["runs"] == 2 and doc["run_dirs"] == ["a", "b"] and len(doc["left_out"]) == 1
    phis = [summarize(d)["phi_max_deg"] for d in tiny[:2]]
    assert st["phi_max_deg"]["mean"] == pytest.approx(np.mean(phis))
    assert st["phi_max_deg"]["sd"] == pytest.approx(np.std(phis, ddof=1))
    for name in E.FILES:
        assert (out / name).exists(), name
    md = (out / "ensemble.md").read_text()
    assert "partial run" in md and "| a |" in md and "![" in md
    # the folder holding the runs names the same family
    r2 = runner.invoke(app, ["report", "--ensemble", str(tiny[0].parent), "-o", str(tmp_path / "o2"), "--no-figures"])
    assert r2.exit_code == 0, r2.output
    assert json.loads((tmp_path / "o2" / "ensemble.json").read_text())["statistics"] == st


def test_report_ensemble_refusals(tiny, tmp_path):
    r = runner.invoke(app, ["report", "--ensemble", str(tiny[2]), "-o", str(tmp_path / "o")])
    assert r.exit_code == 1 and "no finished run" in r.output
    r = runner.invoke(app, ["report", "--ensemble", str(tiny[0]), str(tiny[1])])
    assert r.exit_code == 2 and "needs -o OUT" in r.output
    r = runner.invoke(app, ["report", str(tiny[0]), str(tiny[1])])
    assert r.exit_code == 2 and "go with --ensemble" in r.output
    r = runner.invoke(app, ["report", "--ensemble", str(tmp_path / "nowhere"), "-o", str(tmp_path / "o")])
    assert r.exit_code == 2 and "no such directory" in r.output


# -- the band study's specs ----------------------------------------------------------------------


def _band_study():
    spec = importlib.util.spec_from_file_location("band_study", ROOT / "scripts" / "band_study.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_band_study_specs_place_the_zone_by_rule(tmp_path):
    from biaxcli import sweep as S

    bs = _band_study()
    seeds = [1, 2, 3, 4]
    pos = [bs.seeded_position(s) for s in seeds]
    assert pos == [bs.seeded_position(s) for s in seeds]                 # from the seed alone
    assert len(set(pos)) == 4 and all(bs.SEEDED_RANGE[0] <= c <= bs.SEEDED_RANGE[1] for p in pos for c in p)
    plans = {}
    for v in ("none", "centre", "seeded", "large"):
        p = tmp_path / f"{v}.toml"
        p.write_text(bs.spec_text(v, "study", seeds))
        plans[v] = S.plan_sweep(p)
    for v, plan in plans.items():
        cfgs = [plan.task(r.task).cfg for r in plan.runs]
        assert [c.generate.seed for c in cfgs] == seeds, v
        lo = [c.loading for c in cfgs]
        if v in ("none", "large"):
            assert all(x.weak_zone_friction == 1.0 for x in lo)
        elif v == "centre":
            assert all((x.weak_zone_friction, x.weak_zone_x, x.weak_zone_y) == (0.3, 0.5, 0.5) for x in lo)
        else:
            assert [(x.weak_zone_x, x.weak_zone_y) for x in lo] == pos
    study = C.estimated_particle_count(plans["none"].task(plans["none"].runs[0].task).cfg)
    large = C.estimated_particle_count(plans["large"].task(plans["large"].runs[0].task).cfg)
    assert study == pytest.approx(large / 2, rel=0.02)                  # half the disks of shear-band.toml
    # the same strain rate: v_p / H equal
    a, b = (plans[v].task(plans[v].runs[0].task).cfg for v in ("none", "large"))
    assert a.loading.platen_velocity / a.specimen.height == pytest.approx(b.loading.platen_velocity / b.specimen.height,
                                                                         rel=1e-5)
    assert tomllib.loads(bs.spec_text("seeded", "fast", seeds))["combine"] == "zip"


def test_band_study_page_from_the_template(tiny, tmp_path):
    """The page of two variants from the ensembles of the tiny runs (the sweeps' part is
    scripts/band_study.sh --fast, a couple of minutes: too slow for the suite): every placeholder
    filled, the figures copied beside the page, each variant's numbers those of its ensemble."""
    import argparse

    bs = _band_study()
    ens = E.write(tiny, tmp_path / "ens")
    runs = [{"variant": v, "spec": tmp_path / "specs" / f"{v}.toml", "wall_s": 60.0, "result": ens}
            for v in ("none", "centre")]
    args = argparse.Namespace(fast=True, specimen="fast", seeds=2, workers=1, out=tmp_path)
    doc = bs.write_page(runs, args, tmp_path / "page.md", 120.0)
    page = doc.read_text()
    assert "${" not in page and "## No imperfection" in page and "## Weak zone at the centre" in page
    assert "scripts/band_study.sh --fast" in page and "this invocation of the command: 2.0 min" in page
    assert "the runs' own stage times add up to" in page and "partial run" in page
    assert page.count("**What the detection sees.**") == 2 and page.count("**The thresholds' neighbours.**") == 2
    for v in ("none", "centre"):
        assert (tmp_path / f"page/{v}-bands.png").exists() and f"(page/{v}-inclinations.png)" in page
        assert (tmp_path / f"page/{v}-fields.png").exists() and f"(page/{v}-fields.png)" in page
    assert "\n".join(E.summary_table(ens["statistics"])) in page
    assert page.count("**Where the bands fall.**") == 2 and "7 to 16 d50" in page
    assert "did not include a variant with twice the disks" in page


def test_an_unreadable_run_is_left_out_with_its_reason(tiny, tmp_path):
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / pipeline.RUN_FILE).write_bytes(b"not hdf5")
    members, notes = E.collect([tiny[0], bad])
    assert [m.name for m in members] == ["a"]
    assert len(notes) == 1 and notes[0].startswith(f"{bad}: skipped, not readable")
