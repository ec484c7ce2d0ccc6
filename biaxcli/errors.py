"""biax's exceptions, one hierarchy under :class:`BiaxError`.

Each error carries the exit status the command line gives it (``exit_code``): 2 for bad input (a
config, a sweep spec, a command-line request that cannot be used), 1 for a run that failed (a
stage that cannot go on, a blow-up, an unreadable run file, a locked directory), 128 + the
signal's number for a run stopped by a signal after its checkpoint.  The CLI maps them to exit
statuses in one place (:mod:`biaxcli.cli.app`); the library only raises them.

The classes are defined here, below every other module, and re-exported where they were defined
before (``config.ConfigError``, ``checkpoint.CheckpointError``, ``pipeline.RunError``...).
"""

from __future__ import annotations

from typing import Iterable

__all__ = ["BiaxError", "UsageError", "ConfigError", "SweepError", "CheckpointError", "LockError",
           "StageError", "RunError", "RunFailure", "Interrupted"]


class BiaxError(Exception):
    """Base of biax's own errors; the message is one line.  ``exit_code``: the CLI's exit status
    (2 bad input, 1 run failure), the class's unless given."""

    exit_code: int = 1

    def __init__(self, *args, exit_code: int | None = None):
        super().__init__(*args)
        if exit_code is not None:
            self.exit_code = exit_code

    def lines(self) -> list[str]:
        """The message as the one-line problems the CLI prints (here: the message itself)."""
        return [str(self)]


class UsageError(BiaxError):
    """A command-line request that cannot be served (an option out of range, a directory that
    holds no run); exit status 2 unless given."""

    exit_code = 2


class ConfigError(BiaxError):
    """A configuration that cannot be used.  ``problems`` holds one plain message per problem,
    e.g. ``particles.porosity = 1.5: must be in (0, 1)``; ``source`` is the file, if any."""

    exit_code = 2

    def __init__(self, problems: Iterable[str], source: str | None = None):
        self.problems: list[str] = list(problems)
        self.source = source
        head = f"{source}: " if source else ""
        super().__init__("; ".join(p if p.startswith(head) else head + p for p in self.problems))

    def lines(self) -> list[str]:
        return list(self.problems)


class SweepError(BiaxError):
    """A sweep spec that cannot be used; ``problems`` holds one message per problem, each
    prefixed with the spec's file (``source``) when given."""

    exit_code = 2

    def __init__(self, problems: Iterable[str], source: str | None = None):
        head = f"{source}: " if source else ""
        self.problems = [p if p.startswith(head) else head + p for p in problems]
        super().__init__("; ".join(self.problems))

    def lines(self) -> list[str]:
        return list(self.problems)


class CheckpointError(BiaxError):
    """A run file that cannot be read or written as asked; the message is one line."""


class LockError(BiaxError, RuntimeError):
    """The run directory is locked by another live process (or cannot be locked)."""


class StageError(BiaxError, RuntimeError):
    """A stage cannot go on (no equilibrium within the cycle cap, an unreachable target...)."""


class RunError(BiaxError, RuntimeError):
    """A run cannot start or continue (bad directory, unknown stage, refused branch...)."""


class RunFailure(RunError):
    """A stage blew up (:mod:`biaxcli.guard`) or failed with an internal error; the message names
    the stage, the step, what went wrong, the last good checkpoint and the diagnostic one."""


class Interrupted(RunError):
    """The run stopped on a signal after checkpointing the current step; ``signum`` is the
    signal, ``checkpoint`` the checkpoint written (None at a stage boundary).  Exit status
    128 + ``signum`` (130 for SIGINT, 143 for SIGTERM, 129 for SIGHUP)."""

    def __init__(self, message: str, signum: int, checkpoint: str | None = None):
        super().__init__(message, exit_code=128 + int(signum))
        self.signum, self.checkpoint = signum, checkpoint
