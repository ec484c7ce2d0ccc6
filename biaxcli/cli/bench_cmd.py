"""`biax bench`: time the engine and print one JSON object."""

from __future__ import annotations

from typing import Annotated, Optional

import typer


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
        threads: Annotated[Optional[int], typer.Option(help="numba threads (default: all cores)")] = None,
        write_packing: Annotated[Optional[str], typer.Option(help="also write the scene as CSV here")] = None,
    ) -> None:
        """Nanoseconds per particle-step of the engine (median of repeats, JIT excluded)."""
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
