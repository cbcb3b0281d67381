"""Where numba keeps the compiled kernels: the user's cache folder (a leaf; numba not imported).

:func:`configure` is applied by :mod:`chitrakar._jit` before numba is imported; see
:mod:`chitrakar.warm` for whether the cache is warm and for warming it.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

#: The environment variable numba reads its cache directory from.
CACHE_ENV = "NUMBA_CACHE_DIR"


def user_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/chitrakar/numba``, by default ``~/.cache/chitrakar/numba``."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "chitrakar" / "numba"


def writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
    except OSError:
        return False
    return True


def configure() -> Path | None:
    """Point numba's cache at :func:`user_cache_dir` unless ``NUMBA_CACHE_DIR`` is set.

    Sets the environment variable (processes started from this one share the cache) and,
    if numba is already imported, has it read its configuration again. Returns the cache
    directory, or None when there is no writable one (numba then uses its own fallbacks:
    ``__pycache__`` beside the source, else a user-wide directory of its own).
    """
    chosen = os.environ.get(CACHE_ENV)
    if chosen:
        return Path(chosen) if writable(Path(chosen)) else None
    try:
        candidate = user_cache_dir()
    except RuntimeError:  # no home directory
        return None
    if not writable(candidate):
        return None
    os.environ[CACHE_ENV] = str(candidate)
    if "numba" in sys.modules:
        from numba.core import config

        config.reload_config()
    return candidate
