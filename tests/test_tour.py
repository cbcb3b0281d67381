from __future__ import annotations

import numpy as np
import pytest

from chitrakar.curve import _arraytour, _search, candidates, geometry, tour
from chitrakar.errors import GeometryError

#: Beardwood-Halton-Hammersley: optimal tour of n uniform points in area A ~ 0.7124 sqrt(n A).
BHH = 0.7124


def uniform(n: int, seed: int = 0) -> np.ndarray:
    return geometry.prepare_points(np.random.default_rng(seed).random((n, 2)) * 1000)


def is_permutation(t: np.ndarray, n: int) -> bool:
    return np.array_equal(np.sort(t), np.arange(n))


def test_neighbour_lists_exclude_self_and_are_sorted() -> None:
    pts = uniform(500)
    nb = candidates.neighbour_lists(pts, 8)
    assert nb.shape == (500, 8)
    assert not (nb == np.arange(500)[:, None]).any()
    d = np.hypot(*(pts[nb] - pts[:, None, :]).transpose(2, 0, 1))
    assert (np.diff(d, axis=1) >= 0).all()


def test_greedy_is_a_single_cycle() -> None:
    pts = uniform(3000, seed=1)
    t = tour.greedy_tour(pts)
    assert is_permutation(t, len(pts))
    # greedy edge is typically 14-20 % above optimal on uniform points
    assert geometry.tour_length(pts, t) < 1.25 * BHH * np.sqrt(len(pts) * 1e6)


@pytest.mark.parametrize("n", [5, 50, 5000])
def test_local_search_improves_and_keeps_permutation(n: int) -> None:
    pts = uniform(n, seed=n)
    start = np.random.default_rng(0).permutation(n)
    out = tour.local_search(pts, start)
    assert is_permutation(out, n)
    assert geometry.tour_length(pts, out) < geometry.tour_length(pts, start)


def test_solve_tour_quality_on_uniform_points() -> None:
    pts = uniform(10_000, seed=3)
    t = tour.solve_tour(pts, rng=0)
    assert is_permutation(t, len(pts))
    ratio = geometry.tour_length(pts, t) / (BHH * np.sqrt(len(pts) * 1e6))
    # 2-opt + Or-opt from greedy: about 5 % above the asymptotic optimum (boundary effect adds ~1 %)
    assert ratio < 1.08


def test_local_search_is_a_local_optimum_for_its_moves() -> None:
    pts = uniform(2000, seed=4)
    # local_search alone (solve_tour's random kicks repair with short reversals only, so its
    # result is not a fixed point of the unrestricted search, and it used a fresh seed here)
    t = tour.local_search(pts, tour.greedy_tour(pts))
    again = tour.local_search(pts, t)
    assert geometry.tour_length(pts, again) == pytest.approx(geometry.tour_length(pts, t))


def test_square_grid_tour_is_optimal() -> None:
    xs, ys = np.meshgrid(np.arange(10.0), np.arange(10.0))
    pts = np.column_stack([xs.ravel(), ys.ravel()])
    t = tour.solve_tour(pts, rng=0)
    # an even grid has a Hamiltonian cycle of unit steps: length n is optimal
    assert geometry.tour_length(pts, t) <= 100 * 1.05


def test_move_2opt_any_orientation() -> None:
    t = np.arange(8)
    pos = np.arange(8)
    _arraytour.move_2opt(t, pos, 1, 2, 5, 6)  # forward edges
    assert t.tolist() == [0, 1, 5, 4, 3, 2, 6, 7]
    _arraytour.move_2opt(t, pos, 5, 1, 6, 2)  # same exchange named backwards undoes it
    edges = {frozenset((int(t[i]), int(t[(i + 1) % 8]))) for i in range(8)}
    assert edges == {frozenset((i, (i + 1) % 8)) for i in range(8)}
    assert all(t[pos[c]] == c for c in range(8))


def test_errors() -> None:
    with pytest.raises(GeometryError):
        tour.solve_tour(np.zeros((2, 2)))
    with pytest.raises(GeometryError):
        tour.solve_tour(np.zeros((5, 3)))
    with pytest.raises(GeometryError, match="unknown"):
        tour.solve_tour(uniform(10), solver="nope")


@pytest.mark.slow
@pytest.mark.parametrize("options", [{"three_opt": True}, {"lk_depth": 8}, {"or_opt": 0}])
def test_move_kinds_keep_a_permutation_and_only_shorten(options: dict) -> None:
    for seed in range(15):
        pts = uniform(80, seed=seed)
        start = np.random.default_rng(seed).permutation(80)
        out = tour.local_search(pts, start, **options)
        assert is_permutation(out, 80)
        assert geometry.tour_length(pts, out) < geometry.tour_length(pts, start)


