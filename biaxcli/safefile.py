"""Writing files without following symbolic links (issue "Reliability", file safety).

Every file biax writes goes through :func:`create` (a new file, never through a link and never
onto an existing file: ``O_CREAT | O_EXCL | O_NOFOLLOW``) or :func:`replacing` (the new contents
go to a fresh temporary file beside the target, which is then renamed onto it within the same
directory, so a link planted at the target is replaced as a link, its target untouched).
:func:`append` opens a log for appending and refuses a link.  Sits below every layer (it imports
only the standard library).
"""

from __future__ import annotations

import contextlib
import errno
import os
from pathlib import Path
from typing import IO, Iterator

_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_CLOEXEC = getattr(os, "O_CLOEXEC", 0)


def is_link(path) -> bool:
    """``path`` itself is a symbolic link (whatever it points at)."""
    return os.path.islink(path)


def refuse_link(path, what: str = "file") -> None:
    """OSError(ELOOP) naming ``path`` when it is a symbolic link: biax writes no file through a link."""
    if is_link(path):
        raise OSError(errno.ELOOP, f"{what} is a symbolic link; biax does not write through links "
                                   f"(remove it or write elsewhere)", str(path))


def create_fd(path, flags: int = os.O_WRONLY, mode: int = 0o644) -> int:
    """A descriptor of a new file at ``path``: fails with FileExistsError if anything (a link
    included) is there already."""
    return os.open(path, flags | os.O_CREAT | os.O_EXCL | _NOFOLLOW | _CLOEXEC, mode)


def create(path, mode: str = "w", newline: str | None = None) -> IO:
    """A new file at ``path`` opened with ``mode`` ("w" or "wb"); see :func:`create_fd`."""
    fd = create_fd(path)
    try:
        return os.fdopen(fd, mode, newline=newline) if "b" not in mode else os.fdopen(fd, mode)
    except BaseException:
        os.close(fd)
        raise


def _tmp_name(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


@contextlib.contextmanager
def replacing(path, mode: str = "w", newline: str | None = None, fsync: bool = False) -> Iterator[IO]:
    """``with replacing(path) as fh:`` writes ``fh`` to a new temporary file beside ``path`` and
    renames it onto ``path`` on success (a link at ``path`` is replaced, not followed); on an
    error the temporary file is removed and ``path`` is unchanged.  A directory at ``path`` is
    refused (IsADirectoryError)."""
    path = Path(path)
    if path.is_dir() and not is_link(path):
        raise IsADirectoryError(errno.EISDIR, "is a directory", str(path))
    tmp = _tmp_name(path)
    with contextlib.suppress(FileNotFoundError):
        os.unlink(tmp)  # a stale one of a process with our pid (unlink never follows a link)
    fh = create(tmp, mode, newline)
    try:
        with fh:
            yield fh
            fh.flush()
            if fsync:
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_text(path, text: str) -> Path:
    """Write ``text`` to ``path`` through :func:`replacing`."""
    with replacing(path) as fh:
        fh.write(text)
    return Path(path)


def write_bytes(path, data) -> Path:
    with replacing(path, "wb") as fh:
        fh.write(data)
    return Path(path)


def append(path) -> IO:
    """``path`` opened for appending text (created if missing); a link is refused (ELOOP)."""
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | _NOFOLLOW | _CLOEXEC, 0o644)
    return os.fdopen(fd, "a")
