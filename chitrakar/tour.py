"""Stage 5: a short closed travelling-salesman tour through the stipple points.

Coordinate-based heuristics only (no n x n matrix): greedy-edge construction on k-nearest
neighbour candidate edges, then 2-opt and Or-opt local search with neighbour lists and a
queue of "don't-look" bits, on an array tour with a position index where every reversal takes
the shorter side of the cycle. Moves are judged on true Euclidean lengths; comparing squared
lengths (as some TSP-art tools do) is wrong and leaves crossings.

The quality solver ``lk`` follows Helsgaun's LKH where it counts: candidates by alpha-nearness
after a short Held-Karp ascent (:func:`alpha_neighbour_lists`), a first descent by chained
sequential 4-opt moves (:mod:`chitrakar._kopt`), then kicks repaired with Lin-Kernighan flip
chains.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.spatial import Delaunay, QhullError, cKDTree

from ._jit import njit
from .curve import DEFAULT_EFFORT, SOLVERS, TourInfo
from .errors import GeometryError

#: Candidate neighbours per point for the local search.
DEFAULT_NEIGHBOURS = 10
#: Flips in a Lin-Kernighan chain of the ``lk`` solver's kicks.
LK_DEPTH = 25
#: Alpha-nearness candidates per point for the ``lk`` solver (LKH's default is 5 as well) ...
LK_CANDIDATES = 5
#: ... chosen among this many nearest points ...
ALPHA_POOL = 16
#: ... after this many Held-Karp subgradient steps (60 measured as good as 300 here).
ASCENT_STEPS = 60
#: The ascent aims at this share of a greedy tour's length (greedy tours are 14-20 % longer
#: than optimal ones).
TARGET_SHARE = 0.88
#: Edges in each move of the ``lk`` solver's first descent (sequential 4-opt; 5 is shorter
#: still but takes three times as long).
LK_MOVE = 4
#: Longest chain of non-improving moves that first descent follows.
LK_CHAIN = 50
#: Longest segment a perturbation kick moves.
KICK_MAX_SEGMENT = 50
#: Longest reversal the repair after a kick may make.
KICK_MAX_REVERSAL = 1000
_LOG_SIZE = 1 << 14
#: Alternatives tried for the first step of a Lin-Kernighan chain (5 was measured: twice the
#: time per kick for no better tour at equal time).
_LK_BREADTH = 1
_EPS = 1e-10


def neighbour_lists(points: np.ndarray, k: int = DEFAULT_NEIGHBOURS) -> np.ndarray:
    """The ``k`` nearest other points of each point, nearest first, as an ``(N, k)`` int64 array."""
    n = len(points)
    k = max(1, min(k, n - 1))
    _, idx = cKDTree(points).query(points, k=k + 1)
    idx = np.asarray(idx, dtype=np.int64).reshape(n, k + 1)
    # the point itself is usually column 0, but not always when points coincide in distance
    cand = np.empty((n, k), np.int64)
    self_first = idx[:, 0] == np.arange(n)
    cand[self_first] = idx[self_first, 1:]
    for i in np.flatnonzero(~self_first):
        row = idx[i][idx[i] != i]
        cand[i] = row[:k]
    return cand


def delaunay_edges(points: np.ndarray, near: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The edges (ea[i], eb[i]), ea < eb, of the Delaunay triangulation of ``points``.

    Points Qhull leaves out of the triangulation are joined to their 3 first ``near``
    neighbours (from :func:`neighbour_lists`), so the graph stays connected. Raises
    ``QhullError`` when there is no triangulation (all points on a line).
    """
    triangles = Delaunay(points)
    s = triangles.simplices
    pairs = [s[:, [0, 1]], s[:, [1, 2]], s[:, [0, 2]]]
    if len(triangles.coplanar):
        left = triangles.coplanar[:, 0]
        pairs.append(np.column_stack([left.repeat(3), near[left, :3].ravel()]))
    edges = np.unique(np.sort(np.concatenate(pairs), axis=1), axis=0).astype(np.int64)
    return np.ascontiguousarray(edges[:, 0]), np.ascontiguousarray(edges[:, 1])


