"""Benchmark: our tour + Jordan-curve engine against LKH-3 ("LKH-3 cheap", via elkai), same run.

Point sets (seeded): uniform in a 1000 x 1000 square; "face": the probabilistic stippling
of the Grace Hopper sample photo (the density a portrait really has); and "demo": the points of
``make demo``'s portrait (``chitrakar portrait sample:grace_hopper --seed 2026``, with
``--points`` N), the ones the issues' targets name. For each set it runs

* ``LKH-3 cheap``: elkai's LKH-3 with RUNS = 1, MAX_TRIALS = 1, CANDIDATE_SET_TYPE = DELAUNAY,
  MAX_CANDIDATES = 5, INITIAL_PERIOD = 100, coordinates x 1000 (EUC_2D rounds to integers);
  the baseline every ratio is taken against;
* ``ours default``: ``solve_tour`` (ils, effort 0.6) + exact uncross, on the plain objective
  (as ``--lift 0 --refine 0``), and the same without its last pass of chained 3-opt moves
  (``tour.ILS_FINAL_CHAIN = 0``);
* ``ours quality``: ``--solver lk --time-budget T`` with T = 1/3 of LKH's time, + exact uncross;
* the paper's raster uncross against our exact one, on the greedy construction (before any
  local search, so that there are crossings to remove): 8- and 4-connected Bresenham lines,
  with how many crossings the raster test missed (the exact pass then removes them);

and prints n, solver, seconds (tour + uncross), seconds / LKH's, length, length / LKH,
crossings left (must be 0 for ours: our output is always the uncrossed curve; LKH's tour is
counted as is).

Needs the benchmark extra: ``pip install -e '.[bench]'``.
Usage: ``python benchmarks/tour.py [--sizes 1000 10000 100000] [--kinds uniform face demo]``
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

from chitrakar import tone
from chitrakar.curve import geometry, stipple, tour, uncross
from chitrakar.person import segment
from chitrakar.photo import capture

LKH_PARAMS = (
    "RUNS = 1\nMAX_TRIALS = 1\nCANDIDATE_SET_TYPE = DELAUNAY\nMAX_CANDIDATES = 5\n"
    "INITIAL_PERIOD = 100\nTRACE_LEVEL = 0\nPROBLEM_FILE = :stdin:\n"
)


def lkh_solve(points: np.ndarray, params: str = LKH_PARAMS) -> tuple[np.ndarray, float, str]:
    """LKH-3 through elkai's problem-file entry point; returns (tour, seconds, LKH's output)."""
    import elkai._elkai as lkh  # the public API only takes its heavy default parameters

    xy = np.rint(points * 1000).astype(np.int64)
    nodes = "\n".join(f"{i + 1} {x} {y}" for i, (x, y) in enumerate(xy.tolist()))
    problem = (
        f"TYPE : TSP\nDIMENSION : {len(xy)}\nEDGE_WEIGHT_TYPE : EUC_2D\n"
        f"NODE_COORD_SECTION\n{nodes}\nEOF\n"
    )
    # LKH prints on stdout (fd level, it is C code): keep it out of the table, but keep it
    with tempfile.TemporaryFile() as captured:
        sys.stdout.flush()
        saved = os.dup(1)
        os.dup2(captured.fileno(), 1)
        try:
            start = time.perf_counter()
            result = lkh.solve_problem(params, problem)
            elapsed = time.perf_counter() - start
        finally:
            os.dup2(saved, 1)
            os.close(saved)
        captured.seek(0)
        output = captured.read().decode(errors="replace")
    order = np.array(result, dtype=np.int64) - 1
    if len(order) == len(xy) + 1:
        order = order[:-1]
    return order, elapsed, output


def lkh_cheap(points: np.ndarray) -> tuple[np.ndarray, float]:
    """LKH-3 with our cheap parameters (the baseline)."""
    order, elapsed, _ = lkh_solve(points)
    return order, elapsed


def face_points(n: int, seed: int) -> np.ndarray:
    photo = capture.load_image("sample:grace_hopper", max_size=1000)
    seg = segment.segment_person(photo.rgb)
    toned = tone.tone_image(photo.rgb, seg.alpha)
    return stipple.stipple(toned.tone, n, alpha=seg.alpha, rng=seed)


def demo_points(n: int, seed: int = 2026) -> np.ndarray:
    """The stipple points of ``chitrakar portrait sample:grace_hopper --seed SEED --points N``
    (the ``make demo`` portrait at N = 10,000), drawn as :func:`chitrakar.curve.draw_curve`
    draws them."""
    from chitrakar import pipeline
    from chitrakar.curve.records import CurveParams
    from chitrakar.params import PortraitParams

    params = PortraitParams(seed=seed, points=n).with_seed().with_style()
    prepared = pipeline.prepare_portrait("sample:grace_hopper", params)
    prepared = pipeline.restyle_portrait(prepared, params)
    curve = CurveParams.of(params)
    stipple_rng = np.random.default_rng(np.random.SeedSequence(curve.seed).spawn(3)[0])
    return stipple.stipple(
        prepared.tone.tone,
        curve.points,
        method=curve.stippler,
        rng=stipple_rng,
        weights=prepared.density,
    )


def point_set(kind: str, n: int) -> np.ndarray:
    if kind == "uniform":
        return geometry.prepare_points(np.random.default_rng(n).random((n, 2)) * 1000)
    if kind == "demo":
        return geometry.prepare_points(demo_points(n))
    return geometry.prepare_points(face_points(n, seed=n))


def ours(points: np.ndarray, **options: object) -> tuple[np.ndarray, np.ndarray, float, str]:
    raster = options.pop("raster", 0)
    chain = options.pop("final_chain", tour.ILS_FINAL_CHAIN)
    saved, tour.ILS_FINAL_CHAIN = tour.ILS_FINAL_CHAIN, int(chain)  # type: ignore[call-overload]
    start = time.perf_counter()
    try:
        if options.pop("greedy_only", False):
            order = tour.greedy_tour(points)
        else:
            order = tour.solve_tour(points, rng=1, **options)  # type: ignore[arg-type]
    finally:
        tour.ILS_FINAL_CHAIN = saved
    note = ""
    if raster:
        result, report = uncross.uncross_raster(points, order, connectivity=int(raster), rng=1)
        note = (
            f"raster ({raster}-conn.): {report.fixes} fixes in {report.passes} passes, "
            f"missed {report.missed} crossings"
        )
    else:
        result = uncross.uncross(points, order, rng=1)
        note = f"{result.crossings_found} crossings removed"
    return result.points, result.tour, time.perf_counter() - start, note


def warm_up() -> None:
    """Compile (or load from cache) every numba kernel outside the timed runs."""
    pts = point_set("uniform", 2000)
    for options in ({}, {"solver": "lk", "effort": 0.2}, {"raster": 8, "greedy_only": True}):
        ours(pts, **options)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 10_000, 100_000])
    parser.add_argument("--kinds", nargs="+", default=["uniform", "face", "demo"])
    args = parser.parse_args()
    warm_up()
    print(f"# {time.strftime('%Y-%m-%d')}, {os.cpu_count()} cores, Python {sys.version.split()[0]}")
    print("| points | set | solver | seconds | / LKH's | length | / LKH | crossings | note |")
    print("|---:|---|---|---:|---:|---:|---:|---:|---|")
    for n in args.sizes:
        for kind in args.kinds:
            pts = point_set(kind, n)
            lkh_order, lkh_s = lkh_cheap(pts)
            lkh_len = geometry.tour_length(pts, lkh_order)
            lkh_cross = geometry.count_crossings(pts, lkh_order)
            rows = [("LKH-3 cheap (baseline)", lkh_s, lkh_len, lkh_cross, "tour as LKH returns it")]
            budget = lkh_s / 3
            for name, options in (
                ("ours default (ils)", {}),
                ("ours default without the last chained 3-opt", {"final_chain": 0}),
                (f"ours quality (lk, {budget:.1f} s)", {"solver": "lk", "time_budget": budget}),
                ("greedy tour + exact uncross", {"greedy_only": True}),
                ("greedy tour + raster uncross", {"greedy_only": True, "raster": 8}),
                ("greedy tour + raster uncross", {"greedy_only": True, "raster": 4}),
            ):
                p, t, secs, note = ours(pts, **options)
                assert geometry.is_simple_closed(p[t]), name
                rows.append(
                    (name, secs, geometry.tour_length(p, t), geometry.count_crossings(p, t), note)
                )
            for name, secs, length, crossings, note in rows:
                print(
                    f"| {n:,} | {kind} | {name} | {secs:.2f} | {secs / lkh_s:.3f} | "
                    f"{length:,.0f} | {length / lkh_len:.4f} | {crossings} | {note} |",
                    flush=True,
                )


if __name__ == "__main__":
    from _report import section  # this script's section of docs/benchmarks.md

    with section("tour", __doc__):
        main()
