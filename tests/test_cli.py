"""The CLI's conventions (issue 22, item 7): -h and --version; help that shows no type label on a
flag and no list[...] type, with paragraphs that the terminal wraps, not the source; progress as
bars with percent and ETA on a terminal, one line per stage when redirected; a sweep's task count."""

from __future__ import annotations

import io
import re
import tomllib
from pathlib import Path
from types import SimpleNamespace

import pytest
import typer
from typer.testing import CliRunner

import biaxcli
from biaxcli.cli import run_cmd, sweep_cmd
from biaxcli.cli.main import app

ROOT = Path(__file__).resolve().parents[1]
runner = CliRunner()
WIDE = {"COLUMNS": "250", "TERM": "dumb"}


def commands() -> list[list[str]]:
    """Every command path of the app: [], ["run"], ..., ["config", "show"]."""
    out = []

    def walk(cmd, path):
        out.append(path)
        for name, sub in getattr(cmd, "commands", {}).items():
            walk(sub, [*path, name])

    walk(typer.main.get_command(app), [])
    return out


@pytest.mark.parametrize("path", commands(), ids=lambda p: " ".join(p) or "biax")
def test_help(path):
    long = runner.invoke(app, [*path, "--help"], env=WIDE)
    short = runner.invoke(app, [*path, "-h"], env=WIDE)
    assert long.exit_code == short.exit_code == 0
    assert short.output == long.output
    assert "Usage:" in long.output
    assert "<bool>" not in long.output, long.output
    assert "list[" not in long.output, long.output


def test_help_rows():
    """A flag's row has its names and help and nothing between; a repeatable option its metavar."""
    out = runner.invoke(app, ["run", "--help"], env=WIDE).output
    row = next(line for line in out.splitlines() if "--quiet" in line)
    assert re.search(r"--quiet\s+-q\s+no progress display", row), row
    row = next(line for line in out.splitlines() if "--set" in line)
    assert "KEY=VALUE" in row, row


def test_command_list_keeps_each_help_on_one_line():
    """The command list shows each command's first paragraph whole on its line at a wide terminal
    (the source's line breaks inside a docstring are not kept)."""
    out = runner.invoke(app, ["--help"], env=WIDE).output
    group = typer.main.get_command(app)
    for name, cmd in group.commands.items():
        first = cmd.help.split("\n\n")[0]
        assert "\n" not in first, (name, cmd.help)
        row = next(line for line in out.splitlines() if re.match(rf"[│\s]*{re.escape(name)}\s", line))
        assert first[:60] in row, (name, row)


def test_version():
    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0
    assert res.output.strip() == f"biax {biaxcli.__version__}"
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["version"] == biaxcli.__version__


def test_redirected_progress_is_one_line_per_stage(tmp_path):
    """Not a terminal: one line per stage on stderr, no bar frames; a run paused inside a stage
    ends with a line for it."""
    res = runner.invoke(app, ["run", str(ROOT / "configs/quick.toml"), "-o", str(tmp_path / "q")])
    assert res.exit_code == 0, res.output
    lines = res.stderr.splitlines()
    stages = ["generate", "seat", "membrane-init", "homogenize", "load"]
    assert [line.split(":")[0] for line in lines] == stages, res.stderr
    pattern = r"(\S+): done, steps ([\d,]+) to ([\d,]+) \(([\d,]+)\) in [\d.]+ s; .+ \S+$"
    previous_end = 0
    for line in lines:
        m = re.fullmatch(pattern, line)
        assert m, line
        first, last, count = (int(g.replace(",", "")) for g in m.groups()[1:])
        assert first == previous_end and last - first == count
        previous_end = last
    assert "0:00:00" not in res.stderr and "━" not in res.stderr
    assert "vertical strain -0.01" in lines[-1]

    res = runner.invoke(app, ["run", str(ROOT / "configs/quick.toml"), "-o", str(tmp_path / "p"),
                              "--max-cycles", "2000"])
    assert res.exit_code == 0, res.output
    assert re.fullmatch(r"generate: stopped \(\d+ % of the stage\), steps 0 to [\d,]+ .*", res.stderr.strip())