def alpha_neighbour_lists(
    points: np.ndarray,
    k: int = LK_CANDIDATES,
    *,
    pool: int = ALPHA_POOL,
    ascent_steps: int = ASCENT_STEPS,
    tour_length: float | None = None,
) -> np.ndarray:
    """Alpha-nearness candidates (Helsgaun's, as in LKH), nearest first, ``(N, k)`` int64.

    alpha(i, j) is how much longer the cheapest spanning tree that must contain the edge
    (i, j) is than the cheapest spanning tree, under the costs d(i, j) + pi_i + pi_j with node
    penalties pi from a short Held-Karp subgradient ascent. The edges of good tours are far
    more often among a point's few smallest-alpha edges than among its few nearest ones (LKH-3
    itself ends 2 % longer with 5 nearest neighbours instead). The graph is the Delaunay
    triangulation, which holds a minimum spanning tree.

    Parameters
    ----------
    points : (N, 2) float array
    k : int
        Candidates per point.
    pool : int
        They are the ``k`` of smallest alpha among this many nearest points, returned nearest
        first as :func:`neighbour_lists` are (the searches stop at the first one too far).
    ascent_steps : int
        Subgradient steps.
    tour_length : float, optional
        Length of a tour through the points (a greedy one): the ascent aims at
        ``TARGET_SHARE`` of it. Default: 1.1 x the minimum spanning tree.

    Returns
    -------
    (N, k) int64 ndarray
        :func:`neighbour_lists` instead for fewer than 8 points, points on one line, or a
        graph that is not connected.
    """
    from . import _kopt

    xy = np.ascontiguousarray(points, dtype=np.float64)
    n = len(xy)
    k = max(1, min(k, n - 1))
    if n < 8:
        return neighbour_lists(xy, k)
    near = neighbour_lists(xy, max(k, min(pool, n - 1)))
    try:
        ea, eb = delaunay_edges(xy[:, :2], near)  # of the plane (a lifted tour's too)
    except QhullError:  # all points on a line
        return neighbour_lists(xy, k)
    target = 0.0 if tour_length is None else TARGET_SHARE * tour_length
    pi = _kopt.held_karp_ascent(xy, ea, eb, max(1, ascent_steps), target)
    if len(pi) == 0:
        return neighbour_lists(xy, k)
    alpha = _kopt.alpha_values(xy, pi, ea, eb, near)
    # smallest alpha first (distance breaks ties: near is nearest first and the sort stable)
    chosen = np.take_along_axis(near, np.argsort(alpha, axis=1, kind="stable")[:, :k], axis=1)
    dist = np.sqrt(((xy[chosen] - xy[:, None, :]) ** 2).sum(axis=2))
    return np.ascontiguousarray(np.take_along_axis(chosen, np.argsort(dist, axis=1), axis=1))


# --------------------------------------------------------------------------------------------
# construction: greedy edge matching on candidate edges, repeated on fragment endpoints


@njit(cache=True)
def _find(parent: np.ndarray, i: int) -> int:
    root = i
    while parent[root] != root:
        root = parent[root]
    while parent[i] != root:
        nxt = parent[i]
        parent[i] = root
        i = nxt
    return root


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


@njit(cache=True)
def _d(xy: np.ndarray, i: int, j: int) -> float:
    dx = xy[i, 0] - xy[j, 0]
    dy = xy[i, 1] - xy[j, 1]
    s = dx * dx + dy * dy
    for k in range(2, xy.shape[1]):  # a lifted tour (solve_tour's ``lift``): a third axis
        dz = xy[i, k] - xy[j, k]
        s += dz * dz
    return np.sqrt(s)


