"""The configuration layer: biaxcli.config, configs/*.toml, `biax validate`, `biax config show`."""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import pydantic
import pytest
import tomli_w
from typer.testing import CliRunner

from biaxcli import config as C
from biaxcli.cli.main import app
from biaxcli.config import ConfigError, config_to_toml, config_with_overrides, load_config

ROOT = Path(__file__).resolve().parents[1]
TABLE2 = ROOT / "configs" / "table2.toml"
QUICK = ROOT / "configs" / "quick.toml"


def _variant(tmp_path: Path, section: str | None, key: str, value: str | None, base: Path = QUICK) -> Path:
    """``base`` with ``key`` of ``[section]`` (None: the top level) set to the TOML text ``value``,
    written literally (so ``nan``, ``inf``, ``"0.14"`` reach the parser as typed); None removes it."""
    data = tomllib.loads(base.read_text())
    table = data if section is None else data.setdefault(section, {})
    if value is None:
        del table[key]
    else:
        table[key] = "@@RAW@@"
    text = tomli_w.dumps(data)
    if value is not None:
        assert text.count('"@@RAW@@"') == 1
        text = text.replace('"@@RAW@@"', value)
    p = tmp_path / "variant.toml"
    p.write_text(text)
    return p


def _problems(path: Path) -> list[str]:
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert info.value.problems, "a ConfigError must carry at least one problem"
    for p in info.value.problems:
        assert "Traceback" not in p and "pydantic" not in p.lower() and "\n" not in p
    return info.value.problems


# ------------------------------------------------------------------------------------------------
# the shipped configurations


def test_table2_reproduces_the_paper():
    cfg = load_config(TABLE2)
    p, s, w, sv, ld = cfg.particles, cfg.specimen, cfg.walls, cfg.servo, cfg.loading
    assert (p.density, p.porosity, p.contact_modulus, p.stiffness_ratio, p.friction) == (2630, 0.14, 88e9, 1.0, 0.5)
    assert (p.r_min, p.r_ratio) == (7.5e-4, 1.66)
    assert (s.height, s.width, s.thickness) == (64.01e-3, 32e-3, 1.0)
    assert (w.lateral_stiffness_factor, w.vertical_stiffness_factor) == (0.01, 1.0)
    assert (sv.confining_stress, sv.vertical_stress, sv.tolerance) == (1e6, 1e6, 0.01)
    assert (ld.platen_velocity, ld.acceleration_cycles, ld.acceleration_stages, ld.strain_limit) == (5e-2, 400, 10, -1.5e-2)
    assert cfg.boundary.boundary_radius == 2.5e-4
    assert cfg.stages == C.DEFAULT_STAGES
    # Table 2's "number of assembly balls" is PFC fishtank's mean-radius count
    assert C.fishtank_particle_count(cfg) == 563
    assert 540 < C.estimated_particle_count(cfg) < 560


def test_quick_is_small():
    cfg = load_config(QUICK)
    assert 100 <= C.estimated_particle_count(cfg) <= 150
    assert cfg.loading.strain_limit == -0.01
    assert cfg.particles.contact_modulus == 1e8


@pytest.mark.parametrize("path", [TABLE2, QUICK])
def test_round_trip(path, tmp_path):
    cfg = load_config(path)
    text = config_to_toml(cfg)
    out = tmp_path / "resolved.toml"
    out.write_text(text)
    assert load_config(out) == cfg
    # defaults are written out, unset optional keys are not
    data = tomllib.loads(text)
    assert data["engine"]["local_damping"] == 0.7 and "timestep" not in data["engine"]
    assert data["generate"]["initial_size_factor"] == 0.5


def test_round_trip_with_optional_set(tmp_path):
    cfg = config_with_overrides(load_config(QUICK), ["engine.timestep=1e-7", "engine.gravity=[0, -9.81]"])
    out = tmp_path / "r.toml"
    out.write_text(config_to_toml(cfg))
    again = load_config(out)
    assert again == cfg and again.engine.timestep == 1e-7 and again.engine.gravity == (0.0, -9.81)


def test_frozen():
    cfg = load_config(QUICK)
    with pytest.raises(pydantic.ValidationError):
        cfg.particles.porosity = 0.2
    with pytest.raises(pydantic.ValidationError):
        cfg.name = "x"


