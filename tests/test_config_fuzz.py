"""Property-based tests over configs (issue 7, "Bad input"): every generated config either runs
(a few hundred cycles of the small ones) or is refused with a message that names the offending
key; never a traceback.

Configs are configs/quick.toml with one mutation: a key set to a value of the wrong type, NaN,
an infinity, zero, a negative, a huge or tiny multiple of its value; a key or a whole table
removed; an unknown key added; a table replaced by a scalar.  A second family edits the TOML
text itself (a value token replaced, a line or a table header deleted).  Examples are few
(``max_examples``) so that the file runs in seconds.
"""

from __future__ import annotations

import math
import re
import tempfile
import tomllib
from pathlib import Path

import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from biaxcli import config as C
from biaxcli.bench import read_packing
from biaxcli.cli.main import app

ROOT = Path(__file__).resolve().parents[1]
QUICK = ROOT / "configs" / "quick.toml"
BASE = tomllib.loads(QUICK.read_text())
runner = CliRunner()

#: every key of every table, from the model (so defaults-only keys are mutated too)
KEYS = [(section, key) for section in C.SECTIONS
        for key in C.Config.model_fields[section].annotation.model_fields] + [(None, "name"), (None, "stages")]
FUZZ = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow],
                derandomize=True)


def _value_of(section, key):
    table = BASE if section is None else BASE.get(section, {})
    if key in table:
        return table[key]
    field = (C.Config if section is None else C.Config.model_fields[section].annotation).model_fields[key]
    return field.default


def values_for(section, key):
    base = _value_of(section, key)
    wrong = st.one_of(st.text(max_size=4), st.booleans(), st.lists(st.integers(-3, 3), max_size=3),
                      st.dictionaries(st.sampled_from(["a", "b"]), st.integers(0, 2), max_size=2))
    special = st.sampled_from([math.nan, math.inf, 0.0, -1.0, 1e300, 1e-300, -math.inf, -0.0, 0, -1, 1, 2**62])
    out = [special, special, wrong]
    if isinstance(base, (int, float)) and not isinstance(base, bool) and base:
        scaled = st.sampled_from([0.5, 2.0, 1e-3, 10.0, 0.1, 1e3, 0.9, 1.1, 1e-9, 1e9, -1.0]).map(
            lambda f: type(base)(base * f) if isinstance(base, float) else int(base * f) or 1)
        out = [scaled] * 4 + out  # most draws: plausible numbers, where cross-field checks matter
    return st.one_of(*out)


@st.composite
def mutated(draw):
    data = tomllib.loads(QUICK.read_text())
    kind = draw(st.sampled_from(["set", "set", "set", "set", "delete", "drop-table", "unknown", "scalar-table"]))
    if kind in ("drop-table", "scalar-table"):
        section = draw(st.sampled_from([s for s in C.SECTIONS if s in data]))
        if kind == "drop-table":
            del data[section]
        else:
            data[section] = draw(st.sampled_from([1, "x", 2.5, True]))
        return data, section
    section, key = draw(st.sampled_from(KEYS))
    table = data if section is None else data.setdefault(section, {})
    path = key if section is None else f"{section}.{key}"
    if kind == "delete":
        table.pop(key, None)
    elif kind == "unknown":
        path = (f"{section}." if section else "") + key + "_x"
        table[key + "_x"] = 1.0
    else:
        table[key] = draw(values_for(section, key))
    return data, path


def _names(problem: str, path: str) -> bool:
    """Does the message name ``path`` (a key, or a table for a missing/replaced one)?"""
    return path in problem or f"[{path}]" in problem


def _valid_small(cfg) -> bool:
    return C.fishtank_particle_count(cfg) <= 400


def _run_briefly(cfg_text: str, workdir: Path):
    spec = workdir / "spec.toml"
    spec.write_text(cfg_text)
    return runner.invoke(app, ["run", str(spec), "-o", str(workdir / "run"), "--quiet", "--max-cycles", "200"])


def _assert_clean(result, path: str) -> None:
    """Exit 0; or refused (2) with the key named; or a run failure (1) that names the key or is
    a blow-up stop (stage, step, particle); one line per problem; no traceback."""
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in result.output
    if result.exit_code != 0:
        assert result.exit_code in (1, 2), result.output
        lines = [line for line in result.output.splitlines() if line.strip()]
        assert lines and all(line.startswith("error: ") for line in lines), result.output
        blown = result.exit_code == 1 and len(lines) == 1 and re.match(r"error: [a-z-]+: blow-up at step \d+: ", lines[0])
        assert blown or any(_names(line, path) for line in lines), (path, result.output)