@njit(cache=True)
def _reverse(tour: np.ndarray, pos: np.ndarray, i: int, j: int, log: np.ndarray) -> None:
    """Reverse tour positions i..j (inclusive, cyclic forward), or the complement if shorter.

    Reversing the same (i, j) again restores the tour, so ``log`` (row 0 holds the count;
    a negative count disables logging) lets a rejected perturbation be undone.
    """
    n = tour.shape[0]
    if log[0, 0] >= 0:
        k = log[0, 0] + 1
        if k < log.shape[0]:
            log[k, 0] = i
            log[k, 1] = j
            log[0, 0] = k
        else:
            log[0, 1] = 1  # overflow: this change cannot be undone
    inner = (j - i) % n + 1
    if 2 * inner > n:
        i, j = (j + 1) % n, (i - 1) % n
        inner = n - inner
    for _ in range(inner // 2):
        a = tour[i]
        b = tour[j]
        tour[i] = b
        pos[b] = i
        tour[j] = a
        pos[a] = j
        i += 1
        if i == n:
            i = 0
        j -= 1
        if j < 0:
            j = n - 1


@njit(cache=True)
def _no_log() -> np.ndarray:
    log = np.zeros((1, 2), np.int64)
    log[0, 0] = -1
    return log


@njit(cache=True)
def _move_2opt(tour, pos, x1, x2, y1, y2, log):
    n = tour.shape[0]
    if tour[_mod(pos[x1] + 1, n)] != x2:
        x1, x2, y1, y2 = x2, x1, y2, y1
    _reverse(tour, pos, pos[x2], pos[y1], log)


@njit(cache=True)
def move_2opt(tour: np.ndarray, pos: np.ndarray, x1: int, x2: int, y1: int, y2: int) -> None:
    """Replace tour edges {x1,x2} and {y1,y2} by {x1,y1} and {x2,y2}.

    Needs x2 to follow x1 in the same direction as y2 follows y1 (whatever the tour's current
    orientation is), which is what makes the exchange keep a single cycle.
    """
    _move_2opt(tour, pos, x1, x2, y1, y2, _no_log())


@njit(cache=True)
def _mod(i: int, n: int) -> int:
    """i mod n for -n <= i < 2n, without a division."""
    if i >= n:
        return i - n
    if i < 0:
        return i + n
    return i


@njit(cache=True)
def _succ(tour: np.ndarray, pos: np.ndarray, c: int) -> int:
    p = pos[c] + 1
    if p == tour.shape[0]:
        p = 0
    return tour[p]


@njit(cache=True)
def _pred(tour: np.ndarray, pos: np.ndarray, c: int) -> int:
    p = pos[c] - 1
    if p < 0:
        p = tour.shape[0] - 1
    return tour[p]


@njit(cache=True)
def _push(queue: np.ndarray, inq: np.ndarray, state: np.ndarray, c: int) -> None:
    """Append c to the circular work queue (state = [head, tail, size]) unless queued."""
    if not inq[c]:
        inq[c] = True
        queue[state[1]] = c
        state[1] += 1
        if state[1] == queue.shape[0]:
            state[1] = 0
        state[2] += 1


@njit(cache=True)
def _pop(queue: np.ndarray, inq: np.ndarray, state: np.ndarray) -> int:
    """Take the oldest city off the work queue (which must not be empty)."""
    c = queue[state[0]]
    state[0] += 1
    if state[0] == queue.shape[0]:
        state[0] = 0
    state[2] -= 1
    inq[c] = False
    return c


@njit(cache=True)
def _new_queue(tour: np.ndarray, fill: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An empty work queue (queue, in-queue flags, state), or one holding every city in
    tour order when ``fill`` (every don't-look bit off)."""
    n = tour.shape[0]
    queue = np.empty(n, np.int64)
    inq = np.zeros(n, np.bool_)
    state = np.zeros(3, np.int64)
    if fill:
        for i in range(n):
            _push(queue, inq, state, tour[i])
    return queue, inq, state


@njit(cache=True)
def _try_2opt(xy, neigh, tour, pos, a, log, changed, max_rev):
    """First improving 2-opt move for city a (both tour directions).

    Moves whose reversal (its shorter side) exceeds ``max_rev`` cities are skipped. Writes the
    changed cities into ``changed`` and returns (count, length change).
    """
    n = tour.shape[0]
    for direction in range(2):
        b = _succ(tour, pos, a) if direction == 0 else _pred(tour, pos, a)
        dab = _d(xy, a, b)
        for k in range(neigh.shape[1]):
            c = neigh[a, k]
            dac = _d(xy, a, c)
            if dab - dac <= _EPS:
                break
            dd = _succ(tour, pos, c) if direction == 0 else _pred(tour, pos, c)
            if c == b or dd == a:
                continue
            if max_rev < n:
                span = _mod(pos[c] - pos[a], n)
                if min(span, n - span) > max_rev:
                    continue
            delta = dac + _d(xy, b, dd) - dab - _d(xy, c, dd)
            if delta < -_EPS:
                _move_2opt(tour, pos, a, b, c, dd, log)
                changed[0] = a
                changed[1] = b
                changed[2] = c
                changed[3] = dd
                return 4, delta
    return 0, 0.0


@njit(cache=True)
def _mark6(changed: np.ndarray, a: int, b: int, c: int, d: int, e: int, f: int) -> None:
    """Record the six cities whose edges a 3-opt or Or-opt move changed."""
    changed[0] = a
    changed[1] = b
    changed[2] = c
    changed[3] = d
    changed[4] = e
    changed[5] = f


@njit(cache=True)
def _try_oropt(xy, neigh, tour, pos, a, max_len, log, changed, max_rev):
    """Move a segment of 1..max_len cities that starts or ends at a next to a neighbour of a."""
    n = tour.shape[0]
    for length in range(1, max_len + 1):
        if n < length + 3:
            break
        for end in range(2):
            if end == 0:
                s1 = a
                s2 = tour[_mod(pos[a] + length - 1, n)]
            else:
                s2 = a
                s1 = tour[_mod(pos[a] - length + 1, n)]
            p = _pred(tour, pos, s1)
            nx = _succ(tour, pos, s2)
            gain_remove = _d(xy, p, s1) + _d(xy, s2, nx) - _d(xy, p, nx)
            if gain_remove <= _EPS:
                continue
            start = pos[s1]
            for k in range(neigh.shape[1]):
                c = neigh[a, k]
                if _d(xy, a, c) >= gain_remove:
                    break
                if _mod(pos[c] - start, n) < length:
                    continue
                if max_rev < n:
                    span = _mod(pos[c] - start, n)
                    if min(span, n - span) > max_rev:
                        continue
                for side in range(2):
                    if side == 0:
                        u = c
                        v = _succ(tour, pos, c)
                    else:
                        u = _pred(tour, pos, c)
                        v = c
                    if _mod(pos[u] - start, n) < length or _mod(pos[v] - start, n) < length:
                        continue
                    duv = _d(xy, u, v)
                    add_fwd = _d(xy, u, s1) + _d(xy, s2, v) - duv
                    add_rev = _d(xy, u, s2) + _d(xy, s1, v) - duv
                    add = min(add_fwd, add_rev)
                    if gain_remove - add > _EPS:
                        # p s1..s2 nx ... u v  ->  p nx ... u s2..s1 v  (two 2-opt moves)
                        _move_2opt(tour, pos, p, s1, u, v, log)
                        _move_2opt(tour, pos, p, u, nx, s2, log)
                        if add_fwd < add_rev and s1 != s2:
                            _move_2opt(tour, pos, u, s2, s1, v, log)
                        _mark6(changed, p, nx, s1, s2, u, v)
                        return 6, add - gain_remove
    return 0, 0.0


@njit(cache=True)
def _step(tour: np.ndarray, pos: np.ndarray, c: int, forward: bool) -> int:
    return _succ(tour, pos, c) if forward else _pred(tour, pos, c)


@njit(cache=True)
def _try_3opt(xy, neigh, tour, pos, t1, log, changed, max_rev):
    """First improving sequential 3-opt move from t1 (Lin-Kernighan notation, depth 3).

    Remove (t1,t2), add (t2,t3) with t3 a neighbour of t2, remove (t3,t4), add (t4,t5) with t5
    a neighbour of t4, remove (t5,t6), close with (t6,t1); every partial gain must stay
    positive. Covers both t4 choices: t4 before t3 (the 2-opt-closable case, continued one
    level deeper) and t4 after t3 (pure 3-opt: segment t2..t3 reinserted between t4 and t1).
    """
    n = tour.shape[0]
    for direction in range(2):
        fwd = direction == 0
        t2 = _step(tour, pos, t1, fwd)
        d12 = _d(xy, t1, t2)
        p2 = pos[t2]
        for k3 in range(neigh.shape[1]):
            t3 = neigh[t2, k3]
            g1 = d12 - _d(xy, t2, t3)
            if g1 <= _EPS:
                break
            if t3 == t1:
                continue
            r3 = _mod(pos[t3] - p2, n) if fwd else _mod(p2 - pos[t3], n)
            for closable in range(2):
                t4 = _step(tour, pos, t3, not fwd) if closable == 1 else _step(tour, pos, t3, fwd)
                if t4 == t2 or t4 == t1:
                    continue
                r4 = _mod(pos[t4] - p2, n) if fwd else _mod(p2 - pos[t4], n)
                if max_rev < n and min(r4, n - r4) > max_rev:
                    continue
                g1b = g1 + _d(xy, t3, t4)
                for k5 in range(neigh.shape[1]):
                    t5 = neigh[t4, k5]
                    g2 = g1b - _d(xy, t4, t5)
                    if g2 <= _EPS:
                        break
                    if t5 == t3 or t5 == t1:
                        continue
                    r5 = _mod(pos[t5] - p2, n) if fwd else _mod(p2 - pos[t5], n)
                    if closable == 1:
                        # path t4 -> (back to) t2 -> t3 -> ... -> t1; t6 lies towards t4
                        if r5 <= r4:
                            t6 = _step(tour, pos, t5, fwd)
                        else:
                            t6 = _step(tour, pos, t5, not fwd)
                        if t6 == t1 or t6 == t4:
                            continue
                        gain = g2 + _d(xy, t5, t6) - _d(xy, t6, t1)
                        if gain > _EPS:
                            _move_2opt(tour, pos, t1, t2, t4, t3, log)
                            _move_2opt(tour, pos, t1, t4, t6, t5, log)
                            _mark6(changed, t1, t2, t3, t4, t5, t6)
                            return 6, -gain
                    else:
                        # t5 must lie in the segment t2..t3 cut loose by the first two removals
                        if r5 > r3:
                            continue
                        for side in range(2):
                            after = side == 0
                            if (after and t5 == t3) or (not after and t5 == t2):
                                continue
                            t6 = _step(tour, pos, t5, fwd if after else not fwd)
                            gain = g2 + _d(xy, t5, t6) - _d(xy, t6, t1)
                            if gain <= _EPS:
                                continue
                            if after:
                                # t1 [t2..t5][t6..t3] t4 -> t1 [t6..t3][t2..t5] t4
                                _move_2opt(tour, pos, t1, t2, t3, t4, log)
                                _move_2opt(tour, pos, t1, t3, t6, t5, log)
                                _move_2opt(tour, pos, t3, t5, t2, t4, log)
                            else:
                                # t1 [t2..t6][t5..t3] t4 -> t1 [t6..t2][t3..t5] t4
                                _move_2opt(tour, pos, t1, t2, t6, t5, log)
                                _move_2opt(tour, pos, t2, t5, t3, t4, log)
                            _mark6(changed, t1, t2, t3, t4, t5, t6)
                            return 6, -gain
    return 0, 0.0


@njit(cache=True)
def _rollback(tour: np.ndarray, pos: np.ndarray, log: np.ndarray, mark: int) -> None:
    """Undo the reversals logged after ``mark``."""
    for k in range(log[0, 0], mark, -1):
        _reverse(tour, pos, log[k, 0], log[k, 1], _no_log())
    log[0, 0] = mark


@njit(cache=True)
def _hand_over(log: np.ndarray, own: np.ndarray, count: int) -> None:
    """Append the first ``count`` reversals of a move's own log to the caller's undo log.

    A move that logs its trial reversals separately (to roll back to its best point) hands
    the ones it keeps on; when ``log`` is full it is marked as overflowed (row 0, column 1).
    """
    if log[0, 0] < 0:  # the caller does not log
        return
    for k in range(1, count + 1):
        m = log[0, 0] + 1
        if m < log.shape[0]:
            log[m, 0] = own[k, 0]
            log[m, 1] = own[k, 1]
            log[0, 0] = m
        else:
            log[0, 1] = 1


@njit(cache=True)
def _try_lk(xy, neigh, tour, pos, t1, log, changed, max_rev, lk_log, max_depth, breadth):
    """A Lin-Kernighan chain of flips from t1, kept at its best prefix if that shortens the tour.

    With (t1, cur) the edge to break, each step adds (cur, t3) for the neighbour t3 that
    maximises d(t3, t4) - d(cur, t3), removes (t3, t4) and flips, which leaves (t1, t4) as the
    next edge to break; the running gain must stay positive, added edges are never removed
    again, and the chain stops after ``max_depth`` flips. Flips are applied (and logged in
    ``lk_log``) as the chain grows and rolled back to the best closing point.
    """
    n = tour.shape[0]
    depth_cap = min(max_depth, (changed.shape[0] - 2) // 2, lk_log.shape[0] - 1)
    added_a = np.empty(depth_cap, np.int64)
    added_b = np.empty(depth_cap, np.int64)
    first = np.empty(neigh.shape[1], np.int64)
    first_val = np.empty(neigh.shape[1], np.float64)
    for attempt in range(2 * breadth):
        direction = attempt % 2
        rank = attempt // 2
        orient = direction == 0
        cur = _step(tour, pos, t1, orient)
        gain = _d(xy, t1, cur)
        lk_log[0, 0] = 0
        lk_log[0, 1] = 0
        best = _EPS
        best_mark = 0
        best_touched = 0
        changed[0] = t1
        changed[1] = cur
        touched = 2
        for depth in range(depth_cap):
            pick = -1
            pick_t4 = -1
            pick_val = -1e300
            count = 0
            for k in range(neigh.shape[1]):
                t3 = neigh[cur, k]
                g = gain - _d(xy, cur, t3)
                if g <= _EPS:
                    break
                if t3 == t1 or t3 == _step(tour, pos, cur, orient):
                    continue
                t4 = _step(tour, pos, t3, not orient)
                if t4 == cur:
                    continue
                tabu = False
                for e in range(depth):
                    if (added_a[e] == t3 and added_b[e] == t4) or (
                        added_a[e] == t4 and added_b[e] == t3
                    ):
                        tabu = True
                        break
                if tabu:
                    continue
                if max_rev < n:
                    span = _mod(pos[t4] - pos[cur], n) if orient else _mod(pos[cur] - pos[t4], n)
                    if min(span, n - span) > max_rev:
                        continue
                val = g + _d(xy, t3, t4)
                if depth == 0:
                    first[count] = t3
                    first_val[count] = val
                    count += 1
                elif val > pick_val:
                    pick_val = val
                    pick = t3
                    pick_t4 = t4
            if depth == 0:
                # breadth at the first level: the rank-th best first step
                if rank >= count:
                    break
                order = np.argsort(-first_val[:count])
                pick = first[order[rank]]
                pick_val = first_val[order[rank]]
                pick_t4 = _step(tour, pos, pick, not orient)
            if pick < 0:
                break
            _move_2opt(tour, pos, t1, cur, pick_t4, pick, lk_log)
            added_a[depth] = cur
            added_b[depth] = pick
            changed[touched] = pick
            changed[touched + 1] = pick_t4
            touched += 2
            gain = pick_val
            close = gain - _d(xy, pick_t4, t1)
            if close > best:
                best = close
                best_mark = lk_log[0, 0]
                best_touched = touched
            cur = pick_t4
            orient = _succ(tour, pos, t1) == cur
        if best_mark > 0:
            _rollback(tour, pos, lk_log, best_mark)
            _hand_over(log, lk_log, best_mark)
            return best_touched, -best
        _rollback(tour, pos, lk_log, 0)
    return 0, 0.0


@njit(cache=True)
def _drain(
    xy, neigh, tour, pos, queue, inq, state, or_len, max_moves, log, max_rev, use3, lk_depth
):
    """Run 2-opt / Or-opt (/ 3-opt) from queued cities until the queue is empty.

    ``lk_depth`` None (rather than 0) leaves the Lin-Kernighan chains out of the compiled
    code: the default solvers then do not pay for compiling them. Returns (moves, length
    change).
    """
    depth = 0 if lk_depth is None else lk_depth
    changed = np.empty(2 * depth + 8, np.int64)
    lk_log = np.zeros((depth + 1, 2), np.int64)
    moves = 0
    total = 0.0
    while state[2] > 0 and moves < max_moves:
        a = _pop(queue, inq, state)
        count, delta = _try_2opt(xy, neigh, tour, pos, a, log, changed, max_rev)
        if count == 0 and or_len > 0:
            count, delta = _try_oropt(xy, neigh, tour, pos, a, or_len, log, changed, max_rev)
        if count == 0 and use3:
            count, delta = _try_3opt(xy, neigh, tour, pos, a, log, changed, max_rev)
        if lk_depth is not None and count == 0 and depth > 0:
            count, delta = _try_lk(
                xy, neigh, tour, pos, a, log, changed, max_rev, lk_log, depth, _LK_BREADTH
            )
        if count > 0:
            moves += 1
            total += delta
            for k in range(count):
                _push(queue, inq, state, changed[k])
    return moves, total


@njit(cache=True)
def _positions(tour: np.ndarray) -> np.ndarray:
    pos = np.empty(tour.shape[0], np.int64)
    for i in range(tour.shape[0]):
        pos[tour[i]] = i
    return pos


@njit(cache=True)
def _local_search(xy, neigh, tour, or_len, max_moves, use3, lk_depth):
    n = tour.shape[0]
    pos = _positions(tour)
    queue, inq, state = _new_queue(tour, True)
    moves, _ = _drain(
        xy, neigh, tour, pos, queue, inq, state, or_len, max_moves, _no_log(), n, use3, lk_depth
    )
    return moves


@njit(cache=True)
def _perturb(xy, neigh, tour, or_len, kicks, log_size, max_rev, use3, lk_depth):
    """Iterated local search: segment-exchange kicks, each kept only if the tour got shorter.

    ``kicks`` rows are (position, len1, len2, len3): with B, C, D the len1, len2, len3 cities
    after ``position``, the tour A B C D E becomes A D C B E (a double bridge: four edges
    change and no segment is reversed, which no sequence of improving 2-opt / 3-opt moves
    undoes easily), or A B C D becomes A C B D when len3 is 0. It is done with reversals,
    logged so that a kick that does not pay off after the local repair is undone.
    Returns (kicks kept, total length change).
    """
    n = tour.shape[0]
    pos = _positions(tour)
    queue, inq, state = _new_queue(tour, False)
    log = np.zeros((log_size, 2), np.int64)
    kept = 0
    total = 0.0
    for r in range(kicks.shape[0]):
        p0 = kicks[r, 0]
        l1 = kicks[r, 1]
        l2 = kicks[r, 2]
        l3 = kicks[r, 3]
        if l1 + l2 + l3 + 2 > n // 2:
            continue
        a_end = tour[p0]
        b0 = tour[_mod(p0 + 1, n)]
        b1 = tour[_mod(p0 + l1, n)]
        c0 = tour[_mod(p0 + l1 + 1, n)]
        c1 = tour[_mod(p0 + l1 + l2, n)]
        d0 = tour[_mod(p0 + l1 + l2 + 1, n)]
        log[0, 0] = 0
        log[0, 1] = 0
        if l3 == 0:
            # A B C D -> A (B C)^r D = A C^r B^r D -> A C B D
            delta = (
                _d(xy, a_end, c0)
                + _d(xy, c1, b0)
                + _d(xy, b1, d0)
                - _d(xy, a_end, b0)
                - _d(xy, b1, c0)
                - _d(xy, c1, d0)
            )
            _reverse(tour, pos, _mod(p0 + 1, n), _mod(p0 + l1 + l2, n), log)
            _reverse(tour, pos, _mod(p0 + 1, n), _mod(p0 + l2, n), log)
            _reverse(tour, pos, _mod(p0 + l2 + 1, n), _mod(p0 + l1 + l2, n), log)
            d1 = d0
        else:
            # A B C D E -> A D C B E: four edges change, the segments keep their direction
            d1 = tour[_mod(p0 + l1 + l2 + l3, n)]
            e0 = tour[_mod(p0 + l1 + l2 + l3 + 1, n)]
            delta = (
                _d(xy, a_end, d0)
                + _d(xy, d1, c0)
                + _d(xy, c1, b0)
                + _d(xy, b1, e0)
                - _d(xy, a_end, b0)
                - _d(xy, b1, c0)
                - _d(xy, c1, d0)
                - _d(xy, d1, e0)
            )
            total_len = l1 + l2 + l3
            _reverse(tour, pos, _mod(p0 + 1, n), _mod(p0 + total_len, n), log)
            _reverse(tour, pos, _mod(p0 + 1, n), _mod(p0 + l3, n), log)
            _reverse(tour, pos, _mod(p0 + l3 + 1, n), _mod(p0 + l3 + l2, n), log)
            _reverse(tour, pos, _mod(p0 + l3 + l2 + 1, n), _mod(p0 + total_len, n), log)
            _push(queue, inq, state, e0)
        _push(queue, inq, state, d1)
        for c in (a_end, b0, b1, c0, c1, d0):
            _push(queue, inq, state, c)
        _, change = _drain(
            xy, neigh, tour, pos, queue, inq, state, or_len, n, log, max_rev, use3, lk_depth
        )
        delta += change
        if delta < -_EPS or log[0, 1] == 1:
            kept += 1
            total += delta
        else:
            for k in range(log[0, 0], 0, -1):
                _reverse(tour, pos, log[k, 0], log[k, 1], _no_log())
    return kept, total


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
