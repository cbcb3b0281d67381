"""Stage 8 front door: a curve becomes a checked, timed drawing job for the robot or a plotter.

Robot: place on the sheet -> plan the motion -> check every pose is reachable on one IK
branch within joint speed limits -> emit URScript programs -> statically check them.
Plotter (``config.device.is_plotter``): place on the paper -> check it is inside the device's
work area -> plan the motion with the device's own limits, plus its pen lifts and the travel
from and back to the origin. Nothing is written here; the CLI writes the files and
:mod:`chitrakar.devices.send` sends them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..curve.geometry import is_simple_closed
from ..curve.records import as_vertices
from ..errors import GeometryError, ReachabilityError
from .config import Device, DrawingConfig
from .place import Placement, floor_tenth_mm, largest_factor, place, sheet_to_base
from .plan import MotionPlan, plan_motion, segment_times
from .urscript import Program, emit_programs, program_spans, touch_seconds
from .urscript_check import check_script


@dataclass(frozen=True)
class DrawingJob:
    """Everything needed to draw one curve, with its time estimate."""

    placement: Placement
    plan: MotionPlan
    base_path: np.ndarray  # (M, 3) pen-tip positions in the base frame, closed (last = first)
    programs: list[Program]
    joints: np.ndarray | None  # (K, 6) joint path from the reachability check
    branch: str
    device: Device | None = None
    overhead_s: float = 0.0  # plotter: pen lifts and the travel to the start and back
    #: ``(vertex, seconds)``: where the pen stands still beyond :attr:`plan`'s motion (the
    #: robot's touch-down and lift at each program's ends; the plotter's travel and pen at the
    #: start and the end), so that a time-lapse's clock ends at :attr:`total_time`
    pauses: tuple[tuple[int, float], ...] = ()

    @property
    def script(self) -> str:
        return "".join(p.text for p in self.programs)

    @property
    def total_time(self) -> float:
        """The planned time on the device: the robot's programs, or the plotter's plan plus
        its pen lifts and travel."""
        if self.programs:
            return float(sum(p.seconds for p in self.programs))
        return self.plan.total_time + self.overhead_s

    def summary(self) -> dict[str, Any]:
        return {
            "vertices": len(self.placement.sheet_xy),
            "moves": sum(p.moves for p in self.programs) or len(self.plan.lengths),
            "programs": len(self.programs),
            "path_length_m": self.plan.length,
            "planned_s": self.total_time,
            "drawing_s": self.plan.total_time,
            # the same pen lifts, travel and approach as planned_s, so the two compare
            "stop_and_go_s": self.plan.stop_and_go_time + self.total_time - self.plan.total_time,
            # the same too: the least time of the line, plus what no motion of these
            # programs avoids (the touch-downs, lifts and travel)
            "line_bound_s": self.plan.line_bound_time + self.total_time - self.plan.total_time,
            "scale_mm_per_px": self.placement.scale * 1000,
            "long_side_mm": self.placement.size * 1000,  # the frame's: drawing.size, or fitted
            "line_mm": [v * 1000 for v in self.placement.line_size],
            "fit": self.placement.fitted,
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
    motion_only: bool = False,
) -> DrawingJob:
    """Place, plan, check reachability, emit and check URScript for one curve.

    ``motion_only`` stops after the motion plan: a robot's job then has no programs (nothing
    is emitted or checked; ``chitrakar animate`` needs the timing alone).

    Raises
    ------
    GeometryError
        If ``vertices_px`` is not a simple closed ring (at least 3 finite vertices; no two
        edges crossing or touching, no three vertices all on one line): a curve read from a
        file is verified again before anything is planned from it.
    ReachabilityError
        If the drawing does not fit the sheet, a pose is out of reach, near a singularity,
        needs an IK branch change, or exceeds a joint speed limit (the first offending point
        is named). Nothing is emitted in that case.
    """
    placement = place(_simple_ring(vertices_px), width_px, height_px, config)
    if config.device.is_plotter:
        return plan_plot(placement, config)
    m = config.motion
    spans = program_spans(len(placement.sheet_xy), config.robot.max_moves)
    # every program but the last ends with a blend radius of 0 and a lift: the arm stops there
    seams = [last for _, last in spans]
    plan = plan_motion(
        placement.sheet_xy,
        speed=m.speed,
        acceleration=m.acceleration,
        cornering=m.cornering,
        blend=m.blend,
        stops=seams[:-1],
    )
    base_path = sheet_to_base(plan.path, config.sheet)
    touch = touch_seconds(m)
    pauses = tuple(pause for first, last in spans for pause in ((first - 1, touch), (last, touch)))
    if motion_only:
        # the programs' time without emitting them: each touches down and lifts once
        overhead = sum(seconds for _, seconds in pauses)
        return DrawingJob(
            placement, plan, base_path, [], None, "not checked", config.device, overhead, pauses
        )
    lift = config.sheet.axes[2] * m.pen_up
    height = m.pen_up if dry_run else 0.0
    joints: np.ndarray | None = None
    branch = "not checked"
    q_start = np.zeros(6)
    if check_reach:
        from .reach import check_reachability

        # every pose the programs command: each program goes down at its first point and up
        # at its last (urscript), the touch-downs and lifts timed at the approach speed
        drawn = base_path + config.sheet.axes[2] * height
        pieces = [base_path[:1] + lift]
        timed: list[np.ndarray] = []
        for first, last in spans:
            # the next program's approach is where this one lifted the pen: not repeated
            pieces += [drawn[first - 1 : last + 1], base_path[last : last + 1] + lift]
            timed.append(np.concatenate([[touch], plan.times[first - 1 : last], [touch]]))
        positions = np.vstack(pieces)
        times = np.concatenate(timed)
        report = check_reachability(
            positions,
            np.array(config.tool.orientation),
            tcp=np.array(config.tool.tcp),
            model=config.robot.model,
            segment_times=times,
        )
        joints, branch, q_start = report.joints, report.branch, report.joints[0]
    programs = emit_programs(base_path, plan, config, q_start=q_start, dry_run=dry_run)
    # the joint move is checked against the arm's kinematics only when reach was checked
    problems = check_script("".join(p.text for p in programs), config, kinematics=check_reach)
    if problems:  # never expected: our emitter and checker disagree
        raise ReachabilityError(
            f"internal error: the emitted script fails its check: {problems[0]}"
        )
    return DrawingJob(
        placement, plan, base_path, programs, joints, branch, config.device, pauses=pauses
    )


def _simple_ring(vertices: object) -> np.ndarray:
    """``vertices`` as an (N, 2) float array if they form a simple closed ring, else an error."""
    v = as_vertices(vertices)
    if not is_simple_closed(v):
        import shapely

        reason = shapely.is_valid_reason(shapely.Polygon(v))
        raise GeometryError(
            f"the curve is not a simple closed ring ({reason}): it crosses or touches "
            "itself, or its vertices lie on one line; nothing was planned"
        )
    return v


def check_fits_device(
    sheet_xy: np.ndarray, config: DrawingConfig, *, placement: Placement | None = None
) -> None:
    """Refuse a drawing the plotter cannot reach, naming the sizes (nothing is ever cropped).

    A device whose software turns a portrait page (``rotate``, the AxiDraw) needs the page
    inside its travel either way round; any other needs the drawing's extent, measured from
    the paper's lower-left corner (its origin), inside its work area. An HPGL plotter's
    ranges depend on the paper and how vpype turns it: :func:`chitrakar.machine.plotter.hpgl_text`
    checks the file it writes instead. With the ``placement`` the line came from, a drawing
    outside the work area is refused with the largest ``drawing.size`` that fits there.
    """
    device, paper = config.device, config.paper
    aw, ah = device.area
    if device.formats[0] == "hpgl":
        return  # vpype turns the page to the plotter's ranges: plotter.hpgl_text checks them
    if device.rotate:
        pw, ph = paper.width, paper.height
        if not ((pw <= aw + 1e-9 and ph <= ah + 1e-9) or (ph <= aw + 1e-9 and pw <= ah + 1e-9)):
            raise ReachabilityError(
                f"the {paper.label} page does not fit the {device.label}'s "
                f"{aw * 1000:g} x {ah * 1000:g} mm travel either way round",
                advice="choose a smaller {paper}",
            )
        return
    lo, hi = sheet_xy.min(axis=0), sheet_xy.max(axis=0)
    if lo.min() < -1e-9 or hi[0] > aw + 1e-9 or hi[1] > ah + 1e-9:
        w, h = (hi - lo) * 1000
        most = ""
        if placement is not None and not placement.fitted:
            largest = _largest_size(placement, config)
            cx, cy = (round(v * 1000) for v in placement.centre)
            # "0.0 mm at most" would be true and no help: the page's centre is beyond reach
            most = (
                f": {largest * 1000:.1f} mm at most there"
                if largest > 0
                else f": the drawing's centre ({cx}, {cy}) mm is not inside it, so no size fits"
            )
        raise ReachabilityError(
            f"a {w:.0f} x {h:.0f} mm drawing on the {paper.label} page reaches "
            f"x {lo[0] * 1000:.0f}..{hi[0] * 1000:.0f} mm, y {lo[1] * 1000:.0f}..{hi[1] * 1000:.0f}"
            f" mm, outside the {device.label}'s {aw * 1000:g} x {ah * 1000:g} mm work area{most}",
            advice="choose a smaller {size} or {paper}, or {fit} to fill what it reaches",
        )


def _largest_size(placement: Placement, config: DrawingConfig) -> float:
    """The largest ``drawing.size`` (metres, rounded down to 0.1 mm) at which the placed line
    stays inside the device's work area and its frame inside the paper's margins."""
    sheet, margin = config.sheet, config.drawing.margin
    cx, cy = placement.centre
    half_w, half_h = placement.frame[0] / 2, placement.frame[1] / 2
    corners = np.array([[cx - half_w, cy - half_h], [cx + half_w, cy + half_h]])
    x0, y0, x1, y1 = placement.line_box  # the whole line's, simplified or not
    line = np.array([[x0, y0], [x1, y1]])
    k = min(
        largest_factor(line, placement.centre, (0.0, 0.0, *config.device.area)),
        largest_factor(
            corners, placement.centre, (margin, margin, sheet.width - margin, sheet.height - margin)
        ),
    )
    return floor_tenth_mm(k * placement.size)


def travel_time(distance: float, device: Device) -> float:
    """Seconds for a pen-up move of ``distance`` metres, from rest to rest."""
    d = np.array([distance])
    zero = np.zeros(1)
    return float(segment_times(d, zero, zero, device.travel_speed, device.acceleration)[0])


def plan_plot(placement: Placement, config: DrawingConfig) -> DrawingJob:
    """Plan a placed curve on a plotter: its own speed, acceleration and junction deviation.

    The time is the look-ahead trapezoidal plan of the line (speed 0 at both ends), the pen
    lowered once and lifted once, and the pen-up travel from the paper's origin corner to the
    start and back.

    Raises
    ------
    ReachabilityError
        If the drawing is outside the device's work area (see :func:`check_fits_device`).
    """
    device = config.device
    check_fits_device(placement.sheet_xy, config, placement=placement)
    plan = plan_motion(
        placement.sheet_xy,
        speed=device.speed,
        acceleration=device.acceleration,
        cornering=device.cornering,
    )
    start = float(np.hypot(*plan.path[0]))
    travel = travel_time(start, device)
    overhead = 2 * travel + device.pen_down_s + device.pen_up_s
    base_path = sheet_to_base(plan.path, config.sheet)
    pauses = ((0, travel + device.pen_down_s), (len(plan.path) - 1, device.pen_up_s + travel))
    return DrawingJob(placement, plan, base_path, [], None, "no arm", device, overhead, pauses)
