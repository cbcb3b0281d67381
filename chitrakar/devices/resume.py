"""Where the arm is and where a robot's resume starts: the vertices of a drawing's programs, the
programs that go on from a vertex (checked before they are sent), the last vertex a program has
surely drawn, from the tool positions the arm streams (:class:`VertexTracker`, which the
plotter's session uses too), and where an arm at rest stands on the line it may have drawn since
the last vertex acknowledged (:func:`place_arm`), read from the controller once it runs no
program. The drawing session (:mod:`chitrakar.devices.session`) sends what it plans
(:class:`Resumption`).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import RobotError
from ..machine.config import DrawingConfig
from ..machine.urscript import Move, Program, Span, resume_program
from ..machine.urscript_check import check_script
from .send import SendOptions, already_under_way, check_ready
from .session_state import SessionError, load_state
from .ur import Cancelled, Secondary


def program_ranges(programs: Sequence[Program]) -> list[Span]:
    """The vertex range of each program, as its header states."""
    out = []
    for k, program in enumerate(programs):
        if program.span is None:
            raise SessionError(
                f"program {k + 1} has no 'vertices a..b of n' comment: not one of ours"
            )
        out.append(program.span)
    return out


def vertex_moves(programs: Sequence[Program]) -> dict[int, Move]:
    """The move that reaches each vertex: the ``movep`` moves, and the touch-down that
    reaches each program's start vertex (vertex 0, and each seam)."""
    out: dict[int, Move] = {}
    for k, (span, program) in enumerate(zip(program_ranges(programs), programs, strict=True)):
        down = program.touch_down()
        if down is not None:
            out.setdefault(span.first - 1, down)
        moves = [m for m in program.motions if m.kind == "movep"]
        if len(moves) != span.last - span.first + 1:
            raise SessionError(f"program {k + 1} does not have the moves it states")
        for i, move in enumerate(moves):
            out[span.first + i] = move
    return out


def resume_programs(
    programs: Sequence[Program],
    vertex: int,
    config: DrawingConfig,
    *,
    down_at: Sequence[float] | None = None,
) -> tuple[list[Program], int]:
    """The programs that continue the drawing from ``vertex``, and the index of the first
    original program they replace.

    The first is new: the pen lifted where it stands, moved above ``vertex`` (or, with
    ``down_at``, above that point on the paper: where a stop left the arm on the move from
    ``vertex`` to the next), lowered there, then the rest of that program's moves; the
    others are the original ones after it.
    """
    ranges = program_ranges(programs)
    total = ranges[-1].last
    if not 0 <= vertex < total:
        raise SessionError(f"cannot resume at vertex {vertex}: the drawing has 0..{total - 1}")
    if not all(program.lift() is not None for program in programs):
        raise SessionError("a dry run (the pen never down) is not resumed: send it again")
    moves = vertex_moves(programs)
    if vertex not in moves:
        raise SessionError(f"cannot resume at vertex {vertex}: no move of the script reaches it")
    j = next(k for k, r in enumerate(ranges) if r.first <= vertex + 1 <= r.last)
    span = Span(j + 1, len(programs), vertex + 1, ranges[j].last, total)
    rest = [moves[i] for i in range(vertex + 1, span.last + 1)]
    lift = programs[j].lift()
    assert lift is not None  # every program has one (checked above)
    first = resume_program(moves[vertex], rest, lift, span, config, down_at=down_at)
    return [first, *programs[j + 1 :]], j


#: m: how far off its line the streamed tool position may be, beyond the blend radius at
#: either end of the segment it is on, while the arm moves (its tracking error, the
#: stream's rounding)...
MOVING_SLACK = 0.5e-3
#: ...and once it stands still after a stop (its repeatability).
AT_REST_SLACK = 0.1e-3


