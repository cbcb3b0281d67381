"""Benchmark: the whole `chitrakar portrait` process, as a user runs it, stage by stage.

Each row is a separate process (start-up and imports included), timed from outside, with the
peak resident memory of it and its helper process (:mod:`chitrakar.worker`) added up.
Baselines in the same run:

* ``import floor``: a bare interpreter importing the libraries the pipeline uses. No portrait
  run can be faster than that on this machine.
* ``cold``: the first run with an empty numba cache (what a plain ``pip install`` pays once),
  and beside it ``chitrakar warm`` on another empty cache (what ``make install`` runs) followed
  by the first portrait after it, with its ratio to the warm runs' median.
* ``--baseline REV``: the same warm runs with the code of git revision REV (exported to a
  temporary folder, first on ``PYTHONPATH``), each paired with this tree's run.

Usage: ``python benchmarks/pipeline.py [--points 10000 50000 100000] [--repeat 3]
[--baseline main] [--photo sample:astronaut]``
"""

from __future__ import annotations

import argparse
import io
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import threading
import time
from pathlib import Path

PHOTO = "sample:grace_hopper"
REPO = Path(__file__).resolve().parents[1]
IMPORTS = "import numpy, scipy.spatial, scipy.ndimage, skimage, PIL.Image, shapely, numba, click"


# as on a user's machine, Python may cache bytecode (some sandboxes set this to 1)
BASE_ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
# commands run outside the work tree: `python -m chitrakar` puts the current folder first on
# sys.path, which would hide a --baseline tree on PYTHONPATH behind this one
RUN_DIR = tempfile.gettempdir()


def _descendants(pid: int) -> list[int]:
    try:
        kids = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        return []
    out = [int(k) for k in kids]
    for k in list(out):
        out.extend(_descendants(k))
    return out


