"""Sequential k-opt moves, Lin-Kernighan-Helsgaun style, on the array tour of :mod:`.tour`.

A move removes k tour edges and adds k new ones: remove (t1, t2), add (t2, t3) for a candidate
neighbour t3 of t2, remove one of t3's tour edges (t3, t4), add (t4, t5), ..., and close with
(t2k, t1). Unlike a chain of 2-opt flips, the intermediate states need not be tours: only the
closed move must leave a single cycle. That is checked for any k by sorting the removed edges
along the tour and walking the segments they cut it into (:func:`_feasible`); the move is then
made by at most 2(k - 1) reversals, the longest segment staying in place (:func:`_apply`).

When no improving move of up to K edges exists from (t1, t2), the best non-improving
K-opt move that still has a positive partial gain is made and the search goes on from the new
edge at t1, as LKH chains its moves: the last edge such a move removes must not have been
added or removed earlier in the chain, and its end must have a candidate edge short enough to
gain on; if the chain ends without a gain it is rolled back.

All work arrays are allocated once per descent (:func:`work_arrays`): a move is
tried from every queued city, and allocating per try cost more than the search.

The second half holds the kernels of alpha-nearness candidates
(:func:`chitrakar.curve.candidates.alpha_neighbour_lists`): Kruskal spanning trees, a Held-Karp
subgradient ascent and tree-path maxima by binary lifting.
"""

from __future__ import annotations

import numpy as np

from .._jit import njit
from ._arraytour import (
    _EPS,
    _d,
    _find,
    _hand_over,
    _mod,
    _move_2opt,
    _new_queue,
    _no_log,
    _pop,
    _positions,
    _pred,
    _push_changed,
    _rollback,
    _succ,
)

# rows of the integer work array (each 2K wide)
_T, _BEST, _CI, _SI, _EARLY, _LATE, _ORDER, _OTHER, _SEQ, _SEQ_FWD, _SEGLEN = range(11)
_TGT, _TGT_FWD, _CUR, _HEAD, _TAIL, _FWD = range(11, 17)
_ROWS = 17


@njit(cache=True)
def work_arrays(k: int, chain: int) -> tuple[np.ndarray, ...]:
    """Work arrays for moves of up to ``k`` edges chained up to ``chain`` times."""
    return (
        np.zeros((_ROWS, 2 * k), np.int64),
        np.zeros(k, np.float64),
        np.zeros((chain * k, 2), np.int64),  # edges added in the chain
        np.zeros((chain * k, 2), np.int64),  # edges removed in the chain
        np.zeros((chain * 2 * k + 1, 2), np.int64),  # reversals made by the chain
    )


@njit(cache=True)
def _feasible(tour: np.ndarray, pos: np.ndarray, iw: np.ndarray, t: np.ndarray, k: int) -> bool:
    """Does the closed sequential move ``t[0 .. 2k-1]`` leave a single cycle?

    Removed edge e is (t[2e], t[2e+1]); added edges join t[2e+1] and t[2e+2] (mod 2k). The
    removed edges, sorted by tour position, cut the tour into k segments; the walk from t1
    along segments and added edges must pass all k before it returns. Fills the walk (segment
    order and directions) for :func:`_apply`.
    """
    n = tour.shape[0]
    early, late, order, other = iw[_EARLY], iw[_LATE], iw[_ORDER], iw[_OTHER]
    seq, seq_fwd, seglen = iw[_SEQ], iw[_SEQ_FWD], iw[_SEGLEN]
    for e in range(k):
        if _succ(tour, pos, t[2 * e]) == t[2 * e + 1]:
            early[e], late[e] = 2 * e, 2 * e + 1
        else:
            early[e], late[e] = 2 * e + 1, 2 * e
    for e in range(k):  # insertion sort of the removed edges by position
        order[e] = e
    for i in range(1, k):
        x = order[i]
        px = pos[t[early[x]]]
        j = i - 1
        while j >= 0 and pos[t[early[order[j]]]] > px:
            order[j + 1] = order[j]
            j -= 1
        order[j + 1] = x
    # segment j runs from the late end of removed edge order[j] to the early end of order[j+1]
    for j in range(k):
        s = late[order[j]]
        f = early[order[(j + 1) % k]]
        other[s] = f
        other[f] = s
        seglen[j] = _mod(pos[t[f]] - pos[t[s]], n) + 1
    r = 0
    count = 0
    while True:
        for j in range(k):
            if late[order[j]] == r:
                seq[count], seq_fwd[count] = j, 1
                break
            if early[order[(j + 1) % k]] == r:
                seq[count], seq_fwd[count] = j, 0
                break
        r = other[r]  # along the segment
        count += 1
        r = r + 1 if r % 2 == 1 else r - 1  # along the added edge at its far end
        if r == 2 * k:
            r = 0
        elif r < 0:
            r = 2 * k - 1
        if r == 0 or count >= k:
            break
    return count == k and r == 0


