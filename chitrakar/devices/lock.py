"""One holder at a time on this machine: an exclusive lock on a name, refused at once if taken.

:func:`chitrakar.devices.send.send_programs` holds one per robot controller for the whole send,
so a second sender on this machine (another ``chitrakar send``, a Studio) is refused at once,
told who drives the robot; a session can hold one per state file the same way.

The lock is an ``fcntl.flock`` on a file in a private folder of this user's
(``$XDG_RUNTIME_DIR/chitrakar``, else ``chitrakar-<uid>`` in the temporary folder): made
``0700``, never followed through a symlink, refused if another user owns it. The kernel lets go
of it when the holder's process ends in any way, ``kill -9`` included, and a child forked while
it is held does not keep it. The holder writes its pid, the time it took the lock and its
command into the file, for the message of whoever is refused. Within one process the lock is
re-entrant for the thread that holds it (a session holding it may send under it) and refused
to any other thread.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import re
import stat
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from ..errors import DeviceError


class LockError(DeviceError):
    """The lock cannot be taken: its folder or file is not a private one of this user's."""


class LockHeld(LockError):
    """Another holder has the lock; ``holder`` says who, as far as it has written it."""

    def __init__(self, message: str, holder: str) -> None:
        super().__init__(message)
        self.holder = holder


@dataclass
class _Taken:
    """A lock this process holds: its open file, the thread holding it, how many times."""

    fd: int
    thread: int
    depth: int
    since: float


_TAKEN: dict[str, _Taken] = {}  # lock file -> this process's hold on it
_TAKEN_GUARD = threading.Lock()


def _forget_in_child() -> None:
    # a forked child shares the parent's open lock files: closing its copies (never LOCK_UN,
    # which would release the parent's lock) leaves the lock to end with the parent
    global _TAKEN_GUARD
    _TAKEN_GUARD = threading.Lock()  # another thread may have held it at the fork
    for taken in _TAKEN.values():
        try:
            os.close(taken.fd)
        except OSError:
            pass
    _TAKEN.clear()


os.register_at_fork(after_in_child=_forget_in_child)


def lock_folder() -> Path:
    """Where the lock files are: ``$XDG_RUNTIME_DIR/chitrakar``, else ``chitrakar-<uid>`` in
    the temporary folder."""
    runtime = os.environ.get("XDG_RUNTIME_DIR", "")
    if runtime and os.path.isabs(runtime) and os.path.isdir(runtime):
        return Path(runtime) / "chitrakar"
    return Path(tempfile.gettempdir()) / f"chitrakar-{os.getuid()}"


def _file_name(name: str) -> str:
    # readable, and distinct for names the readable part would confuse
    readable = re.sub(r"[^A-Za-z0-9._-]+", "_", name)[:64]
    return f"{readable}-{hashlib.sha256(name.encode()).hexdigest()[:16]}.lock"


def _open_folder(folder: Path) -> int:
    """The lock folder, opened (made ``0700`` if missing), if it is a private one of ours."""
    try:
        os.mkdir(folder, 0o700)
    except FileExistsError:
        pass
    except OSError as exc:
        raise LockError(f"cannot make the lock folder {folder}: {exc.strerror or exc}") from None
    try:
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError as exc:  # a symlink (ELOOP) or not a folder
        raise LockError(
            f"{folder} is not a folder (a symlink, or a file): not used for locks; remove it"
        ) from exc
    info = os.fstat(fd)
    if info.st_uid != os.getuid():
        os.close(fd)
        raise LockError(
            f"{folder} belongs to another user (uid {info.st_uid}): not used for locks; remove it"
        )
    if stat.S_IMODE(info.st_mode) != 0o700:
        os.fchmod(fd, 0o700)  # ours, but open to others: private again
    return fd


