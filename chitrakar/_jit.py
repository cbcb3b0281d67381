"""The ``njit`` every kernel module uses: numba's, once its cache is pointed at the user's.

Importing this module configures the on-disk kernel cache (:func:`chitrakar._cache.configure`:
``$XDG_CACHE_HOME/chitrakar/numba`` unless ``NUMBA_CACHE_DIR`` is set) before numba is
imported, or at least before any kernel is decorated, which is when numba picks a kernel's
cache directory.
"""

from __future__ import annotations

from ._cache import configure

CACHE_DIR = configure()

from numba import njit  # noqa: E402  (after the cache is configured)

__all__ = ["CACHE_DIR", "njit"]