def test_terminal_progress_shows_percent_and_eta():
    from rich.console import Console

    out = io.StringIO()
    console = Console(file=out, force_terminal=True, width=160)
    sim = SimpleNamespace(step_count=0)
    with run_cmd._Progress(False, console=console) as progress:
        assert progress.bar is not None
        for k, frac in enumerate((0.25, 0.5)):
            sim.step_count = 1000 * (k + 1)
            progress("load", SimpleNamespace(cycles=1000, done=False, label="vertical strain",
                                              measure=-0.005 * (k + 1), fraction=frac), sim)
    text = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", out.getvalue())  # the terminal's colour and cursor codes out
    assert "50%" in text and "vertical strain -0.01" in text
    assert re.search(r"ETA \S*\d:\d\d:\d\d \d\d:\d\d:\d\d", text)  # the remaining time, the elapsed


def test_sweep_lines_count_the_tasks(capsys):
    lines = sweep_cmd._TaskLines(3, quiet=False)
    for name in ("shared/generate-1", "a", "b"):
        lines(name, {"status": "done", "action": "ran", "wall_s": 1.0, "error": None})
    out = capsys.readouterr().out.splitlines()
    assert re.match(r"\[1/3 33 %, ETA \d+ s\] shared/generate-1: ran", out[0])
    assert out[2].startswith("[3/3 100 %] b: ran")


def test_branch_refusal_says_what_works(tmp_path):
    """Issue 22, item 6: a change generate reads cannot be branched from generate, the first stage;
    the message says to start a new run (and why generate reads the key), not "an earlier stage"."""
    base = tmp_path / "base"
    res = runner.invoke(app, ["run", str(ROOT / "configs/quick.toml"), "-o", str(base), "--quiet",
                              "--set", 'stages=["generate", "seat"]'])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["branch", str(base), "--from", "generate", "--set", "servo.confining_stress=2e5",
                              "-o", str(tmp_path / "b")])
    assert res.exit_code == 2
    text = " ".join(res.stderr.split())
    assert "generate.seating_stress is unset" in text
    assert "no stage runs before generate, so start a new run" in text and "earlier stage" not in text
    res = runner.invoke(app, ["branch", str(base), "--from", "seat", "--set", "servo.sustain_cycles=50",
                              "-o", str(tmp_path / "c")])
    assert res.exit_code == 2
    assert "branch from a stage before seat (--from generate)" in " ".join(res.stderr.split())


