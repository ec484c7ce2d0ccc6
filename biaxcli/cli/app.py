"""The one place where errors become exit statuses.

Every command registered on an :class:`App` runs inside :func:`exits`: a :class:`~biaxcli.errors.BiaxError`
escaping it prints its one-line problems to stderr (``error: <problem>``; an interrupted run's
message as it stands) and exits with the error's ``exit_code``: 2 bad input, 1 run failure,
128 + the signal for a run stopped by a signal.  An OSError (a file that cannot be written: a
read-only file system, a full disk, a refused link) prints its file and cause and exits 1.  Commands stop early with :func:`fail`; what a
command sets up from its arguments (a run directory to create, a branch, a run to read) runs
inside :func:`bad_input`, whose errors of the kinds it names exit 2 (a RunError there is a
request refused, not a run that failed).

The help's presentation is also set here, once for every command: ``-h`` as well as ``--help``, no
type label on a flag (``<bool>``) and an element type, not ``<list[...]>``, on a variadic argument,
and docstrings with the source's line breaks inside a paragraph removed (typer keeps them in the
command list, which then breaks sentences mid-line; rich rewraps to the terminal).
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import re
from typing import Iterator, NoReturn

import typer
from typer.core import TyperArgument, TyperCommand, TyperGroup, TyperOption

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


#: the help option's names, for every command (click's contexts hand them down to subcommands)
HELP_OPTIONS = ["-h", "--help"]


def paragraphs(text: str | None) -> str | None:
    """``text`` (a docstring) with each paragraph on one line: the terminal's width, not the
    source's, decides where help text wraps."""
    if not text:
        return text
    return "\n\n".join(" ".join(p.split()) for p in re.split(r"\n\s*\n", inspect.cleandoc(text)))


def _element_type(param: TyperArgument, ctx) -> str:
    label = param.display_type(ctx)  # "<list[Path]>" for a variadic argument
    inner = re.fullmatch(r"<list\[(.*)\]>", label)
    return f"<{inner.group(1).lower()}>" if inner else label


def _presented(params: list) -> list:
    """The parameters as help shows them: a flag without a type label (its presence is its
    value), a repeatable option or a variadic argument with its element's type (the option says
    "repeatable"; the argument's name already ends in "...")."""
    for p in params:
        if isinstance(p, TyperOption) and p.is_flag and p.metavar is None:
            p.metavar = ""
        elif isinstance(p, TyperOption) and p.multiple and p.metavar is None:
            p.metavar = _element_type(p, None)
        elif isinstance(p, TyperArgument) and p.nargs != 1:
            p.display_type_rich = functools.partial(_element_type, p)
    return params


class Command(TyperCommand):
    """A command whose help follows :func:`_presented`."""

    def get_params(self, ctx) -> list:
        return _presented(super().get_params(ctx))


class Group(TyperGroup):
    """A command group whose help follows :func:`_presented`."""

    def get_params(self, ctx) -> list:
        return _presented(super().get_params(ctx))


class App(typer.Typer):
    """A typer app whose commands run inside :func:`exits`, with biax's help presentation."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("cls", Group)
        kwargs.setdefault("context_settings", {"help_option_names": HELP_OPTIONS})
        kwargs["help"] = paragraphs(kwargs.get("help"))
        super().__init__(*args, **kwargs)

    def command(self, *args, **kwargs):
        kwargs.setdefault("cls", Command)
        register = super().command(*args, **kwargs)

        def add(f):
            wrapped = exits(f)
            wrapped.__doc__ = paragraphs(f.__doc__)
            return register(wrapped)

        return add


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