def test_every_field_documented():
    def walk(cls, prefix=""):
        for name, f in cls.model_fields.items():
            ann = f.annotation
            if isinstance(ann, type) and issubclass(ann, pydantic.BaseModel):
                yield from walk(ann, f"{prefix}{name}.")
            else:
                yield prefix + name, f

    docs = (ROOT / "docs" / "config.md").read_text()
    keys = list(walk(C.Config))
    assert len(keys) >= 40
    sections = dict(re.findall(r"### `\[([\w.]+)\]`\n(.*?)(?=\n### |\Z)", docs, re.S))
    sections[""] = docs.split("### Top level", 1)[1].split("### ", 1)[0]
    for key, f in keys:
        assert f.description and "Unit:" in f.description, key
        section, _, leaf = key.rpartition(".")
        assert f"| `{leaf}` |" in sections[section], f"docs/config.md does not list {key}"


# ------------------------------------------------------------------------------------------------
# one message per problem


@pytest.mark.parametrize("section,key,value,expected", [
    ("particles", "porosity", "1.5", "particles.porosity = 1.5: must be in (0, 1)"),
    ("particles", "porosity", "0", "particles.porosity = 0: must be in (0, 1)"),
    ("particles", "porosity", "1", "particles.porosity = 1: must be in (0, 1)"),
    ("particles", "porosity", "nan", "particles.porosity = nan: must be a finite number"),
    ("particles", "contact_modulus", "inf", "particles.contact_modulus = inf: must be a finite number"),
    ("specimen", "height", "-inf", "specimen.height = -inf: must be a finite number"),
    ("particles", "r_ratio", "0.5", "particles.r_ratio = 0.5: must be >= 1"),
    ("particles", "r_min", "-1e-3", "particles.r_min = -0.001: must be > 0"),
    ("particles", "friction", "-0.1", "particles.friction = -0.1: must be >= 0"),
    ("particles", "porosity", '"0.14"', 'particles.porosity = "0.14": must be a number'),
    ("particles", "density", "true", "particles.density = true: must be a number"),
    ("loading", "acceleration_cycles", "400.0", "loading.acceleration_cycles = 400.0: must be an integer"),
    ("loading", "acceleration_stages", "0", "loading.acceleration_stages = 0: must be >= 1"),
    ("servo", "tolerance", "1.0", "servo.tolerance = 1.0: must be in (0, 1)"),
    ("servo", "confining_stress", "0", "servo.confining_stress = 0: must be > 0"),
    ("engine", "local_damping", "1.0", "engine.local_damping = 1.0: must be in [0, 1)"),
    ("engine", "timestep", "0", "engine.timestep = 0: must be > 0"),
    ("engine", "gravity", "[0, nan]", "engine.gravity[1] = nan: must be a finite number"),
    ("engine", "gravity", "[0, 1, 2]", "engine.gravity = [0, 1, 2]: must be an array of exactly 2 numbers"),
    ("boundary", "mode", '"soft"', 'boundary.mode = "soft": must be one of "rigid", "velocity" or "stress"'),
    (None, "stages", '["load", "generate"]', 'stages = ["load", "generate"]: must be in pipeline order'),
    (None, "stages", '["generate", "fly"]', 'stages[1] = "fly": must be one of'),
])
def test_bad_value_messages(tmp_path, section, key, value, expected):
    problems = _problems(_variant(tmp_path, section, key, value))
    assert len(problems) == 1, problems
    assert problems[0].startswith(expected), problems


def test_strain_limit_must_be_negative(tmp_path):
    (msg,) = _problems(_variant(tmp_path, "loading", "strain_limit", "0.01"))
    assert msg.startswith("loading.strain_limit = 0.01: must be in (-1, 0)")
    assert "negative" in msg and "compression" in msg


def test_unknown_key_is_named(tmp_path):
    (msg,) = _problems(_variant(tmp_path, "particles", "colour", '"red"'))
    assert msg.startswith('particles.colour = "red": unknown key')
    assert "porosity" in msg  # the allowed keys are listed
    (msg,) = _problems(_variant(tmp_path, "particles", "porosty", "0.2"))
    assert "particles.porosty" in msg and "did you mean 'porosity'" in msg
    (msg,) = _problems(_variant(tmp_path, None, "colour", '"red"'))
    assert msg.startswith('colour = "red": unknown key')


def test_unknown_section(tmp_path):
    p = tmp_path / "x.toml"
    p.write_text(QUICK.read_text() + "\n[membrane]\nstiffness = 1\n")
    (msg,) = _problems(p)
    assert msg.startswith("membrane = {stiffness = 1}: unknown key")


