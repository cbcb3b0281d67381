"""Scratches: straight edges of a curve that run over the blank background, measured and repaired.

A closed tour through stipples that lie only on the person can still jump across the paper
where the person's outline is concave (from the side of the head down to the shoulder, past
the neck): a travelling-salesman local optimum that passes a narrow part of the person once
and comes back over the background. On paper that edge is a scratch no one asked for.

:func:`background_runs` measures, for every edge, the longest stretch of it outside the person
mask. :func:`repair_scratches` removes such edges from a tour: for each one it searches the
2-opt and sequential 3-opt moves that start by deleting it (the second passage through the
neck, in the example), under a cost that is the Euclidean length plus a heavy penalty per pixel
over the background, and applies the best. :func:`clear_scratches` then shortens the repaired
tour by the ordinary local search where that brings no scratch back. Every point stays on the
curve; the caller removes any crossing the moves made and verifies the curve again.
"""

from __future__ import annotations

import numpy as np

from .records import ScratchReport

#: Sampling step along an edge when measuring its run over the background (pixels).
SAMPLE_STEP = 0.25
#: An edge whose run over the background is longer than this share of the long side is a
#: scratch, and the repair tries to remove it (docs/decisions.md).
SCRATCH_SHARE = 0.01
#: Cost per pixel over the background, in pixels of ordinary length, during the repair.
PENALTY = 50.0


def background_runs(
    starts: np.ndarray, ends: np.ndarray, person: np.ndarray, *, step: float = SAMPLE_STEP
) -> np.ndarray:
    """Longest stretch of each segment ``starts[k] -> ends[k]`` outside ``person`` (pixels).

    Parameters
    ----------
    starts, ends : (M, 2) float ndarray
        Segment end points ``(x, y)`` in pixels (pixel ``(r, c)`` covers ``[c, c+1) x [r, r+1)``).
    person : (H, W) bool ndarray
        True on the person; everything else (and outside the image) is background.
    step : float
        Sampling step along each segment; the result is exact to about one step.

    Returns
    -------
    (M,) float64 ndarray

    Examples
    --------
    >>> import numpy as np
    >>> person = np.ones((10, 40), bool); person[:, 10:30] = False   # a 20 px gap
    >>> float(background_runs(np.array([[5.0, 5]]), np.array([[35.0, 5]]), person)[0])
    20.0
    """
    starts = np.asarray(starts, np.float64).reshape(-1, 2)
    ends = np.asarray(ends, np.float64).reshape(-1, 2)
    out = np.zeros(len(starts))
    if len(starts) == 0:
        return out
    length = np.hypot(*(ends - starts).T)
    count = np.maximum(np.ceil(length / step).astype(np.int64), 1) + 1  # samples per segment
    seg = np.repeat(np.arange(len(starts)), count)
    first = np.cumsum(count) - count
    t = (np.arange(int(count.sum())) - first[seg]) / (count - 1)[seg]
    xy = starts[seg] + t[:, None] * (ends - starts)[seg]
    h, w = person.shape
    col = np.floor(xy[:, 0]).astype(np.int64)
    row = np.floor(xy[:, 1]).astype(np.int64)
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    outside = ~inside
    outside[inside] = ~person[row[inside], col[inside]]
    # consecutive outside samples ending at each sample, counted from the last inside sample
    # or the segment's start, whichever is later
    index = np.arange(len(outside))
    last_inside = np.maximum.accumulate(np.where(outside, -1, index))
    run = np.where(outside, index - np.maximum(last_inside, first[seg] - 1), 0)
    samples = np.maximum.reduceat(run, first)  # every segment has at least two samples
    spacing = length / (count - 1)
    return np.minimum(samples * spacing, length)


def curve_runs(vertices: np.ndarray, person: np.ndarray) -> np.ndarray:
    """:func:`background_runs` of every edge of the closed curve through ``vertices``
    (the same sampling, by a compiled loop)."""
    from ._repair import curve_runs as kernel

    vertices = np.ascontiguousarray(vertices, np.float64)
    return np.asarray(kernel(vertices, np.ascontiguousarray(person, bool), SAMPLE_STEP))


def has_scratches(
    vertices: np.ndarray, person: np.ndarray, *, threshold_px: float | None = None
) -> bool:
    """Whether an edge of the closed curve runs over the background for more than
    ``threshold_px`` (by default :data:`SCRATCH_SHARE` of the long side)."""
    threshold = SCRATCH_SHARE * max(person.shape) if threshold_px is None else threshold_px
    return bool((curve_runs(vertices, person) > threshold).any())


