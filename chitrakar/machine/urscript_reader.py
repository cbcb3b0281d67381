"""Reading URScript back into :mod:`chitrakar.machine.urscript` records: the only regexes of
the dialect.

:func:`read_script` reads every statement the emitter writes (drawing, resume and lift-only
programs), with the line each came from, and says what it could not read (a statement of
another kind, a number that is not finite, a ``def`` without ``end``) instead of failing, so
that :mod:`chitrakar.machine.urscript_check` can report it. The structure a program's
comments state (``program k of n, vertices a..b of N``, ``# planned N s``) is read here too.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from .urscript import Move, MoveKind, Program, ProgramKind, Span

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_SIX = rf"{_NUM}(?:\s*,\s*{_NUM}){{5}}"
_COMMENT = r"\s*(?:#(.*))?$"
_MOVE = re.compile(
    rf"^\s*(movep|movel)\(p\[({_SIX})\]\s*,\s*a=({_NUM})\s*,\s*v=({_NUM})"
    rf"(?:\s*,\s*r=({_NUM}))?\){_COMMENT}"
)
_MOVEJ = re.compile(rf"^\s*movej\(\[({_SIX})\]\s*,\s*a=({_NUM})\s*,\s*v=({_NUM})\){_COMMENT}")
_TCP = re.compile(rf"^\s*set_tcp\(p\[({_SIX})\]\)\s*$")
#: The pen lifted straight up (base z) from wherever the arm stands: the first move of a
#: resumed drawing and the only one of the program that lifts the pen after a stop.
_LIFT_HERE = re.compile(
    rf"^\s*movel\(pose_add\(get_actual_tcp_pose\(\), p\[0, 0, ({_NUM}), 0, 0, 0\]\)\s*,"
    rf"\s*a=({_NUM})\s*,\s*v=({_NUM})\){_COMMENT}"
)
_DEF = re.compile(r"^def ([A-Za-z_][A-Za-z0-9_]*)\(\):\s*$")
# the header comment of a drawing or resume program, and its planned time
_SPAN = re.compile(r"program (\d+) of (\d+), vertices (\d+)\.\.(\d+) of (\d+)")
_VERSION = re.compile(r"^\s*# chitrakar ([^:\s]+):")
_PLANNED = re.compile(r"^\s*# planned (\d+(?:\.\d*)?|\.\d+) s$")


@dataclass(frozen=True)
class Problem:
    """What is wrong on a line of a script."""

    line: int
    message: str

    def __str__(self) -> str:
        return f"line {self.line}: {self.message}"


@dataclass(frozen=True)
class ReadProgram:
    """A program as read, with the lines its parts came from (for the checker's messages).

    Attributes
    ----------
    program : Program
    line : int
        The line of its ``def``.
    move_lines : tuple of int
        The line of each of ``program.motions``.
    tcp_lines : tuple of (int, tuple of float)
        Every ``set_tcp`` statement (``program.tcp`` is the first).
    first_statement : str
        Its first statement (not a comment), as written.
    """

    program: Program
    line: int
    move_lines: tuple[int, ...]
    tcp_lines: tuple[tuple[int, tuple[float, ...]], ...]
    first_statement: str


@dataclass(frozen=True)
class ReadScript:
    """A script as read: its programs, what could not be read, and its number of lines."""

    programs: tuple[ReadProgram, ...]
    problems: tuple[Problem, ...]
    line_count: int


class _Open:
    """A program being read."""

    def __init__(self, line: int, name: str) -> None:
        self.line, self.name = line, name
        self.header = ""
        self.planned: float | None = None
        self.moves: list[tuple[int, Move]] = []
        self.tcp: list[tuple[int, tuple[float, ...]]] = []
        self.first_statement = ""

    def comment(self, line: str) -> None:
        if not self.header and _SPAN.search(line):
            self.header = line
        planned = _PLANNED.match(line)
        if planned and self.planned is None:
            self.planned = float(planned.group(1))

    def close(self, source: list[str]) -> ReadProgram:
        span = None
        if self.header:
            match = _SPAN.search(self.header)
            assert match is not None
            span = Span(*(int(g) for g in match.groups()))
        version = _VERSION.match(self.header)
        motions = tuple(move for _, move in self.moves)
        kind: ProgramKind = "drawing"
        if "resume at vertex" in self.header:
            kind = "resume"
        elif span is None and motions and all(m.kind == "lift_here" for m in motions):
            kind = "lift"
        program = Program(
            self.name,
            kind,
            self.tcp[0][1] if self.tcp else (),
            motions,
            span,
            self.planned,
            dry_run="(dry run, pen up)" in self.header,
            version=version.group(1) if version else "",
            source="\n".join(source) + "\n",
        )
        return ReadProgram(
            program,
            self.line,
            tuple(number for number, _ in self.moves),
            tuple(self.tcp),
            self.first_statement,
        )


def read_script(text: str) -> ReadScript:
    """Every ``def ... end`` program of ``text``, as records, and what could not be read."""
    problems: list[Problem] = []
    programs: list[ReadProgram] = []
    lines = text.splitlines()
    program: _Open | None = None
    start = 0  # the index of the open program's def

    def close(end: int) -> None:
        assert program is not None
        programs.append(program.close(lines[start:end]))

    for number, raw in enumerate(lines, 1):
        line = raw.rstrip()
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            if program is not None:
                program.comment(line)
            continue
        define = _DEF.match(line)
        if define:
            if program is not None:
                problems.append(Problem(number, "'def' inside another program (missing 'end')"))
                close(number - 1)
            program, start = _Open(number, define.group(1)), number - 1
            continue
        if stripped == "end":
            if program is None:
                problems.append(Problem(number, "'end' without 'def'"))
            else:
                close(number)
            program = None
            continue
        if program is None:
            problems.append(Problem(number, "statement outside a def ... end program"))
            continue
        if not program.first_statement:
            program.first_statement = stripped
        statement = _statement(line)
        if isinstance(statement, str):
            problems.append(Problem(number, statement))
        elif isinstance(statement, Move):
            program.moves.append((number, statement))
        else:
            program.tcp.append((number, statement))
    if program is not None:
        problems.append(Problem(len(lines), "program not closed with 'end'"))
        close(len(lines))
    return ReadScript(tuple(programs), tuple(problems), len(lines))


def read_programs(text: str) -> list[Program]:
    """The programs of ``text`` (see :func:`read_script`), without the lines they came from."""
    return [read.program for read in read_script(text).programs]


def split_programs(text: str) -> list[str]:
    """The text of each ``def ... end`` program of a script file, in order."""
    return [program.text for program in read_programs(text)]


#: Any program definition, ours or not: a file with one is a URScript program to check.
_ANY_DEF = re.compile(r"^\s*def\s+\w+\s*\(", re.MULTILINE)
#: The first bytes of the binary files a script is mistaken for, each non-ASCII byte read as
#: U+FFFD (as ``chitrakar check`` reads a file).
_MAGIC = (
    ("\ufffdPNG", "a PNG image"),
    ("\ufffd\ufffd\ufffd", "a JPEG image"),  # FF D8 FF
    ("GIF8", "a GIF image"),
    ("II*\x00", "a TIFF image"),
    ("MM\x00*", "a TIFF image"),
    ("%PDF", "a PDF document"),
    ("PK\x03\x04", "a ZIP archive"),
)
#: A G-code line's start (a word: a letter and a number) and an HPGL command (two capitals,
#: numbers), as the plotter files ``plan`` writes begin.
_GCODE = re.compile(r"(?:[Nn]\d+\s*)?[GgMmXxYyZzFfSsTt]\s*[-+]?[.\d]")
_HPGL = re.compile(r"[A-Z]{2}[-+.\d,\s]*")


def not_a_script(text: str) -> str | None:
    """What ``text`` looks like if it is no URScript program at all: no ``def`` in it and
    statements of some other kind (``"G-code"``, ``"an SVG drawing"``, ``"a JPEG image"``,
    ...); None for a script, however broken (the checker names its problems line by line),
    and for a file of comments or nothing (which :func:`read_script` says has no program).

    >>> not_a_script("G21\\nG90\\nG1 X10 Y20 F3000\\n")
    'G-code'
    >>> not_a_script("def chitrakar_001():\\n  movej([0, 0, 0, 0, 0, 0], a=1, v=1)\\n") is None
    True
    """
    if _ANY_DEF.search(text):
        return None
    lines = [s for s in (line.strip() for line in text.splitlines()) if s]
    statements = [s for s in lines if not s.startswith("#")]
    if not statements or any(not isinstance(_statement(s), str) for s in statements[:200]):
        return None  # nothing, or our statements outside a program: the checker says where
    head = text.lstrip()[:64]
    for magic, kind in _MAGIC:
        if head.startswith(magic):
            return kind
    if text[:4096].count("\ufffd") > 64 or "\x00" in text[:4096]:
        return "binary data, not text"
    start = text[:2048]
    if "<svg" in start:
        return "an SVG drawing"
    if head.startswith("{") and '"chitrakar-curve"' in text[:256]:
        return "a chitrakar curve.json"
    if head.startswith(("{", "[")):
        return "JSON"
    # plotter files: most statements (comments dropped) are G-code words or HPGL commands
    code = [re.sub(r"\([^)]*\)", "", s.split(";", 1)[0]).strip() for s in statements[:200]]
    code = [c for c in code if c]
    if code and sum(bool(_GCODE.match(c)) for c in code) >= 0.8 * len(code):
        return "G-code"
    hpgl = [c for s in statements[:50] for c in s.split(";") if c.strip()]
    if hpgl and sum(bool(_HPGL.fullmatch(c.strip())) for c in hpgl) >= 0.8 * len(hpgl):
        return "HPGL"
    return "text with no def ... end program in it"


def _floats(group: str) -> tuple[float, ...]:
    return tuple(float(v) for v in group.split(","))


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _note(group: str | None) -> str:
    return (group or "").strip()


def _statement(line: str) -> Move | tuple[float, ...] | str:
    """One statement: a move, the numbers of a ``set_tcp``, or what is wrong with it."""
    tcp = _TCP.match(line)
    if tcp:
        values = _floats(tcp.group(1))
        return values if _finite(*values) else "non-finite number"
    joint = _MOVEJ.match(line)
    if joint:
        q = _floats(joint.group(1))
        a, v = float(joint.group(2)), float(joint.group(3))
        if not _finite(*q, a, v):
            return "non-finite number"
        return Move("movej", q, a, v, comment=_note(joint.group(4)))
    lift = _LIFT_HERE.match(line)
    if lift:
        dz, a, v = (float(g) for g in lift.groups()[:3])
        if not _finite(dz, a, v):
            return "non-finite number"
        offset = (0.0, 0.0, dz, 0.0, 0.0, 0.0)
        return Move("lift_here", offset, a, v, comment=_note(lift.group(4)))
    move = _MOVE.match(line)
    if not move:
        return f"unexpected statement: {line.strip()[:60]}"
    kind: MoveKind = "movep" if move.group(1) == "movep" else "movel"
    pose = _floats(move.group(2))
    a, v = float(move.group(3)), float(move.group(4))
    r = None if move.group(5) is None else float(move.group(5))
    if not _finite(*pose, a, v, 0.0 if r is None else r):
        return "non-finite number"
    return Move(kind, pose, a, v, r, _note(move.group(6)))