def test_missing_key_and_section(tmp_path):
    (msg,) = _problems(_variant(tmp_path, "specimen", "height", None))
    assert msg.startswith("specimen.height: required key is missing") and " m)" in msg
    p = tmp_path / "nowalls.toml"
    p.write_text(re.sub(r"\[walls\][^\[]*", "", QUICK.read_text()))
    (msg,) = _problems(p)
    assert msg == "walls: required table [walls] is missing"


def test_section_must_be_table(tmp_path):
    p = tmp_path / "x.toml"
    p.write_text('walls = 3\n' + re.sub(r"\[walls\][^\[]*", "", QUICK.read_text()))
    (msg,) = _problems(p)
    assert msg.startswith("walls = 3: must be a table")


def test_several_problems_one_message_each(tmp_path):
    text = QUICK.read_text().replace("porosity = 0.14", "porosity = 1.5").replace(
        "r_ratio = 1.66", "r_ratio = 0.5").replace("strain_limit = -0.01", "strain_limit = nan")
    p = tmp_path / "x.toml"
    p.write_text(text)
    problems = _problems(p)
    assert len(problems) == 3
    assert [m.split(" ")[0] for m in problems] == ["particles.porosity", "particles.r_ratio", "loading.strain_limit"]


def test_specimen_too_narrow_names_both_values(tmp_path):
    (msg,) = _problems(_variant(tmp_path, "specimen", "width", "4e-3"))
    assert msg.startswith("specimen.width = 0.004")
    assert "particles.r_min = 0.0004" in msg and "particles.r_ratio = 1.66" in msg
    assert "0.005312" in msg  # 8 R_max


def test_acceleration_stages_at_most_cycles(tmp_path):
    (msg,) = _problems(_variant(tmp_path, "loading", "acceleration_stages", "401"))
    assert "loading.acceleration_stages = 401" in msg and "loading.acceleration_cycles = 400" in msg


def test_missing_file(tmp_path):
    (msg,) = _problems(tmp_path / "nope.toml")
    assert "nope.toml" in msg and "no such file" in msg


