"""Stage 6: remove every self-intersection so the closed tour is a Jordan curve, and prove it.

Method ("exact", the default): find every pair of intersecting edges with a uniform grid and
exact integer orientation predicates (:mod:`chitrakar.curve.geometry`), undo each crossing with
the 2-opt exchange, and repeat until none is left. A 2-opt exchange of two edges that cross or
touch, unless all four endpoints are collinear, strictly shortens the tour, so the loop ends.
The rare all-collinear overlaps (and spikes, where the path turns straight back) are broken
by moving each vertex involved by a random offset (seeded) of up to :data:`_NUDGE` = 64 grid
steps on each axis, after which the loop continues. The grid step grows with the image
(:func:`~chitrakar.curve.geometry.grid_step`: ``2**-19`` px for coordinates of 512 to 1023 px),
so a nudge is at most about 1.2e-4 px per axis there; the largest one made is reported as
``max_nudge_px``. Finally shapely checks the result; a curve that fails is an error.
"""

from __future__ import annotations

import numpy as np

from .._jit import njit
from ..errors import GeometryError
from ._arraytour import move_2opt
from .geometry import find_crossings, grid_step, is_simple_closed, segments_intersect, snap_to_grid
from .records import RasterReport, UncrossResult

#: Nudge size, in grid steps, for degenerate collinear contacts.
_NUDGE = 64
_MAX_ROUNDS = 10_000


@njit(cache=True)
def _is_edge(tour: np.ndarray, pos: np.ndarray, a: int, b: int) -> bool:
    n = tour.shape[0]
    return tour[(pos[a] + 1) % n] == b or tour[(pos[b] + 1) % n] == a


@njit(cache=True)
def _collinear4(p: np.ndarray, a: int, b: int, c: int, d: int) -> bool:
    ux = p[b, 0] - p[a, 0]
    uy = p[b, 1] - p[a, 1]
    return (
        ux * (p[c, 1] - p[a, 1]) - uy * (p[c, 0] - p[a, 0]) == 0
        and ux * (p[d, 1] - p[a, 1]) - uy * (p[d, 0] - p[a, 0]) == 0
    )


@njit(cache=True)
def _fix_pairs(p: np.ndarray, tour: np.ndarray, pairs: np.ndarray, stuck: np.ndarray) -> int:
    """Apply a 2-opt exchange to each still-present intersecting pair; flag degenerate ones."""
    n = tour.shape[0]
    pos = np.empty(n, np.int64)
    for i in range(n):
        pos[tour[i]] = i
    fixes = 0
    for r in range(pairs.shape[0]):
        a, b, c, d, kind = pairs[r, 0], pairs[r, 1], pairs[r, 2], pairs[r, 3], pairs[r, 4]
        if kind == 3:
            stuck[b] = True  # spike at b: a-b-d turn straight back
            continue
        if not (_is_edge(tour, pos, a, b) and _is_edge(tour, pos, c, d)):
            continue  # an earlier exchange already replaced one of the edges
        if segments_intersect(p, a, b, c, d) == 0:
            continue
        if _collinear4(p, a, b, c, d):
            stuck[a] = True
            stuck[b] = True
            stuck[c] = True
            stuck[d] = True
            continue
        # orient both edges along the tour, then exchange {a,b},{c,d} -> {a,c},{b,d}
        if tour[(pos[a] + 1) % n] != b:
            a, b = b, a
        if tour[(pos[c] + 1) % n] != d:
            c, d = d, c
        move_2opt(tour, pos, a, b, c, d)
        fixes += 1
    return fixes


