"""Output folders that change all at once: a run writes into a sibling folder that is swapped in.

``chitrakar portrait`` writes several files that belong together (``curve.json`` beside the
pictures of that curve; ``variants.json`` beside the ``variant-NN/`` folders it names). Each
file is written atomically (:func:`chitrakar._fileio.atomic_write`), but a run interrupted
between two of them, or one that fails half-way (a full disk), would leave a mix of two runs.
So :func:`staged_folder` gives the run a fresh sibling folder (``.NAME.XXXX.staging``) and,
only when everything is written, exchanges it with ``NAME`` in one ``renameat2`` call
(``RENAME_EXCHANGE``; where that is missing, two renames and a record of the old folder that
the next run puts back). Until then ``NAME`` holds the previous run's files, untouched.

A folder that is a mount point (a USB stick, a container's volume) cannot be swapped: its
run is staged inside it (``NAME/.chitrakar.XXXX.staging``, its lock ``NAME/.chitrakar.lock``)
and moved in entry by entry, each file replaced and each folder exchanged in one rename, the
index files (``curve.json``, ``variants.json``) last; so each entry changes at once, the folder
not quite as a whole.

Files in ``NAME`` that chitrakar did not write (a photo kept there, notes) are carried over
into the new folder; a folder holding sub-folders chitrakar did not make is refused before
the work starts, as is the current folder. A lock file beside it (``.NAME.lock``, ``flock``)
keeps two runs from writing one folder: the second one stops at once with a clear error. It is
removed when the run ends, and so are the folders a run that wrote nothing had made for it.
"""

from __future__ import annotations

import ctypes
import errno
import fcntl
import os
import re
import shutil
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from .._fileio import check_writable_dir, fresh_folder
from ..errors import OutputError

#: What a run of chitrakar writes into an output folder (replaced as a whole by the next run).
#: ``photo.jpg`` (a camera run's frame) is not among them: without a camera it may be the
#: user's own photo, so it is replaced only by a run that writes one.
OUTPUT_NAME = re.compile(
    r"curve\.(json|svg|png)|tone\.png|stages\.png|variants\.json|contact-sheet\.png"
    r"|variant-\d+|chosen|\..*\.(tmp|lock|staging|staged|old)"
)
_STAGING = ".staging"
_OLD = ".old"
_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


_STAGING_NAME = re.compile(r"\.(.+)\.[^.]+\.staging")
#: The name of what a run in a mount point keeps inside it: its lock, and its staging folder
#: (``.chitrakar.XXXX.staged``: not a swap's ``.NAME.XXXX.staging``, whose NAME it would be).
_IN_PLACE = ".chitrakar"
_STAGED = ".staged"
_STAGED_NAME = re.compile(r"\.chitrakar\.[^.]+\.staged")
#: What says which files go together: moved in last, so the files it names are there first.
_INDEX_FILES = ("curve.json", "variants.json")


def settled_path(path: str) -> str:
    """Where ``path``, inside a run's staging folder, will be once the folder is swapped in
    (``.NAME.XXXX.staging`` becomes ``NAME``; a mount point's ``.chitrakar.XXXX.staged``
    the mount point itself); any other path unchanged.

    >>> settled_path("/home/me/out/.cam.k3j_x.staging/photo.jpg")
    '/home/me/out/cam/photo.jpg'
    >>> settled_path("/media/usb/.chitrakar.k3j_x.staged/photo.jpg")
    '/media/usb/photo.jpg'
    >>> settled_path("sample:astronaut")
    'sample:astronaut'
    """
    parts = Path(path).parts
    settled = []
    for part in parts:
        match = _STAGING_NAME.fullmatch(part)
        if match is not None:
            settled.append(match.group(1))
        elif not _STAGED_NAME.fullmatch(part):
            settled.append(part)
    return path if settled == list(parts) else str(Path(*settled))


def in_place(outdir: Path) -> bool:
    """Whether ``outdir`` is written in place: a mount point, which cannot be swapped."""
    return os.path.ismount(outdir)


def lock_path(outdir: Path) -> Path:
    """The lock file of ``outdir``: ``.NAME.lock`` beside it (it survives the swap), or in
    a mount point ``.chitrakar.lock`` inside it (its parent may not be ours to write)."""
    if in_place(outdir):
        return outdir / f"{_IN_PLACE}.lock"
    return outdir.parent / f".{outdir.name}.lock"


