"""Benchmark: what "most alike" costs when dlib's identity distance ranks the variants.

Each run is a fresh process, as a Studio job is (:mod:`chitrakar.web.runner`): Python starts,
imports chitrakar, and ``make_variants`` draws K variants of one photo; with ``identity`` it
also loads dlib's models, finds the photo's face once (before the workers fork) and scores
every variant's drawing with the recogniser. Baseline in the same run: the same K variants
with ``identity=False`` (FaceMesh's landmarks rank), alternated with it, run for run, on the
same photo and seed (the machine is shared: the pairing keeps its load out of the ratio).

Usage: ``python benchmarks/alike.py [--photo sample:grace_hopper] [--points 10000]
[--variants 8] [--repeat 3]``
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time

RUN = """
import json, sys, time
from pathlib import Path
from chitrakar.params import PortraitParams
from chitrakar.variants import make_variants
photo, points, count, identity, out = sys.argv[1:]
t0 = time.perf_counter()
doc = make_variants(photo, PortraitParams(points=int(points), seed=0), int(count), Path(out),
                    command_for=lambda p, d: ["chitrakar"], identity=identity == "1")
ranked = sorted({v["likeness"]["ranked_by"] for v in doc["variants"]})
best = min(v["likeness"]["identity"] or 9 for v in doc["variants"])
print(json.dumps({"seconds": time.perf_counter() - t0, "ranked_by": ranked, "best": best}))
"""


def _children_cpu() -> float:
    used = resource.getrusage(resource.RUSAGE_CHILDREN)
    return used.ru_utime + used.ru_stime


def one_run(photo: str, points: int, count: int, identity: bool) -> tuple[float, float, dict]:
    """Wall time and CPU time (the process and its workers) of one fresh process, imports
    included, and what it reported."""
    with tempfile.TemporaryDirectory() as out:
        start, cpu = time.perf_counter(), _children_cpu()
        done = subprocess.run(
            [sys.executable, "-c", RUN, photo, str(points), str(count), str(int(identity)), out],
            check=True,
            capture_output=True,
            text=True,
            env={**os.environ, "CHITRAKAR_BENCH_REPORT": "0"},
        )
        wall, cpu = time.perf_counter() - start, _children_cpu() - cpu
        return wall, cpu, json.loads(done.stdout.splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--photo", default="sample:grace_hopper")
    parser.add_argument("--points", type=int, default=10_000)
    parser.add_argument("--variants", type=int, default=8)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    one_run(args.photo, 1000, 1, True)  # the kernel cache and the disk cache, once
    times: dict[bool, list[float]] = {False: [], True: []}
    cpus: dict[bool, list[float]] = {False: [], True: []}
    seen: dict[bool, dict] = {}
    for _ in range(args.repeat):
        for identity in (False, True):
            wall, cpu, report = one_run(args.photo, args.points, args.variants, identity)
            times[identity].append(wall)
            cpus[identity].append(cpu)
            seen[identity] = report
    base, base_cpu = statistics.median(times[False]), statistics.median(cpus[False])
    print(
        f"# {args.variants} variants of {args.photo} at {args.points:,} points, "
        f"{args.repeat} runs each, alternated; load average {os.getloadavg()[0]:.1f}"
    )
    print(
        "| ranking | ranked by | wall, median (s) | vs baseline | CPU, median (s) | vs baseline "
        "| most alike's identity distance |"
    )
    print("|---|---|---:|---:|---:|---:|---:|")
    for identity, label in ((False, "landmarks (baseline)"), (True, "dlib's identity distance")):
        wall, cpu = statistics.median(times[identity]), statistics.median(cpus[identity])
        best = seen[identity]["best"]
        print(
            f"| {label} | {', '.join(seen[identity]['ranked_by'])} | {wall:.1f} "
            f"| {wall / base - 1:+.0%} | {cpu:.1f} | {cpu / base_cpu - 1:+.0%} "
            f"| {'-' if best > 2 else f'{best:.3f}'} |"
        )
    rounded = {k: [round(t, 1) for t in v] for k, v in times.items()}
    print(f"# every run (s): landmarks {rounded[False]}, identity {rounded[True]}")


if __name__ == "__main__":
    from _report import section  # this script's section of docs/benchmarks.md

    with section("alike", __doc__):
        main()
