"""`biax bench`: time the engine and print one JSON object."""

from __future__ import annotations

from typing import Annotated, Optional

import typer

from .config_cmd import _load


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
        threads: Annotated[Optional[int], typer.Option(help="numba threads (default: all cores; 1 with --study)")] = None,
        write_packing: Annotated[Optional[str], typer.Option(help="also write the scene as CSV here")] = None,
        study: Annotated[bool, typer.Option("--study", help="run the speed-error study instead (docs/speed-vs-error.md)")] = False,
        fast: Annotated[bool, typer.Option("--fast", help="with --study: the ~1 minute smoke version")] = False,
        config: Annotated[str, typer.Option(help="with --study: the specimen's config")] = "configs/quick.toml",
        doc: Annotated[str, typer.Option(help="with --study: the page to write (its figure beside it, .png)")] = "docs/speed-vs-error.md",
        workdir: Annotated[Optional[str], typer.Option(help="with --study: keep the specimens' runs here (default: a temporary directory)")] = None,
    ) -> None:
        """Nanoseconds per particle-step of the engine (median of repeats, JIT excluded); with
        --study, the speed-error study: wall time against error for each accuracy choice."""
        if study:
            _study(fast, config, doc, workdir, 1 if threads is None else threads)
            return
        if fast:
            typer.echo("error: --fast: only with --study", err=True)
            raise typer.Exit(2)
        from .. import bench as b

        if write_packing:
            pos, r = b.read_packing(packing) if packing else b.synthetic_packing(particles)
            b.write_packing(write_packing, pos, r)
        try:
            out = b.main_json(particles=particles, packing=packing, steps=steps, repeats=repeats, kn=kn, ks=ks,
                              mu=mu, density=density, dt=dt, damping=damping, threads=threads)
        except (ValueError, OSError) as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2)
        typer.echo(out)


def _study(fast: bool, config: str, doc: str, workdir: str | None, threads: int) -> None:
    """``biax bench --study``: run :func:`biaxcli.study.run_study`, write the page, print the tables."""
    from .. import study as st
    from ..pipeline import RunError
    from ..stages.base import StageError

    import numba

    if not 1 <= threads <= numba.config.NUMBA_NUM_THREADS:
        typer.echo(f"error: --threads = {threads}: must be in [1, {numba.config.NUMBA_NUM_THREADS}] "
                   f"(NUMBA_NUM_THREADS)", err=True)
        raise typer.Exit(2)
    _load(config, None)  # exit 2 with the problems of a bad config, before anything runs
    try:
        res = st.run_study(config, st.FAST if fast else st.FULL, workdir=workdir, threads=threads,
                           log=lambda line: typer.echo(line, err=True))
        page = st.write_doc(res, doc)
    except (RunError, StageError, OSError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(1)
    typer.echo("\n".join(st.verdicts(res) + [""] + st.load_table(res) + [""] + st.engine_table(res) + [""]
                         + st.size_table(res)))
    typer.echo(f"wrote {page} and {page.with_suffix('.png')}", err=True)