def _holder(fd: int) -> str:
    """Who holds the lock of ``fd``, from what it wrote: ``pid 12 (chitrakar send a.script),
    since 2026-12-24 10:17:51``."""
    line = os.pread(fd, 512, 0).decode("utf-8", "replace").split("\n", 1)[0]
    pid, _, rest = line.partition("\t")
    since, _, command = rest.partition("\t")
    if not pid.isdigit():
        return "another process (it has not written its pid yet)"
    try:
        when = time.strftime(" since %Y-%m-%d %H:%M:%S", time.localtime(float(since)))
    except (ValueError, OverflowError):
        when = ""
    return f"pid {pid} ({command or 'command unknown'}),{when}".rstrip(",")


def _command() -> str:
    argv = list(getattr(sys, "orig_argv", None) or sys.argv)
    if argv:
        argv[0] = os.path.basename(argv[0])
    return " ".join(argv).replace("\n", " ").replace("\t", " ")[:200]


class Held(contextlib.AbstractContextManager["Held"]):
    """A lock held by this thread; :meth:`release` (or the end of a ``with`` block) lets go."""

    def __init__(self, path: str, taken: _Taken) -> None:
        self._path = path
        self._taken: _Taken | None = taken

    def __exit__(self, *exc_info: object) -> None:
        self.release()

    def release(self) -> None:
        """Let go of this hold (the lock itself once the outermost hold of the thread ends)."""
        with _TAKEN_GUARD:
            taken, self._taken = self._taken, None
            if taken is None:
                return
            taken.depth -= 1
            if taken.depth == 0 and _TAKEN.get(self._path) is taken:
                del _TAKEN[self._path]
                os.close(taken.fd)  # the lock goes with the last descriptor of the file


def acquire(name: str, what: str) -> Held:
    """Take the lock ``name`` for this thread, or fail at once if anyone else holds it.

    Parameters
    ----------
    name : str
        What is locked, e.g. ``"ur-10.0.0.2-29999"`` (any text: the file name is made from it).
    what : str
        The thing in use, for the message of a refusal: ``"the robot at 10.0.0.2:29999"``.

    Returns
    -------
    Held
        Release it (or use it in a ``with`` block). The same thread may take the lock again
        while it holds it; it is let go when the last of its holds is released.

    Raises
    ------
    LockHeld
        Another process or another thread of this one holds it: the message says ``what`` is
        in use by whom (pid, command, since when).
    LockError
        The lock folder or file is not a private one of this user's, or cannot be locked.
    """
    folder = lock_folder()
    path = str(folder / _file_name(name))
    with _TAKEN_GUARD:
        taken = _TAKEN.get(path)
        if taken is not None:
            if taken.thread != threading.get_ident():
                when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(taken.since))
                holder = f"pid {os.getpid()} (another thread of this process), since {when}"
                raise LockHeld(f"{what} is in use by {holder}", holder)
            taken.depth += 1
            return Held(path, taken)
        fd = _lock(folder, path, what)
        taken = _TAKEN[path] = _Taken(fd, threading.get_ident(), 1, time.time())
        line = f"{os.getpid()}\t{taken.since:.0f}\t{_command()}\n".encode()
        os.pwrite(fd, line, 0)
        os.ftruncate(fd, len(line))
        return Held(path, taken)


def _lock(folder: Path, path: str, what: str) -> int:
    """The open lock file at ``path``, flocked, or LockHeld / LockError."""
    folder_fd = _open_folder(folder)
    try:
        flags = os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC
        fd = os.open(os.path.basename(path), flags, 0o600, dir_fd=folder_fd)
    except OSError as exc:
        raise LockError(f"cannot open the lock file {path}: {exc.strerror or exc}") from None
    finally:
        os.close(folder_fd)
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode) or info.st_uid != os.getuid():
            raise LockError(f"{path} is not a lock file of this user's: remove it")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            raise LockHeld(f"{what} is in use by {holder}", holder) from None
        except OSError as exc:
            raise LockError(f"cannot lock {path}: {exc.strerror or exc}") from None
    except BaseException:
        os.close(fd)
        raise
    return fd