def scratch_report(
    vertices: np.ndarray, person: np.ndarray, *, repaired: int = 0, polished: bool = True
) -> ScratchReport:
    """The :class:`ScratchReport` of the closed curve through ``vertices`` on ``person``."""
    vertices = np.asarray(vertices, np.float64)
    long_side = max(person.shape)
    threshold = SCRATCH_SHARE * long_side
    edges = np.hypot(*(np.roll(vertices, -1, axis=0) - vertices).T)
    runs = curve_runs(vertices, person)
    scratches = int(np.count_nonzero(runs > threshold))
    return ScratchReport(
        longest_edge_px=float(edges.max(initial=0.0)),
        longest_background_px=float(runs.max(initial=0.0)),
        long_side_px=int(long_side),
        scratches=scratches,
        threshold_px=float(threshold),
        repaired=repaired,
        polished=polished,
    )


#: Most partners tried for each end of a scratch (the nearest ones within its reach) ...
MAX_CANDIDATES = 1000
#: ... after the nearest this many.
NEAR_FIRST = 100
#: Most moves one repair applies.
MAX_MOVES = 64
#: The new partners of a scratch's ends are searched within this many times its length.
REACH = 3.0
#: A new edge may run over the background for at most this share of the scratch it replaces.
RELAX = 0.5


def repair_scratches(
    points: np.ndarray,
    tour: np.ndarray,
    person: np.ndarray,
    *,
    threshold_px: float | None = None,
    penalty: float = PENALTY,
) -> tuple[np.ndarray, int]:
    """Remove edges that run over the background from a tour, by 2-opt and 3-opt moves.

    Worst scratch first, the move of least cost (length plus ``penalty`` per pixel over the
    background) among those that delete it is applied if it lowers that cost. The new edges
    join each end of the scratch to one of its :data:`MAX_CANDIDATES` nearest points within
    :data:`REACH` times its length, and may run over the background for at most half of
    ``threshold_px`` or :data:`RELAX` of the scratch's own run (so a scratch out of a narrow
    dead end is pulled back move by move). The cost falls with every move, so the repair ends
    (after :data:`MAX_MOVES` at most); a scratch that no move improves is left (and counted by
    the caller's :func:`scratch_report`).

    Parameters
    ----------
    points : (N, 2) float ndarray
    tour : (N,) int ndarray
        A closed tour (a permutation of ``range(N)``).
    person : (H, W) bool ndarray
        True on the person.
    threshold_px : float, optional
        Runs over the background longer than this are scratches; by default
        :data:`SCRATCH_SHARE` of the long side.
    penalty : float
        Cost per pixel over the background.

    Returns
    -------
    tour : (N,) int64 ndarray
        The repaired tour (the same permutation when nothing needed repair).
    moves : int
        Moves applied.
    """
    from scipy import ndimage
    from scipy.spatial import cKDTree

    from . import _repair

    xy = np.ascontiguousarray(points, np.float64)
    tour = np.asarray(tour, np.int64)
    person = np.ascontiguousarray(person, bool)
    threshold = SCRATCH_SHARE * max(person.shape) if threshold_px is None else threshold_px
    tolerance = threshold / 2
    n = len(tour)
    tree: cKDTree | None = None
    stuck: set[tuple[int, int]] = set()
    moves = 0
    inside = outside = np.zeros((0, 0))
    while moves < MAX_MOVES:
        runs = curve_runs(xy[tour], person)
        worst = [
            int(i)
            for i in np.argsort(-runs, kind="stable")[: len(stuck) + 1]
            if runs[i] > threshold and _key(tour, int(i)) not in stuck
        ]
        if not worst:
            break
        i = worst[0]
        t1, t2 = int(tour[i]), int(tour[(i + 1) % n])
        path = np.roll(tour, -(i + 1))  # path[0] = t2 ... path[n - 1] = t1
        pos = np.empty(n, np.int64)
        pos[path] = np.arange(n)
        edge_runs = np.roll(runs, -(i + 1))[:-1]  # path edge p joins path[p], path[p + 1]
        edge_cost = np.hypot(*(xy[path[1:]] - xy[path[:-1]]).T) + penalty * edge_runs
        length = float(np.hypot(*(xy[t1] - xy[t2])))
        removed = length + penalty * float(runs[i])
        if tree is None:
            tree = cKDTree(xy)
            inside = ndimage.distance_transform_edt(person)
            outside = ndimage.distance_transform_edt(~person)
        reach = REACH * length
        # new edges may still cross the background, if less than half as far as the scratch:
        # a scratch out of a narrow dead end is pulled back by such moves until it is gone
        limit = max(tolerance, RELAX * float(runs[i]))
        us, cost_u = _partners(tree, xy, t2, (t1, t2), reach, person, penalty, limit)
        vs, cost_v = _partners(tree, xy, t1, (t1, t2), reach, person, penalty, limit)
        # the nearest partners first: their best move bounds (and so speeds up) the full search
        near = slice(0, NEAR_FIRST)
        found = _repair.best_move(
            xy, path, pos, edge_cost, person, inside, outside,
            us[near], cost_u[near], vs[near], cost_v[near],
            removed, penalty, limit, SAMPLE_STEP,
        )  # fmt: skip
        full = _repair.best_move(
            xy, path, pos, edge_cost, person, inside, outside, us, cost_u, vs, cost_v,
            removed, penalty, limit, SAMPLE_STEP, found[0],
        )  # fmt: skip
        _, kind, pu, pv = full if full[1] >= 0 else found
        if kind < 0:
            stuck.add(_key(tour, i))
            continue
        tour = _repair.apply_move(path, kind, pu, pv)
        moves += 1
    return tour, moves


