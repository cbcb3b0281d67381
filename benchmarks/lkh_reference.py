"""Benchmark: how far "LKH-3 cheap" is from optimal, where its time goes, and how ours compares.

The quality-mode target of issue #4 asks for a tour at or below LKH-3 cheap's length in at most a
third of its time. This script measures what that asks. For each point set (the ones
``benchmarks/tour.py`` uses) it runs, in the same process:

* ``LKH-3 cheap`` (the baseline, parameters as in ``benchmarks/tour.py``) with its trace on, which
  reports the Held-Karp lower bound its subgradient ascent reached and the split of its time
  into preprocessing (mostly that ascent) and the one Lin-Kernighan trial;
* ``LKH-3, N trials``: the same with ``MAX_TRIALS = N`` (default 100, sizes up to
  ``--reference-max`` only: it is slow), a near-optimal reference;
* ours, ``--solver lk --time-budget T`` for T = 1/3, 1 and 2 times LKH-3 cheap's time.

Lengths are reported against the Held-Karp bound (no tour can be shorter) and against LKH-3
cheap. Needs the benchmark extra: ``pip install -e '.[bench]'``.
Usage: ``python benchmarks/lkh_reference.py [--sizes 10000 100000] [--kinds uniform face]``
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import time

import numpy as np
from tour import LKH_PARAMS, lkh_solve, point_set, warm_up

from chitrakar.curve import geometry, tour

_BOUND = re.compile(r"Lower bound = ([\d.]+), Ascent time = ([\d.]+) sec")
_PRE = re.compile(r"Preprocessing time = ([\d.]+) sec")
_TRIAL = re.compile(r"\* 1: Cost = (\d+), Time = ([\d.]+) sec")


def traced_lkh(points: np.ndarray, trials: int = 1) -> dict[str, float]:
    """Run LKH-3 (cheap settings, ``trials`` trials) and read its trace."""
    params = LKH_PARAMS.replace("TRACE_LEVEL = 0", "TRACE_LEVEL = 1").replace(
        "MAX_TRIALS = 1", f"MAX_TRIALS = {trials}"
    )
    order, seconds, output = lkh_solve(points, params)
    bound, ascent = _BOUND.search(output).groups()  # type: ignore[union-attr]
    pre = _PRE.search(output).group(1)  # type: ignore[union-attr]
    first_trial = _TRIAL.search(output).group(2)  # type: ignore[union-attr]
    return {
        "length": geometry.tour_length(points, order),
        "seconds": seconds,
        "bound": float(bound) / 1000,  # LKH works on coordinates x 1000
        "ascent": float(ascent),
        "preprocessing": float(pre),
        "trial": float(first_trial),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000])
    parser.add_argument("--kinds", nargs="+", default=["uniform", "face"])
    parser.add_argument("--trials", type=int, default=100, help="trials of the reference run")
    parser.add_argument("--reference-max", type=int, default=10_000)
    parser.add_argument("--budgets", type=float, nargs="+", default=[1 / 3, 1, 2])
    args = parser.parse_args()
    warm_up()
    print(f"# {time.strftime('%Y-%m-%d')}, {os.cpu_count()} cores, Python {sys.version.split()[0]}")
    print("| points | set | run | seconds | length | above the HK bound | / LKH-3 cheap | note |")
    print("|---:|---|---|---:|---:|---:|---:|---|")
    for n in args.sizes:
        for kind in args.kinds:
            pts = point_set(kind, n)
            cheap = traced_lkh(pts)
            bound = cheap["bound"]
            rows = [
                (
                    "LKH-3 cheap (baseline)",
                    cheap["seconds"],
                    cheap["length"],
                    f"preprocessing {cheap['preprocessing']:.2f} s (ascent {cheap['ascent']:.2f} s)"
                    f", the one trial {cheap['trial']:.2f} s",
                )
            ]
            if n <= args.reference_max:
                ref = traced_lkh(pts, args.trials)
                rows.append(
                    (f"LKH-3, {args.trials} trials", ref["seconds"], ref["length"], "reference")
                )
            for factor in args.budgets:
                budget = cheap["seconds"] * factor
                start = time.perf_counter()
                order, info = tour.solve_tour_info(pts, solver="lk", time_budget=budget, rng=1)
                rows.append(
                    (
                        f"ours, lk, {factor:.2g} x LKH's time",
                        time.perf_counter() - start,
                        geometry.tour_length(pts, order),
                        f"{info.kicks:,} kicks",
                    )
                )
            for name, secs, length, note in rows:
                print(
                    f"| {n:,} | {kind} | {name} | {secs:.2f} | {length:,.0f} | "
                    f"{100 * (length / bound - 1):.2f} % | {length / cheap['length']:.4f} | "
                    f"{note} |",
                    flush=True,
                )
            print(f"| {n:,} | {kind} | Held-Karp bound (LKH's ascent) | | {bound:,.0f} | | | |")


if __name__ == "__main__":
    from _report import section  # this script's section of docs/benchmarks.md

    with section("lkh_reference", __doc__):
        main()
