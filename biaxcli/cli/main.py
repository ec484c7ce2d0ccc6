"""`biax` entry point: registers the commands of the other modules in this package."""

from __future__ import annotations

from .app import App

app = App(add_completion=False, no_args_is_help=True,
                  help="biax: DEM biaxial compression test with flexible membranes.")

from . import bench_cmd, run_cmd  # noqa: E402
from . import config_cmd  # noqa: E402
from . import sweep_cmd  # noqa: E402
from . import report_cmd  # noqa: E402

run_cmd.register(app)
bench_cmd.register(app)
config_cmd.register(app)
sweep_cmd.register(app)
report_cmd.register(app)

if __name__ == "__main__":  # pragma: no cover
    app()
