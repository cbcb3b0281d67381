"""Benchmark: `chitrakar animate` of a 10,000-point portrait into 20 s at 30 fps (issue 30).

Each row is a process of its own, timed from start to exit, its peak memory the process's and
its children's (ffmpeg's too: benchmarks/pipeline.py's ``run``), the best wall time and the
largest peak of ``--repeat`` runs. Baselines in the same run, each after the same read and
motion plan (UR5, the curve's 150 mm and 0.5 mm pen): *read and plan* alone; *the still
picture*, ``render_drawing`` of the curve at the video's 1080 px (what one ``curve.png``-like
picture costs); *the frames alone*, all 600 of them drawn (``animation_frames``) and none
encoded. Then the command itself, writing a GIF (Pillow, the default install) and an MP4
(imageio-ffmpeg's ffmpeg, the ``video`` extra). Targets: at most 30 s and 500 MB.

Usage: ``python benchmarks/animate.py [CURVE.json] [--repeat N]`` (default: the `make demo`
portrait, Grace Hopper at 10,000 points, seed 2026, made once by ``chitrakar portrait``).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import machine, section
from pipeline import run

#: One stage after the read and the plan, as ``chitrakar animate`` plans (argv: CURVE STAGE).
STAGE = """
import sys
from chitrakar.machine.job import plan_drawing
from chitrakar.machine.request import DrawingRequest, request_config
from chitrakar.output import animate
from chitrakar.output.export import read_curve
from chitrakar.output.render import render_drawing
curve = read_curve(sys.argv[1])
size_mm, pen_mm = animate.drawn_with(curve.doc)
config = request_config(DrawingRequest(size=f"{size_mm:g}mm"))
job = plan_drawing(curve.vertices, curve.width, curve.height, config, check_reach=False,
                   motion_only=True)
line = animate.timeline_from_plan(job.plan, job.placement, curve.width, curve.height,
                                  pen_mm=pen_mm, pauses=job.pauses)
if sys.argv[2] == "still":
    render_drawing(curve.vertices, curve.width, curve.height, pen_px=line.pen_px,
                   scale=1080 / max(curve.width, curve.height))
elif sys.argv[2] == "frames":
    for frame in animate.animation_frames(line, animate.AnimationSettings()):
        pass
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("curve", nargs="?", type=Path, help="a curve.json [default: the demo]")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    exe = [sys.executable, "-m", "chitrakar"]
    with tempfile.TemporaryDirectory() as folder:
        tmp = Path(folder)
        curve = args.curve
        if curve is None:
            run([*exe, "portrait", "sample:grace_hopper", "-n", "10000", "--seed", "2026",
                 "-o", str(tmp / "demo"), "--no-stages", "-q"])  # fmt: skip
            curve = tmp / "demo" / "curve.json"
        curve = curve.resolve()
        stage = [sys.executable, "-c", STAGE, str(curve)]
        animate = [*exe, "animate", str(curve), "-q", "-o"]
        rows = [
            ("read and plan (baseline)", [*stage, "plan"]),
            ("the still picture, 1080 px (baseline)", [*stage, "still"]),
            ("the 600 frames, not encoded (baseline)", [*stage, "frames"]),
            ("`chitrakar animate -o t.gif`", [*animate, str(tmp / "t.gif")]),
            ("`chitrakar animate -o t.mp4`", [*animate, str(tmp / "t.mp4")]),
        ]
        loads = [os.getloadavg()[0]]
        results = []
        for name, cmd in rows:
            runs = [run(cmd) for _ in range(args.repeat)]
            loads.append(os.getloadavg()[0])
            made = next((Path(c) for c in cmd if c.endswith((".gif", ".mp4"))), None)
            size = f"{made.stat().st_size / 1e6:.2f}" if made is not None else "-"
            results.append((name, min(t for t, _ in runs), max(m for _, m in runs), size))
    print(f"# {machine()}; load average (1 min) {min(loads):.1f} to {max(loads):.1f} during")
    print(
        f"# the run; {curve.name if args.curve else 'the demo portrait (10,000 points)'}, the "
        f"UR5's plan, 20 s at 30 fps, 1080 px; best of {args.repeat}. Target: <= 30 s, <= 500 MB."
    )
    print("| what | wall s | peak MB | file MB |")
    print("|---|---:|---:|---:|")
    for name, seconds, peak, size in results:
        print(f"| {name} | {seconds:.2f} | {peak:.0f} | {size} |")


if __name__ == "__main__":
    with section("animate", __doc__):
        main()