def test_toml_syntax_error_names_line(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[specimen]\nheight = 64.01e-3\nwidth = = 2\n")
    (msg,) = _problems(p)
    assert "TOML syntax error" in msg and "line 3" in msg


def test_not_utf8(tmp_path):
    p = tmp_path / "bin.toml"
    p.write_bytes(b"name = \"\xff\"\n")
    (msg,) = _problems(p)
    assert "UTF-8" in msg


# ------------------------------------------------------------------------------------------------
# overrides


def test_overrides_apply():
    cfg = load_config(QUICK)
    new = config_with_overrides(cfg, ["loading.platen_velocity=0.1", "boundary.mode=rigid",
                                      'name="other"', "generate.seed=7", "engine={local_damping = 0.8}"])
    assert new.loading.platen_velocity == 0.1
    assert new.boundary.mode == "rigid"          # bare string fallback
    assert new.name == "other" and new.generate.seed == 7
    assert new.engine.local_damping == 0.8 and new.engine.timestep_factor == 0.3   # merged
    assert cfg.loading.platen_velocity == 0.05   # the original is untouched


def test_overrides_unknown_key():
    cfg = load_config(QUICK)
    with pytest.raises(ConfigError) as info:
        config_with_overrides(cfg, ["loading.platen_velocty=0.1"])
    (msg,) = info.value.problems
    assert "loading.platen_velocty" in msg and "unknown key" in msg and "loading.platen_velocity" in msg
    for bad in (["nosection.x=1"], ["specimen.height.x=1"], ["no_equals_sign"]):
        with pytest.raises(ConfigError) as info:
            config_with_overrides(cfg, bad)
        assert bad[0].split("=")[0] in info.value.problems[0]


def test_overrides_invalid_value():
    with pytest.raises(ConfigError) as info:
        config_with_overrides(load_config(QUICK), ["particles.porosity=1.5", "loading.strain_limit=inf"])
    assert info.value.problems == ["particles.porosity = 1.5: must be in (0, 1)",
                                   "loading.strain_limit = inf: must be a finite number (nan and inf are not allowed)"]


# ------------------------------------------------------------------------------------------------
# derived stiffnesses


def test_stiffness_helpers():
    cfg = load_config(TABLE2)
    assert C.ball_kn(cfg) == pytest.approx(2 * 88e9 * 1.0)
    assert C.contact_kn(cfg) == pytest.approx(88e9)            # Eq. 12, two equal disks: Kn = Ec t
    assert C.ball_ks(cfg) == pytest.approx(C.ball_kn(cfg) / 1.0)
    assert C.wall_kn(cfg, "lateral") == pytest.approx(0.01 * 2 * 88e9)
    assert C.wall_kn(cfg, "y") == pytest.approx(1.0 * 2 * 88e9)
    assert C.wall_ks(cfg, "x") == pytest.approx(0.01 * C.ball_ks(cfg))
    cfg2 = config_with_overrides(cfg, ["particles.stiffness_ratio=2.0", "specimen.thickness=0.5"])
    assert C.ball_kn(cfg2) == pytest.approx(88e9)
    assert C.ball_ks(cfg2) == pytest.approx(44e9)
    with pytest.raises(ValueError):
        C.wall_kn(cfg, "top")
    assert C.r_max(cfg) == pytest.approx(7.5e-4 * 1.66)
    a, b = 7.5e-4, 7.5e-4 * 1.66
    assert C.mean_r2(cfg) == pytest.approx((b**3 - a**3) / (3 * (b - a)))
    assert C.estimated_particle_count(cfg) == pytest.approx(64.01e-3 * 32e-3 * 0.86 / (math.pi * C.mean_r2(cfg)))


# ------------------------------------------------------------------------------------------------
# the commands


runner = CliRunner()


def test_validate_ok():
    res = runner.invoke(app, ["validate", str(TABLE2)])
    assert res.exit_code == 0, res.output
    assert res.stdout.startswith(f"ok: {TABLE2}")
    assert "estimated particles: 552" in res.stdout and "563" in res.stdout


def test_validate_bad(tmp_path):
    p = _variant(tmp_path, "particles", "porosity", "1.5")
    res = runner.invoke(app, ["validate", str(p)])
    assert res.exit_code == 2
    assert res.stderr.strip().splitlines() == ["error: particles.porosity = 1.5: must be in (0, 1)"]
    assert "Traceback" not in res.output and res.stdout == ""


def test_validate_missing_file_and_set(tmp_path):
    res = runner.invoke(app, ["validate", str(tmp_path / "none.toml")])
    assert res.exit_code == 2 and res.stderr.startswith("error: ") and "no such file" in res.stderr
    res = runner.invoke(app, ["validate", str(QUICK), "--set", "particles.r_ratio=0.5", "--set", "foo.bar=1"])
    assert res.exit_code == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 2 and all(ln.startswith("error: ") for ln in lines)


def test_config_show_parses_back(tmp_path):
    res = runner.invoke(app, ["config", "show", str(QUICK), "--set", "loading.platen_velocity=0.1"])
    assert res.exit_code == 0, res.output
    out = tmp_path / "shown.toml"
    out.write_text(res.stdout)
    shown = load_config(out)
    assert shown == config_with_overrides(load_config(QUICK), ["loading.platen_velocity=0.1"])
    assert tomllib.loads(res.stdout)["servo"]["sustain_cycles"] == 200


def test_config_show_bad_override():
    res = runner.invoke(app, ["config", "show", str(QUICK), "--set", "loading.nope=1"])
    assert res.exit_code == 2 and "loading.nope" in res.stderr and res.stdout == ""


def test_from_toml_text():
    cfg = load_config(QUICK)
    assert C.config_from_toml_text(config_to_toml(cfg)) == cfg
    with pytest.raises(ConfigError) as info:
        C.config_from_toml_text("name = \n")
    assert "TOML syntax error" in info.value.problems[0] and "line 1" in info.value.problems[0]


def test_errors_form_one_hierarchy_with_the_exit_codes_of_the_cli():
    """Every biax error is a BiaxError carrying its exit status, and stays importable where it
    was defined before (config, checkpoint, lock, stages.base, pipeline, sweep)."""
    from biaxcli import checkpoint, errors, lock, pipeline, sweep
    from biaxcli.stages import base

    assert C.ConfigError is errors.ConfigError and sweep.SweepError is errors.SweepError
    assert (checkpoint.CheckpointError, lock.LockError, base.StageError) == (
        errors.CheckpointError, errors.LockError, errors.StageError)
    assert (pipeline.RunError, pipeline.RunFailure, pipeline.Interrupted) == (
        errors.RunError, errors.RunFailure, errors.Interrupted)
    codes = {errors.ConfigError(["x"]): 2, errors.SweepError(["x"]): 2, errors.UsageError("x"): 2,
             errors.CheckpointError("x"): 1, errors.LockError("x"): 1, errors.StageError("x"): 1,
             errors.RunError("x"): 1, errors.RunFailure("x"): 1, errors.Interrupted("x", 15): 143,
             errors.Interrupted("x", 2): 130, errors.UsageError("x", exit_code=130): 130}
    for exc, code in codes.items():
        assert isinstance(exc, errors.BiaxError) and exc.exit_code == code, (type(exc), exc.exit_code)
    assert isinstance(errors.RunFailure("x"), errors.RunError) and isinstance(errors.Interrupted("x", 2), errors.RunError)
    # the kinds the library caught as RuntimeError before stay so
    assert all(issubclass(k, RuntimeError) for k in (errors.RunError, errors.StageError, errors.LockError))
    assert errors.ConfigError(["a", "b"], "f.toml").lines() == ["a", "b"]
    assert str(errors.ConfigError(["a", "b"], "f.toml")) == "f.toml: a; f.toml: b"
    assert errors.SweepError(["a"], "s.toml").problems == ["s.toml: a"]


def test_cli_turns_every_biax_error_into_its_message_and_exit_status():
    """One place (cli.app.exits, applied by App to every command) prints the problems and exits
    with the error's code; bad_input makes the named kinds exit 2."""
    import typer

    from biaxcli import errors
    from biaxcli.cli.app import App, bad_input

    demo = App()
    raised = {"config": errors.ConfigError(["a = 1: bad", "b = 2: worse"], "f.toml"),
              "run": errors.RunError("the run failed"), "stop": errors.Interrupted("stopped by SIGTERM", 15),
              "plain": ValueError("a bug")}

    @demo.command()
    def go(what: str, refused: bool = False) -> None:
        if refused:
            with bad_input(errors.RunError):
                raise raised[what]
        raise raised[what]

    @demo.command()
    def other() -> None:
        typer.echo("ok")

    res = runner.invoke(demo, ["go", "config"])
    assert res.exit_code == 2 and res.stderr.splitlines() == ["error: a = 1: bad", "error: b = 2: worse"]
    res = runner.invoke(demo, ["go", "run"])
    assert res.exit_code == 1 and res.stderr == "error: the run failed\n"
    res = runner.invoke(demo, ["go", "run", "--refused"])
    assert res.exit_code == 2 and res.stderr == "error: the run failed\n"
    res = runner.invoke(demo, ["go", "stop"])
    assert res.exit_code == 143 and res.stderr == "stopped by SIGTERM\n"
    res = runner.invoke(demo, ["go", "plain"])     # not biax's: a bug, left to show its traceback
    assert isinstance(res.exception, ValueError)


def test_sweep_spec_messages_use_the_config_wording(tmp_path):
    """The sweep spec's reader and messages are the config's: the same file messages, the same
    value and type wording."""
    from biaxcli import sweep

    (tmp_path / "d").mkdir()
    (tmp_path / "bad.toml").write_bytes(b"\xff")
    (tmp_path / "s.toml").write_text('base = 3\n[[vary]]\nkey = "a"\nvalues = [1]\nnum = 1.5\n')
    for name in ("d", "bad.toml", "nope.toml"):
        with pytest.raises(sweep.SweepError) as spec_err:
            sweep.load_spec(tmp_path / name)
        with pytest.raises(ConfigError) as cfg_err:
            load_config(tmp_path / name)
        assert spec_err.value.problems == cfg_err.value.problems
    with pytest.raises(sweep.SweepError) as info:
        sweep.load_spec(tmp_path / "s.toml")
    assert f"{tmp_path / 's.toml'}: base = 3: must be a string" in info.value.problems


def test_stored_config_without_a_key_whose_default_changed_reads_as_the_version_that_wrote_it():
    """A run file's config lacking a key of STORED_DEFAULTS was written before its default changed:
    read as stored, it takes the old behaviour (placement order; the load at the engine's factor),
    while a new config without the key takes today's default; a key the stored text has is kept."""
    cfg = C.load_config(ROOT / "configs" / "table2.toml")
    text = C.config_to_toml(cfg)
    old = "\n".join(line for line in text.splitlines()
                    if not line.startswith(("spatial_order", "timestep_factor = 1.0")))
    assert "spatial_order" not in old and cfg.loading.timestep_factor == 1.0
    new = C.config_from_toml_text(old)
    assert new.generate.spatial_order is True and new.loading.timestep_factor == 1.0
    stored = C.config_from_toml_text(old, stored=True)
    assert stored.generate.spatial_order is False and stored.loading.timestep_factor is None
    assert C.load_timestep_factor(stored) == cfg.engine.timestep_factor
    assert set(C.STORED_DEFAULTS) == {("generate", "spatial_order"), ("loading", "timestep_factor")}
    # a key the stored text has wins over its legacy value
    assert C.config_from_toml_text(text, stored=True) == cfg