@pytest.mark.slow
def test_stronger_searches_give_shorter_tours() -> None:
    pts = uniform(4000, seed=8)
    lengths = {
        name: geometry.tour_length(pts, tour.solve_tour(pts, solver=name, rng=1))
        for name in ("greedy-2opt", "ils", "lk")
    }
    assert lengths["lk"] < lengths["ils"] < lengths["greedy-2opt"]


def test_perturbation_is_reproducible_and_budget_replays() -> None:
    pts = uniform(3000, seed=9)
    start = tour.local_search(pts, tour.greedy_tour(pts))
    a, done_a, _ = tour.perturb(pts, start, kicks=2000, rng=5)
    b, _, _ = tour.perturb(pts, start, kicks=2000, rng=5)
    assert np.array_equal(a, b) and done_a == 2000
    assert geometry.tour_length(pts, a) < geometry.tour_length(pts, start)
    timed, done, _ = tour.perturb(pts, start, time_budget=0.05, rng=6)
    replay, _, _ = tour.perturb(pts, start, kicks=done, rng=6)
    assert np.array_equal(timed, replay)
    spent, none, _ = tour.perturb(pts, start, time_budget=0.0, rng=6)
    assert none == 0 and np.array_equal(spent, start)


def test_kicks_run_in_pieces_give_the_same_tour() -> None:
    """A budget stops between pieces of a block of kicks: running a plan in pieces is the same."""
    pts = uniform(2000, seed=4)
    start = tour.local_search(pts, tour.greedy_tour(pts))
    rng = np.random.default_rng(3)
    plan = np.column_stack([rng.integers(0, 2000, 600), rng.integers(1, 51, (600, 3))])
    nb = candidates.neighbour_lists(pts)
    whole, pieces = start.copy(), start.copy()
    args = (tour._LOG_SIZE, tour.KICK_MAX_REVERSAL, True, None)
    _search._perturb(pts, nb, whole, 3, plan, *args)
    for first in range(0, 600, 50):
        _search._perturb(pts, nb, pieces, 3, plan[first : first + 50], *args)
    assert np.array_equal(whole, pieces)


@pytest.mark.parametrize("solver", ["lk", "ils"])
def test_small_and_degenerate_inputs(solver: str) -> None:
    """Tiny sets, near-collinear points, grids and two far clusters all give permutations."""
    rng = np.random.default_rng(0)
    for n in (3, 4, 5, 7, 8, 9, 12, 30):
        sets = [
            rng.random((n, 2)),
            np.column_stack([np.arange(n), 2.0 * np.arange(n)]) + rng.random((n, 1)) * 1e-9,
            np.unique(np.round(rng.random((n, 2)) * 3), axis=0),
            np.vstack([rng.random((n // 2, 2)) * 0.01, rng.random((n - n // 2, 2)) * 100]),
        ]
        for pts in sets:
            if len(pts) < 3:
                continue
            for options in ({"effort": 2.0}, {"time_budget": 0.01}):
                t = tour.solve_tour(pts, solver=solver, rng=1, **options)  # type: ignore[arg-type]
                assert is_permutation(t, len(pts))


def test_lifted_tour_runs_along_the_lift_levels() -> None:
    # two interleaved bands of points, lifted to two heights: the plain tour zigzags between
    # the bands, the lifted one stays within a band and crosses over only a few times
    rng = np.random.default_rng(5)
    pts = geometry.prepare_points(rng.random((600, 2)) * [300.0, 60.0])
    band = (pts[:, 1] // 10).astype(int) % 2
    lift = 200.0 * band
    plain = tour.solve_tour(pts, rng=1)
    lifted = tour.solve_tour(pts, rng=1, lift=lift)
    assert is_permutation(lifted, len(pts))

    def changes(t: np.ndarray) -> int:
        return int(np.count_nonzero(band[t] != band[np.roll(t, 1)]))

    assert changes(lifted) <= 4 < changes(plain)
    # a flat lift is no lift
    assert np.array_equal(tour.solve_tour(pts, rng=1, lift=np.zeros(len(pts))), plain)
    with pytest.raises(GeometryError, match="lift"):
        tour.solve_tour(pts, lift=np.zeros(3))
    with pytest.raises(GeometryError, match="lift"):
        tour.solve_tour(pts, lift=np.full(len(pts), np.nan))


def test_lifted_tour_with_the_lk_solver() -> None:
    pts = uniform(400)
    lifted = tour.solve_tour(pts, solver="lk", rng=1, lift=pts[:, 0] * 0.5)
    assert is_permutation(lifted, len(pts))
