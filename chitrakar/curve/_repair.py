"""Numba kernels of :func:`chitrakar.curve.scratch.repair_scratches` (imported only by it).

The tour is handled as a Hamiltonian path ``path[0] = t2 ... path[n-1] = t1`` once the scratch
``(t1, t2)`` is deleted. A move gives ``t2`` a new partner ``u`` and ``t1`` a new partner ``v``,
deletes an edge next to each of them, ``(u, wu)`` and ``(v, wv)``, and adds ``(wu, wv)``; with
``pu, pv`` their positions on the path, the reconnections that leave one cycle are:

======  =================  ===================  ==========================
kind    condition          ``wu``, ``wv``       new path (A, B, C its parts)
======  =================  ===================  ==========================
0       ``pu == pv + 1``   none (2-opt)         A + reversed(B)
1       ``pv < pu``        ``pu-1``, ``pv-1``   A + reversed(B) + reversed(C)
2       ``pv < pu``        ``pu+1``, ``pv+1``   A + reversed(C) + B
3       ``pv <= pu``       ``pu+1``, ``pv-1``   A + C + B
4       ``pu <= pv``       ``pu-1``, ``pv+1``   A + C + reversed(B)
======  =================  ===================  ==========================

(:func:`apply_move` gives the cut points; ``tests/test_scratch.py`` checks every kind against
a brute-force enumeration.)
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import njit


@njit(cache=True)
def run_px(
    person: np.ndarray,
    x0: float,
    y0: float,
    x1: float,
    y1: float,
    step: float,
    limit: float = np.inf,
) -> float:
    """Longest stretch of the segment outside ``person`` (as
    :func:`~chitrakar.curve.scratch.background_runs`); ``inf`` as soon as a stretch is found
    longer than ``limit``."""
    h, w = person.shape
    length = math.hypot(x1 - x0, y1 - y0)
    count = max(math.ceil(length / step), 1) + 1
    spacing = length / (count - 1)
    best = 0
    cur = 0
    for s in range(count):
        t = s / (count - 1)
        x = x0 + t * (x1 - x0)
        y = y0 + t * (y1 - y0)
        c = math.floor(x)
        r = math.floor(y)
        if c < 0 or c >= w or r < 0 or r >= h or not person[r, c]:
            cur += 1
            if cur > best:
                best = cur
                if min(best * spacing, length) > limit:
                    return np.inf
        else:
            cur = 0
    return min(best * spacing, length)


@njit(cache=True)
def curve_runs(vertices: np.ndarray, person: np.ndarray, step: float) -> np.ndarray:
    """:func:`run_px` of every edge of the closed curve through ``vertices``."""
    n = vertices.shape[0]
    out = np.empty(n)
    for k in range(n):
        j = k + 1 if k + 1 < n else 0
        out[k] = run_px(
            person, vertices[k, 0], vertices[k, 1], vertices[j, 0], vertices[j, 1], step
        )
    return out


@njit(cache=True)
def star_runs(
    xy: np.ndarray, end: int, others: np.ndarray, person: np.ndarray, step: float
) -> np.ndarray:
    """:func:`run_px` of every segment from point ``end`` to the points ``others``."""
    out = np.empty(others.shape[0])
    for k in range(others.shape[0]):
        j = others[k]
        out[k] = run_px(person, xy[end, 0], xy[end, 1], xy[j, 0], xy[j, 1], step)
    return out


@njit(cache=True)
def third_run(
    person: np.ndarray,
    inside: np.ndarray,
    outside: np.ndarray,
    x0: float,
    y0: float,
    x1: float,
    y1: float,
    step: float,
    limit: float,
) -> float:
    """:func:`run_px`, fast where the distance maps decide it.

    ``inside`` holds each person pixel's distance to the background, ``outside`` each
    background pixel's distance to the person (pixel centres, as ``distance_transform_edt``).
    A segment covered by the two person discs around its ends is on the person (0); one
    whose stretch through the disc of background around a sample (the pixel's distance to
    the person, less 1.5 px for the grid) is longer than ``limit`` gives ``inf``.
    """
    h, w = person.shape
    length = math.hypot(x1 - x0, y1 - y0)
    c0, r0 = math.floor(x0), math.floor(y0)
    c1, r1 = math.floor(x1), math.floor(y1)
    if 0 <= c0 < w and 0 <= r0 < h and 0 <= c1 < w and 0 <= r1 < h:
        if length <= max(inside[r0, c0] - 2.0, 0.0) + max(inside[r1, c1] - 2.0, 0.0):
            return 0.0
    coarse = max(int(length / max(limit, 1.0)), 1) + 1
    for s in range(coarse):
        t = s / (coarse - 1)
        c = math.floor(x0 + t * (x1 - x0))
        r = math.floor(y0 + t * (y1 - y0))
        if 0 <= c < w and 0 <= r < h:
            # the segment runs through a disc of background of this radius around the sample
            rho = outside[r, c] - 1.5
            if min(rho, t * length) + min(rho, (1.0 - t) * length) > limit + 2.0 * step:
                return np.inf
    return run_px(person, x0, y0, x1, y1, step, limit)


@njit(cache=True)
def best_move(
    xy: np.ndarray,
    path: np.ndarray,
    pos: np.ndarray,
    edge_cost: np.ndarray,
    person: np.ndarray,
    inside: np.ndarray,
    outside: np.ndarray,
    us: np.ndarray,
    cost_u: np.ndarray,
    vs: np.ndarray,
    cost_v: np.ndarray,
    removed: float,
    penalty: float,
    tolerance: float,
    step: float,
    bound: float = 0.0,
) -> tuple[float, int, int, int]:
    """The move of least penalised cost change (``delta``, kind, ``pu``, ``pv``).

    ``edge_cost[p]`` is the penalised cost of path edge ``(path[p], path[p+1])``; ``cost_u``
    and ``cost_v`` those of the candidate edges ``(t2, u)`` and ``(t1, v)``; ``removed`` that of
    the scratch; ``inside`` and ``outside`` the distance maps of :func:`third_run`. A new edge
    ``(wu, wv)`` longer than ``tolerance`` over the background is not
    considered. Only moves whose change is below ``bound`` count; kind -1 means there is none.
    """
    n = path.shape[0]
    best = bound
    best_kind, best_pu, best_pv = -1, -1, -1
    for a in range(us.shape[0]):
        pu = pos[us[a]]
        # the most a move through u can gain by deleting an edge next to it (exact pruning)
        gain_u = max(edge_cost[pu - 1] if pu >= 1 else 0.0, edge_cost[pu] if pu <= n - 2 else 0.0)
        for b in range(vs.shape[0]):
            pv = pos[vs[b]]
            base = cost_u[a] + cost_v[b] - removed
            gain_v = max(
                edge_cost[pv - 1] if pv >= 1 else 0.0, edge_cost[pv] if pv <= n - 2 else 0.0
            )
            if base - gain_u - gain_v >= best:
                continue
            for kind in range(5):
                if kind == 0:
                    if pu != pv + 1:
                        continue
                    delta = base - edge_cost[pv]
                    if delta < best:
                        best, best_kind, best_pu, best_pv = delta, kind, pu, pv
                    continue
                if kind == 1 or kind == 2:
                    if not pv < pu:
                        continue
                elif kind == 3:
                    if not pv <= pu or pu == pv:  # pu == pv is kind 4's move
                        continue
                elif not pu <= pv:
                    continue
                if kind == 1:
                    qu, qv = pu - 1, pv - 1
                elif kind == 2:
                    qu, qv = pu + 1, pv + 1
                elif kind == 3:
                    qu, qv = pu + 1, pv - 1
                else:
                    qu, qv = pu - 1, pv + 1
                if qu < 0 or qu > n - 1 or qv < 0 or qv > n - 1:
                    continue
                cut = edge_cost[min(pu, qu)] + edge_cost[min(pv, qv)]
                wu, wv = path[qu], path[qv]
                if wu == wv or wu == vs[b] or wv == us[a]:
                    continue  # a degenerate reconnection (covered by kind 0 where it is one)
                dx = xy[wu, 0] - xy[wv, 0]
                dy = xy[wu, 1] - xy[wv, 1]
                delta = base - cut + math.hypot(dx, dy)
                if delta >= best:
                    continue
                # the most background the new edge may cross and still make the move the best
                room = min(tolerance, (best - delta) / penalty) if penalty > 0 else tolerance
                run = third_run(
                    person, inside, outside, xy[wu, 0], xy[wu, 1], xy[wv, 0], xy[wv, 1], step,
                    room,
                )  # fmt: skip
                if run > tolerance:
                    continue
                delta += penalty * run
                if delta < best:
                    best, best_kind, best_pu, best_pv = delta, kind, pu, pv
    return best, best_kind, best_pu, best_pv


def apply_move(path: np.ndarray, kind: int, pu: int, pv: int) -> np.ndarray:
    """The new closed tour (as a path to close) after move ``kind`` (see the module table)."""
    if kind == 0:
        j = pv
        return np.concatenate([path[: j + 1], path[j + 1 :][::-1]])
    if kind == 1:
        j, k = pv - 1, pu - 1
        a, b, c = path[: j + 1], path[j + 1 : k + 1], path[k + 1 :]
        return np.concatenate([a, b[::-1], c[::-1]])
    if kind == 2:
        j, k = pv, pu
        a, b, c = path[: j + 1], path[j + 1 : k + 1], path[k + 1 :]
        return np.concatenate([a, c[::-1], b])
    if kind == 3:
        j, k = pv - 1, pu
        a, b, c = path[: j + 1], path[j + 1 : k + 1], path[k + 1 :]
        return np.concatenate([a, c, b])
    j, k = pu - 1, pv
    a, b, c = path[: j + 1], path[j + 1 : k + 1], path[k + 1 :]
    return np.concatenate([a, c, b[::-1]])
