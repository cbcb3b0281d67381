"""Benchmark: ``chitrakar batch`` against a shell loop running ``chitrakar portrait`` once a photo.

The same photos (by default 24 one-face photos of ``/work/faces/MANIFEST.tsv``, made by
``benchmarks/gather_faces.py``; where there are fewer, the bundled samples cropped and
mirrored make up the number), the same options and seed, in one run: first the loop (a
``bash`` ``for`` loop, one ``chitrakar portrait PHOTO -o OUT/<stem>`` process a photo, as a
user would write it), then ``chitrakar batch DIR -o OUT`` (a worker process per core, each
importing and loading the kernels once). Wall-clock seconds of each; throughput in photos per
minute; and a check that every photo's curve is the same vertex for vertex in both.

Usage: ``python benchmarks/batch.py [--photos 24] [--points 10000] [--jobs N] [--repeat 1]``
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image

FACES = Path("/work/faces")


def gather(folder: Path, count: int) -> list[str]:
    """``count`` photos copied into ``folder``: one-face photos from the manifest first."""
    chosen: list[str] = []
    manifest = FACES / "MANIFEST.tsv"
    if manifest.is_file():
        for line in manifest.read_text().splitlines()[1:]:
            name, _, _, faces = line.split("\t")
            if faces == "1" and (FACES / name).is_file() and len(chosen) < count:
                (folder / name).write_bytes((FACES / name).read_bytes())
                chosen.append(f"manifest {name}")
    import skimage.data

    samples = [skimage.data.astronaut()]
    k = 0
    while len(chosen) < count:  # the sample cropped and mirrored: another photo each time
        image = np.asarray(samples[0])
        cut = 8 * (k // 2)
        image = image[cut:, cut : image.shape[1] - cut]
        if k % 2:
            image = image[:, ::-1]
        Image.fromarray(image).save(folder / f"sample-{k:02d}.png")
        chosen.append(f"sample-{k:02d}.png")
        k += 1
    return chosen


def chitrakar() -> list[str]:
    return [sys.executable, "-m", "chitrakar"]


def run_loop(photos: Path, out: Path, options: list[str]) -> float:
    """The shell loop's wall-clock seconds."""
    command = shlex.join(chitrakar())
    script = (
        f'for p in {shlex.quote(str(photos))}/*; do n=$(basename "$p"); '
        f'{command} portrait "$p" -o {shlex.quote(str(out))}/"${{n%.*}}" '
        f"{shlex.join(options)} || true; done"
    )
    start = time.perf_counter()
    subprocess.run(["bash", "-c", script], check=True)
    return time.perf_counter() - start


def run_batch(photos: Path, out: Path, options: list[str], jobs: int | None) -> float:
    start = time.perf_counter()
    extra = [] if jobs is None else ["--jobs", str(jobs)]
    subprocess.run([*chitrakar(), "batch", str(photos), "-o", str(out), *options, *extra])
    return time.perf_counter() - start


def same_curves(a: Path, b: Path) -> tuple[int, int]:
    """(photos made in both with the same vertices, photos made in either)."""
    names = {p.name for p in a.iterdir() if p.is_dir()} | {
        p.name for p in b.iterdir() if p.is_dir()
    }
    same = 0
    for name in names:
        try:
            va = json.loads((a / name / "curve.json").read_text())["vertices"]
            vb = json.loads((b / name / "curve.json").read_text())["vertices"]
        except OSError:
            continue
        same += va == vb
    return same, len(names)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--photos", type=int, default=24)
    parser.add_argument("--points", type=int, default=10_000)
    parser.add_argument("--jobs", type=int, default=None)
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="chitrakar-batch-bench-"))
    photos = work / "photos"
    photos.mkdir()
    chosen = gather(photos, args.photos)
    options = ["-n", str(args.points), "--seed", "1", "-q"]
    # the kernels loaded once, so that neither side pays a compile
    subprocess.run([*chitrakar(), "warm"], check=True, stdout=subprocess.DEVNULL)
    loops, batches = [], []
    for k in range(args.repeat):
        loops.append(run_loop(photos, work / f"loop-{k}", options))
        batches.append(run_batch(photos, work / f"batch-{k}", options, args.jobs))
    same, made = same_curves(work / "loop-0", work / "batch-0")
    with open(work / "batch-0" / "summary.json") as handle:
        counts = json.load(handle)["counts"]
    loop, batched = statistics.median(loops), statistics.median(batches)
    manifest = sum(c.startswith("manifest") for c in chosen)
    jobs = args.jobs or len(os.sched_getaffinity(0))
    print(
        f"# {args.photos} photos ({manifest} from {FACES}/MANIFEST.tsv, "
        f"{args.photos - manifest} the astronaut cropped and mirrored), {args.points:,} points, "
        f"--seed 1, stages.png included; `batch` with {jobs} worker processes; "
        f"`uptime` load average {os.getloadavg()[0]:.1f} at the end; "
        f"median of {args.repeat}, the loop and the batch in turn"
    )
    print("| run | seconds | photos per minute | throughput vs the loop |")
    print("|---|---:|---:|---:|")
    for name, seconds in (
        ("shell loop of `chitrakar portrait`", loop),
        ("`chitrakar batch`", batched),
    ):
        print(
            f"| {name} | {seconds:.1f} | {60 * args.photos / seconds:.1f} | "
            f"{loop / seconds:.2f} x |"
        )
    print(
        f"# batch summary: {counts}; curves identical to the loop's, vertex for vertex: "
        f"{same} of {made} photos"
    )


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _report import section  # this script's section of docs/benchmarks.md

    with section("batch", __doc__):
        main()
