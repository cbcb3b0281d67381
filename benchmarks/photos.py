"""Benchmark: photos users bring (thumbnails, a small face in a scene, a greyscale speaker the
segmentation model misses) and the samples, at 3,000, 10,000 and 100,000 points (issue 13).

Each cell is one ``chitrakar portrait`` process: its outcome (a verified curve, or the error's
first words), seconds, the working size and the person region's source (``model`` or ``face``).
The baseline in the same run is ``--baseline REV`` (default ``main``): the same commands with
that revision's code, which refuses some of these photos.

Usage: ``python benchmarks/photos.py [--points 3000 10000 100000] [--baseline main]``
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import skimage.data

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from conftest import compose_hard_photos  # the photos the tests use
from pipeline import BASE_ENV, RUN_DIR, export_revision

SAMPLES = ["sample:grace_hopper", "sample:astronaut", "sample:camera"]


def portrait(photo: str, points: int, out: Path, env: dict[str, str]) -> str:
    cmd = [sys.executable, "-m", "chitrakar", "portrait", photo, "-n", str(points)]
    cmd += ["--seed", "1", "-q", "--no-stages", "-o", str(out)]
    start = time.perf_counter()
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=RUN_DIR, check=False)
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        lines = done.stderr.strip().splitlines() or ["?"]
        return f"**fails**: {lines[-1].removeprefix('chitrakar: error: ')[:70]}"
    doc = json.loads((out / "curve.json").read_text())
    region = (doc.get("framing") or {}).get("region", "-")
    assert doc["verified_simple"] and doc["points"] == points
    return f"ok {seconds:.1f} s, {doc['width']}x{doc['height']}, {region}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, nargs="+", default=[3000, 10_000, 100_000])
    parser.add_argument("--baseline", default="main", metavar="REV")
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="chitrakar-photos-"))
    hard = compose_hard_photos(tmp, np.asarray(skimage.data.astronaut()))
    photos = [*[str(p) for p in hard.values()], *SAMPLES]
    tree = tmp / "baseline"
    tree.mkdir()
    short = export_revision(args.baseline, tree)
    codes = [
        (f"{args.baseline} ({short})", dict(BASE_ENV, PYTHONPATH=str(tree))),
        ("this tree", BASE_ENV),
    ]
    print(f"# chitrakar portrait PHOTO -n N --seed 1, {time.strftime('%Y-%m-%d')}")
    print("| photo | N | " + " | ".join(label for label, _ in codes) + " |")
    print("|---|---:|" + "---|" * len(codes))
    for photo in photos:
        for n in args.points:
            cells = []
            for k, (_, env) in enumerate(codes):
                out = tmp / f"{Path(photo.removeprefix('sample:')).stem}-{n}-{k}"
                cells.append(portrait(photo, n, out, env))
            name = Path(photo).name if not photo.startswith("sample:") else photo
            print(f"| {name} | {n:,} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    from _report import section  # this script's section of docs/benchmarks.md

    with section("photos", __doc__):
        main()
