"""Benchmark: drawing time of a portrait against stop-and-go, and what bounds it.

Baseline in the same run: *stop-and-go*, one blocking move per point (a triangle or trapezoid
from rest to rest on every segment), which is what the paper's 27 minutes for 10,000 points
amount to. Rows:

* the look-ahead planner (junction deviation, GRBL's method) at several cornering deviations;
* *fillet bound*: every corner rounded by the largest circular arc that still fits in half of
  each neighbouring segment, taken at the speed where its centripetal acceleration is the
  acceleration limit. A pen that follows the line through the stipples cannot corner faster
  (wider arcs cut across the neighbouring corners), so this bounds any planner;
* *straight-line bound*: no corner limit at all, only speed and acceleration along the path;
* for the robot, what ``chitrakar plan`` prints: the whole plan (its programs, the arm at rest
  at each seam between them, the touch-downs, lifts and travel) against the fillet bound with
  the same rests and pen lifts, which it prints beside it.

Usage: ``python benchmarks/drawing.py [CURVE.json] [--config robot.toml]``
(default: the `make demo` portrait, 10,000 points of Grace Hopper, seed 2026).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from chitrakar.machine.config import load_config
from chitrakar.machine.place import place
from chitrakar.machine.plan import line_bound_limits, plan_motion

CORNERING_MM = (0.05, 0.1, 0.2, 0.5, 1.0, 2.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("curve", nargs="?", type=Path, help="a curve.json [default: the demo]")
    parser.add_argument("--config", type=Path, default=None)
    args = parser.parse_args()
    if args.curve is None:
        from chitrakar.params import PortraitParams
        from chitrakar.pipeline import make_portrait

        portrait = make_portrait("sample:grace_hopper", PortraitParams(seed=2026))
        vertices, width, height = (
            portrait.curve.vertices,
            portrait.photo.width,
            portrait.photo.height,
        )
        name = "make demo portrait (Grace Hopper, 10,000 points, seed 2026)"
    else:
        doc = json.loads(args.curve.read_text())
        vertices = np.asarray(doc["vertices"], float)
        width, height, name = doc["width"], doc["height"], str(args.curve)
    config = load_config(args.config)
    m = config.motion
    xy = place(vertices, width, height, config).sheet_xy
    bound = plan_motion(xy, speed=m.speed, acceleration=m.acceleration, cornering=0)
    stop_go = bound.stop_and_go_time

    rows: list[tuple[str, float, str]] = [("stop-and-go (baseline)", stop_go, "")]
    for mm in CORNERING_MM:
        for blend in (None, m.blend):
            plan = plan_motion(
                xy, speed=m.speed, acceleration=m.acceleration, cornering=mm / 1000, blend=blend
            )
            default = " **(default)**" if blend and abs(mm / 1000 - m.cornering) < 1e-12 else ""
            kind = "GRBL junction deviation" if blend is None else "+ blend arcs"
            rows.append((f"planner, cornering {mm:g} mm, {kind}{default}", plan.total_time, ""))
    corners = line_bound_limits(bound.path, m.speed, m.acceleration)[1:-1]
    rows.append(
        (
            "fillet bound (line followed)",
            bound.line_bound_time,
            f"median corner speed {np.median(corners) * 1000:.0f} mm/s",
        )
    )
    free = plan_motion(xy, speed=m.speed, acceleration=m.acceleration, cornering=1e9)
    rows.append(("straight-line bound (no corners)", free.total_time, ""))
    if not config.device.is_plotter:
        from chitrakar.machine.job import plan_drawing

        job = plan_drawing(vertices, width, height, config)
        info = job.summary()
        drawn, line = job.plan.total_time, job.plan.line_bound_time
        rows.append(
            (
                f"robot: the plan `chitrakar plan` prints ({info['programs']} programs)",
                info["planned_s"],
                f"{info['planned_s'] / info['line_bound_s']:.3f} x the bound below; its "
                f"drawing moves {drawn / line:.3f} x the fillet bound with the same rests",
            )
        )
        rows.append(
            (
                "robot: fillet bound with the same rests and pen lifts (printed beside it)",
                info["line_bound_s"],
                f"{info['line_bound_s'] - line:.1f} s of touch-downs, lifts and travel",
            )
        )

    print(f"# {name}: {len(xy):,} moves, {bound.length:.2f} m, {config.drawing.size * 1000:g} mm")
    print(
        f"# {m.speed:g} m/s, {m.acceleration:g} m/s^2; {time.strftime('%Y-%m-%d')}, "
        f"{platform.python_version()}"
    )
    print("| run | minutes | vs stop-and-go | note |")
    print("|---|---:|---:|---|")
    for label, seconds, note in rows:
        print(f"| {label} | {seconds / 60:.2f} | {100 * seconds / stop_go:.0f} % | {note} |")


if __name__ == "__main__":
    from _report import section  # this script's section of docs/benchmarks.md

    with section("drawing", __doc__):
        main()
