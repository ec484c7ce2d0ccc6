"""Shared test set-up.

Every test runs with one numba thread unless it sets another count itself: results do not
depend on the thread count (tests/test_engine.py checks that), and on a shared 2-core machine
one thread per process avoids the busy-waiting of oversubscribed worker threads (a quick run
took 40 s with 2 threads and 1 s with one under load).

Session-scoped runs, made once and shared by every module that asks for them (a quick run costs
a few seconds of CPU; before they were shared, five modules each made their own):

* ``quick_run``: configs/quick.toml run to the end (all five stages) by ``biax run --quiet``.
* ``quick_paused``: the same run stopped by ``--max-cycles 300`` (a partial checkpoint inside
  generate), so that a resume has work to do and files to write.

They are read-only: a test that writes (resume, report, export into it, a corrupted byte) works
on a copy (``shutil.copytree``).  Each fixture fingerprints its directory when made and checks it
again at the end of the session, so a test that wrote into a shared run fails loudly there
instead of changing what later tests read.  ``biax run`` through the CLI and
``pipeline.create`` + ``pipeline.execute`` give the same checkpoints and histories bit for bit
(only log.txt's times differ), so both kinds of test use these.

The suite runs in two pytest-xdist workers (pyproject.toml: ``-n 2 --dist loadfile``): a session
fixture is made once per worker, a module fixture once (a file stays on one worker).  Every test
writes only under its own ``tmp_path`` (unique per worker), so the workers share nothing but the
numba cache, which numba writes safely from several processes.
"""

from __future__ import annotations

import hashlib
import importlib.util
from pathlib import Path

import numba
import pytest

ROOT = Path(__file__).resolve().parents[1]
QUICK = ROOT / "configs" / "quick.toml"


def pytest_addoption(parser, pluginmanager):
    """Where pytest-xdist is not installed (an environment set up before it joined the test
    extra), pyproject's ``-n 2 --dist loadfile`` are accepted and ignored: the suite runs in this
    one process instead of failing on unknown options."""
    if pluginmanager.hasplugin("xdist"):
        return
    group = parser.getgroup("xdist absent")
    # ``_addoption``: a lower-case short option, as xdist itself registers -n; dests of their own, so
    # that no other plugin takes them for xdist's
    group._addoption("-n", "--numprocesses", dest="ignored_numprocesses", default=None,
                     help="ignored: pytest-xdist is not installed")
    group.addoption("--dist", dest="ignored_dist", default=None, help="ignored: pytest-xdist is not installed")


def pytest_report_header(config):
    if not config.pluginmanager.hasplugin("xdist"):
        return "pytest-xdist not installed: one process (pip install -e '.[test]' for two workers)"
    return None


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(before)


@pytest.fixture(scope="session")
def script():
    """``script(name)``: scripts/NAME.py loaded as a module (the scripts are not a package)."""
    def load(name: str):
        spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module
    return load


def fingerprint(run_dir: Path) -> dict[str, str]:
    """sha256 of every file under ``run_dir`` (and the target of every link), by relative path."""
    out = {}
    for p in sorted(run_dir.rglob("*")):
        rel = p.relative_to(run_dir).as_posix()
        if p.is_symlink():
            out[rel] = "link -> " + str(p.readlink())
        elif p.is_file():
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
        else:
            out[rel] = "dir"
    return out


def _shared_run(tmp_path_factory, name: str, *args: str):
    """``biax run configs/quick.toml -o DIR --quiet ARGS`` in-process; yields DIR and checks at
    teardown that no test changed it."""
    from typer.testing import CliRunner

    from biaxcli.cli.main import app

    d = tmp_path_factory.mktemp("shared") / name
    res = CliRunner().invoke(app, ["run", str(QUICK), "-o", str(d), "--quiet", *args])
    assert res.exit_code == 0, res.output
    before = fingerprint(d)
    yield d
    assert fingerprint(d) == before, f"a test wrote into the shared run {d}: copy it first"


@pytest.fixture(scope="session")
def quick_run(tmp_path_factory) -> Path:
    """configs/quick.toml to the end of load (read-only: copy it before writing)."""
    yield from _shared_run(tmp_path_factory, "quick-done")


@pytest.fixture(scope="session")
def quick_paused(tmp_path_factory) -> Path:
    """configs/quick.toml stopped after 300 cycles, inside generate (read-only: copy it before
    resuming)."""
    yield from _shared_run(tmp_path_factory, "quick-paused", "--max-cycles", "300")