def test_bench_skin():
    """`biax bench --skin` sets the Verlet skin (m) and reports it; without it the engine's default
    (0.2 mean radii) holds; a negative or non-finite skin is refused naming the value."""
    import json

    from biaxcli.bench import synthetic_packing

    runner = CliRunner()
    base = ["bench", "--particles", "200", "--steps", "5", "--repeats", "1", "--threads", "1"]
    r = runner.invoke(app, [*base, "--skin", "1e-4"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["skin"] == 1e-4
    r = runner.invoke(app, base)
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["skin"] == 0.2 * float(synthetic_packing(200)[1].mean())
    for bad in ("-1e-4", "nan", "inf"):
        r = runner.invoke(app, [*base, "--skin", bad])
        assert r.exit_code == 2 and f"--skin = {float(bad)}" in r.output, r.output
    r = runner.invoke(app, ["bench", "--study", "--skin", "1e-4"])
    assert r.exit_code == 2 and "not with --study" in r.output
    for key in ("--steps", "--repeats"):  # refused before a scene is built
        for bad in ("0", "-3"):
            r = runner.invoke(app, ["bench", key, bad])
            assert r.exit_code == 2 and f"{key} = {bad}: must be an integer >= 1" in r.output, r.output


def test_bench_steal_and_thread_list(monkeypatch):
    """`biax bench` reports the host's steal over the timed runs (null without /proc/stat); with
    `--threads 1,2` it builds one scene per count and alternates the counts run by run (each
    repeat runs every count once, the order reversed on odd repeats), reporting per count the
    median and each repeat's time over the first count's in that repeat.  The thread setting is
    recorded, not applied (the test's one thread), so both scenes run the same work."""
    import json

    import numba

    from biaxcli import cpustat

    runner = CliRunner()
    base = ["bench", "--particles", "200", "--steps", "5", "--repeats", "3"]
    clock = iter(range(1000))  # steal: 0.5 s more at every reading
    monkeypatch.setattr(cpustat, "read", lambda *a: cpustat.CpuTimes(0.0, 0.5 * next(clock), 2))
    r = runner.invoke(app, [*base, "--threads", "1"])
    assert r.exit_code == 0, r.output
    one = json.loads(r.output)
    assert one["threads"] == 1 and len(one["ns_per_particle_step_all"]) == 3
    assert one["steal_s"] == pytest.approx(3 * 0.5)  # a reading before and after each run
    calls = []
    monkeypatch.setattr(numba, "set_num_threads", calls.append)
    monkeypatch.setattr(numba.config, "NUMBA_NUM_THREADS", 2)
    r = runner.invoke(app, [*base, "--threads", "1,2"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)
    assert calls == [1, 2, 1, 2, 2, 1, 1, 2]  # warm-up of each scene, then 1 2 | 2 1 | 1 2
    assert out["threads"] == [1, 2] and out["order"] == [[1, 2], [2, 1], [1, 2]]
    assert "ns_per_particle_step" not in out  # per count only
    by = out["by_threads"]
    assert by["1"]["ratio_to_first_all"] == [1.0] * 3 and by["1"]["ratio_to_first"] == 1.0
    ns1, ns2 = by["1"]["ns_per_particle_step_all"], by["2"]["ns_per_particle_step_all"]
    assert by["2"]["ratio_to_first_all"] == pytest.approx([b / a for a, b in zip(ns1, ns2)])
    assert by["2"]["ratio_to_first"] == pytest.approx(sorted(b / a for a, b in zip(ns1, ns2))[1])
    assert by["2"]["ns_per_particle_step"] == pytest.approx(sorted(ns2)[1])
    assert by["1"]["steal_s_all"] == by["2"]["steal_s_all"] == [0.5] * 3
    assert out["steal_s_repeats"] == [1.0] * 3 and out["steal_s"] == pytest.approx(3.0)
    monkeypatch.setattr(cpustat, "read", lambda *a: None)
    r = runner.invoke(app, [*base, "--threads", "2,1"])
    out = json.loads(r.output)
    assert out["steal_s"] is None and out["by_threads"]["2"]["steal_s_all"] == [None] * 3
    assert out["by_threads"]["2"]["ratio_to_first"] == 1.0  # the first count listed is the reference
    for bad in ("0", "1,1", "1,", "a", "1,3"):
        r = runner.invoke(app, [*base, "--threads", bad])
        assert r.exit_code == 2 and "--threads" in r.output, r.output
    r = runner.invoke(app, ["bench", "--study", "--threads", "1,2"])
    assert r.exit_code == 2 and "one count with --study" in r.output


def test_bench_alternation_keeps_the_scenes_alike():
    """The alternating runs advance each count's scene by the same steps: the copies end equal
    (here on one thread; tests/test_engine.py shows the thread count does not change results)."""
    import numpy as np

    from biaxcli import bench

    pos, r = bench.synthetic_packing(150)
    sims = {k: bench.scene(pos, r, kn=1e6, ks=1e6, mu=0.5) for k in (1, 2)}
    times, steal, orders = bench.alternating_runs(sims, 7, 2, set_threads=lambda k: None)
    assert orders == [[1, 2], [2, 1]] and all(len(t) == 2 for t in times.values())
    assert sims[1].step_count == sims[2].step_count == 20 + 2 * 7
    np.testing.assert_array_equal(sims[1].particles.positions, sims[2].particles.positions)
