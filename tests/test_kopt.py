from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import minimum_spanning_tree
from scipy.spatial.distance import cdist

from chitrakar.curve import _kopt, candidates, geometry, tour


def edge_set(t: np.ndarray) -> set[frozenset[int]]:
    return {frozenset((int(t[i]), int(t[(i + 1) % len(t)]))) for i in range(len(t))}


def is_hamiltonian_cycle(edges: list[tuple[int, int]], n: int) -> bool:
    if len({frozenset(e) for e in edges}) != n or any(a == b for a, b in edges):
        return False
    adj: dict[int, list[int]] = {i: [] for i in range(n)}
    for a, b in edges:
        adj[a].append(b)
        adj[b].append(a)
    if any(len(v) != 2 for v in adj.values()):
        return False
    prev, cur, steps = -1, 0, 0
    while True:
        nxt = adj[cur][0] if adj[cur][0] != prev else adj[cur][1]
        prev, cur, steps = cur, nxt, steps + 1
        if cur == 0:
            return steps == n


@pytest.mark.slow
@settings(max_examples=400, deadline=None)
@given(
    n=st.integers(6, 14),
    k=st.integers(2, 5),
    seed=st.integers(0, 2**32 - 1),
)
def test_feasibility_and_application_of_any_sequential_move(n: int, k: int, seed: int) -> None:
    """_feasible agrees with a brute-force cycle check, and _apply makes exactly that tour."""
    rng = np.random.default_rng(seed)
    t_tour = rng.permutation(n).astype(np.int64)
    pos = np.argsort(t_tour).astype(np.int64)
    t = np.empty(2 * k, np.int64)
    removed: set[frozenset[int]] = set()
    for e in range(k):  # k distinct tour edges, each end chosen at random
        while True:
            a = int(rng.integers(n))
            b = int(t_tour[(pos[a] + (1 if rng.random() < 0.5 else -1)) % n])
            if frozenset((a, b)) not in removed:
                break
        removed.add(frozenset((a, b)))
        t[2 * e], t[2 * e + 1] = a, b
    added = [(int(t[2 * i + 1]), int(t[(2 * i + 2) % (2 * k)])) for i in range(k)]
    kept = [tuple(e) for e in edge_set(t_tour) if e not in removed]
    expected = is_hamiltonian_cycle(kept + added, n)  # type: ignore[arg-type]
    iw = _kopt.work_arrays(k, 1)[0]
    assert _kopt._feasible(t_tour, pos, iw, t, k) == expected
    if expected:
        log = np.zeros((4 * k + 1, 2), np.int64)
        _kopt._apply(t_tour, pos, iw, t, k, log)
        assert edge_set(t_tour) == {frozenset(e) for e in kept + added}  # type: ignore[arg-type]
        assert all(t_tour[pos[c]] == c for c in range(n))
        assert log[0, 0] <= 2 * (k - 1)  # at most 2(k - 1) reversals


@pytest.mark.slow
def test_descent_only_shortens_and_its_gain_is_exact() -> None:
    for seed in range(5):
        pts = geometry.prepare_points(np.random.default_rng(seed).random((400, 2)) * 1000)
        start = np.random.default_rng(seed).permutation(400).astype(np.int64)
        t = start.copy()
        nb = candidates.neighbour_lists(pts, 8)
        moves, change = _kopt.kopt_descent(pts, nb, t, 4, np.full(4, 5), 20)
        assert np.array_equal(np.sort(t), np.arange(400))
        before, after = geometry.tour_length(pts, start), geometry.tour_length(pts, t)
        assert moves > 0 and after < before
        assert abs((after - before) - change) < 1e-6


@pytest.mark.slow
def test_deeper_moves_give_shorter_tours() -> None:
    pts = geometry.prepare_points(np.random.default_rng(7).random((3000, 2)) * 1000)
    nb = candidates.alpha_neighbour_lists(pts)
    start = tour.greedy_tour(pts)
    lengths = []
    for k in (2, 3, 5):
        t = start.copy()
        _kopt.kopt_descent(pts, nb, t, k, np.full(k, 5), 50)
        lengths.append(geometry.tour_length(pts, t))
    assert lengths[2] < lengths[1] < lengths[0] < geometry.tour_length(pts, start)


def test_alpha_candidates_hold_the_spanning_tree() -> None:
    """With pi = 0 (one ascent step) alpha is 0 exactly on minimum spanning tree edges."""
    pts = geometry.prepare_points(np.random.default_rng(2).random((300, 2)) * 1000)
    nb = candidates.alpha_neighbour_lists(pts, 5, ascent_steps=1)
    assert nb.shape == (300, 5)
    assert not (nb == np.arange(300)[:, None]).any()
    d = np.hypot(*(pts[nb] - pts[:, None, :]).transpose(2, 0, 1))
    assert (np.diff(d, axis=1) >= 0).all()  # nearest first, as the searches need
    mst = minimum_spanning_tree(cdist(pts, pts)).tocoo()
    pool = candidates.neighbour_lists(pts, candidates.ALPHA_POOL)
    neighbours: dict[int, set[int]] = {i: set() for i in range(300)}
    for a, b in zip(mst.row.tolist(), mst.col.tolist(), strict=True):
        neighbours[a].add(b)
        neighbours[b].add(a)
    checked = 0
    for i in range(300):
        in_pool = neighbours[i] & set(pool[i].tolist())
        if len(in_pool) <= 5:
            assert in_pool <= set(nb[i].tolist())
            checked += 1
    assert checked > 290


def test_alpha_candidates_fall_back_on_degenerate_input() -> None:
    line = np.column_stack([np.arange(20.0), 2 * np.arange(20.0)])
    assert np.array_equal(
        candidates.alpha_neighbour_lists(line, 5), candidates.neighbour_lists(line, 5)
    )
    few = np.random.default_rng(0).random((6, 2))
    assert np.array_equal(
        candidates.alpha_neighbour_lists(few, 5), candidates.neighbour_lists(few, 5)
    )


def test_ascent_raises_the_bound() -> None:
    """The subgradient steps find penalties whose spanning-tree bound beats the plain tree's."""
    pts = geometry.prepare_points(np.random.default_rng(4).random((2000, 2)) * 1000)
    ea, eb = candidates.delaunay_edges(pts, candidates.neighbour_lists(pts, 3))

    def bound(pi: np.ndarray) -> float:
        w = np.hypot(*(pts[ea] - pts[eb]).T) + pi[ea] + pi[eb]
        tree = _kopt._spanning_tree(len(pts), ea, eb, w)
        return float(w[tree].sum() - 2 * pi.sum())

    pi = _kopt.held_karp_ascent(pts, ea, eb, 60, 0.0)
    plain = bound(np.zeros(len(pts)))
    assert bound(pi) > plain * 1.02
    optimal_estimate = 0.7124 * np.sqrt(len(pts) * 1000 * 1000)  # Beardwood-Halton-Hammersley
    assert bound(pi) < optimal_estimate * 1.02