class VertexTracker:
    """The last vertex a program has surely drawn, from the tool positions the arm reports.

    The program draws the line ``points[0]`` (the vertex ``first`` it touches down on) to
    ``points[m]``, each segment within ``radii`` (the blend radius at either of its ends) of
    the arm; the arm goes along it forward only. A position is placed on the *earliest*
    point of the line, from where the arm was last placed, that it lies within that distance
    (and ``slack``) of. The point the arm really is at is such a point, so the place is never
    ahead of it, however often the line comes back near itself (a tour passes within a
    millimetre of itself constantly): at worst it is behind, and a resume draws a little
    twice. A position near no point ahead (the pen up, travelling) places nothing.

    :attr:`vertex` is the last vertex at or before the place: every vertex up to it drawn.

    Examples
    --------
    A square's three sides from vertex 10, seen with a slack of 0.6 m: the position is
    nearer the last side, but first within reach of the second (behind, never ahead)

    >>> line = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.0]])
    >>> tracker = VertexTracker(line, np.zeros(4), first=10)
    >>> tracker.see((0.5, 0.9, 0.0), slack=0.6)
    11
    >>> tracker.see((0.4, 1.0, 0.0), slack=0.6), tracker.see((0.9, 0.0, 0.0), slack=0.6)
    (12, 12)
    """

    def __init__(
        self,
        points: np.ndarray,
        radii: np.ndarray,
        *,
        first: int,
        vertices: Sequence[int] | None = None,
    ) -> None:
        self.points = np.asarray(points, float).reshape(-1, 3)
        radii = np.asarray(radii, float)
        self.reach = np.maximum(radii[:-1], radii[1:])  # of each segment
        self.first = first
        # the vertex each point is (a pen-up point, above or at a program's end, is the vertex
        # below it: a segment between two of one vertex draws nothing); by default first, on
        self.vertices = (
            first + np.arange(len(self.points))
            if vertices is None
            else np.asarray(vertices, int).reshape(len(self.points))
        )
        self.segment = 0  # the arm is on segment [segment, segment + 1]...
        self.fraction = 0.0  # ...this far along it

    @classmethod
    def of_program(cls, program: Program, first: int) -> VertexTracker:
        """The tracker of a drawing (or resume) program that starts at vertex ``first``: its
        line from the pose it touches down on (the last ``movel`` before its first
        ``movep``) through its ``movep`` targets."""
        moves = [m for m in program.motions if m.kind in ("movel", "movep")]
        draws = [i for i, m in enumerate(moves) if m.kind == "movep"]
        line = moves[max(draws[0] - 1, 0) : draws[0]] + [moves[i] for i in draws] if draws else []
        points = np.array([m.target[:3] for m in line], float).reshape(-1, 3)
        radii = np.array([m.r or 0.0 if m.kind == "movep" else 0.0 for m in line])
        return cls(points, radii, first=first)

    @property
    def vertex(self) -> int:
        """The last vertex the arm has surely passed."""
        return int(self.vertices[self.segment])

    def see(
        self, tcp: Sequence[float], slack: float = MOVING_SLACK, *, nearest: bool = False
    ) -> int:
        """Place the tool position ``tcp`` (m) on the line; returns :attr:`vertex`.

        On the earliest segment ahead within reach (a report may lag the tool: behind it,
        never ahead); with ``nearest``, on the nearest of them (a report of a tool at rest is
        where it stands: where the line turns back close by itself the earliest is the leg
        behind it)."""
        self.place(tcp, slack, nearest=nearest)
        return self.vertex

    def place(
        self,
        tcp: Sequence[float] | np.ndarray,
        slack: float = MOVING_SLACK,
        *,
        nearest: bool = False,
        first_pass: bool = False,
    ) -> bool:
        """:meth:`see`, and whether ``tcp`` was within reach of the line ahead at all (if not,
        the place is as it was). With ``first_pass`` too, on the nearest segment of the
        first *pass* of the line within reach (a run of consecutive segments within reach,
        as around a corner): where the line comes back near that point later (or crosses
        itself there), a position cannot tell the later pass from the first, and the first
        is never ahead of the arm."""
        q = np.asarray(tcp, float)[:3]
        j, size = self.segment, 32
        if nearest:
            size = len(self.points)  # every segment ahead at once
        while j < len(self.points) - 1:  # the earliest segment near it, a chunk at a time
            k, t = self._nearby(q, j, size, slack, nearest=nearest, first_pass=first_pass)
            if k is not None:
                if k == self.segment and t < 1.0:  # of what was left of the segment
                    t = self.fraction + t * (1 - self.fraction)
                self.segment, self.fraction = (k + 1, 0.0) if t >= 1.0 else (k, t)
                return True
            j, size = j + size, size * 2
        return False

    def distance(self, tcp: Sequence[float]) -> float:
        """How far (m) ``tcp`` is from the line ahead (inf if no segment is left)."""
        if self.segment >= len(self.points) - 1:
            return math.inf
        _, off = self._offsets(np.asarray(tcp, float)[:3], self.segment, len(self.points))
        return float(off.min())

    def _offsets(self, q: np.ndarray, j: int, size: int) -> tuple[np.ndarray, np.ndarray]:
        """For each segment of ``j .. j + size``: where on it ``q`` is nearest (0..1), and how
        far from it."""
        p = self.points
        start = p[j : j + size].copy()
        end = p[j + 1 : j + size + 1]
        start = start[: len(end)]
        if j == self.segment:
            start[0] += self.fraction * (end[0] - start[0])  # the arm is at least this far
        ab = end - start
        length2 = np.einsum("ij,ij->i", ab, ab)
        t = np.clip(np.einsum("ij,ij->i", q - start, ab) / np.maximum(length2, 1e-18), 0, 1)
        return t, np.linalg.norm(start + t[:, None] * ab - q, axis=1)

    def _nearby(
        self,
        q: np.ndarray,
        j: int,
        size: int,
        slack: float,
        *,
        nearest: bool = False,
        first_pass: bool = False,
    ) -> tuple[int | None, float]:
        """The first (or the nearest, or the nearest of the first pass) segment of
        ``j .. j + size`` within reach of ``q``, and where on it."""
        t, off = self._offsets(q, j, size)
        near = np.flatnonzero(off <= self.reach[j : j + len(off)] + slack)
        if not len(near):
            return None, 0.0
        if first_pass:
            breaks = np.flatnonzero(np.diff(near) > 1)
            near = near[: breaks[0] + 1] if len(breaks) else near
        k = int(near[np.argmin(off[near])]) if nearest else int(near[0])
        return j + k, float(t[k])


