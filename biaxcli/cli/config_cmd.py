"""`biax validate` and `biax config show`: check and print a run configuration."""

from __future__ import annotations

from typing import Annotated, List, Optional

import typer

SetOption = Annotated[Optional[List[str]], typer.Option(
    "--set", metavar="KEY=VALUE",
    help="override one key, e.g. --set loading.platen_velocity=0.1 (TOML value syntax; repeatable)")]


def _load(path: str, overrides: Optional[List[str]]):
    """The validated configuration, or exit 2 after printing each problem as `error: ...`."""
    from ..config import ConfigError, config_with_overrides, load_config

    try:
        cfg = load_config(path)
        if overrides:
            cfg = config_with_overrides(cfg, overrides)
    except ConfigError as exc:
        for problem in exc.problems:
            typer.echo(f"error: {problem}", err=True)
        raise typer.Exit(2)
    return cfg


def register(app: typer.Typer) -> None:
    @app.command()
    def validate(
        config: Annotated[str, typer.Argument(metavar="CONFIG.toml", help="run configuration")],
        set_: SetOption = None,
    ) -> None:
        """Check a configuration; print "ok" and the estimated particle count, or every problem."""
        from ..config import estimated_particle_count, fishtank_particle_count

        cfg = _load(config, set_)
        typer.echo(f"ok: {config}")
        typer.echo(f"estimated particles: {estimated_particle_count(cfg):.0f} "
                   f"(H w (1 - n) / (pi E[r^2]), radii uniform in [r_min, r_max]; "
                   f"PFC fishtank's mean-radius count: {fishtank_particle_count(cfg)})")

    config_app = typer.Typer(no_args_is_help=True, help="Inspect run configurations.")

    @config_app.command("show")
    def show(
        config: Annotated[str, typer.Argument(metavar="CONFIG.toml", help="run configuration")],
        set_: SetOption = None,
    ) -> None:
        """Print the resolved configuration (defaults and --set overrides applied) as TOML."""
        from ..config import config_to_toml

        typer.echo(config_to_toml(_load(config, set_)), nl=False)

    app.add_typer(config_app, name="config")
