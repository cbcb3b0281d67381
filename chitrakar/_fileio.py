"""Writing files so that a reader never sees half of one: temp file in the folder, then rename.

Every output of chitrakar (curve.json, pictures, URScript, G-code, camera frames, job files) is
written through :func:`atomic_write`; an interrupted run leaves the previous file intact.
"""

from __future__ import annotations

import errno
import os
import secrets
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

from .errors import OutputError


def atomic_write(path: Path, write: Callable[[BinaryIO], object]) -> None:
    """Write ``path`` through ``write(file)`` into a temp file, then rename it into place.

    Raises
    ------
    OutputError
        The file cannot be written (no permission, disk full, read-only, not a folder); the
        temp file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = fresh_file(path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise _output_error(path, exc) from None
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(exc, OSError) and exc.errno in WRITE_ERRNOS:
            raise _output_error(path, exc) from None
        raise


#: Errors of writing a file that are the place's fault, not the program's: reported as
#: :class:`~chitrakar.errors.OutputError` (one line, exit 2).
WRITE_ERRNOS = frozenset(
    {
        errno.ENOSPC,
        errno.EDQUOT,
        errno.EFBIG,
        errno.EROFS,
        errno.EACCES,
        errno.EPERM,
        errno.EISDIR,
        errno.ENOTDIR,
        errno.ENAMETOOLONG,
        errno.EEXIST,
        errno.EIO,
    }
)


def _output_error(path: Path, exc: OSError) -> OutputError:
    reason = exc.strerror or str(exc)
    return OutputError(f"cannot write {path}: {reason}", reason)


def check_writable_dir(folder: Path) -> None:
    """Make sure files can be written into ``folder`` (created if missing), before the work.

    Raises
    ------
    OutputError
        It is a file, cannot be created, or a probe file cannot be written into it (no
        permission, read-only, or no space left).
    """
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".chitrakar-probe.", suffix=".tmp")
    except (FileExistsError, NotADirectoryError):
        raise OutputError(f"cannot write into {folder}: part of that path is a file") from None
    except OSError as exc:
        raise OutputError(f"cannot write into {folder}: {exc.strerror or exc}") from None
    try:
        os.write(fd, bytes(4096))  # a full disk refuses a block, not an empty name
        os.fsync(fd)
    except OSError as exc:
        raise OutputError(f"cannot write into {folder}: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
        os.unlink(probe)


#: How :func:`fresh_file` opens: as :func:`tempfile.mkstemp` does (never an existing name, never
#: through a link, not inherited by child processes).
_FRESH_FLAGS = os.O_RDWR | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0) | os.O_CLOEXEC


def fresh_file(folder: Path, *, prefix: str, suffix: str) -> tuple[int, Path]:
    """A new file of a name of its own in ``folder``, open for writing: its descriptor and path.

    Like :func:`tempfile.mkstemp`, but with the usual permissions, 0666 less the umask (the
    kernel applies it; mkstemp's own 0600 would keep the file from its group), without
    reading the umask, which only setting it can do: in a threaded server that would change
    it for every other thread meanwhile.
    """
    return _fresh(folder, prefix, suffix, lambda name: os.open(name, _FRESH_FLAGS, 0o666))


def fresh_folder(folder: Path, *, prefix: str, suffix: str) -> Path:
    """A new folder of a name of its own in ``folder``, with the usual permissions (0777 less
    the umask; :func:`tempfile.mkdtemp`'s own are 0700), as :func:`fresh_file` makes files."""
    return _fresh(folder, prefix, suffix, lambda name: os.mkdir(name, 0o777))[1]


def _fresh(
    folder: Path, prefix: str, suffix: str, make: Callable[[Path], object]
) -> tuple[Any, Path]:
    """``make(path)`` on names ``prefix + 8 random characters + suffix`` in ``folder`` until one
    is new; what it returned, and the path."""
    for _ in range(tempfile.TMP_MAX):
        path = Path(folder) / f"{prefix}{secrets.token_hex(4)}{suffix}"
        try:
            return make(path), path
        except FileExistsError:
            continue
    raise FileExistsError(errno.EEXIST, "no new name is left", str(folder))
