"""docs/api.md's example, run as the page shows it on the quick config, then checked against the
run file read through the layers below the API."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from biaxcli import api, checkpoint as ck
from biaxcli.errors import CheckpointError

ROOT = Path(__file__).resolve().parents[1]


def example() -> str:
    blocks = re.findall(r"^```python\n(.*?)^```", (ROOT / "docs" / "api.md").read_text(), re.S | re.M)
    assert len(blocks) == 1
    return blocks[0]


def test_the_page_example_runs(tmp_path, monkeypatch):
    shutil.copytree(ROOT / "configs", tmp_path / "configs")
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    exec(compile(example(), "docs/api.md", "exec"), ns)

    path = tmp_path / "runs" / "quick-api" / "run.h5"
    assert all(row["completed"] for row in ns["run"].stages())
    hist = ck.read_history(path, "load")
    np.testing.assert_array_equal(ns["eps_y"], hist["eps_y"])
    np.testing.assert_array_equal(ns["q"], hist["deviatoric"])
    stored = ck.read_snapshots(path, "load")
    assert ns["snap"].step_count == stored[-1]["step_count"]
    np.testing.assert_array_equal(ns["xy"], stored[-1]["positions"])
    assert ns["xy"].shape == (len(ns["r"]), 2) and np.all(ns["r"] > 0)
    assert ns["s"]["load_rows"] == len(hist["eps_y"])
    end_step = ck.load_checkpoint(path, stage="load")[3]["step_count"]
    assert ns["sim"].step_count == end_step + 10
    with pytest.raises(IndexError, match="load snapshots"):
        ns["run"].snapshot(len(stored))


def test_open_refuses_a_directory_without_a_run(tmp_path):
    with pytest.raises(CheckpointError, match="no run.h5"):
        api.open(tmp_path)