def _key(tour: np.ndarray, i: int) -> tuple[int, int]:
    a, b = int(tour[i]), int(tour[(i + 1) % len(tour)])
    return (a, b) if a < b else (b, a)


def _partners(
    tree: object,
    xy: np.ndarray,
    end: int,
    exclude: tuple[int, int],
    radius: float,
    person: np.ndarray,
    penalty: float,
    tolerance: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Points that ``end`` may join instead (within ``radius``, nearly all on the person),
    nearest first, and the penalised cost of each new edge."""
    count = min(MAX_CANDIDATES + len(exclude), len(xy))
    dist, idx = tree.query(xy[end], k=count, distance_upper_bound=radius)  # type: ignore[attr-defined]
    found = np.isfinite(dist)
    idx = np.asarray(idx)[found]
    idx = idx[~np.isin(idx, exclude)].astype(np.int64)
    from ._repair import star_runs

    runs = star_runs(xy, end, idx, person, SAMPLE_STEP)
    ok = runs <= tolerance
    cost = np.hypot(*(xy[idx] - xy[end]).T) + penalty * runs
    return np.ascontiguousarray(idx[ok]), np.ascontiguousarray(cost[ok])


#: Rounds of repair and polish before the last repair is kept unpolished.
ROUNDS = 3


def clear_scratches(
    points: np.ndarray, tour: np.ndarray, person: np.ndarray, *, threshold_px: float | None = None
) -> tuple[np.ndarray, int, bool]:
    """:func:`repair_scratches`, then shorten the repaired tour by local search.

    The moves of the repair leave a few long edges on the person; the ordinary local search
    (:func:`chitrakar.curve.tour.local_search`) shortens them, but it measures plain length and may
    find its way back to an edge over the background. Then the repair runs again, at most
    :data:`ROUNDS` times; if the scratch keeps coming back, the best repaired tour (fewest
    scratches, then the shortest longest run, then the shortest) is kept without that
    polish: longer, with a few long edges on the person, but none over the background.

    Returns
    -------
    tour : (N,) int64 ndarray
    moves : int
        Repair moves applied in all rounds.
    polished : bool
        False when a repaired tour was kept without the local search.
    """
    from .tour import local_search

    threshold = SCRATCH_SHARE * max(person.shape) if threshold_px is None else threshold_px
    total = 0
    best: tuple[tuple[int, float, float], np.ndarray] | None = None
    for _ in range(ROUNDS):
        tour, moves = repair_scratches(points, tour, person, threshold_px=threshold)
        total += moves
        if moves == 0 and best is None:
            return tour, 0, True  # nothing to repair (or nothing that can be)
        runs = curve_runs(points[tour], person)
        key = (
            int(np.count_nonzero(runs > threshold)),
            float(runs.max()),
            float(np.hypot(*(points[np.roll(tour, -1)] - points[tour]).T).sum()),
        )
        if best is None or key < best[0]:
            best = (key, tour)
        polished = local_search(points, tour)
        if not (curve_runs(points[polished], person) > threshold).any():
            return polished, total, True
        tour = polished
    assert best is not None
    return best[1], total, False
