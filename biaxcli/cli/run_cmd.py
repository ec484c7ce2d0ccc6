"""`biax run`, `biax resume`, `biax branch`, `biax status`: thin wrappers over biaxcli.pipeline."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, List, Optional

import typer

from ..errors import CheckpointError, RunError
from .app import bad_input, fail

Quiet = Annotated[bool, typer.Option("--quiet", "-q", help="no progress bar (batch use)")]
MaxCycles = Annotated[Optional[int], typer.Option(help="stop after about this many cycles, with a checkpoint")]
Sets = Annotated[Optional[List[str]], typer.Option("--set", help="override a config key: key=value (TOML value)")]


def require_run(run_dir: Path) -> None:
    """Exit 2 unless ``run_dir`` holds a run file."""
    from .. import pipeline

    if not pipeline.run_file(run_dir).exists():
        fail(f"{run_dir}: no {pipeline.RUN_FILE} here; is this a biax run directory?")


class _Progress:
    """A rich progress bar per stage, showing the stage's own convergence measure."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.bar = None
        self.tasks = {}

    def __enter__(self):
        if not self.quiet:
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

            self.bar = Progress(TextColumn("{task.description:<10}"), BarColumn(), TextColumn("{task.fields[info]}"),
                                TimeElapsedColumn())
            self.bar.__enter__()
        return self

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.__exit__(*exc)

    def __call__(self, stage, report, sim):
        if self.bar is None:
            return
        if stage not in self.tasks:
            self.tasks[stage] = self.bar.add_task(stage, total=1.0, info="")
        info = f"step {sim.step_count:,}  {report.label} {report.measure:.3g}"
        self.bar.update(self.tasks[stage], completed=report.fraction, info=info)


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
    def run(config: Annotated[Path, typer.Argument(help="TOML spec")],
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
    def resume(run_dir: Annotated[Path, typer.Argument(help="run directory")], quiet: Quiet = False,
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
    def branch(run_dir: Annotated[Path, typer.Argument(help="run directory to branch from")],
               from_stage: Annotated[str, typer.Option("--from", help="stage whose end checkpoint the branch starts at")],
               output: Annotated[Path, typer.Option("-o", "--output", help="new run directory")],
               set_: Sets = None, quiet: Quiet = False, max_cycles: MaxCycles = None) -> None:
        """Start a new run from a stage's checkpoint with changed parameters for the later stages."""
        from .. import pipeline

        with pipeline.catching_signals():
            with bad_input(RunError, CheckpointError):
                pipeline.branch(run_dir, from_stage, set_ or [], output)
            _execute(output, quiet, max_cycles)

    @app.command()
    def status(run_dir: Annotated[Path, typer.Argument(help="run directory")],
               as_json: Annotated[bool, typer.Option("--json", help="print JSON")] = False) -> None:
        """Each stage of a run: completed or not, steps and wall time."""
        from .. import pipeline

        with bad_input(CheckpointError):
            rows = pipeline.status(run_dir)
        if as_json:
            typer.echo(json.dumps(rows))
        else:
            _print_status(rows)
