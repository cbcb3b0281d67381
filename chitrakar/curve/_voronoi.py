"""Compiled (numba) kernels of the light stage modules, imported only when they run.

Keeping them here lets :mod:`chitrakar.curve.stipple` be imported (its options,
:func:`~chitrakar.curve.stipple.darkness`) without loading numba.
"""

from __future__ import annotations

from .._jit import njit


@njit(cache=True)
def assign_nearest(px, py, sites, owner, neighbours):
    """Nearest site of each pixel among its current owner and the owner's neighbours."""
    changed = 0
    for i in range(px.shape[0]):
        o = owner[i]
        best = o
        dx = px[i] - sites[o, 0]
        dy = py[i] - sites[o, 1]
        best_d = dx * dx + dy * dy
        for k in range(neighbours.shape[1]):
            c = neighbours[o, k]
            dx = px[i] - sites[c, 0]
            dy = py[i] - sites[c, 1]
            d = dx * dx + dy * dy
            if d < best_d:
                best_d = d
                best = c
        if best != o:
            owner[i] = best
            changed += 1
    return changed
