"""Every command that README.md and docs/*.md show works.

The commands are taken from the fenced shell blocks (```bash, ```sh, ```console or unlabelled)
of README.md and docs/*.md, one per line, comments dropped; an optional part written ``[--json]``
is taken as given.  Each ``biax ...`` line is

* parsed: its options and arguments go through typer's parser for that command, so an option
  that does not exist, a missing required one or a value of the wrong type fails here; and
* run in full, in document order in one scratch directory (README's runs are what docs/report.md
  then reports on; a line shown twice runs once), unless :func:`how` says why not.  Runs use configs/quick.toml where the page
  shows configs/table2.toml: the same pipeline and the same keys with 120 disks instead of 563.

A line that is not ``biax``: the install and the test command are CI's own (``.ci/run``; checked
here to be there), and a ``scripts/`` line must name an executable script that ``bash -n`` accepts.
"""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from biaxcli.cli.main import app

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SHELL_BLOCKS = {"bash", "sh", "console", "shell", ""}


def shell_lines(page: Path) -> list[str]:
    """The command lines of the page's fenced shell blocks (comments and blank lines dropped;
    ``a && b`` gives two commands)."""
    out = []
    for m in re.finditer(r"^```(\w*)\n(.*?)^```", page.read_text(), re.S | re.M):
        if m.group(1) not in SHELL_BLOCKS:
            continue
        for line in m.group(2).splitlines():
            part: list[str] = []
            for word in [*shlex.split(line, comments=True), "&&"]:
                if word != "&&":
                    part.append(word)
                elif part:
                    out.append(shlex.join(part))
                    part = []
    return out


def biax_args(line: str) -> list[str]:
    """The arguments after ``biax``, with an optional ``[--flag]`` taken as given."""
    words = shlex.split(line)[1:]
    return [w[1:-1] if re.fullmatch(r"\[-[^\]]+\]", w) else w for w in words]


#: (page, line) for every command line of every page, in document order
COMMANDS = [(p.relative_to(ROOT).as_posix(), line) for p in PAGES for line in shell_lines(p)]
BIAX = [(page, line) for page, line in COMMANDS if line.startswith("biax ")]


def how(args: list[str]) -> str | None:
    """None: run in full; otherwise why the line is parsed only."""
    if args[0] == "bench":
        return ("times the engine on 20,000 disks, or runs the speed-error study for minutes; "
                "tests/test_study.py runs the study's machinery, tests/test_engine.py the engine")
    if args[0] == "sweep" and "--dry-run" not in args:
        return ("runs a study of many runs (--scheduler: on a Dask cluster); tests/test_sweep.py runs small "
                "sweeps, and the page's --dry-run of the same spec runs in full here")
    if args[0] == "report" and "--ensemble" in args:
        return "needs a finished sweep; tests/test_ensemble.py writes ensembles of small runs"
    return None


def parse(args: list[str]) -> dict:
    """The parameters typer's parser gives the command line ``biax ARGS`` (click's errors raised)."""
    cmd = typer.main.get_command(app)
    ctx = cmd.make_context("biax", list(args))
    while hasattr(cmd, "resolve_command"):
        name, cmd, rest = cmd.resolve_command(ctx, [*ctx._protected_args, *ctx.args])
        ctx = cmd.make_context(name, rest, parent=ctx)
    return ctx.params


def test_the_pages_show_commands():
    pages = {page for page, _ in BIAX}
    assert {"README.md", "docs/report.md", "docs/sweep.md", "docs/config.md"} <= pages
    assert len(BIAX) >= 20


@pytest.mark.parametrize("page, line", BIAX, ids=[f"{p}: {line}" for p, line in BIAX])
def test_command_parses(page, line):
    parse(biax_args(line))


def test_the_parser_refuses_a_wrong_line():
    """The parse above would catch a page's typo: an unknown option or a missing required one fails."""
    with pytest.raises(Exception, match="No such option"):
        parse(["run", "configs/quick.toml", "-o", "runs/x", "--no-such-option"])
    with pytest.raises(Exception, match="Missing parameter: output"):
        parse(["branch", "runs/t2", "--from", "seat"])


@pytest.mark.parametrize("page, line", [c for c in COMMANDS if not c[1].startswith("biax ")],
                         ids=[f"{p}: {line}" for p, line in COMMANDS if not line.startswith("biax ")])
def test_other_lines(page, line):
    words = shlex.split(line)
    if words[:2] == ["python3", "-m"]:  # the install and the test suite: what .ci/run runs
        ci = (ROOT / ".ci" / "run").read_text()
        assert " ".join(words[2:4]) in ci, f"{line}: not what .ci/run does"
        return
    while words and "=" in words[0] and not words[0].startswith("scripts/"):  # VAR=value before the command
        words = words[1:]
    if words[:1] == ["python3"] and len(words) > 1 and words[1].endswith(".py"):  # a Python script
        script = ROOT / words[1]
        assert words[1].startswith("scripts/") and script.is_file(), f"{page}: {line}: not a biax script"
        subprocess.run([sys.executable, str(script), "--help"], check=True, capture_output=True, timeout=120,
                       cwd=ROOT)
        return
    script = ROOT / words[0]
    assert words[0].startswith("scripts/") and script.is_file(), f"{page}: {line}: not a biax command or script"
    assert script.stat().st_mode & 0o111, f"{script} is not executable"
    subprocess.run(["bash", "-n", str(script)], check=True)


def test_run_in_full(tmp_path, monkeypatch):
    """The pages' commands in document order, in a scratch directory holding the shipped configs."""
    shutil.copytree(ROOT / "configs", tmp_path / "configs")
    monkeypatch.chdir(tmp_path)
    runner = CliRunner()
    ran: set[tuple[str, ...]] = set()
    for page, line in BIAX:
        args = biax_args(line)
        if how(args) is not None or tuple(args) in ran:  # a line shown twice runs once
            continue
        ran.add(tuple(args))
        args = [a.replace("configs/table2.toml", "configs/quick.toml") for a in args]
        res = runner.invoke(app, args)
        assert res.exit_code == 0, f"{page}: {line}: exit {res.exit_code}\n{res.output}"
    assert len(ran) >= 15
    assert (tmp_path / "runs" / "t2-200k" / "report" / "summary.json").is_file()