@dataclass(frozen=True)
class Resumption:
    """What resuming a session sends: from ``vertex`` (or from ``down_at``, where the arm was
    found stopped ``fraction`` of the way on to the next vertex), ``programs`` (the first
    new, replacing original program ``first``; none when the arm was found at the drawing's
    end), and their planned ``seconds``. ``sent``: the programs of the drawing the
    controller may have taken, as the state says (0: it does not say). ``note``: what the
    arm's position said, one line ("" before the arm was looked at: :func:`place_arm`)."""

    vertex: int
    first: int
    programs: list[Program]
    seconds: list[float]
    fraction: float = 0.0
    down_at: tuple[float, float, float] | None = None
    sent: int = 0
    note: str = ""


def plan_resume(
    programs: Sequence[Program], script_text: str, config: DrawingConfig, state_file: Path
) -> Resumption:
    """The programs that resume the session in ``state_file`` from its last acknowledged
    vertex, checked (what :func:`~chitrakar.devices.session.draw_session` sends with
    ``resume``, unless the arm is found further on: :func:`place_arm`).

    Raises
    ------
    SessionError
        No state file for this script, the drawing is finished, the file does not match the
        script, or the resuming programs fail their check.
    """
    ranges = program_ranges(programs)
    total = ranges[-1].last
    previous = load_state(state_file, script_text)
    if previous.status == "done" or previous.acknowledged >= total:
        raise SessionError(f"{state_file}: this drawing is already finished")
    if previous.programs != len(programs) or previous.vertices != total:
        raise SessionError(
            f"{state_file}: records {previous.programs} programs and {previous.vertices} "
            f"vertices, the script has {len(programs)} and {total}; send it anew"
        )
    return _resumption(programs, previous.acknowledged, config, sent=previous.sent)


