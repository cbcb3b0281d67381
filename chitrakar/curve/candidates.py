"""Candidate edges for the tour search: k nearest neighbours, Delaunay edges, and LKH's
alpha-nearness (a short Held-Karp ascent, :mod:`chitrakar.curve._kopt`)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import Delaunay, QhullError, cKDTree

#: Candidate neighbours per point for the local search.
DEFAULT_NEIGHBOURS = 10
#: Alpha-nearness candidates per point for the ``lk`` solver (LKH's default is 5 as well) ...
LK_CANDIDATES = 5
#: ... chosen among this many nearest points ...
ALPHA_POOL = 16
#: ... after this many Held-Karp subgradient steps (as good as more: docs/decisions.md).
ASCENT_STEPS = 60
#: The ascent aims at this share of a greedy tour's length (greedy tours are 14-20 % longer
#: than optimal ones).
TARGET_SHARE = 0.88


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