@njit(cache=True)
def _apply(
    tour: np.ndarray, pos: np.ndarray, iw: np.ndarray, t: np.ndarray, k: int, log: np.ndarray
) -> None:
    """Make the move :func:`_feasible` accepted: put the segments in its walk's order."""
    early, late, order = iw[_EARLY], iw[_LATE], iw[_ORDER]
    seq, seq_fwd, seglen = iw[_SEQ], iw[_SEQ_FWD], iw[_SEGLEN]
    tgt, tgt_fwd, cur, head, tail, fwd = (
        iw[_TGT],
        iw[_TGT_FWD],
        iw[_CUR],
        iw[_HEAD],
        iw[_TAIL],
        iw[_FWD],
    )
    anchor = 0
    for j in range(1, k):
        if seglen[j] > seglen[anchor]:
            anchor = j
    at = 0
    for i in range(k):
        if seq[i] == anchor:
            at = i
    # the target cycle read from the anchor, in the direction that keeps the anchor forward
    for i in range(k):
        if seq_fwd[at]:
            tgt[i], tgt_fwd[i] = seq[(at + i) % k], seq_fwd[(at + i) % k]
        else:
            tgt[i], tgt_fwd[i] = seq[(at - i) % k], 1 - seq_fwd[(at - i) % k]
    for i in range(k):
        j = (anchor + i) % k
        cur[i] = j
        head[i] = t[late[order[j]]]
        tail[i] = t[early[order[(j + 1) % k]]]
        fwd[i] = 1
    # selection by reversals: bring the wanted segment to slot p, then turn it if needed
    for p in range(1, k):
        q = p
        while cur[q] != tgt[p]:
            q += 1
        if q != p:
            _move_2opt(tour, pos, tail[p - 1], head[p], tail[q], head[(q + 1) % k], log)
            i, j = p, q
            while i < j:
                cur[i], cur[j] = cur[j], cur[i]
                head[i], head[j] = head[j], head[i]
                tail[i], tail[j] = tail[j], tail[i]
                fwd[i], fwd[j] = fwd[j], fwd[i]
                i += 1
                j -= 1
            for i in range(p, q + 1):
                head[i], tail[i] = tail[i], head[i]
                fwd[i] = 1 - fwd[i]
        if fwd[p] != tgt_fwd[p] and head[p] != tail[p]:
            _move_2opt(tour, pos, tail[p - 1], head[p], tail[p], head[(p + 1) % k], log)
            head[p], tail[p] = tail[p], head[p]
            fwd[p] = 1 - fwd[p]


@njit(cache=True, inline="always")
def _has_pair(pairs: np.ndarray, count: int, a: int, b: int) -> bool:
    for e in range(count):
        if (pairs[e, 0] == a and pairs[e, 1] == b) or (pairs[e, 0] == b and pairs[e, 1] == a):
            return True
    return False


@njit(cache=True, inline="always")
def _removed_in_move(t: np.ndarray, upto: int, a: int, b: int) -> bool:
    for e in range(upto):
        if (t[2 * e] == a and t[2 * e + 1] == b) or (t[2 * e] == b and t[2 * e + 1] == a):
            return True
    return False


@njit(cache=True, inline="always")
def _cheapest_candidate(xy, neigh, tour, pos, a):
    """Length of a's shortest candidate edge that is not a tour edge (LKH's ``t->Cost``)."""
    s = _succ(tour, pos, a)
    p = _pred(tour, pos, a)
    for k in range(neigh.shape[1]):
        c = neigh[a, k]
        if c != s and c != p:
            return _d(xy, a, c)
    return np.inf