@FUZZ
@given(mutated())
def test_mutated_configs_run_or_name_the_key(case):
    data, path = case
    try:
        cfg = C.config_from_dict(data)
    except C.ConfigError as exc:
        assert exc.problems and all("\n" not in p for p in exc.problems)
        assert any(_names(p, path) for p in exc.problems), (path, exc.problems)
        return
    if not _valid_small(cfg):
        # too large to run here: the memory check or a run would refuse or take long; it must
        # still answer `biax validate`
        with tempfile.TemporaryDirectory() as tmp:
            spec = Path(tmp) / "spec.toml"
            spec.write_text(tomli_w.dumps(data))
            result = runner.invoke(app, ["validate", str(spec)])
            assert result.exit_code == 0 and "Traceback" not in result.output, result.output
        return
    with tempfile.TemporaryDirectory() as tmp:
        result = _run_briefly(tomli_w.dumps(data), Path(tmp))
        _assert_clean(result, path)


TOKENS = ["nan", "inf", "-inf", "+inf", "1e999", '"x"', "true", "[]", "{}", "0", "-1", "1_0", "0x10", "1979-05-27",
          "[1, 2]", "-0.0", "1e-320"]


@st.composite
def edited_text(draw):
    lines = QUICK.read_text().splitlines()
    editable = [i for i, line in enumerate(lines) if "=" in line and not line.lstrip().startswith("#")]
    headers = [i for i, line in enumerate(lines) if line.startswith("[")]
    kind = draw(st.sampled_from(["token", "token", "delete-line", "delete-header"]))
    section = None
    if kind == "delete-header":
        i = draw(st.sampled_from(headers))
        path = lines[i].strip("[] ")
        del lines[i]
        return "\n".join(lines) + "\n", path, kind
    i = draw(st.sampled_from(editable))
    for j in range(i, -1, -1):
        if lines[j].startswith("["):
            section = lines[j].strip("[] ")
            break
    key = lines[i].split("=", 1)[0].strip()
    path = f"{section}.{key}" if section else key
    if kind == "delete-line":
        del lines[i]
    else:
        lines[i] = f"{key} = {draw(st.sampled_from(TOKENS))}"
    return "\n".join(lines) + "\n", path, kind


@FUZZ
@given(edited_text())
def test_edited_toml_text_is_validated_with_the_key_named(case):
    text, path, kind = case
    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "spec.toml"
        spec.write_text(text)
        result = runner.invoke(app, ["validate", str(spec)])
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert result.exit_code in (0, 2) and "Traceback" not in result.output
    if result.exit_code == 2:
        lines = [line for line in result.output.splitlines() if line.strip()]
        assert all(line.startswith("error: ") for line in lines)
        if kind == "delete-header":
            # its keys land in the table above: they are named as unknown there
            assert any("unknown key" in line or _names(line, path) for line in lines), result.output
        else:
            assert any(_names(line, path) or "TOML syntax error" in line for line in lines), (path, result.output)


# -- packing files ---------------------------------------------------------------------------------------------
ROW_ITEMS = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32).map(repr),
                      st.sampled_from(["", "x", "1,2", "  ", "nan", "-1", "0", "1e-3"]))


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.lists(st.lists(ROW_ITEMS, min_size=0, max_size=5), min_size=0, max_size=6))
def test_packing_files_read_or_name_the_row(rows):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "packing.csv"
        path.write_text("x,y,r\n" + "\n".join(",".join(r) for r in rows) + "\n")
        try:
            pos, r = read_packing(path)
        except ValueError as exc:
            text = str(exc)
            assert "\n" not in text and str(path) in text
            assert re.search(r":\d+: |row|no particles|overlap|malformed", text), text
            return
    assert (r > 0).all() and pos.shape == (r.shape[0], 2)


def test_packing_cli_errors_are_one_line(tmp_path):
    bad = tmp_path / "dup.csv"
    bad.write_text("x,y,r\n0,0,1e-3\n0,0,1e-3\n")
    result = runner.invoke(app, ["bench", "--packing", str(bad), "--steps", "1", "--repeats", "1"])
    assert result.exit_code == 2 and "overlap by 2 of the smaller radius" in result.output
    assert "Traceback" not in result.output