@contextmanager
def folder_lock(outdir: Path) -> Iterator[None]:
    """Hold the lock of ``outdir`` (created with its parents if missing) for the block.

    Raises
    ------
    OutputError
        Another process holds it (its pid is named), or the lock file cannot be made.
    """
    outdir = Path(outdir)
    if outdir.is_symlink():
        outdir = outdir.resolve()  # the folder it names: the lock a run into it takes
    path = lock_path(outdir)
    made = _missing_folders(path.parent)
    try:
        fd = hold_lock(
            path,
            f"{outdir}: another chitrakar run{{who}} is writing into it; wait for it to finish "
            "or choose another output folder",
        )
    except BaseException:
        _remove_empty(made)  # the lock could not be made: nor is anything else
        raise
    try:
        yield
    finally:
        release_lock(path, fd)
        if not outdir.exists():
            # a run that wrote nothing (a photo that would not load) leaves no folders behind
            _remove_empty(made)


def _remove_empty(folders: list[Path]) -> None:
    """Remove ``folders`` (deepest first) while they are empty."""
    for folder in folders:
        try:
            folder.rmdir()
        except OSError:
            break  # not empty (another run's, or the user's): keep it and its parents


def _missing_folders(folder: Path) -> list[Path]:
    """``folder`` and those of its parents that do not exist yet, deepest first."""
    missing = []
    while not folder.exists() and folder != folder.parent:
        missing.append(folder)
        folder = folder.parent
    return missing


def release_lock(path: Path, fd: int) -> None:
    """Remove the lock file ``path`` taken by :func:`hold_lock` and release it.

    Unlinked while still held, so a process waiting on the old file finds, once it has it,
    that ``path`` is no longer that file, and takes the lock again (:func:`hold_lock`).
    """
    try:
        os.unlink(path)
    except OSError:
        pass  # gone already, or a read-only folder: the lock is released all the same
    os.close(fd)


