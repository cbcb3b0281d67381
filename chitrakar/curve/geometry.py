"""Exact planar predicates, fixed-point snapping, crossing search and the shapely simplicity oracle.

Every predicate here is exact: coordinates are first snapped to a power-of-two fixed-point grid
(:func:`snap_to_grid`) so that they are small integers times a step that doubles represent
exactly, and orientations are then computed in ``int64`` without rounding. Shapely/GEOS, which
verifies the result, sees the very same doubles, so the two always agree.
"""

from __future__ import annotations

import math

import numpy as np
import shapely

from .._jit import njit
from ..errors import GeometryError

#: Snapped integer coordinates stay below this many grid steps (2**29): every orientation
#: determinant then fits in int64 with room to spare.
GRID_BITS = 29


def grid_step(points: np.ndarray) -> float:
    """Return the fixed-point step used to snap ``points`` (a power of two).

    The step is chosen so that ``max(|coordinate|) / step < 2**GRID_BITS``; for pixel
    coordinates below 1024 it is ``2**-19`` px.
    """
    points = np.asarray(points, dtype=np.float64)
    extent = float(np.max(np.abs(points))) if points.size else 0.0
    if not math.isfinite(extent):
        raise GeometryError("points contain NaN or infinite coordinates")
    exponent = math.frexp(extent + 1.0)[1]  # extent + 1 < 2**exponent
    return math.ldexp(1.0, exponent - GRID_BITS)


