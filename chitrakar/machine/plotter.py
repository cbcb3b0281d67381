"""Pen-plotter outputs through vpype: SVG in millimetres, G-code (GRBL dialects), HPGL.

The curve is given in sheet coordinates (metres, origin at the sheet's lower-left corner,
y up); vpype documents are y-down CSS pixels, so the page is the sheet and y is flipped. The
G-code dialects are kept as data in ``chitrakar/data/plotters.toml`` (vpype-gcode's profile
format, written by our own formatter so that every segment carries its planned feed).
"""

from __future__ import annotations

import contextlib
import io
import re
import tomllib
from collections.abc import Iterator
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ChitrakarError, ConfigError, ParameterError, ReachabilityError
from .config import Paper, Sheet, device_presets, read_toml
from .plan import MotionPlan

if TYPE_CHECKING:
    from .config import DrawingConfig
    from .job import DrawingJob

FORMATS = ("svg", "gcode", "hpgl")
GCODE_PROFILES = ("grbl_servo", "grbl_z")


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        yield


def _document(sheet_xy: np.ndarray, sheet: Sheet, pen: float | None = None) -> Any:
    import vpype as vp

    mm = vp.convert_length("1mm")
    closed = np.vstack([sheet_xy, sheet_xy[:1]]) * 1000.0  # metres -> mm
    line = closed[:, 0] * mm + 1j * (sheet.height * 1000.0 - closed[:, 1]) * mm
    doc = vp.Document()
    doc.add(vp.LineCollection([line]), 1)
    doc.layers[1].set_property(vp.METADATA_FIELD_COLOR, vp.Color("black"))  # not vpype's blue
    if pen is not None:  # vpype's own pen width (CSS px), read back from stroke-width
        doc.layers[1].set_property(vp.METADATA_FIELD_PEN_WIDTH, pen * 1000.0 * mm)
    doc.page_size = (sheet.width * 1000.0 * mm, sheet.height * 1000.0 * mm)
    return doc


def svg_text(sheet_xy: np.ndarray, sheet: Sheet, *, pen: float | None = None) -> str:
    """SVG of the sheet in millimetres (width/height with units, viewBox in CSS px), the line
    stroked at the ``pen`` width (metres) if given.

    The pen width is the layer's ``stroke-width``, written in mm (``stroke-width="0.5mm"``):
    vpype reads a layer's ``stroke-width`` as its pen width (its ``vp_pen_width`` property, in
    CSS px, which ``vpype read FILE stat`` lists), Inkscape and browsers draw it to scale.
    """
    import vpype as vp

    doc = _document(sheet_xy, sheet, pen)
    out = io.StringIO()
    vp.write_svg(out, doc, page_size=doc.page_size, source_string="chitrakar", set_date=False)
    text = out.getvalue()
    # vpype states the page size in its own choice of unit (cm here); say millimetres
    head, rest = text.split("<metadata", 1) if "<metadata" in text else (text, "")
    head = re.sub(r'width="[^"]*"', f'width="{sheet.width * 1000:g}mm"', head, count=1)
    head = re.sub(r'height="[^"]*"', f'height="{sheet.height * 1000:g}mm"', head, count=1)
    if pen is not None:  # the layer's pen width, as vpype wrote it in px: in mm
        rest = re.sub(
            r'(<g [^>]*)stroke-width="[^"]*"',
            rf'\g<1>stroke-width="{pen * 1000:g}mm"',
            rest,
            count=1,
        )
    return head + ("<metadata" + rest if rest else "")