def _resumption(
    programs: Sequence[Program],
    vertex: int,
    config: DrawingConfig,
    *,
    fraction: float = 0.0,
    down_at: tuple[float, float, float] | None = None,
    sent: int = 0,
    note: str = "",
) -> Resumption:
    """The checked programs that resume the drawing at ``vertex`` (or ``down_at``, that
    ``fraction`` of the way on)."""
    ranges = program_ranges(programs)
    to_send, first = resume_programs(programs, vertex, config, down_at=down_at)
    _check_resumed(to_send, programs, config)
    expected = [program.seconds for program in programs]
    span = ranges[first]
    done = (vertex + fraction - span.first + 1) / (span.last - span.first + 1)
    seconds = [expected[first] * (1 - done), *expected[first + 1 :]]
    return Resumption(vertex, first, to_send, seconds, fraction, down_at, sent, note)


#: m: a stop point this close to a vertex is that vertex (poses are written to 1 um)
SNAP = 5e-6


def _taken_line(programs: Sequence[Program], vertex: int, sent: int) -> VertexTracker:
    """The path the arm may have followed since ``vertex`` was acknowledged, as a tracker
    placed at ``vertex``: on to the end of the program under way and of each later one the
    controller may have taken (``sent`` programs of the drawing; at least the one under
    way), each with its pen-up moves (its approach above its start and touch-down, when
    nothing of it was acknowledged, and its lift), whose points are the vertex below them."""
    ranges = program_ranges(programs)
    j = next(k for k, r in enumerate(ranges) if r.first <= vertex + 1 <= r.last)
    points: list[tuple[float, ...]] = []
    radii: list[float] = []
    labels: list[int] = []

    def add(move: Move | None, label: int) -> None:
        if move is not None:
            points.append(move.target[:3])
            # a blended path strays from its two segments by at most half its radius
            radii.append((move.r or 0.0) / 2 if move.kind == "movep" else 0.0)
            labels.append(label)

    for k in range(j, min(max(sent, j + 1), len(programs))):
        span, program = ranges[k], programs[k]
        draws = [m for m in program.motions if m.kind == "movep"]
        on = vertex + 1 if k == j else span.first  # the first vertex it may draw to
        if on == span.first:  # nothing of it acknowledged: from its approach, pen up
            add(next((m for m in program.motions if m.kind == "movel"), None), on - 1)
            add(program.touch_down(), on - 1)
        else:
            add(draws[on - 1 - span.first], on - 1)
        for v in range(on, span.last + 1):
            add(draws[v - span.first], v)
        add(program.lift(), span.last)
    return VertexTracker(np.array(points), np.array(radii), first=labels[0], vertices=labels)


@dataclass(frozen=True)
class ArmPlace:
    """Where on the line an arm at rest was found: at ``vertex`` and ``fraction`` of the way
    on to the next (``drawing``: on a drawing move; else on a pen-up move, above or at
    ``vertex``), ``lifted`` when found ``pen_up`` above the line (our lift after a stop).
    ``point``: where it stands (lowered when lifted), on the paper, part-way along the move
    (None at a vertex)."""

    vertex: int
    fraction: float
    drawing: bool
    lifted: bool
    point: tuple[float, float, float] | None = None