@njit(cache=True)
def _kopt_step(xy, neigh, tour, pos, G0, K, breadth, max_rev, work, n_add, n_rem, log):
    """One search for a sequential move of up to K edges from the removed edge (t[0], t[1]).

    Returns (k, gain) after making an improving move of k edges (``t`` holds it); (-1, G)
    when none improves but ``best`` holds the feasible K-opt move with the largest partial
    gain G that is worth continuing from (not made); or (0, 0.0).
    """
    iw, G, added, removed, _ = work
    t, best, ci, si = iw[_T], iw[_BEST], iw[_CI], iw[_SI]
    n = tour.shape[0]
    t1 = t[0]
    G[0] = G0
    level = 0
    ci[0] = 0
    si[0] = 0
    best_g = -1.0
    while True:
        advanced = False
        width = breadth[min(level, breadth.shape[0] - 1)]
        a = t[2 * level + 1]
        while ci[level] < width:
            c = neigh[a, ci[level]]
            g1 = G[level] - _d(xy, a, c)
            if g1 <= _EPS:  # candidates are nearest first: no later one has a gain either
                ci[level] = width
                break
            if si[level] >= 2 or c == _succ(tour, pos, a) or c == _pred(tour, pos, a):
                ci[level] += 1
                si[level] = 0
                continue
            side = si[level]
            si[level] += 1
            nxt = _succ(tour, pos, c) if side == 0 else _pred(tour, pos, c)
            if _removed_in_move(t, level + 1, c, nxt):
                continue
            repeat = False
            for e in range(level):
                x, y = t[2 * e + 1], t[2 * e + 2]
                if (x == a and y == c) or (x == c and y == a):
                    repeat = True
            if repeat:
                continue
            t[2 * level + 2] = c
            t[2 * level + 3] = nxt
            k = level + 2
            gk = g1 + _d(xy, c, nxt)
            if nxt != t1 and not _removed_in_move(t, k, nxt, t1):
                gain = gk - _d(xy, nxt, t1)
                worth = gain > _EPS or (
                    k == K
                    and gk > best_g
                    and gk > _cheapest_candidate(xy, neigh, tour, pos, nxt)
                    and not _has_pair(added, n_add, c, nxt)
                    and not _has_pair(removed, n_rem, c, nxt)
                )
                if worth and _feasible(tour, pos, iw, t, k):
                    longest = 0
                    for j in range(k):
                        longest = max(longest, iw[_SEGLEN, j])
                    if n - longest <= max_rev:
                        if gain > _EPS:
                            _apply(tour, pos, iw, t, k, log)
                            return k, gain
                        best_g = gk
                        best[: 2 * K] = t[: 2 * K]
            if k < K:
                level += 1
                G[level] = gk
                ci[level] = 0
                si[level] = 0
                advanced = True
                break
        if not advanced:
            if level == 0:
                break
            level -= 1
    if best_g > 0:
        return -1, best_g
    return 0, 0.0


