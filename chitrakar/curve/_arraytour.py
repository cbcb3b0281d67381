"""The array tour the compiled searches share: a tour and its position index, and the
elementary moves on it (shorter-side reversals with an undo log, successor and predecessor,
the don't-look-bit queue).

Private to :mod:`chitrakar.curve`: used by :mod:`~chitrakar.curve.tour` (2-opt, Or-opt,
3-opt, Lin-Kernighan kicks), :mod:`~chitrakar.curve._kopt` (the ``lk`` solver's sequential
4-opt), :mod:`~chitrakar.curve.uncross` and :mod:`~chitrakar.curve.scratch`.
"""

from __future__ import annotations

import numpy as np

from .._jit import njit

_EPS = 1e-10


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
def _push_changed(
    queue: np.ndarray, inq: np.ndarray, state: np.ndarray, changed: np.ndarray, count: int
) -> None:
    """Queue the ``count`` cities an improving move changed (their neighbourhoods may improve)."""
    for j in range(count):
        _push(queue, inq, state, changed[j])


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
def _mark6(changed: np.ndarray, a: int, b: int, c: int, d: int, e: int, f: int) -> None:
    """Record the six cities whose edges a 3-opt or Or-opt move changed."""
    changed[0] = a
    changed[1] = b
    changed[2] = c
    changed[3] = d
    changed[4] = e
    changed[5] = f


@njit(cache=True)
def _step(tour: np.ndarray, pos: np.ndarray, c: int, forward: bool) -> int:
    return _succ(tour, pos, c) if forward else _pred(tour, pos, c)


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
def _positions(tour: np.ndarray) -> np.ndarray:
    pos = np.empty(tour.shape[0], np.int64)
    for i in range(tour.shape[0]):
        pos[tour[i]] = i
    return pos