def uncross(
    points: np.ndarray,
    tour: np.ndarray,
    *,
    rng: np.random.Generator | int | None = None,
    verify: bool = True,
) -> UncrossResult:
    """Turn a closed tour into a simple polygon (Jordan curve) through the same points.

    Parameters
    ----------
    points : (N, 2) array_like
        Distinct points ``(x, y)``; they are snapped to the exact grid of
        :func:`chitrakar.curve.geometry.snap_to_grid` (a no-op for points already on it).
    tour : (N,) array_like of int
        A permutation of ``range(N)``.
    rng : numpy.random.Generator | int | None
        Seeds the nudges that break collinear degeneracies.
    verify : bool
        Check the result with ``shapely.is_ring`` and raise if it is not simple.

    Returns
    -------
    UncrossResult

    Raises
    ------
    GeometryError
        If the points are not distinct, or (never expected) the result fails verification.

    Examples
    --------
    >>> import numpy as np
    >>> pts = np.array([[0, 0], [1, 1], [1, 0], [0, 1]], float)  # a bow-tie
    >>> res = uncross(pts, np.arange(4))
    >>> res.tour.tolist(), res.fixes
    ([0, 2, 1, 3], 1)
    """
    rng = np.random.default_rng(rng)
    step = grid_step(points)
    snapped, integer = snap_to_grid(points, step)
    n = len(snapped)
    t = np.array(tour, dtype=np.int64, copy=True)
    if t.shape != (n,) or not np.array_equal(np.sort(t), np.arange(n)):
        raise GeometryError("tour must be a permutation of the point indices")
    if n < 3:
        raise GeometryError(f"a closed curve needs at least 3 points, got {n}")
    if len(np.unique(integer, axis=0)) != n:
        raise GeometryError("points must be distinct (see geometry.prepare_points)")
    original = integer.copy()
    found_first = -1
    fixes = 0
    nudged = np.zeros(n, bool)
    rounds = 0
    while True:
        rounds += 1
        if rounds > _MAX_ROUNDS:  # pragma: no cover - would mean a bug in the predicates
            raise GeometryError(f"crossings remain after {_MAX_ROUNDS} rounds")
        pairs = find_crossings(integer, t)
        if found_first < 0:
            found_first = len(pairs)
        if len(pairs) == 0:
            break
        stuck = np.zeros(n, np.bool_)
        fixes += _fix_pairs(integer, t, pairs, stuck)
        if stuck.any():
            _nudge(integer, np.flatnonzero(stuck), rng)
            nudged |= stuck
    points_out = integer.astype(np.float64) * step
    moved = np.hypot(*((integer - original) * step).T)
    if verify and not is_simple_closed(points_out[t]):
        raise GeometryError("internal error: the uncrossed curve failed the shapely check")
    return UncrossResult(
        points=points_out,
        tour=t,
        crossings_found=found_first,
        fixes=fixes,
        rounds=rounds,
        nudged=int(nudged.sum()),
        max_nudge_px=float(moved.max()) if n else 0.0,
    )


def _nudge(integer: np.ndarray, which: np.ndarray, rng: np.random.Generator) -> None:
    """Move the given vertices by a random offset of a few grid steps, keeping points distinct."""
    taken = {tuple(row) for row in integer.tolist()}
    for i in which.tolist():
        taken.discard(tuple(integer[i].tolist()))
        while True:
            offset = rng.integers(-_NUDGE, _NUDGE + 1, size=2)
            if offset.any():
                candidate = integer[i] + offset
                key = tuple(candidate.tolist())
                if key not in taken:
                    integer[i] = candidate
                    taken.add(key)
                    break


# --------------------------------------------------------------------------------------------
# the paper's Algorithm 2: intersections found on a raster (Bresenham lines), fixed by 2-opt


@njit(cache=True)
def _line_pixels(x0: int, y0: int, x1: int, y1: int, four: bool, out: np.ndarray) -> int:
    """Bresenham's line from (x0, y0) to (x1, y1) into ``out`` (rows x, y); returns the count.

    With ``four`` the line is 4-connected (a diagonal step becomes two axis steps).
    """
    dx = abs(x1 - x0)
    dy = -abs(y1 - y0)
    sx = 1 if x0 < x1 else -1
    sy = 1 if y0 < y1 else -1
    err = dx + dy
    x, y = x0, y0
    count = 0
    while True:
        if count < out.shape[0]:
            out[count, 0] = x
            out[count, 1] = y
        count += 1
        if x == x1 and y == y1:
            break
        e2 = 2 * err
        if four and e2 >= dy and e2 <= dx:
            # both axes would step: take them one at a time
            if abs(err + dy) < abs(err + dx):
                err += dy
                x += sx
            else:
                err += dx
                y += sy
            continue
        if e2 >= dy:
            err += dy
            x += sx
        if e2 <= dx:
            err += dx
            y += sy
    return count


