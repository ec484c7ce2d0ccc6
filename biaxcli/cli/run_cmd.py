"""`biax run`, `biax resume`, `biax branch`, `biax status`: thin wrappers over biaxcli.pipeline."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated, List, Optional

import typer

from ..errors import CheckpointError, RunError
from .app import bad_input, fail
from .config_cmd import SetOption as Sets

Quiet = Annotated[bool, typer.Option("--quiet", "-q", help="no progress display (batch use)")]
MaxCycles = Annotated[Optional[int], typer.Option(metavar="N", help="stop after about N cycles, with a checkpoint")]
RunDir = Annotated[Path, typer.Argument(metavar="RUN_DIR", help="run directory")]


def require_run(run_dir: Path) -> None:
    """Exit 2 unless ``run_dir`` holds a run file."""
    from .. import pipeline

    if not pipeline.run_file(run_dir).exists():
        fail(f"{run_dir}: no {pipeline.RUN_FILE} here; is this a biax run directory?")


class _Progress:
    """Progress of the stages, as the pipeline's ``progress(stage, report, sim)`` callback.

    On a terminal: a rich bar per stage with the stage's ``fraction`` as percent and its ETA
    (the load's strain towards its limit, seat's time within the servo tolerance, generate's
    unbalanced ratio towards its target on a log scale), the step and the stage's own measure.
    Redirected (a log file, a batch job): one plain line per stage when it ends (or when the run
    stops inside it), with its steps, wall time and final measure, instead of bars that a file
    shows as 0:00:00 frames.  Both go to stderr, which leaves stdout to the command's result."""

    def __init__(self, quiet: bool, console=None):
        self.quiet = quiet
        self.bar = None
        self.tasks = {}
        self.console = console  # a rich Console (default: stderr's)
        self.since = time.perf_counter()  # when the stage in progress started
        self.open = None  # redirected: the stage in progress (name, steps, last figures)

    def __enter__(self):
        if self.quiet:
            return self
        from rich.console import Console  # rich only once a run starts (biax --help stays light)

        self.console = self.console or Console(stderr=True)
        if self.console.is_terminal:
            from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn, TimeRemainingColumn

            self.bar = Progress(TextColumn("{task.description:<13}"), BarColumn(), TaskProgressColumn(),
                                TextColumn("ETA"), TimeRemainingColumn(), TextColumn("{task.fields[elapsed]}"),
                                TextColumn("{task.fields[info]}"), console=self.console)
            self.bar.__enter__()
        self.since = time.perf_counter()
        return self

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.__exit__(*exc)
        elif self.open is not None:
            self._line("stopped")

    def __call__(self, stage, report, sim):
        if self.quiet:
            return
        if self.bar is not None:
            if stage not in self.tasks:
                self.tasks[stage] = self.bar.add_task(stage, total=1.0, info="", elapsed="")
            # the stage's own wall time, from the end of the stage before (rich's clock starts at the first report)
            elapsed = time.strftime("%H:%M:%S", time.gmtime(time.perf_counter() - self.since))
            self.bar.update(self.tasks[stage], completed=report.fraction, elapsed=elapsed,
                            info=f"step {sim.step_count:,}  {report.label} {report.measure:.3g}")
            if report.done:
                self.since = time.perf_counter()
            return
        if self.open is None or self.open["stage"] != stage:
            self.open = {"stage": stage, "first": sim.step_count - report.cycles}
        self.open.update(last=sim.step_count, figures=f"{report.label} {report.measure:.3g}",
                         fraction=report.fraction)
        if report.done:
            self._line("done")

    def _line(self, what: str) -> None:
        o, now = self.open, time.perf_counter()
        share = "" if what == "done" else f" ({100 * o['fraction']:.0f} % of the stage)"
        self.console.print(f"{o['stage']}: {what}{share}, steps {o['first']:,} to {o['last']:,} "
                           f"({o['last'] - o['first']:,}) in {now - self.since:.1f} s; {o['figures']}",
                           highlight=False, soft_wrap=True)
        self.open, self.since = None, now