def hpgl_text(sheet_xy: np.ndarray, paper: Paper, *, device: str = "hp7475a") -> str:
    """HPGL for a vpype-known plotter (default the HP 7475A), placed as on the paper.

    The paper must be one the device's vpype profile knows (a4, a3, letter, tabloid for the
    HP 7475A). vpype crops lines to the plotter's range: a line that does not fit would come
    out in pieces, so the result is checked to be one pen-down stroke and otherwise refused.

    Raises
    ------
    ConfigError
        The device or its paper is unknown to vpype.
    ReachabilityError
        The drawing is outside the plotter's range on that paper (it would be cut).
    """
    import vpype as vp

    try:
        plotter = vp.config_manager.get_plotter_config(device)
    except (ValueError, KeyError):
        plotter = None
    if plotter is None:
        raise ConfigError(f"vpype knows no HPGL device {device!r}")
    names = {p.name: p for p in plotter.paper_configs}
    for p in plotter.paper_configs:
        names.update({alias: p for alias in p.aka_names or []})
    config = names.get(paper.name)
    if config is None:
        known = ", ".join(sorted(n for n in names if n.islower()))
        raise ConfigError(f"the {device} takes the papers {known}, not {paper.name!r}")
    doc = _document(sheet_xy, Sheet((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), paper.width, paper.height))
    out = io.StringIO()
    with _quiet():  # vpype prints the device's notes
        vp.write_hpgl(
            out,
            doc,
            page_size=config.name,
            landscape=paper.orientation == "landscape",
            center=False,
            device=device,
            velocity=None,
        )
    text = out.getvalue()
    strokes = len(re.findall(r"PD", text))
    if strokes != 1:
        unit = plotter.plotter_unit_length / vp.convert_length("1mm")
        x0, x1 = config.x_range
        y0, y1 = config.y_range
        w, h = (sheet_xy.max(axis=0) - sheet_xy.min(axis=0)) * 1000
        raise ReachabilityError(
            f"a {w:.0f} x {h:.0f} mm drawing does not fit the {device}'s "
            f"{(x1 - x0) * unit:.1f} x {(y1 - y0) * unit:.1f} mm range on {paper.label} paper "
            f"(vpype would cut the line into {strokes} pieces)",
            advice="choose a smaller {size} or a larger {paper}",
        )
    return text


def gcode_profile_table(profile: str, profiles: Path | None) -> dict[str, Any]:
    """The ``[gwrite.NAME]`` table of G-code dialect ``profile``: the packaged ones, and
    those of the file ``profiles``; an unknown name or an unreadable file is a ConfigError."""
    config = resources.files("chitrakar.data").joinpath("plotters.toml")
    known: dict[str, Any] = tomllib.loads(config.read_text()).get("gwrite", {})
    if profiles is not None:
        try:
            extra = tomllib.loads(Path(profiles).read_text())
        except FileNotFoundError:
            raise ConfigError(f"{profiles}: no such G-code profile file") from None
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise ConfigError(f"{profiles}: not a readable TOML file ({exc})") from None
        tables = extra.get("gwrite", {})
        if not isinstance(tables, dict):
            raise ConfigError(f"{profiles}: holds no [gwrite.NAME] profile tables")
        known = {**known, **tables}
    if profile not in known:
        raise ConfigError(f"unknown G-code profile {profile!r}; known: {sorted(known)}")
    table = known[profile]
    if not isinstance(table, dict):
        raise ConfigError(f"G-code profile {profile!r}: [gwrite.{profile}] is not a table")
    if table.get("unit", "mm") != "mm":
        raise ConfigError(f"G-code profile {profile!r}: only unit = 'mm' is supported")
    return dict(table)


#: The keys of a ``[gwrite.NAME]`` G-code profile that must be text.
_GCODE_TEXT_KEYS = frozenset(
    ("document_start", "segment_first", "segment", "line_end", "document_end", "unit", "info")
)


def check_gcode_config(path: Path) -> None:
    """Before the work: the G-code profile file ``path`` (parameter ``gcode_config``) is a
    readable TOML file of ``[gwrite.NAME]`` tables."""
    try:
        data = read_toml(path, f"gcode config {path}")
    except ConfigError as exc:
        raise ConfigError(str(exc), param="gcode_config") from None
    profiles = data.get("gwrite")
    if not isinstance(profiles, dict) or not profiles:
        raise ConfigError(
            f"gcode config {path}: holds no [gwrite.NAME] profile", param="gcode_config"
        )
    for name, profile in profiles.items():
        # the templates (and unit, info) are text; vpype-gcode's other settings, such as the
        # packaged profiles' vertical_flip, may be true/false or numbers
        if not isinstance(profile, dict) or not all(
            isinstance(v, str) if k in _GCODE_TEXT_KEYS else isinstance(v, (str, bool, int, float))
            for k, v in profile.items()
        ):
            raise ConfigError(
                f"gcode config {path}: [gwrite.{name}] must be a table of text templates",
                param="gcode_config",
            )