@njit(cache=True)
def try_kopt(xy, neigh, tour, pos, t1, log, changed, max_rev, K, breadth, work):
    """An improving chain of sequential moves (each of up to K edges) from city t1.

    Writes the cities whose edges changed into ``changed`` (room for 2K per chained move) and
    returns (count, length change); (0, 0.0) with the tour unchanged if none was found. The
    reversals made are appended to ``log`` (see :func:`chitrakar.curve._arraytour._reverse`).
    """
    iw, _, added, removed, chain_log = work
    t, best = iw[_T], iw[_BEST]
    steps = added.shape[0] // K
    for direction in range(2):
        t2 = _succ(tour, pos, t1) if direction == 0 else _pred(tour, pos, t1)
        G0 = _d(xy, t1, t2)
        chain_log[0, 0] = 0
        chain_log[0, 1] = 0
        n_add = 0
        n_rem = 0
        touched = 0
        for step in range(steps):
            t[0] = t1
            t[1] = t2
            size, value = _kopt_step(
                xy, neigh, tour, pos, G0, K, breadth, max_rev, work, n_add, n_rem, chain_log
            )
            if size > 0:  # improvement: keep the chain
                for j in range(2 * size):
                    changed[touched] = t[j]
                    touched += 1
                _hand_over(log, chain_log, chain_log[0, 0])
                return touched, -value
            if size == 0 or step == steps - 1 or chain_log[0, 1] == 1:
                break
            # no gain yet: make the most promising K-opt move and go on from its last end
            _feasible(tour, pos, iw, best, K)
            _apply(tour, pos, iw, best, K, chain_log)
            for e in range(K):
                removed[n_rem, 0] = best[2 * e]
                removed[n_rem, 1] = best[2 * e + 1]
                n_rem += 1
            for e in range(K - 1):
                added[n_add, 0] = best[2 * e + 1]
                added[n_add, 1] = best[2 * e + 2]
                n_add += 1
            for j in range(2 * K):
                changed[touched] = best[j]
                touched += 1
            t2 = best[2 * K - 1]
            G0 = value
        _rollback(tour, pos, chain_log, 0)
    return 0, 0.0


@njit(cache=True)
def kopt_descent(xy, neigh, tour, K, breadth, chain):
    """Chained k-opt moves from every city until none improves (don't-look bits).

    Modifies ``tour`` in place; returns (moves made, total length change).
    """
    n = tour.shape[0]
    pos = _positions(tour)
    queue, inq, state = _new_queue(tour, True)
    work = work_arrays(K, chain)
    changed = np.empty(2 * K * chain, np.int64)
    log = _no_log()
    moves = 0
    total = 0.0
    while state[2] > 0:
        a = _pop(queue, inq, state)
        count, delta = try_kopt(xy, neigh, tour, pos, a, log, changed, n, K, breadth, work)
        if count > 0:
            moves += 1
            total += delta
            _push_changed(queue, inq, state, changed, count)
    return moves, total


# --------------------------------------------------------------------------------------------
# alpha-nearness candidates (Helsgaun 2000): how much longer the cheapest spanning tree that must
# contain an edge is than the cheapest one, under the costs d(i, j) + pi_i + pi_j of a short
# Held-Karp subgradient ascent