def hold_lock(path: Path, busy: str) -> int:
    """Take the ``flock`` of ``path`` (made if missing) and write our pid into it.

    Returns the open descriptor: closing it releases the lock. ``busy`` is the message when
    another process holds it; ``{who}`` in it becomes `` (pid N)``.

    Raises
    ------
    OutputError
        Another process holds the lock, or the file cannot be made.
    """
    while True:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except (FileExistsError, NotADirectoryError):
            raise OutputError(
                f"cannot write into {path.parent}: part of that path is a file"
            ) from None
        except OSError as exc:
            raise OutputError(f"cannot write into {path.parent}: {exc.strerror or exc}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
            os.close(fd)
            who = f" (pid {holder})" if holder.isdigit() else ""
            raise OutputError(busy.format(who=who)) from None
        except BaseException:
            os.close(fd)
            raise
        # the holder before us may have removed the file as it let go (release_lock): then
        # this lock is on a file nobody else can find, and the one at `path` is the lock
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    return fd


def _is_ours(name: str) -> bool:
    return OUTPUT_NAME.fullmatch(name) is not None


def _siblings(outdir: Path, suffix: str) -> list[Path]:
    prefix = f".{outdir.name}."
    return [
        p
        for p in outdir.parent.iterdir()
        if p.name.startswith(prefix) and p.name.endswith(suffix) and p.is_dir()
    ]


def _recover(outdir: Path) -> None:
    """Put back a folder a crash left half-swapped, and remove dead runs' staging folders.

    Called with the lock held, so no other run is using any of them.
    """
    if in_place(outdir):
        for path in outdir.glob(f"{_IN_PLACE}.*"):
            if path.is_dir() and path.name.endswith(_STAGED):
                shutil.rmtree(path, ignore_errors=True)
        return
    old = _siblings(outdir, _OLD)
    if old and not outdir.exists():
        # crashed between the two renames of the fallback swap: the old folder goes back
        os.rename(old[0], outdir)
        old = old[1:]
    for path in [*old, *_siblings(outdir, _STAGING)]:
        shutil.rmtree(path, ignore_errors=True)


def check_output_folder(outdir: Path) -> None:
    """Refuse, before any work, an output folder that a run must not replace.

    Raises
    ------
    OutputError
        It is a file, the current folder (or holds it), or holds sub-folders chitrakar did
        not make (a mount point may: it is written in place).
    """
    outdir = Path(outdir)
    if outdir.exists() and not outdir.is_dir():
        raise OutputError(f"{outdir}: exists and is not a folder")
    if not outdir.exists():
        return
    here, target = Path.cwd().resolve(), outdir.resolve()
    if here == target or target in here.parents:
        raise OutputError(
            f"{outdir}: is the current folder (or holds it); give a folder of its own with -o"
        )
    if in_place(outdir):
        return  # written entry by entry: the folders in it (lost+found) are left where they are
    foreign = sorted(p.name for p in outdir.iterdir() if p.is_dir() and not _is_ours(p.name))
    if foreign:
        raise OutputError(
            f"{outdir}: holds folders chitrakar did not make ({', '.join(foreign[:3])}); "
            "give a new or empty folder with -o"
        )


@contextmanager
def staged_folder(outdir: Path) -> Iterator[Path]:
    """A fresh folder to write a run's outputs into; swapped in for ``outdir`` on success.

    The lock of ``outdir`` is held for the whole block. On an exception (Ctrl-C too) the
    staging folder is removed and ``outdir`` keeps what it had; after a SIGKILL the next run
    into ``outdir`` removes it.

    Raises
    ------
    OutputError
        As :func:`check_output_folder` and :func:`folder_lock`, or the folder cannot be
        written (checked with a probe file before the block runs).
    """
    outdir = Path(outdir)
    if outdir.is_symlink():
        outdir = outdir.resolve()  # swap the folder it names, not the link
    check_output_folder(outdir)
    with folder_lock(outdir):
        _recover(outdir)
        check_output_folder(outdir)  # again, now that nobody else can change it
        here, prefix, suffix = (
            (outdir, f"{_IN_PLACE}.", _STAGED)
            if in_place(outdir)
            else (outdir.parent, f".{outdir.name}.", _STAGING)
        )
        try:
            staging = fresh_folder(here, prefix=prefix, suffix=suffix)
        except OSError as exc:
            raise OutputError(f"cannot write into {here}: {exc.strerror or exc}") from None
        try:
            check_writable_dir(staging)
            yield staging
            if here == outdir:
                _commit_in_place(staging, outdir)
            else:
                _commit(staging, outdir)
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            raise


def _commit(staging: Path, outdir: Path) -> None:
    """Swap ``staging`` in for ``outdir``, carrying over the files that are not ours."""
    try:
        if outdir.exists():
            written = {p.name for p in staging.iterdir()}
            for entry in outdir.iterdir():
                if entry.name in written or _is_ours(entry.name):
                    continue
                if entry.is_dir() and not entry.is_symlink():
                    # appeared during the run (checked before it): keep it, do not move it
                    raise OutputError(
                        f"{outdir}: the folder {entry.name} appeared in it during the run; "
                        "nothing was replaced"
                    )
                _carry(entry, staging / entry.name)
            _swap(staging, outdir)
            shutil.rmtree(staging, ignore_errors=True)  # now the previous run's files
        else:
            os.rename(staging, outdir)
        _fsync_dir(outdir.parent)
    except OSError as exc:
        raise OutputError(f"cannot replace {outdir}: {exc.strerror or exc}") from None


def _commit_in_place(staging: Path, outdir: Path) -> None:
    """Move ``staging``'s entries into ``outdir`` (a mount point), the index files last, then
    remove what earlier runs wrote that this one did not; the files that are not ours stay."""
    try:
        written = sorted(staging.iterdir(), key=lambda p: (p.name in _INDEX_FILES, p.name))
        for entry in written:
            target = outdir / entry.name
            if entry.is_dir() and target.is_dir() and not target.is_symlink():
                _swap(entry, target)  # the old folder is now in staging, removed with it
            else:
                os.replace(entry, target)
        names = {entry.name for entry in written}
        for entry in outdir.iterdir():
            if entry.name in names or not _is_ours(entry.name) or entry.name.startswith("."):
                continue  # this run's, the user's, or a run's own (its lock, its staging)
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink()
        shutil.rmtree(staging, ignore_errors=True)
        _fsync_dir(outdir)
    except OSError as exc:
        raise OutputError(f"cannot write into {outdir}: {exc.strerror or exc}") from None


def _carry(src: Path, dst: Path) -> None:
    # a hard link, so that the original stays where it was until the swap
    try:
        os.link(src, dst, follow_symlinks=False)
    except OSError:
        if src.is_symlink():
            os.symlink(os.readlink(src), dst)
        else:
            shutil.copy2(src, dst)


def _swap(staging: Path, outdir: Path) -> None:
    """Exchange the two folders atomically (``renameat2``), else by two renames."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            renameat2 = libc.renameat2
        except (OSError, AttributeError):
            renameat2 = None
        if renameat2 is not None:
            result = renameat2(
                _AT_FDCWD, os.fsencode(staging), _AT_FDCWD, os.fsencode(outdir), _RENAME_EXCHANGE
            )
            if result == 0:
                return
            code = ctypes.get_errno()
            if code not in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
                raise OSError(code, os.strerror(code), str(outdir))
    # no atomic exchange here: a crash between the two renames leaves NAME missing and the
    # old folder as .NAME.XXXX.old, which the next run's _recover puts back
    old = Path(tempfile.mkdtemp(dir=outdir.parent, prefix=f".{outdir.name}.", suffix=_OLD))
    os.rmdir(old)
    os.rename(outdir, old)
    os.rename(staging, outdir)
    os.rename(old, staging)  # so that the caller removes it like the exchanged one


def _fsync_dir(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
