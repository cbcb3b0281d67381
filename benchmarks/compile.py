"""Benchmark: where a first run's kernel compile goes, kernel by kernel, and the warm load.

Runs :func:`chitrakar.warm.warm` in a fresh process on an empty ``NUMBA_CACHE_DIR`` (the
compile of a first run), then again in another fresh process on the cache it filled (the
baseline: what every later run pays to load the same kernels). In the first, numba's compiler
events give the CPU seconds of each compiled function, its callees' compiles subtracted, and
of each compiler pass; the LLVM part is the time under numba's LLVM lock.

Usage: ``python benchmarks/compile.py [--solver ils] [--uncross exact] [--top 15]``
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

PROBE = r"""
import collections, json, sys, time
from numba.core import event
from chitrakar import warm

clock = time.process_time
by_function, by_pass, stack, llvm = collections.Counter(), collections.Counter(), [], [0.0, []]


class Passes(event.Listener):
    def on_start(self, ev):
        stack.append([clock(), 0.0])

    def on_end(self, ev):
        start, inner = stack.pop()
        spent = clock() - start
        if stack:
            stack[-1][1] += spent
        own = spent - inner
        by_function[ev.data["qualname"]] += own
        by_pass[ev.data["name"].split(" ")[0]] += own


class Llvm(event.Listener):
    def on_start(self, ev):
        llvm[1].append(clock())

    def on_end(self, ev):
        llvm[0] += clock() - llvm[1].pop()


event.register("numba:run_pass", Passes())
event.register("numba:llvm_lock", Llvm())
choices = warm.Choices(solver=sys.argv[1], uncross=sys.argv[2])
wall, cpu = time.perf_counter(), clock()
warm._run_tiny(choices, None)  # in this process only (warm.warm would fork a second one)
print(json.dumps({
    "wall": time.perf_counter() - wall, "cpu": clock() - cpu, "llvm": llvm[0],
    "functions": by_function.most_common(), "passes": by_pass.most_common(),
}))
"""


def _probe(cache: str, solver: str, uncross: str) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    done = subprocess.run(
        [sys.executable, "-c", PROBE, solver, uncross],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return dict(json.loads(done.stdout.splitlines()[-1]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--solver", default="ils", choices=["ils", "lk", "greedy-2opt"])
    parser.add_argument("--uncross", default="exact", choices=["exact", "raster"])
    parser.add_argument("--top", type=int, default=15)
    args = parser.parse_args()
    cache = tempfile.mkdtemp(prefix="chitrakar-compile-bench-")
    cold = _probe(cache, args.solver, args.uncross)
    loaded = _probe(cache, args.solver, args.uncross)

    print(f"# kernels of --solver {args.solver} --uncross {args.uncross}, one process, CPU s")
    print("| run | CPU s | wall s |")
    print("|---|---:|---:|")
    print(f"| load from the cache (baseline) | {loaded['cpu']:.2f} | {loaded['wall']:.2f} |")
    print(f"| compile, empty cache | {cold['cpu']:.2f} | {cold['wall']:.2f} |")
    print(f"| ... of it under the LLVM lock | {cold['llvm']:.2f} | |")
    print("\n| compiler pass | CPU s |\n|---|---:|")
    for name, secs in cold["passes"][:6]:
        print(f"| {name} | {secs:.2f} |")
    print("\n| function (its callees' compiles not counted) | CPU s |\n|---|---:|")
    for name, secs in cold["functions"][: args.top]:
        print(f"| {name} | {secs:.2f} |")


if __name__ == "__main__":
    from _report import section  # this script's section of docs/benchmarks.md

    with section("compile", __doc__):
        main()
