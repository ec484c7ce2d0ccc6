"""`biax bench`: time the engine and print one JSON object."""

from __future__ import annotations

import math
from typing import Annotated, Optional

import typer

from .app import fail
from .config_cmd import load_with_sets


def register(app: typer.Typer) -> None:
    @app.command()
    def bench(
        particles: Annotated[int, typer.Option(help="disks in the synthetic dense assembly")] = 20_000,
        packing: Annotated[Optional[str], typer.Option(help="CSV with columns x, y, r (m) instead of the synthetic scene")] = None,
        steps: Annotated[int, typer.Option(help="steps per timed repeat")] = 3000,
        repeats: Annotated[int, typer.Option(help="timed repeats (the median is reported)")] = 5,
        kn: Annotated[float, typer.Option(help="particle normal stiffness, N/m")] = 1e6,
        ks: Annotated[float, typer.Option(help="particle shear stiffness, N/m")] = 1e6,
        mu: Annotated[float, typer.Option(help="friction coefficient")] = 0.5,
        density: Annotated[float, typer.Option(help="kg/m^3")] = 2630.0,
        dt: Annotated[float, typer.Option(help="time step, s")] = 2e-6,
        damping: Annotated[float, typer.Option(help="local damping coefficient")] = 0.0,
        skin: Annotated[Optional[float], typer.Option(help="Verlet skin, m (default: the engine's, 0.2 x the mean radius)")] = None,
        threads: Annotated[Optional[str], typer.Option(help="numba threads (default: all cores; 1 with --study), or a comma list such as 1,2: one scene per count, the counts alternating run by run, with each count's time over the first's")] = None,
        write_packing: Annotated[Optional[str], typer.Option(help="also write the scene as CSV here")] = None,
        study: Annotated[bool, typer.Option("--study", help="run the speed-error study instead (writes a page, its figure and its results)")] = False,
        fast: Annotated[bool, typer.Option("--fast", help="with --study: the smoke version (fewer choices, no repeats)")] = False,
        config: Annotated[str, typer.Option(help="with --study: the specimen's config")] = "configs/quick.toml",
        output: Annotated[str, typer.Option("--output", "-o", help="with --study: the page to write (its figure .png and results .json beside it)")] = "speed-vs-error.md",
        from_results: Annotated[Optional[str], typer.Option(help="with --study: write the page from these results (.json) instead of running the study")] = None,
        workdir: Annotated[Optional[str], typer.Option(help="with --study: keep the specimens' runs here (default: a temporary directory)")] = None,
    ) -> None:
        """Nanoseconds per particle-step of the engine (median of repeats, JIT excluded) and the
        host's steal during the timed runs (steal_s); with --threads 1,2 the counts alternate run
        by run on copies of one scene; with --study, the speed-error study: wall time against
        error for each accuracy choice."""
        from .. import bench as b

        try:
            counts = None if threads is None else b.parse_threads(threads)
        except ValueError as exc:
            fail(str(exc))
        if study:
            if skin is not None:
                fail("--skin: not with --study (the study varies the skin itself)")
            if isinstance(counts, list):
                fail(f"--threads = {threads!r}: one count with --study")
            _study(fast, config, output, workdir, 1 if counts is None else counts, from_results)
            return
        if fast:
            fail("--fast: only with --study")
        for key, value in (("--steps", steps), ("--repeats", repeats)):
            if value < 1:  # 0 steps divided the time by zero; 0 repeats gave a median of nothing
                fail(f"{key} = {value}: must be an integer >= 1")
        if skin is not None and not (math.isfinite(skin) and skin >= 0.0):
            fail(f"--skin = {skin}: must be a finite length >= 0 (m)")

        if write_packing:
            pos, r = b.read_packing(packing) if packing else b.synthetic_packing(particles)
            b.write_packing(write_packing, pos, r)
        try:
            out = b.main_json(particles=particles, packing=packing, steps=steps, repeats=repeats, kn=kn, ks=ks,
                              mu=mu, density=density, dt=dt, damping=damping, threads=counts,
                              skin=skin)
        except (ValueError, OSError) as exc:
            fail(str(exc))
        typer.echo(out)


def _study(fast: bool, config: str, doc: str, workdir: str | None, threads: int, from_results: str | None) -> None:
    """``biax bench --study``: run :func:`biaxcli.study.run_study` (or load its results), write the
    page, print the tables."""
    from .. import study as st

    import numba

    if not 1 <= threads <= numba.config.NUMBA_NUM_THREADS:
        fail(f"--threads = {threads}: must be in [1, {numba.config.NUMBA_NUM_THREADS}] (NUMBA_NUM_THREADS)")
    if from_results is None:
        load_with_sets(config, None)  # exit 2 with the problems of a bad config, before anything runs
    else:
        try:
            stored = st.load_result(from_results)
        except (OSError, ValueError) as exc:
            fail(f"--from-results {from_results}: {exc}")
    try:
        res = stored if from_results else st.run_study(
            config, st.FAST if fast else st.FULL, workdir=workdir, threads=threads,
            log=lambda line: typer.echo(line, err=True))
        page = st.write_doc(res, doc)
    except OSError as exc:
        fail(str(exc), 1)
    typer.echo("\n".join(st.console_lines(res)))
    typer.echo(f"wrote {page}, {page.with_suffix('.png')} and {page.with_suffix('.json')}", err=True)
