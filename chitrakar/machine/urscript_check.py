"""The static check of a URScript file against the configuration it is sent with.

``chitrakar check`` and ``chitrakar send`` run :func:`inspect_script` before anything moves, on
the records :func:`chitrakar.machine.urscript_reader.read_script` reads; the emitter's drawing
programs, and a session's resume and lift-only programs, are held to the same rules (see
:func:`inspect_script`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .config import MAX_JOINT_ACCELERATION, UR5_JOINT_SPEED_LIMIT, DrawingConfig
from .plan import BLEND_FRACTION
from .urscript_reader import Problem, ReadProgram, read_script

__all__ = ["Problem", "ScriptReport", "check_script", "inspect_script"]

#: Checker tolerances. Speeds and accelerations are written with 4 decimals: one may exceed
#: its configured limit by RATE_TOLERANCE (relative) plus half its last digit.
RATE_TOLERANCE = 1e-3
#: m: poses are written with 6 decimals; heights above the paper and the drift of a vertical
#: move (touch-down, lift) are compared within this.
POSITION_TOLERANCE = 1e-5
#: The joint move must put the pen tip on the approach pose within these (forward kinematics).
JOINT_MOVE_POSITION_TOLERANCE = 1e-4  # m
JOINT_MOVE_ANGLE_TOLERANCE = 1e-3  # rad


@dataclass(frozen=True)
class ScriptReport:
    """What :func:`inspect_script` found.

    Attributes
    ----------
    problems : list of Problem
        Empty if the script passed every check.
    programs : int
        ``def ... end`` programs in the script.
    lowest : float
        Lowest height above the paper of any pose the script moves the pen tip to (m; NaN if
        it has none). The joint move's pose is the approach pose it is checked to reach.
    lowest_line : int
        The line of that pose (0 if none).
    """

    problems: list[Problem]
    programs: int
    lowest: float
    lowest_line: int

    def pen_up_only(self, config: DrawingConfig) -> bool:
        """True if every pose is at least ``pen_up`` above the paper: a dry run."""
        return self.lowest >= config.motion.pen_up - POSITION_TOLERANCE


@dataclass
class _Move:
    line: int
    kind: str  # movej, movel, movep, or lift_here (a movel relative to the actual pose)
    values: np.ndarray  # joints (movej), pose [x, y, z, rx, ry, rz], or lift_here's offset
    a: float
    v: float
    r: float = 0.0
    height: float = math.nan  # above the paper (movel, movep)


@dataclass
class _Program:
    line: int
    tcp: list[tuple[int, np.ndarray]] = field(default_factory=list)
    first_statement: str = ""
    moves: list[_Move] = field(default_factory=list)

    @classmethod
    def of(cls, read: ReadProgram, axes: np.ndarray, origin: np.ndarray) -> _Program:
        moves = []
        for line, move in zip(read.move_lines, read.program.motions, strict=True):
            values = np.array(move.target)
            height = math.nan
            if move.kind in ("movel", "movep"):
                height = float((axes @ (values[:3] - origin))[2])
            moves.append(_Move(line, move.kind, values, move.a, move.v, move.r or 0.0, height))
        tcp = [(line, np.array(values)) for line, values in read.tcp_lines]
        return cls(read.line, tcp, read.first_statement, moves)


def check_script(
    text: str,
    config: DrawingConfig,
    *,
    kinematics: bool = True,
    q_branch: np.ndarray | None = None,
) -> list[Problem]:
    """The problems :func:`inspect_script` finds (empty: the script may be sent)."""
    return inspect_script(text, config, kinematics=kinematics, q_branch=q_branch).problems


def inspect_script(
    text: str,
    config: DrawingConfig,
    *,
    kinematics: bool = True,
    q_branch: np.ndarray | None = None,
) -> ScriptReport:
    """Static checks of a URScript file we emitted, against the configuration it is sent with.

    * **Structure**: ASCII; at least one program; every line inside a ``def``/``end`` pair and
      one of the statements we emit; finite numbers.
    * **Tool**: each program begins with ``set_tcp`` equal to ``[tool] tcp`` (to 1e-6), and
      every pose has the configured orientation (to 1e-5 rad).
    * **Pen up at both ends**: the first program (and only it) begins with ``movej``; every
      program's first
      (next) move is a ``movel`` ``pen_up`` above the paper; the pen is put down only by a
      vertical ``movel`` from there (touch-down) and then every move draws on the paper
      (``movep``) until a vertical ``movel`` lifts it back to ``pen_up``, the program's last
      move. A program that never touches down draws ``pen_up`` above the paper (a dry run).
    * **Resume and lift-only programs** (:mod:`chitrakar.devices.session`): the first program of a
      script may instead begin (after its ``set_tcp``) with a *lift in place*,
      ``movel(pose_add(get_actual_tcp_pose(), p[0, 0, pen_up, 0, 0, 0]), ...)``: straight up
      by exactly ``motion.pen_up`` at no more than ``motion.approach_speed`` and
      ``motion.acceleration``, from wherever a stop left the arm. Such a program has no
      ``movej`` (the arm is already on the drawing's IK branch) and then either follows every
      rule above from its approach on (a *resume* program: approach above a vertex,
      touch-down, drawing, lift), or has no other move (a *lift-only* program, accepted only
      as a script of its own). A lift in place anywhere else is refused.
    * **Joint move**: joints within +-360 degrees; speed at most ``motion.joint_speed`` (itself
      at most a UR5 joint's 180 degrees/s), acceleration at most
      :data:`~chitrakar.machine.config.MAX_JOINT_ACCELERATION`; with ``kinematics``, the UR5's
      forward kinematics with the configured TCP put the pen tip on the approach pose that
      follows (to 0.1 mm and 1e-3 rad).
    * **Tool speeds and accelerations** at most the configured ones: ``motion.speed`` drawing,
      ``motion.travel_speed`` for the approach, ``motion.approach_speed`` for touch-down and
      lift, ``motion.acceleration`` for all; each may exceed its limit by
      :data:`RATE_TOLERANCE` (0.1 %) plus 0.00005 (half the last of the 4 decimals written).
    * **Poses** inside the sheet box (on the paper up to ``pen_up`` + 5 mm above it), heights
      equal to 0 or ``pen_up`` within :data:`POSITION_TOLERANCE`; at most ``robot.max_moves``
      drawing moves per program.
    * **Blends**: each radius at most ``motion.blend`` and ``BLEND_FRACTION`` (0.49) x its
      shorter neighbouring segment, neighbouring blends not overlapping, none on a program's
      first or last move.
    * **Reach** (with ``kinematics``, once all of the above pass): every pose, in order,
      reachable on the IK branch the joint move starts on, away from singularities, each
      joint within +-360 degrees and below a UR5 joint's pi rad/s with every move timed at
      its commanded speed (:func:`chitrakar.machine.reach.check_reachability`). A resumed drawing
      has no joint move: its poses are checked on the branch nearest to ``q_branch`` (the
      joints of the original script's ``movej``, which the arm drew on), or without it on
      the preferred branch. A lift-only script has no pose to check.
    """
    problems: list[Problem] = []
    if not text.isascii():
        bad = next(i for i, line in enumerate(text.splitlines(), 1) if not line.isascii())
        problems.append(Problem(bad, "non-ASCII characters"))
    axes = config.sheet.axes
    origin = np.array(config.sheet.origin)
    read = read_script(text)
    problems.extend(read.problems)
    programs = [_Program.of(program, axes, origin) for program in read.programs]
    if not programs:
        problems.append(Problem(max(read.line_count, 1), "no program (def ... end) in the script"))
    lowest, lowest_line = math.inf, 0
    for k, prog in enumerate(programs):
        problems.extend(_check_program(prog, k, len(programs), config, kinematics=kinematics))
        for move in prog.moves:
            if move.kind in ("movel", "movep") and move.height < lowest:
                lowest, lowest_line = move.height, move.line
    if kinematics and not problems:
        problems.extend(_check_reach(programs, config, q_branch))
    problems.sort(key=lambda p: p.line)
    return ScriptReport(problems, len(programs), lowest if lowest_line else math.nan, lowest_line)


def _rate_ok(value: float, limit: float) -> bool:
    return 0 < value <= limit * (1 + RATE_TOLERANCE) + 5e-5


def _check_program(
    prog: _Program, k: int, count: int, config: DrawingConfig, *, kinematics: bool
) -> list[Problem]:
    """The rules of one program (see :func:`inspect_script`)."""
    m = config.motion
    out: list[Problem] = []
    name = f"program {k + 1}"
    if not prog.first_statement.startswith("set_tcp("):
        out.append(Problem(prog.line, f"{name} does not begin with set_tcp(...)"))
    for i, (number, tcp) in enumerate(prog.tcp):
        if i > 0:
            out.append(Problem(number, "set_tcp only once, at the start of a program"))
        elif not np.allclose(tcp, config.tool.tcp, rtol=0, atol=1e-6):
            shown = ", ".join(f"{v:g}" for v in config.tool.tcp)
            out.append(Problem(number, f"TCP differs from [tool] tcp = [{shown}]"))
    out.extend(_check_poses(prog.moves, config))
    moves = list(prog.moves)
    if not moves:
        return [*out, Problem(prog.line, f"{name} has no moves")]
    joint = moves.pop(0) if moves[0].kind == "movej" else None
    for extra in (mv for mv in moves if mv.kind == "movej"):
        out.append(Problem(extra.line, "movej only as a program's first move"))
    moves = [mv for mv in moves if mv.kind != "movej"]
    pen_up = m.pen_up
    # a lift in place (session.py): only as the first move of the first program, with no
    # joint move (which would swing the arm with the pen possibly on the paper)
    lift = moves.pop(0) if moves and moves[0].kind == "lift_here" else None
    for extra in (mv for mv in moves if mv.kind == "lift_here"):
        out.append(Problem(extra.line, "a lift in place only as the first move of a program"))
    moves = [mv for mv in moves if mv.kind != "lift_here"]
    if lift is not None:
        if k > 0:
            out.append(Problem(lift.line, "a lift in place only in the first program of a script"))
        if joint is not None:
            out.append(
                Problem(joint.line, "no movej in a program that lifts in place (a resumed drawing)")
            )
        if abs(lift.values[2] - pen_up) > POSITION_TOLERANCE:
            out.append(
                Problem(
                    lift.line,
                    f"the lift in place is {lift.values[2] * 1000:g} mm, not motion.pen_up = "
                    f"{pen_up * 1000:g} mm",
                )
            )
        if not _rate_ok(lift.v, m.approach_speed):
            out.append(_too_fast(lift, "speed", m.approach_speed, "motion.approach_speed"))
        if not _rate_ok(lift.a, m.acceleration):
            out.append(_too_fast(lift, "acceleration", m.acceleration, "motion.acceleration"))
        if not moves:
            # a lift-only program: the pen lifted after a stop, sent on its own
            if count > 1:
                out.append(Problem(prog.line, f"{name} only lifts the pen: send it on its own"))
            return out
    if joint is not None and k > 0:
        # the reach check follows one IK branch from the first program's joint move
        out.append(Problem(joint.line, "movej only at the start of the first program"))
    if joint is None and k == 0 and lift is None:
        out.append(
            Problem(prog.line, "the first program must begin with movej to its approach pose")
        )
    if not moves:
        return [*out, Problem(prog.line, f"{name} has no approach above the paper")]
    approach = moves[0]
    approached = approach.kind == "movel" and abs(approach.height - pen_up) <= POSITION_TOLERANCE
    if not approached:
        out.append(
            Problem(
                approach.line,
                f"{name} does not start with the approach {pen_up * 1000:g} mm above the "
                "paper (motion.pen_up)",
            )
        )
    elif not _rate_ok(approach.v, m.travel_speed):
        out.append(_too_fast(approach, "speed", m.travel_speed, "motion.travel_speed"))
    if joint is not None:
        out.extend(_check_joint_move(joint, approach, config, kinematics=kinematics))
    rest = moves[1:]
    touched = approached and bool(rest) and rest[0].kind == "movel"
    # without the approach the pen's state is unknown: the heights below are not judged
    draw_height: float | None = pen_up if approached else None
    if touched:
        touch = rest.pop(0)
        draw_height = 0.0
        if not _vertical(approach, touch) or abs(touch.height) > POSITION_TOLERANCE:
            out.append(Problem(touch.line, "touch-down is not straight down onto the paper"))
        if not _rate_ok(touch.v, m.approach_speed):
            out.append(_too_fast(touch, "speed", m.approach_speed, "motion.approach_speed"))
        if not rest or rest[-1].kind != "movel":
            last = rest[-1].line if rest else touch.line
            out.append(Problem(last, f"{name} does not end by lifting the pen"))
        else:
            up = rest.pop()
            before = rest[-1] if rest else touch
            if not _vertical(before, up) or abs(up.height - pen_up) > POSITION_TOLERANCE:
                out.append(Problem(up.line, f"the lift is not straight up to {pen_up * 1000:g} mm"))
            if not _rate_ok(up.v, m.approach_speed):
                out.append(_too_fast(up, "speed", m.approach_speed, "motion.approach_speed"))
    drawing = [mv for mv in rest if mv.kind == "movep"]
    if not touched and approached and drawing:
        down = next((mv for mv in drawing if mv.height < pen_up - POSITION_TOLERANCE), None)
        if down is not None:
            # one problem, not one per move: the pen goes down without the touch-down
            out.append(
                Problem(
                    down.line,
                    f"{name} moves the pen {down.height * 1000:.3f} mm above the paper with no "
                    "straight touch-down from the approach",
                )
            )
            draw_height = None
    for mv in rest:
        if mv.kind != "movep" and draw_height is not None:
            out.append(Problem(mv.line, "only movep between touch-down and lift"))
    if len(drawing) > config.robot.max_moves:
        out.append(
            Problem(
                prog.line,
                f"{name} has {len(drawing)} drawing moves, more than robot.max_moves = "
                f"{config.robot.max_moves}",
            )
        )
    for mv in drawing:
        if draw_height is not None and abs(mv.height - draw_height) > POSITION_TOLERANCE:
            where = "on the paper" if touched else f"{pen_up * 1000:g} mm above it (dry run)"
            out.append(
                Problem(
                    mv.line,
                    f"drawing move {mv.height * 1000:.3f} mm above the paper, not {where}",
                )
            )
        if not _rate_ok(mv.v, m.speed):
            out.append(_too_fast(mv, "speed", m.speed, "motion.speed"))
        if mv.r > m.blend + 1e-6:
            out.append(
                Problem(
                    mv.line,
                    f"blend radius {mv.r * 1000:.3f} mm above motion.blend = {m.blend * 1000:g} mm",
                )
            )
    for mv in moves:
        if not _rate_ok(mv.a, m.acceleration):
            out.append(_too_fast(mv, "acceleration", m.acceleration, "motion.acceleration"))
    return out


def _too_fast(move: _Move, what: str, limit: float, key: str) -> Problem:
    value = move.v if what == "speed" else move.a
    unit = "m/s" if what == "speed" else "m/s^2"
    if value <= 0:
        return Problem(move.line, f"{what} {value:g} {unit} must be positive")
    return Problem(move.line, f"{what} {value:g} {unit} above {key} = {limit:g} {unit}")


def _vertical(a: _Move, b: _Move) -> bool:
    """``b`` straight above or below ``a`` (the same point on the sheet)."""
    d = b.values[:3] - a.values[:3]
    return float(np.linalg.norm(d - np.array([0.0, 0.0, 1.0]) * d[2])) <= POSITION_TOLERANCE


def _check_joint_move(
    joint: _Move, approach: _Move, config: DrawingConfig, *, kinematics: bool
) -> list[Problem]:
    out: list[Problem] = []
    limit = min(config.motion.joint_speed, UR5_JOINT_SPEED_LIMIT)
    if not _rate_ok(joint.v, limit):
        out.append(
            Problem(
                joint.line,
                f"joint speed {joint.v:g} rad/s above motion.joint_speed = {limit:g} rad/s",
            )
        )
    if not _rate_ok(joint.a, MAX_JOINT_ACCELERATION):
        out.append(
            Problem(
                joint.line,
                f"joint acceleration {joint.a:g} rad/s^2 outside (0, {MAX_JOINT_ACCELERATION:g}]",
            )
        )
    if (np.abs(joint.values) > 2 * math.pi + 1e-6).any():
        out.append(Problem(joint.line, "joint angle beyond +-360 degrees"))
    elif kinematics and approach.kind == "movel":
        from .reach import forward_kinematics, pose_to_matrix

        tip = forward_kinematics(joint.values, config.robot.model) @ pose_to_matrix(
            np.array(config.tool.tcp)
        )
        want = pose_to_matrix(approach.values)
        off = float(np.linalg.norm(tip[:3, 3] - want[:3, 3]))
        cos = (np.trace(tip[:3, :3].T @ want[:3, :3]) - 1.0) / 2.0
        angle = math.acos(max(-1.0, min(1.0, float(cos))))
        if off > JOINT_MOVE_POSITION_TOLERANCE or angle > JOINT_MOVE_ANGLE_TOLERANCE:
            out.append(
                Problem(
                    joint.line,
                    f"movej puts the pen tip {off * 1000:.1f} mm and {math.degrees(angle):.2f} "
                    f"degrees from the approach pose on line {approach.line}",
                )
            )
    return out


def _check_reach(
    programs: list[_Program], config: DrawingConfig, q_branch: np.ndarray | None = None
) -> list[Problem]:
    """Every pose, in order, reachable by the UR5 on the IK branch of the joint move (of a
    resumed drawing: nearest to ``q_branch``), away from singularities, within +-360 degrees
    and a joint speed of pi rad/s.

    Each move is timed at its commanded speed throughout (shorter than it takes, with the
    acceleration phases), so the joint speeds checked are upper bounds.
    """
    from ..errors import ReachabilityError
    from .reach import check_reachability

    moves = [mv for prog in programs for mv in prog.moves if mv.kind != "lift_here"]
    if not moves:
        return []  # a lift-only script: no pose of its own
    joint = moves[0] if moves[0].kind == "movej" else None
    q_start = joint.values if joint is not None else q_branch
    poses = [mv for mv in moves if mv.kind != "movej"]
    xyz = np.array([mv.values[:3] for mv in poses])
    lengths = np.linalg.norm(np.diff(xyz, axis=0), axis=1)
    speeds = np.array([mv.v for mv in poses[1:]])
    times = np.maximum(lengths / speeds, 1e-3)  # a move that goes nowhere takes some time
    try:
        check_reachability(
            xyz,
            np.array(config.tool.orientation),
            tcp=np.array(config.tool.tcp),
            model=config.robot.model,
            q_start=q_start,
            segment_times=times,
        )
    except ReachabilityError as exc:
        line = poses[exc.point].line if exc.point is not None else (joint or poses[0]).line
        return [Problem(line, f"the arm cannot draw this as written: {exc}")]
    return []


def _check_poses(moves: list[_Move], config: DrawingConfig) -> list[Problem]:
    """Sheet box, orientation and blends of one program's poses."""
    sheet, m = config.sheet, config.motion
    axes, origin = sheet.axes, np.array(sheet.origin)
    out: list[Problem] = []
    poses: list[tuple[int, np.ndarray, float, str]] = []
    for mv in moves:
        if mv.kind in ("movej", "lift_here"):
            continue
        pose = mv.values
        local = axes @ (pose[:3] - origin)
        if not (
            -1e-6 <= local[0] <= sheet.width + 1e-6
            and -1e-6 <= local[1] <= sheet.height + 1e-6
            and -1e-3 <= local[2] <= m.pen_up + 5e-3
        ):
            out.append(
                Problem(
                    mv.line,
                    f"pose ({pose[0]:.4f}, {pose[1]:.4f}, {pose[2]:.4f}) m is outside the sheet "
                    "box",
                )
            )
        if not np.allclose(pose[3:], config.tool.orientation, atol=1e-5):
            out.append(Problem(mv.line, "tool orientation differs from the configured one"))
        if mv.r < 0:
            out.append(Problem(mv.line, f"negative blend radius {mv.r}"))
        poses.append((mv.line, pose[:3], mv.r, mv.kind))
    return out + _check_blends(poses)


def _check_blends(poses: list[tuple[int, np.ndarray, float, str]]) -> list[Problem]:
    out: list[Problem] = []
    for i, (number, p, r, _) in enumerate(poses):
        if r == 0:
            continue
        if i == 0 or i == len(poses) - 1:
            out.append(Problem(number, "blend on the first or last move of a program"))
            continue
        before = float(np.linalg.norm(p - poses[i - 1][1]))
        after = float(np.linalg.norm(poses[i + 1][1] - p))
        if r > BLEND_FRACTION * min(before, after) * (1 + 1e-6) + 1e-9:
            out.append(
                Problem(
                    number,
                    f"blend radius {r * 1000:.3f} mm exceeds {BLEND_FRACTION:g} x the shorter "
                    f"neighbouring segment ({min(before, after) * 1000:.3f} mm)",
                )
            )
        r_next = poses[i + 1][2]
        if r + r_next > after + 1e-9:
            out.append(Problem(number, "blend overlaps the next one"))
    return out
