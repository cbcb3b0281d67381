"""Stage 8: the URScript model (a program and its moves, as records) and its one emitter.

One program per chunk of at most ``robot.max_moves`` moves (controllers are reported to fail
on programs of more than about 1,000-2,500 moves); the sender runs them one after another.
Every program starts and ends with the pen up: it sets the configured TCP, goes ``pen_up``
above its first point, touches down slowly (the pen is spring loaded), draws, and lifts the
pen straight up again; the first program moves the joints to the configuration chosen by the
reachability check before that. Every drawing move is ``movep`` (constant tool speed with a
circular blend) to a pen-tip pose in the base frame, in SI units, with the fixed tool
orientation, the segment's planned peak speed, the acceleration limit, and a blend radius no
larger than :data:`~chitrakar.machine.plan.BLEND_FRACTION` (0.49) x the shorter neighbouring
segment (so blends never overlap) and 0 at the end of each program, where the arm comes to rest
(the plan has a stop there: :func:`chitrakar.machine.job.plan_drawing`). With the pen lifted
at both ends of every program it never stands on the paper between two programs, and a drawing
can be resumed at any vertex (:mod:`chitrakar.devices.resume`). ``dry_run`` draws everything
``pen_up`` above the paper.

Three kinds of program, all written here: the *drawing* programs (:func:`emit_programs`), a
session's *resume* program (:func:`resume_program`: the pen lifted straight up where the arm
stands, then the approach above a vertex, touch-down, drawing and lift) and its *lift-only*
program (:func:`lift_program`: that lift and nothing else). A :class:`Program` holds its
numbers as they are written (poses to 6 decimals, speeds to 4), so that
:func:`chitrakar.machine.urscript_reader.read_script` gives back the same records from the
text; :mod:`chitrakar.machine.urscript_check` holds a script to its configuration.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Literal

import numpy as np

from .._version import __version__
from .config import DrawingConfig, Motion
from .plan import BLEND_FRACTION, MotionPlan, blend_radii, segment_times

_TOUCH_ACCELERATION = 0.5  # m/s^2 for touch-down and lift (at most the configured one)

MoveKind = Literal["movej", "movel", "movep", "lift_here"]
ProgramKind = Literal["drawing", "resume", "lift"]

#: The comments that say what a ``movel`` is for (the checker goes by the poses, not by these).
ABOVE_START = "above the start"
TOUCH_DOWN = "touch down"
LIFT = "lift"
LIFT_HERE = "lift here"


@dataclass(frozen=True)
class Move:
    """One motion statement of a program, its numbers as written.

    Attributes
    ----------
    kind : {"movej", "movel", "movep", "lift_here"}
        ``lift_here`` is a ``movel`` relative to the actual tool pose (the pen lifted where
        the arm stands).
    target : tuple of 6 float
        Joints (rad) of a ``movej``; the pose ``[x, y, z, rx, ry, rz]`` (base frame, metres)
        of a ``movel`` or ``movep``; the offset ``[0, 0, dz, 0, 0, 0]`` of a ``lift_here``.
    a, v : float
        Acceleration and speed (tool: m/s^2, m/s; joints: rad/s^2, rad/s).
    r : float or None
        Blend radius (m) of a ``movep``; None where none is written.
    comment : str
        What the move is for (:data:`ABOVE_START`, :data:`TOUCH_DOWN`, :data:`LIFT`...).
    """

    kind: MoveKind
    target: tuple[float, ...]
    a: float
    v: float
    r: float | None = None
    comment: str = ""


@dataclass(frozen=True)
class Span:
    """Program ``number`` of ``count`` of a drawing of ``total`` moves draws the moves to
    vertices ``first..last`` (1-based: vertex 0 is the start)."""

    number: int
    count: int
    first: int
    last: int
    total: int


@dataclass(frozen=True)
class Program:
    """One URScript program: a chunk of a drawing, a session's resume, or its lift.

    Attributes
    ----------
    name : str
        The name after ``def``.
    kind : {"drawing", "resume", "lift"}
    tcp : tuple of 6 float
        The ``set_tcp`` pose (empty if the program sets none).
    motions : tuple of Move
        Its moves, in order.
    span : Span or None
        The vertices it draws (stated in its header comment; None for a lift).
    planned_s : float or None
        The planned seconds (stated in a drawing program, to the millisecond; the emitter's
        records keep the plan's exact sum).
    dry_run : bool
        Planned ``pen_up`` above the paper (stated in its header).
    version : str
        The chitrakar version its header names ("" where it names none).
    source : str
        The program's text as read from a file ("" for an emitted program): what is sent, so
        that the text checked is the text that runs. Not compared.
    """

    name: str
    kind: ProgramKind
    tcp: tuple[float, ...]
    motions: tuple[Move, ...]
    span: Span | None = None
    planned_s: float | None = None
    dry_run: bool = False
    version: str = ""
    source: str = field(default="", compare=False, repr=False)

    @cached_property
    def text(self) -> str:
        """The program's URScript, ending in a newline."""
        return self.source or render_program(self)

    @property
    def moves(self) -> int:
        """Drawing moves (``movep``)."""
        return sum(1 for m in self.motions if m.kind == "movep")

    def touch_down(self) -> Move | None:
        """The ``movel`` that lowers the pen onto the first vertex: the one just before the
        first ``movep``, after the approach; None in a dry run (the pen stays above the paper).
        Found by position, not by its comment, which a hand edit may change."""
        first = next((i for i, m in enumerate(self.motions) if m.kind == "movep"), None)
        before = [m for m in self.motions[:first] if m.kind == "movel"] if first else []
        return before[-1] if len(before) >= 2 else None

    def lift(self) -> Move | None:
        """The ``movel`` that lifts the pen off the last vertex: the first after the last
        ``movep``; None in a dry run. Found by position, as :meth:`touch_down`."""
        drawing = [i for i, m in enumerate(self.motions) if m.kind == "movep"]
        after = [m for m in self.motions[drawing[-1] + 1 :] if m.kind == "movel"] if drawing else []
        return after[0] if after else None

    @property
    def seconds(self) -> float:
        """Planned time: :attr:`planned_s`, else the sum of :meth:`move_seconds` (a rough
        upper bound, for programs that state none)."""
        if self.planned_s is not None:
            return self.planned_s
        return float(self.move_seconds().sum())

    def move_seconds(self) -> np.ndarray:
        """Seconds from each pose the program moves to (``movel``, ``movep``) to the next:
        length / commanded speed."""
        moves = [m for m in self.motions if m.kind in ("movel", "movep")]
        if len(moves) < 2:
            return np.zeros(0)
        pts = np.array([m.target[:3] for m in moves])
        speeds = np.array([m.v for m in moves[1:]])
        return np.linalg.norm(np.diff(pts, axis=0), axis=1) / np.maximum(speeds, 1e-3)


# --------------------------------------------------------------------------------------------
# the text of a record


def _f6(values: Sequence[float]) -> str:
    return ", ".join(f"{v:.6f}" for v in values)


def render_move(move: Move) -> str:
    """One move's line (indented, no newline)."""
    note = f"  # {move.comment}" if move.comment else ""
    if move.kind == "movej":
        # the joint acceleration is a constant, written as it is ("1.0")
        return f"  movej([{_f6(move.target)}], a={move.a!r}, v={move.v:.4f}){note}"
    if move.kind == "lift_here":
        dz = move.target[2]
        return (
            f"  movel(pose_add(get_actual_tcp_pose(), p[0, 0, {dz:.6f}, 0, 0, 0]), "
            f"a={move.a:.4f}, v={move.v:.4f}){note}"
        )
    blend = "" if move.r is None else f", r={move.r:.6f}"
    return f"  {move.kind}(p[{_f6(move.target)}], a={move.a:.4f}, v={move.v:.4f}{blend}){note}"


def _header(program: Program) -> str:
    s = program.span
    assert s is not None
    version = f" {program.version}" if program.version else ""
    resume = f"resume at vertex {s.first - 1}, " if program.kind == "resume" else ""
    dry = " (dry run, pen up)" if program.dry_run else ""
    return (
        f"  # chitrakar{version}: {resume}program {s.number} of {s.count}, "
        f"vertices {s.first}..{s.last} of {s.total}{dry}"
    )


def render_program(program: Program) -> str:
    """A program's URScript: ``def``, its header and planned time, ``set_tcp``, the moves,
    ``end``."""
    lines = [f"def {program.name}():"]
    if program.span is not None:
        lines.append(_header(program))
    if program.planned_s is not None:
        # read back by `chitrakar send` for its time-left estimate
        lines.append(f"  # planned {program.planned_s:.3f} s")
    if program.tcp:
        lines.append(f"  set_tcp(p[{_f6(program.tcp)}])")
    lines += [render_move(m) for m in program.motions]
    lines.append("end")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------
# the emitter: records of the programs, with every number rounded as it is written


def _w(values: Sequence[float] | np.ndarray, digits: int = 6) -> tuple[float, ...]:
    """``values`` as written with ``digits`` decimals (and read back)."""
    return tuple(float(f"{v:.{digits}f}") for v in values)


def _r4(value: float) -> float:
    return float(f"{value:.4f}")


def touch_acceleration(motion: Motion) -> float:
    """m/s^2 of every touch-down and lift (and a session's lift in place)."""
    return min(_TOUCH_ACCELERATION, motion.acceleration)


def touch_seconds(motion: Motion) -> float:
    """Seconds of one touch-down or lift: ``pen_up`` from rest to rest at the approach speed
    and :func:`touch_acceleration` (a trapezoid: 0.54 s for 10 mm at 20 mm/s and 0.5 m/s^2,
    not the 0.5 s of the cruise alone)."""
    one = np.array([motion.pen_up])
    zero = np.zeros(1)
    return float(
        segment_times(one, zero, zero, motion.approach_speed, touch_acceleration(motion))[0]
    )


def program_spans(n_moves: int, max_moves: int) -> list[tuple[int, int]]:
    """``(first, last)`` vertex indices (1-based moves) of each program of a drawing."""
    return [(f, min(f + max_moves - 1, n_moves)) for f in range(1, n_moves + 1, max_moves)]


def _tcp(config: DrawingConfig) -> tuple[float, ...]:
    return _w(config.tool.tcp)


def _movel(pose: Sequence[float], a: float, v: float, comment: str) -> Move:
    return Move("movel", _w(pose), _r4(a), _r4(v), comment=comment)


def _touch(pose: Sequence[float], motion: Motion, comment: str) -> Move:
    """A touch-down or lift: vertical, at the approach speed."""
    return _movel(pose, touch_acceleration(motion), motion.approach_speed, comment)


def emit_programs(
    base_path: np.ndarray,
    plan: MotionPlan,
    config: DrawingConfig,
    *,
    q_start: np.ndarray,
    dry_run: bool = False,
    name: str = "chitrakar",
) -> list[Program]:
    """The drawing programs that draw ``base_path`` (pen-tip positions, base frame, metres).

    Parameters
    ----------
    base_path : (M, 3) ndarray
        The closed curve as travelled: ``plan.path`` mapped to the base frame (the last vertex
        equals the first).
    plan : MotionPlan
        Speeds and times for the same vertices.
    q_start : (6,) ndarray
        Joint configuration (rad) to move to first, ``pen_up`` above the start point.
    dry_run : bool
        Draw everything ``pen_up`` above the paper.
    """
    m, tool, robot = config.motion, config.tool, config.robot
    lift = config.sheet.axes[2] * m.pen_up
    # poses are written with 6 decimals (1 um): plan the blends on exactly those numbers, and
    # round radii down, so that the checker re-reading the file finds the same geometry
    draw = np.round(base_path + (lift if dry_run else 0.0), 6)
    radii = np.floor(blend_radii(draw, m.blend) * 1e6) / 1e6
    speeds = np.maximum(plan.peak, 1e-3)
    rot = tool.orientation
    touch_s = touch_seconds(m)
    n_moves = len(draw) - 1
    spans = program_spans(n_moves, robot.max_moves)
    programs: list[Program] = []
    for k, (first, last) in enumerate(spans):
        start = draw[first - 1]
        motions: list[Move] = []
        if k == 0:
            motions.append(Move("movej", _w(q_start), 1.0, _r4(m.joint_speed)))
        above = start + (0.0 if dry_run else lift)
        motions.append(_movel((*above, *rot), m.acceleration, m.travel_speed, ABOVE_START))
        extra = 0.0
        if not dry_run:
            motions.append(_touch((*start, *rot), m, TOUCH_DOWN))
            extra += touch_s
        a = _r4(m.acceleration)
        for i in range(first, last + 1):
            r = 0.0 if i == last else radii[i]
            motions.append(Move("movep", _w((*draw[i], *rot)), a, _r4(speeds[i - 1]), _w([r])[0]))
        if not dry_run:
            motions.append(_touch((*(draw[last] + lift), *rot), m, LIFT))
            extra += touch_s
        programs.append(
            Program(
                f"{name}_{k + 1:03d}",
                "drawing",
                _tcp(config),
                tuple(motions),
                Span(k + 1, len(spans), first, last, n_moves),
                planned_s=float(plan.times[first - 1 : last].sum()) + extra,
                dry_run=dry_run,
                version=__version__,
            )
        )
    return programs


def lift_here(motion: Motion) -> Move:
    """The pen lifted straight up by ``pen_up`` from wherever the arm stands, at the
    touch-down's speed and acceleration."""
    offset = (0.0, 0.0, _w([motion.pen_up])[0], 0.0, 0.0, 0.0)
    return Move(
        "lift_here",
        offset,
        _r4(touch_acceleration(motion)),
        _r4(motion.approach_speed),
        comment=LIFT_HERE,
    )


def lift_program(config: DrawingConfig) -> Program:
    """The lift-only program: the configured TCP, then the pen lifted by ``pen_up`` where it
    stands."""
    return Program("chitrakar_lift", "lift", _tcp(config), (lift_here(config.motion),))


def resume_program(
    at: Move,
    rest: Sequence[Move],
    lift: Move,
    span: Span,
    config: DrawingConfig,
    *,
    down_at: Sequence[float] | None = None,
) -> Program:
    """The program that goes on with a drawing from vertex ``span.first - 1``.

    The pen lifted where it stands, moved above ``at`` (the move that reached that vertex),
    lowered onto it, then ``rest`` (the moves to vertices ``span.first..span.last``) and
    ``lift`` (the lift that ends the original program). With ``down_at`` (x, y, z on the
    paper, base frame: where a stop left the arm on the move from ``at`` to the first of
    ``rest``), the pen is lowered there instead, the blend at the end of that move no more
    than :data:`~chitrakar.machine.plan.BLEND_FRACTION` of what is left of it.
    """
    m = config.motion
    target = at.target
    where = f"vertex {span.first - 1}"
    if down_at is not None:
        target = _w((*down_at[:3], *at.target[3:]))
        where = f"the stop after vertex {span.first - 1}"
        left = math.dist(target[:3], rest[0].target[:3])
        most = math.floor(BLEND_FRACTION * left * 1e6) / 1e6
        if rest[0].r is not None and rest[0].r > most:
            rest = [replace(rest[0], r=most), *rest[1:]]
    pose = np.array(target)
    above = (*(pose[:3] + config.sheet.axes[2] * m.pen_up), *pose[3:])
    motions = (
        lift_here(m),
        _movel(above, m.acceleration, m.travel_speed, f"above {where}"),
        _touch(target, m, TOUCH_DOWN),
        *rest,
        lift,
    )
    return Program(f"chitrakar_resume_{span.number:03d}", "resume", _tcp(config), motions, span)