@njit(cache=True)
def _raster_pass(cells, xy, tour, pos, owner, stamp_of, stamp, width, four, buf):
    """One pass of Algorithm 2 over the tour; returns the number of 2-opt fixes made."""
    n = tour.shape[0]
    fixes = 0
    for i in range(n):
        a = tour[i]
        b = tour[i + 1 if i + 1 < n else 0]
        count = _line_pixels(cells[a, 0], cells[a, 1], cells[b, 0], cells[b, 1], four, buf)
        count = min(count, buf.shape[0])
        hit = False
        for k in range(1, count):  # the first pixel is shared with the previous line
            cell = buf[k, 1] * width + buf[k, 0]
            if stamp_of[cell] != stamp:
                continue
            c = owner[cell, 0]
            d = owner[cell, 1]
            if c == a or c == b or d == a or d == b or not _is_edge(tour, pos, c, d):
                continue
            # an earlier line owns this pixel: 2-opt the two lines if that shortens the tour
            cc, dd = (c, d) if tour[(pos[c] + 1) % n] == d else (d, c)
            delta = (
                np.hypot(xy[a, 0] - xy[cc, 0], xy[a, 1] - xy[cc, 1])
                + np.hypot(xy[b, 0] - xy[dd, 0], xy[b, 1] - xy[dd, 1])
                - np.hypot(xy[a, 0] - xy[b, 0], xy[a, 1] - xy[b, 1])
                - np.hypot(xy[cc, 0] - xy[dd, 0], xy[cc, 1] - xy[dd, 1])
            )
            if delta < -1e-12:
                move_2opt(tour, pos, a, b, cc, dd)
                fixes += 1
                hit = True
                break
        if not hit:
            for k in range(count):
                cell = buf[k, 1] * width + buf[k, 0]
                stamp_of[cell] = stamp
                owner[cell, 0] = a
                owner[cell, 1] = b
    return fixes


def uncross_raster(
    points: np.ndarray,
    tour: np.ndarray,
    *,
    connectivity: int = 8,
    cells_per_px: float = 1.0,
    rng: np.random.Generator | int | None = None,
    max_passes: int = 1000,
) -> tuple[UncrossResult, RasterReport]:
    """The paper's intersection removal (Algorithm 2), finished by the exact method.

    Lines are drawn in tour order with Bresenham's algorithm on a raster of
    ``cells_per_px`` cells per pixel; a line that meets a pixel already drawn by an earlier,
    non-adjacent line is 2-opt exchanged with it (if that shortens the tour). Passes repeat
    until one finds nothing. Two lines can cross between pixel centres without sharing a
    pixel, so the raster test misses crossings; :func:`uncross` then removes what is left,
    and ``RasterReport.missed`` says how many crossings the raster method left behind.

    Parameters
    ----------
    connectivity : {8, 4}
        Bresenham lines with diagonal steps (8) or axis steps only (4).
    """
    if connectivity not in (4, 8):
        raise GeometryError(f"connectivity must be 4 or 8, got {connectivity}")
    snapped, _ = snap_to_grid(points)
    t = np.array(tour, dtype=np.int64, copy=True)
    n = len(snapped)
    if t.shape != (n,) or not np.array_equal(np.sort(t), np.arange(n)):
        raise GeometryError("tour must be a permutation of the point indices")
    origin = snapped.min(axis=0)
    cells = np.floor((snapped - origin) * cells_per_px).astype(np.int64)
    width = int(cells[:, 0].max()) + 1
    height = int(cells[:, 1].max()) + 1
    owner = np.zeros((width * height, 2), np.int64)
    stamp_of = np.zeros(width * height, np.int64)
    buf = np.empty((2 * (width + height) + 4, 2), np.int64)
    pos = np.empty(n, np.int64)
    pos[t] = np.arange(n)
    passes = fixes = 0
    for passes in range(1, max_passes + 1):
        found = _raster_pass(
            cells, snapped, t, pos, owner, stamp_of, passes, width, connectivity == 4, buf
        )
        fixes += found
        if found == 0:
            break
    exact = uncross(snapped, t, rng=rng)
    report = RasterReport(passes, fixes, exact.crossings_found, connectivity)
    return exact, report