def snap_to_grid(points: np.ndarray, step: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Snap points to the fixed-point grid.

    Parameters
    ----------
    points : (N, 2) array_like
        Coordinates ``(x, y)``.
    step : float, optional
        Grid step; by default :func:`grid_step` of the points.

    Returns
    -------
    snapped : (N, 2) float64 ndarray
        Points rounded to the nearest multiple of ``step`` (exact doubles).
    integer : (N, 2) int64 ndarray
        The same points in grid units, for exact predicates.
    """
    points = np.asarray(points, dtype=np.float64)
    if step is None:
        step = grid_step(points)
    integer = np.rint(points / step).astype(np.int64)
    return integer.astype(np.float64) * step, integer


def prepare_points(points: np.ndarray) -> np.ndarray:
    """Snap, de-duplicate and check points before a closed curve is built through them.

    Duplicate points cannot lie on a simple closed curve (the curve would touch itself), so
    each location is kept once, in order of first appearance.

    Raises
    ------
    GeometryError
        If fewer than 3 unique points remain or all of them are collinear.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 2:
        raise GeometryError(f"points must have shape (N, 2), got {points.shape}")
    snapped, integer = snap_to_grid(points)
    _, first = np.unique(integer, axis=0, return_index=True)
    first.sort()
    snapped, integer = snapped[first], integer[first]
    if len(snapped) < 3:
        raise GeometryError(f"a closed curve needs at least 3 distinct points, got {len(snapped)}")
    if all_collinear(integer):
        raise GeometryError("all points are collinear: no simple closed curve passes through them")
    return snapped


def all_collinear(integer: np.ndarray) -> bool:
    """True if all integer points lie on one line (exact)."""
    p0 = integer[0]
    d = integer - p0
    far = int(np.argmax(np.abs(d).sum(axis=1)))
    u = d[far]
    if not u.any():
        return True
    # |d| < 2**30 after snapping, so these products stay far inside int64.
    cross = u[0] * d[:, 1] - u[1] * d[:, 0]
    return not bool(np.any(cross))


def is_simple_closed(vertices: np.ndarray) -> bool:
    """The oracle: True if the closed polygon through ``vertices`` is a Jordan curve.

    Uses ``shapely.is_ring`` (closed and simple) on the explicitly closed line string, as
    shapely's documentation recommends over ``is_simple`` alone.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    if len(vertices) < 3:
        return False
    ring = shapely.LineString(np.vstack([vertices, vertices[:1]]))
    return bool(shapely.is_ring(ring))


def tour_length(points: np.ndarray, tour: np.ndarray | None = None) -> float:
    """Euclidean length of the closed polygon ``points[tour]`` (or ``points`` in order)."""
    v = np.asarray(points, dtype=np.float64)
    if tour is not None:
        v = v[np.asarray(tour)]
    if len(v) < 2:
        return 0.0
    d = np.diff(np.vstack([v, v[:1]]), axis=0)
    return float(np.hypot(d[:, 0], d[:, 1]).sum())


# --------------------------------------------------------------------------------------------
# exact predicates (int64 grid coordinates)


@njit(cache=True)
def orient(ax: int, ay: int, bx: int, by: int, cx: int, cy: int) -> int:
    """Sign of the turn a -> b -> c: +1 left, -1 right, 0 collinear (exact in int64)."""
    det = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    if det > 0:
        return 1
    if det < 0:
        return -1
    return 0


@njit(cache=True)
def _on_segment(ax, ay, bx, by, cx, cy) -> bool:
    """For collinear a, b, c: True if c lies on the closed segment ab."""
    return min(ax, bx) <= cx <= max(ax, bx) and min(ay, by) <= cy <= max(ay, by)


@njit(cache=True)
def segments_intersect(p: np.ndarray, a: int, b: int, c: int, d: int) -> int:
    """Classify closed segments ab and cd of integer points ``p``.

    Returns 0 (disjoint), 1 (proper crossing: interiors cross at one point) or
    2 (improper contact: touching at an endpoint or overlapping collinearly).
    """
    ax, ay = p[a, 0], p[a, 1]
    bx, by = p[b, 0], p[b, 1]
    cx, cy = p[c, 0], p[c, 1]
    dx, dy = p[d, 0], p[d, 1]
    o1 = orient(ax, ay, bx, by, cx, cy)
    o2 = orient(ax, ay, bx, by, dx, dy)
    o3 = orient(cx, cy, dx, dy, ax, ay)
    o4 = orient(cx, cy, dx, dy, bx, by)
    if o1 * o2 < 0 and o3 * o4 < 0:
        return 1
    if o1 == 0 and _on_segment(ax, ay, bx, by, cx, cy):
        return 2
    if o2 == 0 and _on_segment(ax, ay, bx, by, dx, dy):
        return 2
    if o3 == 0 and _on_segment(cx, cy, dx, dy, ax, ay):
        return 2
    if o4 == 0 and _on_segment(cx, cy, dx, dy, bx, by):
        return 2
    return 0


@njit(cache=True)
def is_spike(p: np.ndarray, a: int, b: int, c: int) -> bool:
    """True if consecutive edges a-b and b-c overlap (the path turns back on itself at b)."""
    if orient(p[a, 0], p[a, 1], p[b, 0], p[b, 1], p[c, 0], p[c, 1]) != 0:
        return False
    dot = (p[a, 0] - p[b, 0]) * (p[c, 0] - p[b, 0]) + (p[a, 1] - p[b, 1]) * (p[c, 1] - p[b, 1])
    return dot > 0


# --------------------------------------------------------------------------------------------
# crossing search on a uniform grid: near-linear for the short edges of a good tour


@njit(cache=True)
def _cell_range(lo: float, hi: float, origin: float, inv: float, cells: int) -> tuple[int, int]:
    i0 = int((lo - origin) * inv)
    i1 = int((hi - origin) * inv)
    return max(0, min(i0, cells - 1)), max(0, min(i1, cells - 1))


@njit(cache=True)
def _find_crossings(p: np.ndarray, tour: np.ndarray, out: np.ndarray) -> int:
    """Write every intersecting pair of tour edges into ``out`` as rows (a, b, c, d, kind).

    Edge k joins ``tour[k]`` and ``tour[k+1]`` (cyclic). Non-adjacent edges that touch in any
    way are reported with their :func:`segments_intersect` kind; adjacent edges that overlap
    (a spike) are reported with kind 3 as (a, b, b, c). Returns the number of pairs found;
    if that exceeds ``len(out)`` only the first ``len(out)`` were written.
    """
    n = tour.shape[0]
    xmin = np.empty(n, np.float64)
    xmax = np.empty(n, np.float64)
    ymin = np.empty(n, np.float64)
    ymax = np.empty(n, np.float64)
    total = 0.0
    for k in range(n):
        a = tour[k]
        b = tour[(k + 1) % n]
        x0, x1 = float(p[a, 0]), float(p[b, 0])
        y0, y1 = float(p[a, 1]), float(p[b, 1])
        xmin[k] = min(x0, x1)
        xmax[k] = max(x0, x1)
        ymin[k] = min(y0, y1)
        ymax[k] = max(y0, y1)
        total += max(xmax[k] - xmin[k], ymax[k] - ymin[k])
    gx0, gx1 = xmin.min(), xmax.max()
    gy0, gy1 = ymin.min(), ymax.max()
    # cells about the size of a typical edge keep both cell counts and occupancy small
    size = max(total / n, (max(gx1 - gx0, gy1 - gy0) + 1.0) / 2048.0, 1.0)
    inv = 1.0 / size
    cx = int((gx1 - gx0) * inv) + 1
    cy = int((gy1 - gy0) * inv) + 1
    counts = np.zeros(cx * cy + 1, np.int64)
    for k in range(n):
        i0, i1 = _cell_range(xmin[k], xmax[k], gx0, inv, cx)
        j0, j1 = _cell_range(ymin[k], ymax[k], gy0, inv, cy)
        for j in range(j0, j1 + 1):
            for i in range(i0, i1 + 1):
                counts[j * cx + i + 1] += 1
    for c in range(1, cx * cy + 1):
        counts[c] += counts[c - 1]
    fill = counts[:-1].copy()
    items = np.empty(counts[-1], np.int64)
    for k in range(n):
        i0, i1 = _cell_range(xmin[k], xmax[k], gx0, inv, cx)
        j0, j1 = _cell_range(ymin[k], ymax[k], gy0, inv, cy)
        for j in range(j0, j1 + 1):
            for i in range(i0, i1 + 1):
                items[fill[j * cx + i]] = k
                fill[j * cx + i] += 1
    found = 0
    cap = out.shape[0]
    for cell in range(cx * cy):
        ci = cell % cx
        cj = cell // cx
        for s in range(counts[cell], counts[cell + 1]):
            e = items[s]
            for t in range(s + 1, counts[cell + 1]):
                f = items[t]
                # test each pair once: in the cell holding the low corner of the bbox overlap
                lx = max(xmin[e], xmin[f])
                ly = max(ymin[e], ymin[f])
                if lx > min(xmax[e], xmax[f]) or ly > min(ymax[e], ymax[f]):
                    continue
                i0, _ = _cell_range(lx, lx, gx0, inv, cx)
                j0, _ = _cell_range(ly, ly, gy0, inv, cy)
                if i0 != ci or j0 != cj:
                    continue
                lo = min(e, f)
                hi = max(e, f)
                a = tour[lo]
                b = tour[(lo + 1) % n]
                c = tour[hi]
                d = tour[(hi + 1) % n]
                kind = 0
                if hi == lo + 1:
                    if is_spike(p, a, b, d):
                        kind = 3
                        c, d = b, d
                elif lo == 0 and hi == n - 1:
                    # edges (tour[n-1], tour[0]) and (tour[0], tour[1]) share tour[0]
                    if is_spike(p, c, a, b):
                        kind = 3
                        a, b, c, d = c, a, a, b
                else:
                    kind = segments_intersect(p, a, b, c, d)
                if kind != 0:
                    if found < cap:
                        out[found, 0] = a
                        out[found, 1] = b
                        out[found, 2] = c
                        out[found, 3] = d
                        out[found, 4] = kind
                    found += 1
    return found


def find_crossings(integer_points: np.ndarray, tour: np.ndarray) -> np.ndarray:
    """All pairs of tour edges that intersect, as an ``(K, 5)`` int64 array ``(a, b, c, d, kind)``.

    ``integer_points`` are grid coordinates from :func:`snap_to_grid`. Kinds: 1 proper
    crossing, 2 touching or collinear overlap, 3 a spike (consecutive edges a-b, b-d overlap).
    """
    p = np.ascontiguousarray(integer_points, dtype=np.int64)
    t = np.ascontiguousarray(tour, dtype=np.int64)
    if len(t) < 3:
        return np.empty((0, 5), np.int64)
    out = np.empty((max(64, len(t) // 8), 5), np.int64)
    found = _find_crossings(p, t, out)
    if found > len(out):
        out = np.empty((found, 5), np.int64)
        found = _find_crossings(p, t, out)
    return out[:found].copy()


def count_crossings(points: np.ndarray, tour: np.ndarray | None = None) -> int:
    """Number of intersecting edge pairs of the closed polygon ``points[tour]`` (exact)."""
    points = np.asarray(points, dtype=np.float64)
    if tour is None:
        tour = np.arange(len(points))
    _, integer = snap_to_grid(points)
    return len(find_crossings(integer, np.asarray(tour)))
