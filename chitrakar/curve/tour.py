"""Stage 5: a short closed travelling-salesman tour through the stipple points.

Coordinate-based heuristics only (no n x n matrix): greedy-edge construction on k-nearest
neighbour candidate edges, then 2-opt, Or-opt and 3-opt local search with neighbour lists and a
queue of "don't-look" bits (``ils``: then kicks, and a last pass of chained 3-opt moves), on an
array tour with a position index where every reversal takes the shorter side of the cycle.
Moves are judged on true Euclidean lengths; comparing squared lengths (as some TSP-art tools
do) is wrong and leaves crossings.

The quality solver ``lk`` follows Helsgaun's LKH where it counts: candidates by alpha-nearness
after a short Held-Karp ascent (:func:`alpha_neighbour_lists`), a first descent by chained
sequential 4-opt moves (:mod:`chitrakar.curve._kopt`), then kicks repaired with Lin-Kernighan flip
chains.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.spatial import cKDTree

from .._jit import njit
from ..errors import GeometryError
from ..params import DEFAULT_EFFORT, SOLVERS
from ._arraytour import (
    _find,
)
from ._search import _local_search, _perturb
from .candidates import DEFAULT_NEIGHBOURS, alpha_neighbour_lists, neighbour_lists
from .records import TourInfo

#: Flips in a Lin-Kernighan chain of the ``lk`` solver's kicks.
LK_DEPTH = 25
#: Edges in each move of the ``lk`` solver's first descent (sequential 4-opt; 5 is a little
#: shorter, and slower: docs/decisions.md).
LK_MOVE = 4
#: Longest chain of non-improving moves that first descent follows.
LK_CHAIN = 50
#: Longest segment a perturbation kick moves.
KICK_MAX_SEGMENT = 50
#: Longest reversal the repair after a kick may make.
KICK_MAX_REVERSAL = 1000
#: The ``ils`` solver's last pass: chained sequential 3-opt moves (:mod:`._kopt`) from every
#: city, with this breadth per level and chains of up to ``ILS_FINAL_CHAIN`` moves. The kicks
#: leave improving moves that only a chain of non-improving ones reaches: on the 10,000-point
#: demo photo it takes 0.4 % off for a third more tour time, where as much more time in kicks
#: takes 0.15 % off (docs/decisions.md). 0 turns the pass off.
ILS_FINAL_BREADTH = (5, 3, 3)
ILS_FINAL_CHAIN = 10
_LOG_SIZE = 1 << 14


# --------------------------------------------------------------------------------------------
# construction: greedy edge matching on candidate edges, repeated on fragment endpoints


@njit(cache=True)
def _greedy_add(
    ei: np.ndarray, ej: np.ndarray, adj: np.ndarray, deg: np.ndarray, parent: np.ndarray
) -> int:
    """Add candidate edges (already sorted by length) that keep every fragment a path."""
    added = 0
    for k in range(ei.shape[0]):
        i = ei[k]
        j = ej[k]
        if deg[i] >= 2 or deg[j] >= 2:
            continue
        ri = _find(parent, i)
        rj = _find(parent, j)
        if ri == rj:
            continue
        parent[ri] = rj
        adj[i, deg[i]] = j
        deg[i] += 1
        adj[j, deg[j]] = i
        deg[j] += 1
        added += 1
    return added


@njit(cache=True)
def _walk(adj: np.ndarray, deg: np.ndarray) -> np.ndarray:
    """Order of a Hamiltonian path given as adjacency, starting at one of its ends."""
    n = adj.shape[0]
    start = 0
    for i in range(n):
        if deg[i] < 2:
            start = i
            break
    tour = np.empty(n, np.int64)
    prev = -1
    cur = start
    for k in range(n):
        tour[k] = cur
        nxt = adj[cur, 0]
        if nxt == prev or nxt == -1:
            nxt = adj[cur, 1]
        prev = cur
        cur = nxt
    return tour


def greedy_tour(
    points: np.ndarray, k: int = DEFAULT_NEIGHBOURS, *, neighbours: np.ndarray | None = None
) -> np.ndarray:
    """Greedy-edge construction: shortest candidate edges first, fragments joined by rounds.

    Each round takes the fragment endpoints, finds their nearest endpoints with a KD-tree and
    adds the shortest admissible joins; rounds repeat (with wider searches when needed) until
    one Hamiltonian path is left, which closes into the tour. ``neighbours`` (from
    :func:`neighbour_lists`) saves computing the candidate lists again.
    """
    n = len(points)
    adj = -np.ones((n, 2), np.int64)
    deg = np.zeros(n, np.int64)
    parent = np.arange(n, dtype=np.int64)
    nb = neighbour_lists(points, k) if neighbours is None else neighbours
    ei = np.repeat(np.arange(n, dtype=np.int64), nb.shape[1])
    ej = nb.ravel()
    keep = ei < ej
    ei, ej = ei[keep], ej[keep]
    d = np.sqrt(((points[ei] - points[ej]) ** 2).sum(axis=1))
    order = np.argsort(d, kind="stable")
    _greedy_add(ei[order], ej[order], adj, deg, parent)
    search = 8
    while True:
        ends = np.flatnonzero(deg < 2)
        roots = np.array([_find(parent, int(i)) for i in ends], dtype=np.int64)
        if len(np.unique(roots)) <= 1:
            break
        kk = min(search, len(ends) - 1)
        dist, idx = cKDTree(points[ends]).query(points[ends], k=kk + 1)
        dist = np.asarray(dist).reshape(len(ends), kk + 1)[:, 1:]
        idx = np.asarray(idx).reshape(len(ends), kk + 1)[:, 1:]
        ci = np.repeat(ends, kk)
        cj = ends[idx.ravel()]
        cd = dist.ravel()
        keep = (ci < cj) & (roots.repeat(kk) != roots[idx.ravel()])
        order = np.argsort(cd[keep], kind="stable")
        added = _greedy_add(ci[keep][order], cj[keep][order], adj, deg, parent)
        if added == 0:
            search *= 2
    return _walk(adj, deg)


# --------------------------------------------------------------------------------------------
# local search: 2-opt + Or-opt on an array tour with position index


def local_search(
    points: np.ndarray,
    tour: np.ndarray,
    *,
    neighbours: np.ndarray | None = None,
    or_opt: int = 3,
    three_opt: bool = True,
    lk_depth: int = 0,
    max_moves: int | None = None,
    max_passes: int = 10,
) -> np.ndarray:
    """Improve a closed tour with 2-opt and Or-opt moves until no candidate move helps.

    Parameters
    ----------
    points : (N, 2) float array
    tour : (N,) int array
        Initial tour (not modified).
    neighbours : (N, k) int array, optional
        Candidate lists; by default :func:`neighbour_lists`.
    or_opt : int
        Longest segment Or-opt may move (0 disables Or-opt).
    three_opt : bool
        Also try sequential 3-opt moves (Lin-Kernighan depth 3).
    lk_depth : int
        Also try Lin-Kernighan chains of up to this many flips (0: off).
    max_moves : int, optional
        Stop after this many improving moves (default: no limit).
    max_passes : int
        Don't-look bits can hide a few improving moves (neighbour lists are not symmetric),
        so the search restarts with every city queued until a pass finds nothing, at most
        this many times.

    Returns
    -------
    (N,) int64 ndarray
        The improved tour.
    """
    xy = np.ascontiguousarray(points, dtype=np.float64)
    if neighbours is None:
        neighbours = neighbour_lists(xy)
    t = np.array(tour, dtype=np.int64, copy=True)
    if len(t) < 4:
        return t
    budget = max_moves or 2**62
    neighbours = np.ascontiguousarray(neighbours)
    for _ in range(max_passes):
        moves = _local_search(xy, neighbours, t, or_opt, budget, three_opt, lk_depth or None)
        budget -= moves
        if moves == 0 or budget <= 0:
            break
    return t


def perturb(
    points: np.ndarray,
    tour: np.ndarray,
    *,
    kicks: int | None = None,
    time_budget: float | None = None,
    rng: np.random.Generator | int | None = None,
    neighbours: np.ndarray | None = None,
    or_opt: int = 3,
    three_opt: bool = True,
    lk_depth: int = 0,
    max_segment: int = KICK_MAX_SEGMENT,
    max_reversal: int = KICK_MAX_REVERSAL,
) -> tuple[np.ndarray, int, int]:
    """Iterated local search on a 2-opt/Or-opt-optimal tour: random segment-exchange kicks.

    Parameters
    ----------
    kicks : int, optional
        Number of kicks (reproducible for a given ``rng``).
    time_budget : float, optional
        Instead of (or as well as) ``kicks``: stop after this many seconds. Not reproducible
        by itself; the returned count replays it exactly as ``kicks``.
    max_segment : int
        Longest segment a kick moves.
    max_reversal : int
        Repairs after a kick skip moves that reverse more than this many cities: kicks are
        local, and on an array tour one long reversal costs more than thousands of kicks.

    Returns
    -------
    tour : (N,) int64 ndarray
    kicks_done : int
    kicks_kept : int
    """
    if kicks is None and time_budget is None:
        raise ValueError("give kicks, time_budget or both")
    rng = np.random.default_rng(rng)
    xy = np.ascontiguousarray(points, dtype=np.float64)
    n = len(xy)
    t = np.array(tour, dtype=np.int64, copy=True)
    seg = max(1, min(max_segment, n // 8))
    if n < 8:
        return t, 0, 0
    if neighbours is None:
        neighbours = neighbour_lists(xy)
    neighbours = np.ascontiguousarray(neighbours)
    limit = kicks if kicks is not None else 2**62
    deadline = None if time_budget is None else time.perf_counter() + time_budget
    # kicks are drawn in blocks of a fixed size, so that the random stream (and so the tour)
    # does not depend on where a time budget ran out; with a budget, a block runs in pieces
    # with a look at the clock in between (a block takes up to 0.5 s at 100,000 points)
    block = max(1000, n // 10)
    piece = block if deadline is None else max(50, block // 20)
    done = kept = 0
    out_of_time = time_budget is not None and time_budget <= 0
    while done < limit and not out_of_time:
        lengths = rng.integers(1, seg + 1, (block, 3))
        plan = np.column_stack([rng.integers(0, n, block), lengths])
        for first in range(0, min(block, limit - done), piece):
            size = min(piece, block - first, limit - done)
            k, _ = _perturb(
                xy,
                neighbours,
                t,
                or_opt,
                plan[first : first + size],
                _LOG_SIZE,
                max_reversal,
                three_opt,
                lk_depth or None,
            )
            done += size
            kept += int(k)
            if deadline is not None and time.perf_counter() >= deadline:
                out_of_time = True
                break
    return t, done, kept


def _solve(
    points: np.ndarray,
    rng: np.random.Generator,
    *,
    solver: str,
    kicks: int,
    time_budget: float | None,
) -> tuple[np.ndarray, TourInfo]:
    timings: dict[str, float] = {}
    start = began = time.perf_counter()
    nb_points = neighbour_lists(points)
    first = greedy_tour(points, neighbours=nb_points)
    if solver == "lk":
        closed = points[np.append(first, first[0])]  # in all the points' axes (a lifted tour)
        greedy_length = float(np.sqrt((np.diff(closed, axis=0) ** 2).sum(axis=1)).sum())
        nb_points = alpha_neighbour_lists(points, tour_length=greedy_length)
    # renumber cities along the first tour: neighbours in the tour become neighbours in
    # memory, which makes the local search about 30 % faster at 100k points
    xy = np.ascontiguousarray(points[first])
    rank = np.empty(len(first), np.int64)
    rank[first] = np.arange(len(first))
    nb = np.ascontiguousarray(rank[nb_points[first]])  # the same lists, renumbered
    local = np.arange(len(xy), dtype=np.int64)
    timings["construction"] = time.perf_counter() - start
    three_opt = solver != "greedy-2opt"
    lk_depth = LK_DEPTH if solver == "lk" else 0
    start = time.perf_counter()
    if solver == "lk":
        from ._kopt import kopt_descent

        kopt_descent(xy, nb, local, LK_MOVE, np.full(LK_MOVE, nb.shape[1]), LK_CHAIN)
    else:
        local = local_search(xy, local, neighbours=nb, three_opt=three_opt)
    timings["local_search"] = time.perf_counter() - start
    done = kept = 0
    if kicks > 0 or time_budget is not None:
        start = time.perf_counter()
        local, done, kept = perturb(
            xy,
            local,
            kicks=kicks if time_budget is None else None,
            # the budget covers the whole solve: construction and first descent included
            time_budget=None if time_budget is None else max(0.0, began + time_budget - start),
            rng=rng,
            neighbours=nb,
            three_opt=three_opt,
            lk_depth=lk_depth,
        )
        timings["perturbation"] = time.perf_counter() - start
    if solver == "ils" and ILS_FINAL_CHAIN > 0:
        from ._kopt import kopt_descent

        start = time.perf_counter()
        breadth = np.array(ILS_FINAL_BREADTH, np.int64)
        kopt_descent(xy, nb, local, len(ILS_FINAL_BREADTH), breadth, ILS_FINAL_CHAIN)
        timings["final_3opt"] = time.perf_counter() - start
    info = TourInfo(solver, done, kept, {k: round(v, 4) for k, v in timings.items()})
    return first[local], info


def solve_tour(
    points: np.ndarray,
    *,
    solver: str = "ils",
    effort: float = DEFAULT_EFFORT,
    time_budget: float | None = None,
    rng: np.random.Generator | int | None = None,
    lift: np.ndarray | None = None,
) -> np.ndarray:
    """A short closed tour through ``points``.

    Parameters
    ----------
    points : (N, 2) array_like
        Distinct points ``(x, y)``, N >= 3.
    solver : str
        Name of a heuristic in :data:`SOLVERS`.
    effort : float
        For ``ils`` and ``lk``: kicks per point (reproducible for a given ``rng``).
    time_budget : float, optional
        For ``ils`` and ``lk``: kick until this many seconds have passed instead (quality
        mode; not reproducible by itself, but the kicks done replay it through ``effort``).
    rng : numpy.random.Generator | int | None
        Randomness of the kicks.
    lift : (N,) array_like, optional
        A third coordinate of each point (pixels): the tour is made short in
        ``(x, y, lift)``, so it runs along the level lines of the lift rather than across
        them (:func:`chitrakar.curve.draw_curve` lifts the points by the tone). The tour is
        still a tour of the points in the plane, where it may cross itself.

    Returns
    -------
    (N,) int64 ndarray
        A permutation of ``range(N)``; the tour is closed implicitly.

    Examples
    --------
    >>> import numpy as np
    >>> pts = np.random.default_rng(0).random((200, 2))
    >>> sorted(solve_tour(pts, rng=0)) == list(range(200))
    True
    """
    return solve_tour_info(
        points, solver=solver, effort=effort, time_budget=time_budget, rng=rng, lift=lift
    )[0]


def solve_tour_info(
    points: np.ndarray,
    *,
    solver: str = "ils",
    effort: float = DEFAULT_EFFORT,
    time_budget: float | None = None,
    rng: np.random.Generator | int | None = None,
    lift: np.ndarray | None = None,
) -> tuple[np.ndarray, TourInfo]:
    """:func:`solve_tour`, also returning a :class:`TourInfo` (kicks done, stage times)."""
    xy = np.ascontiguousarray(points, dtype=np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise GeometryError(f"points must have shape (N, 2), got {xy.shape}")
    if lift is not None:
        z = np.asarray(lift, dtype=np.float64)
        if z.shape != (len(xy),) or not np.isfinite(z).all():
            raise GeometryError(f"lift must be {len(xy)} finite numbers, got shape {z.shape}")
        xy = np.ascontiguousarray(np.column_stack([xy, z]))
    if len(xy) < 3:
        raise GeometryError(f"a tour needs at least 3 points, got {len(xy)}")
    if solver not in SOLVERS:
        raise GeometryError(f"unknown tour solver {solver!r}; choose from {sorted(SOLVERS)}")
    if effort < 0 or (time_budget is not None and time_budget < 0):
        raise GeometryError("effort and time budget must not be negative")
    kicks = round(effort * len(xy)) if solver != "greedy-2opt" else 0
    budget = time_budget if solver != "greedy-2opt" else None
    return _solve(xy, np.random.default_rng(rng), solver=solver, kicks=kicks, time_budget=budget)
