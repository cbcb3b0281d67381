"""The compiled local search of the tour stage: 2-opt, Or-opt and 3-opt moves on neighbour
lists with don't-look bits, Lin-Kernighan flip chains, and double-bridge kicks repaired by them.

Private to :mod:`chitrakar.curve`; the front doors are :func:`chitrakar.curve.tour.local_search`
and :func:`chitrakar.curve.tour.perturb`.
"""

from __future__ import annotations

import numpy as np

from .._jit import njit
from ._arraytour import (
    _EPS,
    _d,
    _hand_over,
    _mark6,
    _mod,
    _move_2opt,
    _new_queue,
    _no_log,
    _pop,
    _positions,
    _pred,
    _push,
    _push_changed,
    _reverse,
    _rollback,
    _step,
    _succ,
)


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
            _push_changed(queue, inq, state, changed, count)
    return moves, total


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


#: Alternatives tried for the first step of a Lin-Kernighan chain (more cost time for no
#: better tour: docs/decisions.md).
_LK_BREADTH = 1