def _execute(run_dir: Path, quiet: bool, max_cycles: Optional[int]) -> None:
    """Run the stages; exit 0 (finished or paused), 1 (the run failed: blow-up, stage failure,
    unreadable or unwritable run file, locked directory), 2 (bad input), 128 + the signal's
    number when stopped by SIGINT / SIGTERM / SIGHUP after a checkpoint (130, 143, 129): the
    codes of :mod:`biaxcli.errors`, applied by :func:`biaxcli.cli.app.exits`."""
    from .. import pipeline

    with pipeline.catching_signals() as signals:
        try:
            with _Progress(quiet) as progress:
                finished = pipeline.execute(run_dir, progress=progress, max_cycles=max_cycles)
        except KeyboardInterrupt:
            fail(f"interrupted again: stopped at once, without a checkpoint of the current step; the checkpoints "
                 f"in {pipeline.run_file(run_dir)} are intact (`biax resume {run_dir}` continues from the last)", 130)
        rows = pipeline.status(run_dir)
        if not quiet:
            _print_status(rows)
        typer.echo(f"{'finished' if finished else 'paused'}: {run_dir}")
        if signals.received is not None:  # after the last checkpoint (the run is complete or paused)
            raise pipeline.stopped(signals, run_dir, "after the last stage" if finished else "at a pause")


def _print_status(rows):
    from rich.console import Console
    from rich.table import Table

    t = Table("stage", "completed", "steps", "wall time (s)")
    for r in rows:
        t.add_row(r["stage"], "yes" if r["completed"] else "no", f"{r['steps']:,}", f"{r['wall_time']:.1f}")
    Console().print(t)


def register(app: typer.Typer) -> None:
    @app.command()
    def run(config: Annotated[Path, typer.Argument(metavar="CONFIG.toml", help="run configuration")],
            output: Annotated[Path, typer.Option("-o", "--output", help="run directory to create")],
            set_: Sets = None, quiet: Quiet = False, max_cycles: MaxCycles = None,
            overwrite: Annotated[bool, typer.Option(help="replace a run already in the directory")] = False) -> None:
        """Run the stages of CONFIG into a new run directory."""
        from .. import pipeline
        from .config_cmd import load_with_sets

        with pipeline.catching_signals() as signals:  # a signal during start-up stops the run with its line
            cfg = load_with_sets(config, set_)
            with bad_input(RunError):
                pipeline.create(output, cfg, overwrite=overwrite)
            _execute(output, quiet, max_cycles)

    @app.command()
    def resume(run_dir: RunDir, quiet: Quiet = False,
               max_cycles: MaxCycles = None) -> None:
        """Continue a run from its last checkpoint (mid-stage included), with the config stored in
        its run.h5 (a config.toml edited by hand is not used: one line says so)."""
        from .. import pipeline

        with pipeline.catching_signals():
            require_run(run_dir)
            note = pipeline.config_note(run_dir)
            if note:
                typer.echo(note, err=True)
            _execute(run_dir, quiet, max_cycles)

    @app.command()
    def branch(run_dir: Annotated[Path, typer.Argument(metavar="RUN_DIR", help="run directory to branch from")],
               from_stage: Annotated[str, typer.Option("--from", metavar="STAGE",
                                                       help="stage whose end checkpoint the branch starts at")],
               output: Annotated[Path, typer.Option("-o", "--output", help="new run directory")],
               set_: Sets = None, quiet: Quiet = False, max_cycles: MaxCycles = None) -> None:
        """Start a new run from a stage's checkpoint with changed parameters for the later stages."""
        from .. import pipeline

        with pipeline.catching_signals():
            with bad_input(RunError, CheckpointError):
                pipeline.branch(run_dir, from_stage, set_ or [], output)
            _execute(output, quiet, max_cycles)

    @app.command()
    def status(run_dir: RunDir,
               as_json: Annotated[bool, typer.Option("--json", help="print JSON")] = False) -> None:
        """Each stage of a run: completed or not, steps and wall time."""
        from .. import pipeline

        with bad_input(CheckpointError):
            rows = pipeline.status(run_dir)
        if as_json:
            typer.echo(json.dumps(rows))
        else:
            _print_status(rows)