def locate_arm(
    programs: Sequence[Program], vertex: int, sent: int, tcp: Sequence[float], lift: np.ndarray
) -> ArmPlace | None:
    """Where the tool position ``tcp`` of an arm at rest is on the path the controller may
    have drawn since ``vertex`` was acknowledged (the programs under way and taken, ``sent``:
    :func:`_taken_line`), or None if not on it: on the *nearest* segment within reach (half
    the blend radius at either end of it, as far as a blended path strays from its two
    segments, plus :data:`AT_REST_SLACK`) of the first pass of the line within reach, else
    ``lift`` (m, the pen_up vector) below it. Where the line comes back near that point (a
    tour does, constantly) or crosses itself there, a position cannot tell the passes
    apart: the first is never ahead of the arm (the part between is drawn again). Within
    :data:`SNAP` of a vertex along the move, on it."""
    q = np.asarray(tcp, float)[:3]
    tracker = _taken_line(programs, vertex, sent)
    lifted = not tracker.place(q, AT_REST_SLACK, nearest=True, first_pass=True)
    if lifted:
        q = q - lift
        if not tracker.place(q, AT_REST_SLACK, nearest=True, first_pass=True):
            return None
    k, t, found = tracker.segment, tracker.fraction, tracker.vertex
    drawing = k + 1 < len(tracker.points) and int(tracker.vertices[k + 1]) == found + 1
    if not drawing or t <= 0.0:
        return ArmPlace(found, 0.0, drawing, lifted)
    a, b = tracker.points[k], tracker.points[k + 1]
    length = math.dist(a, b)
    if (1.0 - t) * length <= SNAP:
        return ArmPlace(found + 1, 0.0, drawing, lifted)
    if t * length <= SNAP:
        return ArmPlace(found, 0.0, drawing, lifted)
    # where it stands (in a corner's blend, off the move by up to half the blend radius), on
    # the paper: at the height of its place on the move
    normal = lift / np.linalg.norm(lift)
    point = q + normal * float(np.dot(a + t * (b - a) - q, normal))
    x, y, z = (float(v) for v in point)
    return ArmPlace(found, t, drawing, lifted, (x, y, z))


def place_arm(
    programs: Sequence[Program],
    plan: Resumption,
    config: DrawingConfig,
    tcp: Sequence[float],
) -> Resumption | None:
    """The resumption from where the arm stands (``tcp``: its tool position at rest, no
    program running), or None if it is not on the path the controller may have drawn since
    the last acknowledged vertex (``plan``, :func:`plan_resume`'s; someone moved the arm).

    A controller whose sender was killed or cut off runs the program under way to its end,
    unless it is stopped on the teach pendant: the arm stands on that path, at rest
    (:func:`locate_arm`). On a drawing move, the resume goes down exactly there, part-way
    along it; on a pen-up move (at or above a program's end and the next one's start: that
    program ran to its end, or had not put its pen down) at the vertex below it, so it
    starts with the next program; at the drawing's end nothing is left (``programs``
    empty)."""
    ranges = program_ranges(programs)
    total, count = ranges[-1].last, len(programs)
    lift = config.sheet.axes[2] * config.motion.pen_up
    found = locate_arm(programs, plan.vertex, plan.sent, tcp, lift)
    if found is None:
        return None
    vertex, fraction = found.vertex, found.fraction
    if found.drawing:
        at = f"{fraction:.3f} of the way from vertex {vertex:,} to {vertex + 1:,}"
        at = at if fraction else f"at vertex {vertex:,}"
        up = f"{config.motion.pen_up * 1000:g} mm above the line {at} (lifted after a stop)"
        where = up if found.lifted else f"on the line {at}"
    else:
        where = f"at or above vertex {vertex:,}, between drawing moves"
        ended = next((n for n, r in enumerate(ranges) if r.last == vertex), None)
        if ended is not None:
            where += f": program {ended + 1}/{count} ran to its end"
    acked = f"the last vertex acknowledged was {plan.vertex:,}"
    if vertex >= total:
        note = f"the arm stands {where}: nothing is left to draw ({acked})"
        return Resumption(total, count, [], [], sent=plan.sent, note=note)
    note = f"the arm stands {where}; the resume starts there ({acked})"
    if vertex == plan.vertex and not fraction:
        return replace(plan, note=note)
    return _resumption(
        programs,
        vertex,
        config,
        fraction=fraction,
        down_at=found.point,
        sent=plan.sent,
        note=note,
    )


