"""The per-stage time-step factor: ``loading.timestep_factor`` validated, set by the load stage
at its start, and kept by a resume bit for bit."""

from __future__ import annotations

import pytest

from biaxcli import checkpoint as ck
from biaxcli import config as C
from biaxcli import pipeline
from biaxcli.errors import ConfigError

from test_pipeline import QUICK, assert_identical, final_arrays, quick_cfg, run_quick

FACTOR = "loading.timestep_factor=0.5"


@pytest.mark.parametrize("value, message", [("0", r"must be in \(0, 1\]"), ("1.5", r"must be in \(0, 1\]"),
                                            ("-0.3", r"must be in \(0, 1\]"), ('"fast"', "must be a number")])
def test_load_factor_out_of_range_is_refused_with_its_range(value, message):
    with pytest.raises(ConfigError, match=rf"loading.timestep_factor = .*{message}"):
        C.config_with_overrides(C.load_config(QUICK), [f"loading.timestep_factor={value}"])


def test_load_factor_defaults_to_the_studys_choice_and_is_accepted_up_to_one():
    # the time-step study's choice (docs/speed-vs-error.md), apart from the stages' own factor
    assert C.load_config(QUICK).loading.timestep_factor == 1.0 != C.EngineConfig().timestep_factor
    assert C.config_with_overrides(C.load_config(QUICK), ["loading.timestep_factor=0.3"]).loading.timestep_factor == 0.3
    assert C.config_with_overrides(C.load_config(QUICK), ["loading.timestep_factor=1"]).loading.timestep_factor == 1.0


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    d = tmp_path_factory.mktemp("timestep") / "run"
    assert run_quick(d, FACTOR)
    return d


def test_load_runs_at_its_own_factor_and_the_stages_before_at_the_engine_one(whole):
    path = pipeline.run_file(whole)
    before, *_ = ck.load_checkpoint(path, stage="homogenize")
    after, *_ = ck.load_checkpoint(path, stage="load")
    assert before.timestep_factor == C.EngineConfig().timestep_factor
    assert after.timestep_factor == 0.5


def test_resume_inside_a_load_with_its_own_factor_is_bit_identical(whole, tmp_path):
    rows = pipeline.status(whole)
    before = sum(r["steps"] for r in rows[:-1])
    d = tmp_path / "cut"
    pipeline.create(d, quick_cfg(FACTOR))
    assert pipeline.execute(d, max_cycles=before + rows[-1]["steps"] // 2) is False
    assert [r["completed"] for r in pipeline.status(d)][-2:] == [True, False]
    assert any(c["stage"] == "load" and c["label"] != "end" for c in ck.list_checkpoints(pipeline.run_file(d)))
    assert pipeline.execute(d) is True
    for stage in pipeline.load_config(d).stages:
        assert_identical(final_arrays(whole, stage), final_arrays(d, stage))
    h_ref, h_cut = ck.read_history(pipeline.run_file(whole)), ck.read_history(pipeline.run_file(d))
    for series in h_ref["load"]:
        assert h_ref["load"][series].tobytes() == h_cut["load"][series].tobytes(), series
    assert [r["steps"] for r in pipeline.status(d)] == [r["steps"] for r in rows]


def test_timestep_study_on_the_quick_specimen_measures_a_floor_over_seeds(tmp_path):
    from biaxcli import study

    s = study.Settings(timestep_factors=(0.3, 1.0), inertial_numbers=(), local_dampings=(), skin_factors=(),
                       size_scales=(), repeats=1, timed_total=0.0, floor_runs=1, floor_seeds=(2,),
                       reference_dampings=(), label="tiny")
    ts = study.run_timestep_study(QUICK, s, tmp_path, log=lambda m: None)
    t = ts["test"]
    assert [r["timestep_factor"] for r in t["rows"]] == [0.3, 1.0] and t["rows"][0]["reference"]
    assert t["rows"][1]["steps"] < t["rows"][0]["steps"] / 2  # the load's own step, ~1/f as many
    assert [x["seed"] for x in t["seeds"]] == [2] and (tmp_path / "seed-2").is_dir()
    # both floors measured (another specimen, one trajectory perturbed); the floor is the larger of each
    assert t["floor_seeds"]["peak_deviatoric"] > 0.0 and t["floor_trajectory"]["peak_deviatoric"] > 0.0
    assert t["floor"] == {k: max(t["floor_seeds"][k], t["floor_trajectory"][k]) for k in study.TEST_ERRORS}
    assert study.recommended_factor(ts) in (0.3, 1.0)


# -- generate.timestep_factor: generation's own step, handed back to engine.timestep_factor --------
GENERATE = ("generate.timestep_factor=1", 'stages=["generate", "seat"]')


def test_generate_factor_is_unset_by_default_and_checked():
    assert C.load_config(QUICK).generate.timestep_factor is None
    with pytest.raises(ConfigError, match=r"generate.timestep_factor = .*must be in \(0, 1\]"):
        C.config_with_overrides(C.load_config(QUICK), ["generate.timestep_factor=1.5"])


def test_generate_runs_at_its_own_factor_and_a_resume_inside_it_is_bit_identical(tmp_path):
    """Generation steps at its factor (its partial checkpoints store it), seat at the engine's;
    a run cut inside generate and resumed ends with the same arrays, bit for bit."""
    whole = tmp_path / "whole"
    assert run_quick(whole, *GENERATE)
    path = pipeline.run_file(whole)
    generated, *_ = ck.load_checkpoint(path, stage="generate")
    seated, *_ = ck.load_checkpoint(path, stage="seat")
    assert generated.timestep_factor == seated.timestep_factor == C.EngineConfig().timestep_factor
    cut = tmp_path / "cut"
    assert run_quick(cut, *GENERATE, max_cycles=pipeline.status(whole)[0]["steps"] // 2) is False
    partial = [c for c in ck.list_checkpoints(pipeline.run_file(cut)) if c["stage"] == "generate"]
    assert len(partial) == 1 and partial[0]["label"] != "end"
    inside, *_ = ck.load_checkpoint(pipeline.run_file(cut), name=partial[0]["name"])
    assert inside.timestep_factor == 1.0
    assert pipeline.execute(cut) is True
    for stage in ("generate", "seat"):
        assert_identical(final_arrays(whole, stage), final_arrays(cut, stage))