#: The comment a G-code file from :func:`gcode_text` names its dialect with.
PROFILE_COMMENT = "gcode profile: "


def gcode_file_profile(text: str) -> str | None:
    """The dialect a G-code file from :func:`gcode_text` names in its leading comments, or
    None (a file from elsewhere).

    >>> gcode_file_profile("; chitrakar 0.1.0\\n; gcode profile: grbl_z\\nG21\\n")
    'grbl_z'
    >>> gcode_file_profile("G21\\n; gcode profile: grbl_z\\n") is None
    True
    """
    for raw in text.splitlines():
        line = raw.strip()
        if not line:
            continue
        if not line.startswith(";"):
            return None  # the comments at the head of the file are over
        body = line[1:].strip()
        if body.startswith(PROFILE_COMMENT):
            return body[len(PROFILE_COMMENT) :].strip() or None
    return None


#: One line of G-code words (a letter and a number each, as GRBL reads them: ``G1 X1.5 Y-2``,
#: ``G1X1.5``), or the program delimiter ``%``.
_GCODE_LINE = re.compile(r"(?:[A-Za-z]\s*[-+]?(?:\d+\.?\d*|\.\d+)\s*)+|%")
_GCODE_WORD = re.compile(r"([A-Za-z])\s*([-+]?)(\d*)(?:\.(\d*))?")
#: GRBL 1.1's line buffer holds 79 characters, the newline the 80th (``LINE_BUFFER_SIZE`` in
#: ``grbl/protocol.h``; a longer line is ``error:11``). Counted with spaces, which GRBL drops.
GRBL_LINE_CHARS = 79
#: GRBL reads the first 8 digits of a number and drops the rest (``MAX_INT_DIGITS`` in
#: ``grbl/nuts_bolts.c``, ``read_float``).
GRBL_DIGITS = 8
#: Bytes GRBL acts on wherever they come, even inside a line (``serial.c``).
_REALTIME = {"?": "status report", "!": "feed hold", "~": "cycle start", "\x18": "soft reset"}
#: Program flow (``gcode.c``): M0 pauses until a cycle start, with the pen where it is; M1 is
#: an optional stop, which GRBL ignores; M2 and M30 end the program (only as its last line).
_PROGRAM_FLOW = {
    0: "a program pause",
    1: "an optional stop",
    2: "a program end",
    30: "a program end",
}


def _excerpt(raw: str) -> str:
    """A line as a message shows it: short, and ASCII whatever it holds."""
    return ascii(raw[:40]) + ("..." if len(raw) > 40 else "")


def _grbl_reads(sign: str, whole: str, fraction: str) -> float:
    """The value GRBL's ``read_float`` makes of a number: its first 8 digits, the integer
    part's later ones as zeros, the fraction's dropped."""
    kept = (whole + fraction)[:GRBL_DIGITS]
    value = float(kept or "0") * 10.0 ** (len(whole) - len(kept))
    return -value if sign == "-" else value


def _number_problem(line: str) -> str | None:
    """What GRBL would misread in the numbers of ``line``, or None."""
    for match in _GCODE_WORD.finditer(line):
        letter, sign, whole, fraction = match.groups(default="")
        if not whole and not fraction:
            continue
        token = match.group(0).replace(" ", "")
        if len(whole) > GRBL_DIGITS:
            return f"{token} has {len(whole)} digits before its point"
        written = float(f"{sign}{whole or '0'}.{fraction or '0'}")
        read = _grbl_reads(sign, whole, fraction)
        if abs(read - written) > 0.0005:  # half our files' 0.001 mm
            return f"GRBL would read {token} as {letter}{read:.10g}"
    return None