def _peak_kib(pid: int) -> int:
    """Peak resident set (VmHWM) of a live process, in KiB; 0 if it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def run(cmd: list[str], env: dict[str, str] | None = None) -> tuple[float, float]:
    """Wall seconds, and peak memory (MiB) of the process plus its helper processes.

    The peak is the sum of each process's own peak resident set (the helper is forked, so
    pages they share count twice: an upper bound); a thread samples the helpers every 20 ms
    while the call itself waits for the process, so the wall time is not rounded to a poll.
    """
    start = time.perf_counter()
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env or BASE_ENV, cwd=RUN_DIR
    )
    helpers: dict[int, int] = {}
    done = threading.Event()

    def sample() -> None:
        while not done.wait(0.02):
            for child in _descendants(proc.pid):
                helpers[child] = max(helpers.get(child, 0), _peak_kib(child))

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    _, status, usage = os.wait4(proc.pid, 0)
    elapsed = time.perf_counter() - start
    done.set()
    sampler.join()
    if os.waitstatus_to_exitcode(status) != 0:
        err = proc.stderr.read().decode() if proc.stderr else ""
        raise SystemExit(f"benchmark command failed: {' '.join(cmd)}\n{err}")
    return elapsed, (usage.ru_maxrss + sum(helpers.values())) / 1024.0


def export_revision(rev: str, folder: Path) -> str:
    """The package of git revision ``rev`` in ``folder`` (for PYTHONPATH); its short hash."""
    short = subprocess.run(
        ["git", "-C", str(REPO), "rev-parse", "--short", rev],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    data = subprocess.run(
        ["git", "-C", str(REPO), "archive", rev, "chitrakar"], capture_output=True, check=True
    ).stdout
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(folder, filter="data")
    return short


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, nargs="+", default=[10_000, 50_000, 100_000])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--max-size", type=int, default=1000)
    parser.add_argument("--stippler", default="voronoi", choices=["voronoi", "probabilistic"])
    parser.add_argument("--baseline", metavar="REV", help="also time git revision REV's code")
    parser.add_argument("--photo", default=PHOTO)
    args = parser.parse_args()

    exe = [sys.executable, "-m", "chitrakar"]
    rows: list[tuple[str, str, float, float, str]] = []
    tmp = Path(tempfile.mkdtemp(prefix="chitrakar-bench-"))
    base_env = None
    if args.baseline:
        tree = tmp / "baseline"
        tree.mkdir()
        base_label = f"baseline {args.baseline} ({export_revision(args.baseline, tree)})"
        base_env = dict(BASE_ENV, PYTHONPATH=str(tree))

    floor = [run([sys.executable, "-c", IMPORTS]) for _ in range(args.repeat)]
    rows.append(("import floor", "-", min(t for t, _ in floor), max(m for _, m in floor), ""))
    helps = [run([*exe, "--help"]) for _ in range(args.repeat)]
    rows.append(("chitrakar --help", "-", statistics.median(t for t, _ in helps), 0.0, ""))

    for n in args.points:
        out = tmp / f"p{n}"
        cmd = [
            *exe,
            "portrait",
            args.photo,
            "-n",
            str(n),
            "--seed",
            "1",
            "-o",
            str(out),
            "-q",
            "--max-size",
            str(args.max_size),
            "--stippler",
            args.stippler,
        ]
        cold_env = dict(BASE_ENV, NUMBA_CACHE_DIR=str(tmp / f"numba-cold-{n}"))
        cold, cold_mem = run(cmd, env=cold_env)
        rows.append(("portrait (cold numba cache)", f"{n:,}", cold, cold_mem, ""))
        warmed_env = dict(BASE_ENV, NUMBA_CACHE_DIR=str(tmp / f"numba-warmed-{n}"))
        compiling, compile_mem = run([*exe, "warm", "-q"], env=warmed_env)
        rows.append(("chitrakar warm (cold cache)", "-", compiling, compile_mem, ""))
        first, first_mem = run(cmd, env=warmed_env)
        run(cmd)  # untimed: fills the normal numba and bytecode caches
        if base_env is not None:
            run(cmd, env=base_env)
        # each portrait run is paired with an import-floor run just before it: on a shared
        # host both slow down together, and the pair shows whether a slow run was the host
        warm, floors, based = [], [], []
        for _ in range(args.repeat):
            floors.append(run([sys.executable, "-c", IMPORTS])[0])
            warm.append(run(cmd))
            if base_env is not None:
                based.append(run(cmd, env=base_env))
        if based:
            base_times = [t for t, _ in based]
            rows.append(
                (
                    f"portrait (warm), {base_label}",
                    f"{n:,}",
                    statistics.median(base_times),
                    max(m for _, m in based),
                    f"range {min(base_times):.2f}-{max(base_times):.2f}",
                )
            )
        doc = json.loads((out / "curve.json").read_text())
        stages = " ".join(f"{k}={v:.2f}" for k, v in doc["timings_s"].items())
        times = [t for t, _ in warm]
        above_floor = statistics.median(t - f for t, f in zip(times, floors, strict=True))
        spread = f"range {min(times):.2f}-{max(times):.2f}, minus paired floor {above_floor:.2f}; "
        median = statistics.median(times)
        rows.append(("portrait (warm)", f"{n:,}", median, max(m for _, m in warm), spread + stages))
        ratios = f"{first / median:.2f} x warm (the cold run: {cold / median:.2f} x)"
        rows.append(("portrait (first after warm)", f"{n:,}", first, first_mem, ratios))

    print(
        f"# chitrakar portrait {args.photo}, --stippler {args.stippler}, max-size {args.max_size}, "
        f"median of {args.repeat}"
    )
    print(f"# {time.strftime('%Y-%m-%d')}, {os.cpu_count()} cores, Python {sys.version.split()[0]}")
    header = f"| {'run':<40} | {'points':>8} | {'seconds':>8} | {'peak MiB':>8} |"
    print(header + " spread; stages (s, last run) |")
    print(f"|{'-' * 42}|{'-' * 10}|{'-' * 10}|{'-' * 10}|{'-' * 22}|")
    for name, n, secs, mem, stages in rows:
        mem_text = f"{mem:8.0f}" if mem else f"{'':>8}"
        print(f"| {name:<40} | {n:>8} | {secs:8.2f} | {mem_text} | {stages} |")


if __name__ == "__main__":
    from _report import section  # this script's section of docs/benchmarks.md

    with section("pipeline", __doc__):
        main()
