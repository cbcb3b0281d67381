"""Stage 8 front door: a curve becomes a checked, timed drawing job for the robot or a plotter.

place on the sheet -> plan the motion -> check every pose is reachable on one IK branch within
joint speed limits -> emit URScript programs -> statically check them. Nothing is written
here; the CLI writes the files and :mod:`chitrakar.send` sends them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .config import DrawingConfig
from .errors import ReachabilityError
from .place import Placement, place, sheet_to_base
from .plan import MotionPlan, plan_motion
from .urscript import Program, check_script, emit_programs


@dataclass(frozen=True)
class DrawingJob:
    """Everything needed to draw one curve, with its time estimate."""

    placement: Placement
    plan: MotionPlan
    base_path: np.ndarray  # (M, 3) pen-tip positions in the base frame, closed (last = first)
    programs: list[Program]
    joints: np.ndarray | None  # (K, 6) joint path from the reachability check
    branch: str

    @property
    def script(self) -> str:
        return "".join(p.text for p in self.programs)

    @property
    def total_time(self) -> float:
        return float(sum(p.planned_s for p in self.programs))

    def summary(self) -> dict[str, Any]:
        return {
            "vertices": len(self.placement.sheet_xy),
            "moves": sum(p.moves for p in self.programs),
            "programs": len(self.programs),
            "path_length_m": self.plan.length,
            "planned_s": self.total_time,
            "drawing_s": self.plan.total_time,
            "stop_and_go_s": self.plan.stop_and_go_time,
            "line_bound_s": self.plan.line_bound_time,
            "scale_mm_per_px": self.placement.scale * 1000,
            "merged_vertices": self.placement.merged,
            "simplified_vertices": self.placement.simplified,
            "ik_branch": self.branch,
        }


def plan_drawing(
    vertices_px: np.ndarray,
    width_px: int,
    height_px: int,
    config: DrawingConfig,
    *,
    dry_run: bool = False,
    check_reach: bool = True,
) -> DrawingJob:
    """Place, plan, check reachability, emit and check URScript for one curve.

    Raises
    ------
    ReachabilityError
        If the drawing does not fit the sheet, a pose is out of reach, near a singularity,
        needs an IK branch change, or exceeds a joint speed limit (the first offending point
        is named). Nothing is emitted in that case.
    """
    placement = place(vertices_px, width_px, height_px, config)
    m = config.motion
    plan = plan_motion(
        placement.sheet_xy,
        speed=m.speed,
        acceleration=m.acceleration,
        cornering=m.cornering,
        blend=m.blend,
    )
    base_path = sheet_to_base(plan.path, config.sheet)
    lift = config.sheet.axes[2] * m.pen_up
    height = m.pen_up if dry_run else 0.0
    joints: np.ndarray | None = None
    branch = "not checked"
    q_start = np.zeros(6)
    if check_reach:
        from .reach import check_reachability

        drawn = base_path + config.sheet.axes[2] * height
        positions = np.vstack([base_path[:1] + lift, drawn, base_path[-1:] + lift])
        touch = m.pen_up / m.approach_speed
        times = np.concatenate([[touch], plan.times, [touch]])
        report = check_reachability(
            positions,
            np.array(config.tool.orientation),
            tcp=np.array(config.tool.tcp),
            model=config.robot.model,
            segment_times=times,
        )
        joints, branch, q_start = report.joints, report.branch, report.joints[0]
    programs = emit_programs(base_path, plan, config, q_start=q_start, dry_run=dry_run)
    problems = check_script("".join(p.text for p in programs), config)
    if problems:  # never expected: our emitter and checker disagree
        raise ReachabilityError(
            f"internal error: the emitted script fails its check: {problems[0]}"
        )
    return DrawingJob(placement, plan, base_path, programs, joints, branch)
