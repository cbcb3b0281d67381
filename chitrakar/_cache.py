"""Where numba keeps the compiled kernels: the user's cache folder (a leaf; numba not imported).

:func:`configure` is applied by :mod:`chitrakar._jit` before numba is imported; see
:mod:`chitrakar.warm` for whether the cache is warm and for warming it.

The folder is one per :func:`kernel_key` (the kernels' sources and where they are, numba,
llvmlite and Python): numba keeps each function's machine code keyed by its own file only, so a
kernel that calls one of another file (``_search`` calls ``_arraytour``'s) would otherwise keep
running the old callee after an upgrade that changed only that other file; and it files the
code under the source's folder path, so the same sources elsewhere (a second clone, another
virtual environment) compile again, which a key of the contents alone would call warm.
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path

#: The environment variable numba reads its cache directory from.
CACHE_ENV = "NUMBA_CACHE_DIR"


def user_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/chitrakar/numba``, by default ``~/.cache/chitrakar/numba``."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "chitrakar" / "numba"


#: What other kernel versions left in the cache folder is removed once untouched this long
#: (their owner, an old install, has been gone that long; one still in use only recompiles).
STALE_DAYS = 30
#: Where every module with numba kernels lives (beside this package's ``_jit``).
KERNEL_PACKAGE = "curve"


def dist_version(name: str) -> str:
    """The installed version of distribution ``name``, or ``"none"``."""
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "none"


@functools.cache
def kernel_key() -> str:
    """Digest of everything compiled kernels depend on: every source of the kernel package and
    ``_jit`` and the folder they are in, and the numba, llvmlite and Python versions."""
    return package_key(Path(__file__).parent)


def package_key(here: Path) -> str:
    """:func:`kernel_key` of the package in folder ``here``."""
    digest = hashlib.sha256()
    for name in ("numba", "llvmlite"):
        digest.update(dist_version(name).encode() + b"\0")
    digest.update(sys.version.encode() + b"\0")
    # numba files machine code by the source's path as imported: the same files elsewhere
    # (or under another name) are cold
    digest.update(os.path.abspath(here).encode() + b"\0")
    try:
        sources = [here / "_jit.py", *sorted((here / KERNEL_PACKAGE).glob("*.py"))]
        for path in sources:
            digest.update(path.name.encode() + b"\0" + path.read_bytes())
    except OSError:  # not installed as files: the versions decide alone
        pass
    return digest.hexdigest()[:16]


def kernel_cache_dir() -> Path:
    """This version's kernel folder: :func:`user_cache_dir` / :func:`kernel_key`."""
    return user_cache_dir() / kernel_key()


def writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
    except OSError:
        return False
    return True


def configure() -> Path | None:
    """Point numba's cache at :func:`kernel_cache_dir` unless the user set ``NUMBA_CACHE_DIR``.

    Sets the environment variable (processes started from this one share the cache) and,
    if numba is already imported, has it read its configuration again. Returns the cache
    directory, or None when there is no writable one (numba then uses its own fallbacks:
    ``__pycache__`` beside the source, else a user-wide directory of its own).
    """
    chosen = os.environ.get(CACHE_ENV)
    try:
        ours = user_cache_dir()
    except RuntimeError:  # no home directory
        ours = None
    if chosen and (ours is None or Path(chosen).parent != ours):
        return Path(chosen) if writable(Path(chosen)) else None
    if ours is None:
        return None
    candidate = ours / kernel_key()
    if not writable(candidate):
        return None
    if chosen != str(candidate):
        _remove_stale(ours, keep=candidate)
    os.environ[CACHE_ENV] = str(candidate)
    if "numba" in sys.modules:
        from numba.core import config

        config.reload_config()
    return candidate


def _remove_stale(folder: Path, keep: Path) -> None:
    """Remove what other versions left in ``folder`` (key folders, and numba's per-module
    folders of the layout before keys) untouched for :data:`STALE_DAYS`."""
    cutoff = time.time() - STALE_DAYS * 86400
    try:
        entries = list(folder.iterdir())
    except OSError:
        return
    for entry in entries:
        if entry == keep:
            continue
        try:
            if entry.is_dir() and entry.stat().st_mtime < cutoff:
                shutil.rmtree(entry, ignore_errors=True)
        except OSError:
            pass
