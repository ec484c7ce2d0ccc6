"""The run file explains itself: every dataset carries the ``units`` and ``description`` of
biaxcli/h5schema.py, the doc's tables are that table, and files of schema 2 (without the attrs)
still open, resume and report."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from biaxcli import checkpoint as ck
from biaxcli import config as C
from biaxcli import h5schema, pipeline
from biaxcli.engine import Simulation
from biaxcli.report.summary import summarize
from biaxcli.stages import generate, homogenize, load, membrane_init, paths, seat

ROOT = Path(__file__).resolve().parents[1]
QUICK = ROOT / "configs" / "quick.toml"
DOC = ROOT / "docs" / "checkpoint-schema.md"
#: configs/quick.toml, loaded to -0.2 % instead of -1 %
SHORT = ("loading.strain_limit=-0.002",)
#: the units the schema may use: SI symbols and products of them, "1" dimensionless, "" text
#: SI, and "deg" for the fabric's directions (stored in degrees, as the report gives them)
UNITS = {"", "1", "m", "s", "kg", "rad", "deg", "N", "Pa", "J", "N m", "N/m", "m/s", "rad/s", "m/s^2", "kg m^2"}


def short_cfg():
    return C.config_with_overrides(C.load_config(QUICK), list(SHORT))


#: the cut run stops after this many cycles, inside load (generate to homogenize take 14,680, a
#: trajectory-dependent count: 14,100 before generate.spatial_order became the default)
CUT_CYCLES = 15000


@pytest.fixture(scope="module")
def cut_run(tmp_path_factory) -> Path:
    """The short run stopped inside load (with a partial checkpoint)."""
    d = tmp_path_factory.mktemp("schema") / "cut"
    pipeline.create(d, short_cfg())
    assert pipeline.execute(d, max_cycles=CUT_CYCLES) is False
    assert ck.list_checkpoints(pipeline.run_file(d))[-1]["stage"] == "load"
    return d


@pytest.fixture(scope="module")
def short_run(cut_run, tmp_path_factory) -> Path:
    """The cut run, resumed to its end (schema 3 throughout)."""
    d = tmp_path_factory.mktemp("schema") / "run"
    shutil.copytree(cut_run, d)
    assert pipeline.execute(d)
    return d


# -- the table and the doc -------------------------------------------------------------------------
def test_the_doc_tables_are_the_code_table():
    text = DOC.read_text()
    assert h5schema.render(text) == text, "docs/checkpoint-schema.md is stale: run python3 scripts/schema_doc.py"
    markers = set(re.findall(r"<!-- h5schema:([\w-]+) -->", text))
    assert markers == set(h5schema.tables()), "every table of h5schema appears in the doc once"


def test_render_replaces_a_stale_table():
    stale = "a\n<!-- h5schema:snapshot -->\n| old | table |\n<!-- /h5schema -->\nb"
    new = h5schema.render(stale)
    assert "| old | table |" not in new and "| `positions` | m |" in new
    assert new.startswith("a\n") and new.endswith("\nb")


def test_units_are_si_strings():
    entries = [*h5schema.CHECKPOINT.values(), *h5schema.STAGE_STATE.values(), *h5schema.SNAPSHOT.values(),
               *(e for series in h5schema.HISTORY.values() for e in series.values())]
    for e in entries:
        assert all(u in UNITS for u in e.units.split(", ")), e
        assert e.description, e
    assert h5schema.CHECKPOINT["walls/names"].units == ""  # text only
    assert h5schema.HISTORY["load"]["deviatoric"].units == "Pa"
    assert h5schema.HISTORY["load"]["eps_y"].units == "1"


def test_every_stage_series_and_state_field_is_in_the_schema():
    assert set(h5schema.HISTORY) == {"generate", "seat", "membrane-init", "homogenize", "load"}
    for stage, series in (("generate", generate.SERIES), ("seat", seat.SERIES),
                          ("membrane-init", membrane_init.VELOCITY_SERIES), ("homogenize", homogenize.SERIES),
                          ("load", load.SERIES + paths.SERIES)):
        assert list(h5schema.HISTORY[stage]) == list(series), stage
    stored = {"energy"} | {f"{g}/{n}" for g, (names, _) in Simulation.state_layout().items() for n in names}
    assert stored == set(h5schema.CHECKPOINT)


def test_lookup_by_path():
    assert h5schema.attrs_for("/checkpoints/0003_seat_end/particles/radius")["units"] == "m"
    assert h5schema.attrs_for("/checkpoints/0004_load_end/stage_state/membrane-init.left_force")["units"] == "N"
    assert h5schema.attrs_for("/checkpoints/0004_load_end/stage_state/membrane_right_height")["units"] == "m"
    assert h5schema.attrs_for("/snapshots/load/000000012345/pair_fn")["units"] == "N"
    load_eps = h5schema.attrs_for("/history/load/eps_y")
    assert load_eps["units"] == "1" and "negative in compression" in load_eps["description"]
    assert h5schema.attrs_for("/history/load/nonsense") == {}
    assert h5schema.attrs_for("/history/seat/time") == {}  # seat records no time


# -- a real run ------------------------------------------------------------------------------------
def test_every_dataset_of_a_run_carries_the_schemas_units(short_run):
    path = pipeline.run_file(short_run)
    assert ck.undescribed(path) == []
    seen = set()
    with h5py.File(path, "r") as f:
        assert int(f.attrs["schema_version"]) == ck.SCHEMA_VERSION == 3

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                seen.add(name.split("/")[0])
                want = h5schema.entry(obj.name)
                assert want is not None, name
                assert obj.attrs["units"] == want.units, name
                assert obj.attrs["description"].startswith(want.description), name

        f.visititems(visit)
        assert f["history/load/sigma_y_platen"].attrs["units"] == "Pa"
    assert seen == {"checkpoints", "history", "snapshots"}
    ck.verify_run(path)  # the attrs are inside the checksums


def test_undescribed_names_what_is_missing_or_wrong(short_run, tmp_path):
    path = tmp_path / "run.h5"
    shutil.copyfile(pipeline.run_file(short_run), path)
    with h5py.File(path, "r+") as f:
        del f["history/load/eps_y"].attrs["units"]
        f["history/load/height"].attrs["units"] = "mm"
    problems = ck.undescribed(path)
    assert len(problems) == 2
    assert "history/load/eps_y: no units attr" in problems[0]
    assert "history/load/height: units 'mm', the schema's 'm'" in problems[1]


# -- files of schema 2 -----------------------------------------------------------------------------
def to_schema_2(path: Path) -> None:
    """What biax wrote before schema 3: the same data without ``units`` / ``description``, the
    checksums over what is left."""
    with h5py.File(path, "r+") as f:
        f.attrs["schema_version"] = np.int64(2)
        datasets = []
        f.visititems(lambda _, o: datasets.append(o) if isinstance(o, h5py.Dataset) else None)
        for ds in datasets:
            for key in ("units", "description"):
                if key in ds.attrs:
                    del ds.attrs[key]
        for name in f["checkpoints"]:
            g = f["checkpoints"][name]
            g.attrs["sha256"] = ck.checkpoint_digest(g)
        for obj in ck._sealable(f):
            ck._seal(obj)


def test_a_schema_2_file_opens_reports_and_is_described_when_written(short_run, tmp_path):
    d = tmp_path / "old"
    shutil.copytree(short_run, d)
    path = pipeline.run_file(d)
    to_schema_2(path)
    assert len(ck.undescribed(path)) > 100
    ck.verify_run(path)
    sim, _, _, info = ck.load_checkpoint(path, stage="load")
    assert info["stage"] == "load" and sim.particles.n > 0
    assert ck.read_snapshots(path, "load")
    old, new = summarize(d), summarize(short_run)
    assert old["deviatoric_max"] == new["deviatoric_max"] and old["deviatoric_max"] is not None
    with h5py.File(path, "r") as f:
        assert int(f.attrs["schema_version"]) == 2  # reading changes nothing
    branched = tmp_path / "branch.h5"  # a branch copies old checkpoints and history: described as copied
    ck.create_run(branched, ck.read_config_toml(path))
    ck.copy_checkpoints(path, branched, ["seat", "homogenize"])
    assert ck.undescribed(branched) == []
    ck.verify_run(branched)
    ck.mark_stage(path, "extra", False, 0, 0.0)  # any write upgrades the file
    assert ck.undescribed(path) == []
    ck.verify_run(path)
    with h5py.File(path, "r") as f:
        assert int(f.attrs["schema_version"]) == 3


def test_a_corrupted_schema_2_checkpoint_is_not_signed_anew(short_run, tmp_path):
    path = tmp_path / "run.h5"
    shutil.copyfile(pipeline.run_file(short_run), path)
    to_schema_2(path)
    with h5py.File(path, "r+") as f:
        name = sorted(f["checkpoints"])[0]
        f["checkpoints"][name]["particles/radius"][0] *= 1.5
    ck.mark_stage(path, "extra", False, 0, 0.0)
    with pytest.raises(ck.CheckpointError, match="checksum mismatch"):
        ck.verify_run(path)
    assert all(p.startswith(f"checkpoints/{name}/") for p in ck.undescribed(path))


def test_a_cut_schema_2_run_resumes_bit_identically(cut_run, short_run, tmp_path):
    """The cut run as biax of schema 2 would have left it resumes to what the schema-3 file
    resumes to (resume identity itself: tests/test_pipeline.py)."""
    d = tmp_path / "old"
    shutil.copytree(cut_run, d)
    path = pipeline.run_file(d)
    to_schema_2(path)
    assert pipeline.execute(d)
    assert ck.undescribed(path) == []
    ck.verify_run(path)
    done, ref = ck.read_history(path), ck.read_history(pipeline.run_file(short_run))
    assert done.keys() == ref.keys()
    for stage in ref:
        for key in ref[stage]:
            assert done[stage][key].tobytes() == ref[stage][key].tobytes(), (stage, key)
    a, _, _, _ = ck.load_checkpoint(path, stage="load")
    b, _, _, _ = ck.load_checkpoint(pipeline.run_file(short_run), stage="load")
    assert a.particles.positions.tobytes() == b.particles.positions.tobytes()
