"""Writing files so that a reader never sees half of one: temp file in the folder, then rename.

Every output of chitrakar (curve.json, pictures, URScript, G-code, camera frames, job files) is
written through :func:`atomic_write`; an interrupted run leaves the previous file intact.
"""

from __future__ import annotations

import errno
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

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
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise _output_error(path, exc) from None
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual permissions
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


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