def gcode_lines(text: str) -> list[str]:
    """The lines of a G-code file worth sending: comments (``;`` and ``( )``) and blank lines
    dropped, whitespace stripped (every byte counts in GRBL's buffer).

    Raises
    ------
    ParameterError
        A line is not G-code, or not one GRBL 1.1 takes as it is, each named with its line
        number: a URScript program or any other text; a GRBL system command (``$...``),
        which would change the machine's settings rather than draw; a real-time byte
        (``?``, ``!``, ``~``, ``0x18``) in a line; a line longer than GRBL's line buffer
        (``GRBL_LINE_CHARS``); a number with more digits than GRBL reads (``GRBL_DIGITS``);
        a program pause or optional stop (``M0``, ``M1``), or a program end (``M2``,
        ``M30``) before the last line.
    """
    out: list[str] = []
    flow: list[tuple[int, str, int]] = []  # the program-flow commands: line, text, code
    last = 0  # the number of the last G-code line
    for number, raw in enumerate(text.splitlines(), start=1):
        line = re.sub(r"\([^)]*\)", "", raw.split(";", 1)[0]).strip()
        if not line:
            continue
        where = f"line {number} {_excerpt(raw)}"
        if not line.isascii():
            raise ParameterError(f"G-code {where} is not ASCII")
        if line.startswith("$"):
            raise ParameterError(
                f"{where} is a GRBL system command, not a drawing move: "
                "plot sends G-code only (set the machine up with its own sender)"
            )
        if realtime := next((c for c in _REALTIME if c in line), None):
            raise ParameterError(
                f"G-code {where} holds {realtime!r}, GRBL's real-time {_REALTIME[realtime]} "
                "command, which GRBL acts on wherever it comes"
            )
        if not _GCODE_LINE.fullmatch(line):
            raise ParameterError(f"{where} is not G-code: not a G-code file?")
        if len(line) > GRBL_LINE_CHARS:
            raise ParameterError(
                f"G-code {where} is {len(line)} characters long: GRBL's line buffer holds "
                f"{GRBL_LINE_CHARS} (LINE_BUFFER_SIZE: {GRBL_LINE_CHARS + 1} with the newline)"
            )
        if problem := _number_problem(line):
            raise ParameterError(
                f"G-code {where}: {problem}; GRBL reads {GRBL_DIGITS} digits of a number "
                "(MAX_INT_DIGITS)"
            )
        codes = [int(v) for k, v in re.findall(r"([Mm])\s*0*(\d+)(?![\d.])", line)]
        flow += [(number, raw, code) for code in codes if code in _PROGRAM_FLOW]
        out.append(line)
        last = number
    for number, raw, code in flow:
        if code in (0, 1) or number != last:
            why = {
                0: "where GRBL would wait, the pen where it is, for a cycle start",
                1: "which GRBL ignores",
            }.get(code, "before the last line")
            raise ParameterError(
                f"G-code line {number} {_excerpt(raw)} is {_PROGRAM_FLOW[code]} (M{code}), "
                f"{why}: take it out (plot streams a drawing through)"
            )
    return out


def pen_up_lines(profile: str = "grbl_servo", profiles: Path | None = None) -> list[str]:
    """The profile's pen-up commands (its ``line_end``), sent after a stop."""
    return str(gcode_profile_table(profile, profiles).get("line_end", "")).splitlines()