@njit(cache=True)
def _spanning_tree(n: int, ea: np.ndarray, eb: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Indices of the edges of a minimum spanning forest (Kruskal)."""
    parent = np.arange(n)
    chosen = np.empty(n - 1, np.int64)
    count = 0
    for e in np.argsort(w):
        ra = _find(parent, ea[e])
        rb = _find(parent, eb[e])
        if ra != rb:
            parent[ra] = rb
            chosen[count] = e
            count += 1
            if count == n - 1:
                break
    return chosen[:count]


@njit(cache=True)
def held_karp_ascent(
    xy: np.ndarray, ea: np.ndarray, eb: np.ndarray, steps: int, target: float
) -> np.ndarray:
    """Node penalties pi from ``steps`` subgradient steps on the spanning trees of a graph.

    Each step moves pi by a multiple of (degree - 2) of the cheapest spanning tree under the
    shifted costs (the Held-Karp subgradient), scaled by how far the tree's bound is below
    ``target`` (about the optimal tour length; <= 0: 1.1 x the spanning tree's length, close
    to it for points in the plane) and halved whenever the bound has not grown for 10 steps;
    the pi of the best bound are returned, or an empty array if the graph is not connected.
    """
    n = xy.shape[0]
    m = ea.shape[0]
    base = np.empty(m, np.float64)
    for e in range(m):
        base[e] = _d(xy, ea[e], eb[e])
    pi = np.zeros(n)
    best_pi = pi.copy()
    best_bound = -np.inf
    previous = np.zeros(n)
    w = np.empty(m, np.float64)
    scale = 0.1
    stall = 0
    for step in range(steps):
        for e in range(m):
            w[e] = base[e] + pi[ea[e]] + pi[eb[e]]
        tree = _spanning_tree(n, ea, eb, w)
        if tree.shape[0] < n - 1:
            return np.empty(0)
        degree = np.zeros(n)
        bound = 0.0
        for e in tree:
            degree[ea[e]] += 1.0
            degree[eb[e]] += 1.0
            bound += w[e]
        bound -= 2.0 * pi.sum()
        if target <= 0.0:
            target = 1.1 * bound
        if bound > best_bound:
            best_bound = bound
            best_pi[:] = pi
            stall = 0
        else:
            stall += 1
            if stall >= 10:
                scale /= 2.0
                stall = 0
        v = degree - 2.0
        if step > 0:
            v = 0.7 * v + 0.3 * previous  # Helsgaun's damped subgradient
        previous = v
        norm = (v * v).sum()
        if norm == 0.0:
            break
        pi += scale * max(target - bound, 0.0) / norm * v
    return best_pi


@njit(cache=True)
def _rooted_tree(n, ea, eb, tree, w):
    """Parent, parent-edge cost and depth of every node of a spanning tree rooted at 0."""
    degree = np.zeros(n + 1, np.int64)
    for e in tree:
        degree[ea[e] + 1] += 1
        degree[eb[e] + 1] += 1
    start = np.cumsum(degree)
    fill = start[:-1].copy()
    adj = np.empty(2 * tree.shape[0], np.int64)
    cost = np.empty(2 * tree.shape[0], np.float64)
    for e in tree:
        a, b = ea[e], eb[e]
        adj[fill[a]], cost[fill[a]] = b, w[e]
        fill[a] += 1
        adj[fill[b]], cost[fill[b]] = a, w[e]
        fill[b] += 1
    parent = np.full(n, -1, np.int64)
    up_cost = np.zeros(n)
    depth = np.zeros(n, np.int64)
    stack = np.empty(n, np.int64)
    for root in range(n):  # one root per component (the graph is connected: just node 0)
        if parent[root] >= 0:
            continue
        parent[root] = root
        top = 0
        stack[0] = root
        while top >= 0:
            a = stack[top]
            top -= 1
            for q in range(start[a], start[a + 1]):
                b = adj[q]
                if parent[b] < 0:
                    parent[b] = a
                    up_cost[b] = cost[q]
                    depth[b] = depth[a] + 1
                    top += 1
                    stack[top] = b
    return parent, up_cost, depth


@njit(cache=True)
def alpha_values(xy, pi, ea, eb, pool):
    """alpha(i, pool[i, c]) for a spanning tree of the graph (ea, eb) under the costs pi.

    alpha(i, j) = c(i, j) - (the largest tree edge on the tree path from i to j): the extra
    cost of the cheapest spanning tree that contains (i, j). Path maxima by binary lifting.
    """
    n = xy.shape[0]
    m = ea.shape[0]
    w = np.empty(m, np.float64)
    for e in range(m):
        w[e] = _d(xy, ea[e], eb[e]) + pi[ea[e]] + pi[eb[e]]
    tree = _spanning_tree(n, ea, eb, w)
    parent, up_cost, depth = _rooted_tree(n, ea, eb, tree, w)
    levels = 1
    while (1 << levels) <= depth.max():
        levels += 1
    up = np.empty((levels, n), np.int64)
    top = np.empty((levels, n), np.float64)
    up[0] = parent
    top[0] = up_cost
    for k in range(1, levels):
        for v in range(n):
            u = up[k - 1, v]
            up[k, v] = up[k - 1, u]
            top[k, v] = max(top[k - 1, v], top[k - 1, u])
    out = np.empty(pool.shape, np.float64)
    for i in range(n):
        for c in range(pool.shape[1]):
            a, b = i, pool[i, c]
            longest = 0.0
            if depth[a] < depth[b]:
                a, b = b, a
            diff = depth[a] - depth[b]
            k = 0
            while diff:
                if diff & 1:
                    longest = max(longest, top[k, a])
                    a = up[k, a]
                diff >>= 1
                k += 1
            if a != b:
                for k in range(levels - 1, -1, -1):
                    if up[k, a] != up[k, b]:
                        longest = max(longest, top[k, a], top[k, b])
                        a = up[k, a]
                        b = up[k, b]
                longest = max(longest, top[0, a], top[0, b])
            j = pool[i, c]
            out[i, c] = _d(xy, i, j) + pi[i] + pi[j] - longest
    return out
