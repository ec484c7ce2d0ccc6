"""The report's figures say what they show: colour scales set by the interior, not by an edge or
a corner; the cell-history legend names the cells it averages; the sweep plot's x axis has its
unit, and a run without a peak is drawn as such.  Figures are captured before saving
(``figures._save`` patched) and their artists read back."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from biaxcli import sweep
from biaxcli.report import fields as F
from biaxcli.report import figures as G

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def captured(monkeypatch):
    figs = []
    monkeypatch.setattr(G, "_save", lambda fig, path: figs.append(fig) or Path(path))
    return figs


def test_interior_erodes_the_edges_and_keeps_a_grid_too_small():
    m = np.ones((6, 7), dtype=bool)
    core = F.interior(m, 2)
    assert core.sum() == (6 - 4) * (7 - 4) and core[2:4, 2:5].all()
    assert F.interior(np.ones((3, 8), dtype=bool), 2).sum() == 3 * 4  # y not eroded (3 <= 4)
    m[3, 3] = False
    assert not F.interior(m, 1)[3, 4] and not F.interior(m, 1)[2, 3]


def test_field_colour_scale_ignores_the_edge_and_a_corner(captured):
    """An interior field of 0.2 +- 0.01 with edge nodes at 1.1 and a saturated corner: the colour
    scale is that of the interior, and the colour bar shows that values lie beyond it."""
    ny, nx = 60, 30
    rng = np.random.default_rng(1)
    v = 0.2 + 0.01 * rng.standard_normal((ny, nx))
    v[:3, :], v[-3:, :], v[:, :3], v[:, -3:] = 1.1, 1.1, 1.1, 1.1
    v[3:8, 3:8] = 5.0  # a corner artefact
    grid = F.Grid(0.0, 0.0, 1e-3, 1e-3, nx, ny)
    inside = np.ones((ny, nx), dtype=bool)
    G.field_maps(grid, [(v, "void ratio", "cividis", False)], inside, (0, 0.03, 0, 0.06), Path("x.png"),
                 "t", margin=4, note="scale note")
    fig = captured[0]
    im = fig.axes[0].get_images()[0]
    lo, hi = im.get_clim()
    assert 0.17 < lo < 0.2 < hi < 0.23
    assert fig.axes[1].get_label() == "<colorbar>" or fig.axes[1].get_ylabel() == "void ratio"
    assert fig._supxlabel.get_text() == "scale note"


def test_cell_history_legend_names_the_cells(captured):
    eps = [-0.01, -0.02]
    d = {"q": [1e6, 1.1e6], "void_ratio": [0.2, 0.21]}
    G.cell_history(eps, None, d, None, Path("x.png"))
    leg = captured[0].axes[0].get_legend()
    assert "outer ring left out" in leg.get_title().get_text()
    assert [t.get_text() for t in leg.get_texts()] == ["all interior cells (no band)"]


def test_sweep_figure_axis_has_its_unit_and_marks_runs_without_a_peak(captured, tmp_path):
    plan = sweep.plan_sweep(ROOT / "configs" / "sweep-example.toml")
    rows = []
    for k, (c, v) in enumerate([(5e5, 0.025), (1e6, 0.025), (2e6, 0.025), (5e5, 0.05), (1e6, 0.05), (2e6, 0.05)]):
        peak = k % 2 == 0
        rows.append({"status": "done", "run": f"r{k}", "dir": f"r{k}", "confining_stress": c,
                     "loading.platen_velocity": v, "phi_peak_deg": 20.0 + k if peak else None,
                     "phi_max_deg": 20.0 + k})
    sweep.comparison_figures(plan, rows, tmp_path)
    labels = {f.axes[0].get_xlabel() for f in captured}
    assert labels == {"confining_stress (Pa)", "loading.platen_velocity (m/s)"}
    ax = captured[0].axes[0]
    open_dots = [ln for ln in ax.get_lines() if ln.get_marker() == "o" and ln.get_markerfacecolor() == "none"]
    assert len(open_dots) == 3 + 1  # three runs without a peak, and the legend's entry
    assert any("no peak reached" in t.get_text() for t in ax.get_legend().get_texts())
