"""Run-directory lock: one ``biax run`` / ``resume`` / ``branch`` per run directory at a time.

The lock is the file ``<run_dir>/run.lock``, created with ``O_CREAT | O_EXCL`` and holding one
JSON line ``{"pid", "host", "started", "command"}``.  The holder also keeps an exclusive
``flock`` on it for as long as it runs; the kernel drops that lock when the process dies,
SIGKILL included.  So a lock file is

* **held** when its flock cannot be taken: the second process refuses, naming the holder;
* **stale** when its flock can be taken (the holder is gone): the new process takes the file
  over and says so in the run's log.  The recorded pid is checked as well where the flock
  cannot tell (a file system without flock, ``ENOLCK``): on the same host, a pid that no longer
  exists marks the lock stale; a lock from another host is then reported as held.

Taking over re-checks, after the flock is taken, that the path still names the same file (the
holder may have removed it between our open and our flock), so two processes never both hold
the lock.  Release removes the file, then drops the flock.

Re-entrant within one process (a counter per directory): ``pipeline.create`` followed by
``pipeline.execute`` in the same process does not lock itself out.
"""

from __future__ import annotations

import datetime as _dt
import errno
import fcntl
import json
import os
import socket
import sys
from pathlib import Path

from .errors import LockError  # defined in errors, importable here

LOCK_FILE = "run.lock"
#: never open the lock file through a symbolic link (it would truncate the link's target)
_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)

#: held locks of this process: resolved directory -> [fd, depth]
_HELD: dict[str, list] = {}


def lock_path(run_dir) -> Path:
    return Path(run_dir) / LOCK_FILE


def _info() -> dict:
    return {"pid": os.getpid(), "host": socket.gethostname(),
            "started": _dt.datetime.now().isoformat(timespec="seconds"),
            "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]])[:200] if sys.argv else ""}


def read_holder(run_dir) -> dict | None:
    """The holder recorded in the lock file ({} when unreadable), or None when there is none."""
    try:
        text = lock_path(run_dir).read_text()
    except FileNotFoundError:
        return None
    except OSError:
        return {}
    try:
        data = json.loads(text)
    except ValueError:
        return {}
    return data if isinstance(data, dict) else {}


def _pid_alive(pid) -> bool:
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, ValueError, TypeError, OverflowError):
        return True  # exists but not ours / unreadable: assume alive
    return True


def _describe(holder: dict | None) -> str:
    if not holder:
        return "another process (the lock file is unreadable)"
    return (f"pid {holder.get('pid', '?')} on {holder.get('host', '?')} since {holder.get('started', '?')}"
            + (f" ({holder['command']})" if holder.get("command") else ""))


def _flock(fd: int) -> bool | None:
    """True: taken; False: held by another open file; None: flock not supported here."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except BlockingIOError:
        return False
    except OSError as exc:
        if exc.errno in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
            return None
        raise


def _write(fd: int, info: dict) -> None:
    os.ftruncate(fd, 0)
    os.lseek(fd, 0, os.SEEK_SET)
    os.write(fd, (json.dumps(info) + "\n").encode())
    os.fsync(fd)


def _same_file(fd: int, path: Path) -> bool:
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return False
    mine = os.fstat(fd)
    return (st.st_ino, st.st_dev) == (mine.st_ino, mine.st_dev)


def acquire(run_dir) -> str | None:
    """Take the lock of ``run_dir`` (which must exist); returns a note when a stale lock was
    taken over (for the run's log), else None.  Raises :class:`LockError` when another live
    process holds it, or the lock file cannot be created (the message says why)."""
    run_dir = Path(run_dir)
    key = str(run_dir.resolve())
    if key in _HELD:
        _HELD[key][1] += 1
        return None
    path = lock_path(run_dir)
    if os.path.islink(path):
        raise LockError(f"{run_dir}: the lock file {path.name} is a symbolic link; biax does not write through "
                        f"links: remove {path} if no biax process runs there")
    for _ in range(5):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_RDWR | _NOFOLLOW, 0o644)
        except FileExistsError:
            pass
        except OSError as exc:
            raise LockError(f"{run_dir}: cannot create the lock file {path.name}: "
                            f"{exc.strerror or exc}") from None
        else:
            try:
                if _flock(fd) is False:  # someone opened our fresh file and locked it: theirs now
                    os.close(fd)
                    continue
                _write(fd, _info())
            except OSError as exc:
                os.close(fd)
                _unlink(path)
                raise LockError(f"{run_dir}: cannot write the lock file {path.name}: {exc.strerror or exc}") from None
            _HELD[key] = [fd, 1]
            return None
        # the lock file exists: held, or stale?
        try:
            fd = os.open(path, os.O_RDWR | _NOFOLLOW)
        except FileNotFoundError:
            continue  # released meanwhile: try to create it again
        except OSError as exc:
            raise LockError(f"{run_dir}: cannot open the lock file {path.name}: {exc.strerror or exc}") from None
        holder = read_holder(run_dir)
        taken = _flock(fd)
        if taken is None:  # no flock here: go by the recorded pid
            same_host = bool(holder) and holder.get("host") == socket.gethostname()
            taken = same_host and not _pid_alive(holder.get("pid"))
        if not taken:
            os.close(fd)
            raise LockError(f"{run_dir} is in use by {_describe(holder)}; wait for it to finish, or stop it "
                            f"(it checkpoints on Ctrl-C / SIGTERM); if no such process runs, remove "
                            f"{path}")
        if not _same_file(fd, path):  # removed and maybe re-created meanwhile
            os.close(fd)
            continue
        _write(fd, _info())
        _HELD[key] = [fd, 1]
        return f"took over the stale lock of {_describe(holder)} (that process is gone)"
    raise LockError(f"{run_dir}: could not take the lock file {path.name} (it kept changing)")


def _unlink(path: Path) -> None:
    try:
        path.unlink()
    except FileNotFoundError:
        pass


def release(run_dir) -> None:
    """Drop one level of the lock; at the last, remove the lock file and the flock."""
    key = str(Path(run_dir).resolve())
    held = _HELD.get(key)
    if held is None:
        return
    held[1] -= 1
    if held[1] > 0:
        return
    del _HELD[key]
    fd = held[0]
    path = lock_path(run_dir)
    try:
        if _same_file(fd, path):
            _unlink(path)
    except OSError:
        pass
    finally:
        os.close(fd)


class RunLock:
    """``with RunLock(run_dir) as note:`` holds the lock of ``run_dir`` (see :func:`acquire`)."""

    def __init__(self, run_dir):
        self.run_dir = Path(run_dir)
        self.note: str | None = None

    def __enter__(self) -> str | None:
        self.note = acquire(self.run_dir)
        return self.note

    def __exit__(self, *exc) -> None:
        release(self.run_dir)