def _find_the_arm(
    programs: Sequence[Program],
    plan: Resumption,
    config: DrawingConfig,
    host: str,
    options: SendOptions,
    stop_event: threading.Event,
) -> Resumption:
    """``plan`` from where the arm stands (:func:`place_arm`), asked of the controller once
    it reports no program running (else the refusal of any send); where that cannot be read,
    or is not on the path, ``plan`` (the last vertex acknowledged) with a note saying so."""
    fallback = (
        f"resuming at the last vertex acknowledged, {plan.vertex:,} (what was drawn after it "
        "may be drawn again)"
    )
    try:
        check_ready(host, options, stop_event=stop_event)  # refused while a program runs
        tcp, running = _arm_at_rest(host, options, config.tool.tcp, cancelled=stop_event.is_set)
    except Cancelled:
        return plan  # the send that follows ends at once, nothing sent
    if running:
        raise already_under_way(host, f"robot mode data of {host}:{options.port}")
    if tcp is None:
        return replace(
            plan,
            note=f"the arm's position could not be read from {host}:{options.port}; {fallback}",
        )
    placed = place_arm(programs, plan, config, tcp)
    if placed is None:
        gap = _taken_line(programs, plan.vertex, plan.sent).distance(tcp)
        return replace(
            plan,
            note=f"the arm stands {gap * 1000:.1f} mm from the line the controller may have "
            f"drawn since vertex {plan.vertex:,} (moved by hand?); {fallback}",
        )
    return placed


def _check_resumed(
    to_send: Sequence[Program], programs: Sequence[Program], config: DrawingConfig
) -> None:
    """The programs of a resume pass the checker, their poses on the IK branch of the
    original script's joint move (the arm drew on it, and a stop keeps it there)."""
    joints = next((m for m in programs[0].motions if m.kind == "movej"), None)
    q_branch = np.array(joints.target) if joints is not None else None
    problems = check_script("".join(p.text for p in to_send), config, q_branch=q_branch)
    if problems:
        raise SessionError(f"the resumed programs fail their check ({problems[0]}); not sent")


#: s: how long the arm's rest is waited for after a stop, and the stream read at a time
REST_WAIT = 2.0
REST_GAP = 0.15
#: s: a stream that has given no position at all by then gives none (it streams ten a second)
REST_FIRST = 0.5
#: m: two positions REST_GAP apart this close: the arm stands still
REST_MOVE = 1e-5


def _pose_at_rest(
    host: str, options: SendOptions, pen_tcp: Sequence[float]
) -> tuple[float, float, float] | None:
    """After a stop: the pen tip's position once the arm stands still (:func:`_arm_at_rest`)."""
    return _arm_at_rest(host, options, pen_tcp)[0]


def _arm_at_rest(
    host: str,
    options: SendOptions,
    pen_tcp: Sequence[float],
    *,
    cancelled: Callable[[], bool] | None = None,
) -> tuple[tuple[float, float, float] | None, bool]:
    """The pen tip's position (``pen_tcp``: its TCP; the controller may report the tool
    position of another once no program runs, :class:`~chitrakar.devices.ur.Secondary`) once
    the arm stands still (two positions of the stream, on a
    connection of its own, REST_GAP apart and within REST_MOVE; None when the stream does
    not say so within REST_WAIT, or gives no position within REST_FIRST), and whether the
    stream's latest robot mode data said a program runs. :class:`~chitrakar.devices.ur.Cancelled`
    once ``cancelled()``."""
    started = time.monotonic()
    deadline = started + REST_WAIT
    try:
        stream = Secondary(
            host,
            options.port,
            min(options.timeout, REST_WAIT),
            cancelled=cancelled,
            pen_tcp=pen_tcp,
        )
    except RobotError:
        return None, False
    try:
        last: tuple[float, float, float] | None = None
        while time.monotonic() < deadline:
            if cancelled is not None and cancelled():
                raise Cancelled
            stream.pump(REST_GAP)
            now = stream.tcp
            if now is None and time.monotonic() - started > REST_FIRST:
                break
            if now is None or now is last:  # nothing new came
                continue
            if last is not None and math.dist(now, last) <= REST_MOVE:
                return now, bool(stream.running)
            last = now
        return None, bool(stream.running)
    finally:
        stream.close()