def gcode_text(
    plan: MotionPlan,
    *,
    profile: str = "grbl_servo",
    profiles: Path | None = None,
    header: str = "",
) -> str:
    """G-code of a planned closed line, with the plan's peak speed as each segment's feed.

    The dialect is a profile of ``chitrakar/data/plotters.toml`` (or of ``profiles``, the
    same format: vpype-gcode's ``[gwrite.NAME]`` tables): ``document_start``,
    ``segment_first`` (the move to the start and the pen down), ``segment`` (each drawn
    move), ``line_end`` (pen up) and ``document_end``, with the placeholders ``{x}``,
    ``{y}`` (mm on the paper, y up), ``{f}`` (feed, mm/min) and ``{index}``. ``header``
    lines go first, as ``;`` comments.

    With a machine set to the same acceleration and junction deviation as the plan (GRBL's
    ``$120``/``$121`` and ``$11``), each segment's feed is the speed the plan reaches in it,
    so the machine's own look-ahead drives the planned motion.
    """
    p = gcode_profile_table(profile, profiles)
    mm = np.asarray(plan.path, float) * 1000.0
    feeds = np.asarray(plan.peak, float) * 60_000.0  # m/s -> mm/min

    def fill(key: str, **values: float) -> str:
        template = str(p.get(key, ""))
        try:
            return template.format(**values)
        except (KeyError, IndexError) as exc:
            raise ConfigError(
                f"G-code profile {profile!r}: {key} uses {exc}, which is not one of "
                "{x}, {y}, {f}, {index}"
            ) from None
        except (ValueError, TypeError, AttributeError) as exc:
            raise ConfigError(f"G-code profile {profile!r}: {key} is malformed ({exc})") from None

    parts = ["".join(f"; {line}\n" for line in header.splitlines())]
    # machine-readable: `chitrakar plot` lifts the pen the way this dialect does after a stop
    parts.append(f"; {PROFILE_COMMENT}{profile}\n")
    parts.append(fill("document_start"))
    parts.append(fill("segment_first", x=mm[0, 0], y=mm[0, 1], f=feeds[0], index=0))
    parts.extend(
        fill("segment", x=mm[i, 0], y=mm[i, 1], f=feeds[i - 1], index=i) for i in range(1, len(mm))
    )
    parts.append(fill("line_end"))
    parts.append(fill("document_end"))
    return "".join(parts)


def drawing_file(
    job: DrawingJob,
    config: DrawingConfig,
    fmt: str,
    *,
    gcode_profile: str | None = None,
    gcode_config: Path | None = None,
) -> str:
    """The file of a planned drawing: ``urscript`` (the robot's programs), ``svg`` (the
    paper in mm), ``hpgl`` or ``gcode`` (with the device's profile, the plan's feeds and a
    header stating the plan; refused if ``chitrakar plot`` would refuse it)."""
    from .._version import __version__

    if fmt == "urscript":
        return job.script
    xy = job.placement.sheet_xy
    if fmt == "svg":
        return svg_text(xy, config.sheet, pen=config.drawing.pen)
    if fmt == "hpgl":
        return hpgl_text(xy, config.paper, device=config.device.hpgl_device)
    if fmt != "gcode":
        raise ConfigError(f"unknown format {fmt!r}; choose from urscript, svg, gcode, hpgl")
    d = config.device
    limits = d if d.is_plotter else None
    speed = limits.speed if limits else config.motion.speed
    acc = limits.acceleration if limits else config.motion.acceleration
    corner = limits.cornering if limits else config.motion.cornering
    header = (
        f"chitrakar {__version__}: {d.label}, {config.paper.label}\n"
        f"planned {job.total_time:.1f} s: look-ahead trapezoidal plan at "
        f"{speed * 1000:g} mm/s, {acc * 1000:g} mm/s^2, junction deviation "
        f"{corner * 1000:g} mm; each F is the segment's planned peak speed\n"
        f"set the machine to the same: $120=$121={acc * 1000:g} $11={corner * 1000:g}"
    )
    if limits and d.travel_speed != device_presets().get(d.name, {}).get("travel_speed"):
        # G0 runs at GRBL's max rate, which caps every G1 feed too: the faster of the two
        rate = max(d.travel_speed, d.speed) * 60_000
        header += (
            f"\npen-up moves (G0) planned at {d.travel_speed * 1000:g} mm/s: "
            f"set $110=$111={rate:g} (mm/min)"
        )
    profile = gcode_profile or d.gcode_profile
    text = gcode_text(job.plan, profile=profile, profiles=gcode_config, header=header)
    try:  # a file `plot` would refuse is not written (a profile's $H, a typo)
        gcode_lines(text)
    except ChitrakarError as exc:
        raise ChitrakarError(
            f"G-code profile {profile!r} writes what `chitrakar plot` refuses: {exc}"
        ) from None
    return text
