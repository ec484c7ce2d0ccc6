"""The one place where errors become exit statuses.

Every command registered on an :class:`App` runs inside :func:`exits`: a :class:`~biaxcli.errors.BiaxError`
escaping it prints its one-line problems to stderr (``error: <problem>``; an interrupted run's
message as it stands) and exits with the error's ``exit_code``: 2 bad input, 1 run failure,
128 + the signal for a run stopped by a signal.  An OSError (a file that cannot be written: a
read-only file system, a full disk, a refused link) prints its file and cause and exits 1.  Commands stop early with :func:`fail`; what a
command sets up from its arguments (a run directory to create, a branch, a run to read) runs
inside :func:`bad_input`, whose errors of the kinds it names exit 2 (a RunError there is a
request refused, not a run that failed).
"""

from __future__ import annotations

import contextlib
import functools
from typing import Iterator, NoReturn

import typer

from ..errors import BiaxError, Interrupted, UsageError


def exits(command):
    """``command`` with biax's errors turned into their message on stderr and their exit status."""

    @functools.wraps(command)
    def run(*args, **kwargs):
        try:
            return command(*args, **kwargs)
        except BiaxError as exc:
            head = "" if isinstance(exc, Interrupted) else "error: "
            for line in exc.lines():
                typer.echo(head + line, err=True)
            raise typer.Exit(exc.exit_code) from None
        except OSError as exc:  # a file biax could not write or read (read-only file system, a link...)
            where = f"{exc.filename}: " if exc.filename else ""
            typer.echo(f"error: {where}{exc.strerror or exc}", err=True)
            raise typer.Exit(1) from None

    return run


class App(typer.Typer):
    """A typer app whose commands run inside :func:`exits`."""

    def command(self, *args, **kwargs):
        register = super().command(*args, **kwargs)
        return lambda f: register(exits(f))


def fail(message: str, code: int = 2) -> NoReturn:
    """Stop the command: ``error: <message>`` on stderr, exit status ``code`` (2: bad input)."""
    raise UsageError(message, exit_code=code)


@contextlib.contextmanager
def bad_input(*kinds: type[BiaxError]) -> Iterator[None]:
    """Errors of ``kinds`` raised inside are the user's input refused (a run directory that cannot
    be created, a branch refused, a run file that cannot be read): exit status 2, not their kind's."""
    try:
        yield
    except kinds as exc:
        exc.exit_code = 2
        raise
