"""Benchmark: likeness score of each stippler at 2k / 10k / 30k points, and of feature emphasis.

The score (:mod:`chitrakar.score`) compares the blurred curve with the tone it was made from
(SSIM; blur 1 % of the long side). Baseline: the paper's probabilistic stippling, in the same
run. Usage: ``python benchmarks/likeness.py [--photos sample:grace_hopper sample:astronaut]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from chitrakar import face, pipeline
from chitrakar.score import likeness


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--photos", nargs="+", default=["sample:grace_hopper", "sample:astronaut"])
    parser.add_argument("--points", type=int, nargs="+", default=[2000, 10_000, 30_000])
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()
    print(f"# {time.strftime('%Y-%m-%d')}; mean of {args.seeds} seeds; SSIM (correlation)")
    print("| photo | points | stippler | features | likeness | face likeness |")
    print("|---|---:|---|---:|---:|---:|")
    for photo in args.photos:
        base = pipeline.PortraitParams()
        prepared = pipeline.prepare_portrait(photo, base)
        faces = face.detect_faces(prepared.photo.rgb)
        box = faces[0].box if faces else None
        for n in args.points:
            for stippler, features in (("probabilistic", 0.0), ("voronoi", 0.0), ("voronoi", 2.0)):
                glob, local = [], []
                for seed in range(args.seeds):
                    params = pipeline.PortraitParams(
                        points=n, seed=seed, stippler=stippler, features=features
                    )
                    p = pipeline.make_portrait(photo, params)
                    tone, alpha = p.tone.tone, p.segmentation.alpha
                    glob.append((p.score.ssim, p.score.correlation))  # type: ignore[union-attr]
                    if box is not None:
                        s = likeness(p.curve.vertices, tone, alpha, box=box)
                        local.append((s.ssim, s.correlation))
                g = np.mean(glob, axis=0)
                f = np.mean(local, axis=0) if local else (float("nan"),) * 2
                print(
                    f"| {photo} | {n:,} | {stippler} | {features:g} | {g[0]:.3f} ({g[1]:.3f}) "
                    f"| {f[0]:.3f} ({f[1]:.3f}) |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
