"""Drawing configuration: robot placement, sheet, motion limits, pen and tool, from TOML.

The packaged defaults (``chitrakar/data/robot.toml``) are read first, then a user file
(``--config FILE``) overrides any keys it sets; the result is a tree of frozen dataclasses in SI
units (metres, seconds, radians). Lengths may be written with units: ``"150mm"``, ``"15cm"``,
``"0.15m"``, ``"6in"`` (read by :func:`chitrakar.machine.units.parse_length`); a bare number is
refused, except in the vectors documented in metres (``sheet.origin``, ``drawing.position``).
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import ConfigError
from .units import METRE_PX, parse_length

if TYPE_CHECKING:  # numpy only where a sheet's axes are computed: the CLI starts without it
    import numpy as np

#: Motion limits a configuration (and so every script we emit) is held to. A UR5 can move its
#: tool faster (its datasheet gives 1 m/s as the typical TCP speed); a drawing never needs to.
MAX_TOOL_SPEED = 1.0  # m/s
MAX_TOOL_ACCELERATION = 5.0  # m/s^2
#: Slowest tool speed a program states (scripts write speeds with 4 decimals).
MIN_TOOL_SPEED = 0.001  # m/s
#: rad/s, UR5 datasheet: 180 degrees/s on all joints.
UR5_JOINT_SPEED_LIMIT = math.pi
#: rad/s^2 for the joint move (``movej``) a drawing starts with: URScript's own default joint
#: acceleration. The controller allows more; the checker refuses more.
MAX_JOINT_ACCELERATION = 1.4
#: Most moves per program: controllers are reported to fail on longer programs.
MAX_MOVES_LIMIT = 2500
#: Upper bounds that catch unit mistakes (``pen_up = 1`` is one metre).
MAX_PEN_UP = 0.1  # m
#: The lowest pen lift: one that clears the paper for travel and dry runs (docs/decisions.md).
MIN_PEN_UP = 0.0005  # m
MAX_SMALL_LENGTH = 0.01  # m: cornering, blend, min_step, tolerance
MIN_DRAWING_SIZE = 0.001  # m
#: The finest pen line a drawing states (``portrait --pen``'s own lower bound).
MIN_PEN = 0.00005  # m
#: Bounds of a plotter's [device] limits, to catch unit mistakes (``speed = 3000``: a feed in
#: mm/min); the presets are far below them.
MAX_PLOTTER_SPEED = 2.0  # m/s
MAX_PLOTTER_ACCELERATION = 50.0  # m/s^2
MAX_PEN_TIME = 10.0  # s, to lower or lift the pen
#: A GRBL plotter's serial link (``[plotter]``): the baud rates a serial port may be opened at,
#: the seconds GRBL may take to answer, and the pyserial URL schemes a port may be given as.
BAUD_RANGE = (50, 4_000_000)
PLOTTER_TIMEOUT_RANGE = (0.1, 120.0)
SERIAL_URL_SCHEMES = ("socket", "rfc2217", "loop", "spy", "alt", "hwgrep", "cp2110")


def _vector(value: object, size: int, name: str) -> tuple[float, ...]:
    if not isinstance(value, list | tuple) or len(value) != size:
        raise ConfigError(f"{name}: expected a list of {size} numbers, got {value!r}")
    return tuple(parse_length(v, name=name, bare_metres=True) for v in value)


def _numbers(value: object, size: int, name: str) -> tuple[float, ...]:
    """``size`` finite plain numbers (no units: axes, angles, the TCP)."""
    if not isinstance(value, list | tuple) or len(value) != size:
        raise ConfigError(f"{name}: expected a list of {size} numbers, got {value!r}")
    return tuple(_number(v, name) for v in value)


def _number(value: object, name: str, unit: str | None = None) -> float:
    """A finite plain number; ``unit`` is what it is counted in, said when it is not one
    (``speed = "100mm/s"``: rates are plain numbers in SI units, lengths carry their unit)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        if isinstance(value, str) and re.fullmatch(r"\s*[-+]?(\d+\.?\d*|\.\d+)\s*", value):
            raise ConfigError(f"{name}: write the number without quotes: {value.strip()}")
        example = ": 0.1 is 100 mm/s" if unit == "m/s" else ""
        counted = "" if unit is None else f" of {unit} (no unit written{example})"
        raise ConfigError(f"{name}: expected a number{counted}, got {value!r}")
    out = float(value)
    if not math.isfinite(out):
        raise ConfigError(f"{name}: must be finite, got {value!r}")
    return out


def _bounded(
    value: float, name: str, lo: float, hi: float, unit: str, *, scale: float = 1.0
) -> float:
    """``value`` in ``[lo, hi]`` (``lo`` excluded when it is 0 and ``unit`` is a rate), else
    a ConfigError naming the key; ``scale`` converts to ``unit`` for the message."""
    if not lo <= value <= hi:
        raise ConfigError(
            f"{name} must be from {lo * scale:g} to {hi * scale:g} {unit}, "
            f"got {value * scale:g} {unit}"
        )
    return value


def _positive(value: float, name: str, hi: float, unit: str, *, scale: float = 1.0) -> float:
    if not 0 < value <= hi:
        raise ConfigError(
            f"{name} must be more than 0 and at most {hi * scale:g} {unit}, "
            f"got {value * scale:g} {unit}"
        )
    return value


def _integer(value: object, name: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | float) or value != int(value):
        raise ConfigError(f"{name}: expected a whole number from {lo} to {hi}, got {value!r}")
    if not lo <= value <= hi:
        raise ConfigError(f"{name} must be from {lo} to {hi}, got {value!r}")
    return int(value)


def _mm(value: object, name: str, lo: float, hi: float) -> float:
    """A length from ``lo`` to ``hi`` metres; the message says mm."""
    return _bounded(parse_length(value, name=name), name, lo, hi, "mm", scale=1000.0)


@dataclass(frozen=True)
class Sheet:
    """The paper: its lower-left corner, width direction and size, in the robot base frame."""

    origin: tuple[float, float, float]
    x_axis: tuple[float, float, float]
    width: float
    height: float

    @property
    def axes(self) -> np.ndarray:
        """Rows: the sheet's unit x axis, y axis and normal, in base coordinates."""
        import numpy as np

        x = np.array(self.x_axis, float)
        x = x - np.array([0.0, 0.0, 1.0]) * x[2]  # the sheet lies flat: its x axis is horizontal
        x /= np.linalg.norm(x)
        z = np.array([0.0, 0.0, 1.0])
        return np.array([x, np.cross(z, x), z])


@dataclass(frozen=True)
class Drawing:
    size: float  # the curve's frame, long side on paper (m)
    margin: float
    position: tuple[float, float] | None  # centre on the sheet (m); None = sheet centre
    min_step: float
    tolerance: float
    pen: float = 0.0005  # the pen's line width (m): a plotter SVG's stroke width
    fit: bool = False  # the line's bounding box as large as fits inside the margins, centred


@dataclass(frozen=True)
class Motion:
    speed: float
    acceleration: float
    cornering: float
    blend: float
    pen_up: float
    approach_speed: float
    travel_speed: float
    joint_speed: float


@dataclass(frozen=True)
class Tool:
    tcp: tuple[float, float, float, float, float, float]
    orientation: tuple[float, float, float]


@dataclass(frozen=True)
class Robot:
    model: str
    host: str
    port: int
    dashboard_port: int
    max_moves: int


@dataclass(frozen=True)
class PlotterPort:
    """The GRBL pen plotter the Studio draws on (``[plotter]``): its serial port (a device
    path or a pyserial URL such as ``socket://host:port``; ``""``: none), baud rate, the
    device preset it is (its G-code dialect and limits) and the seconds GRBL has to answer."""

    port: str = ""
    baud: int = 115_200
    device: str = "grbl-servo"
    timeout: float = 5.0

    @property
    def configured(self) -> bool:
        return bool(self.port)


#: Keys a ``[device]`` table may set (a preset's, and ``name``).
DEVICE_KEYS = frozenset(
    {
        "name", "kind", "label", "formats", "area", "rotate", "speed", "acceleration",
        "travel_speed", "cornering", "pen_down_s", "pen_up_s", "gcode_profile", "hpgl_device",
    }
)  # fmt: skip


@dataclass(frozen=True)
class Device:
    """The machine that draws: a preset of ``chitrakar/data/devices.toml`` and overrides.

    For ``kind == "robot"`` the limits are in :class:`Motion` and the paper is the sheet;
    the plotter fields below are unused (``area`` is the sheet's size).
    """

    name: str
    kind: str  # "robot" or "plotter"
    label: str
    formats: tuple[str, ...]  # the first is the default
    area: tuple[float, float]  # work area (m), x and y from the paper's lower-left corner
    rotate: bool  # its software turns a portrait page to plot it (AxiDraw)
    speed: float  # m/s pen down
    acceleration: float  # m/s^2
    travel_speed: float  # m/s pen up
    cornering: float  # junction deviation (m)
    pen_down_s: float
    pen_up_s: float
    gcode_profile: str
    hpgl_device: str

    @property
    def is_plotter(self) -> bool:
        return self.kind == "plotter"


@dataclass(frozen=True)
class Paper:
    """The page a plotter draws on (for the robot: the sheet), in metres, width across."""

    name: str  # "a4", "a3", "letter", ... or "WxH" as given
    width: float
    height: float
    orientation: str  # "portrait" or "landscape"

    @property
    def label(self) -> str:
        return f"{self.name} {self.orientation} ({self.width * 1000:g} x {self.height * 1000:g} mm)"


def device_presets() -> dict[str, dict[str, Any]]:
    """The packaged device presets (``chitrakar/data/devices.toml``), by name."""
    text = resources.files("chitrakar.data").joinpath("devices.toml").read_text()
    return tomllib.loads(text)


def parse_paper(size: str, orientation: str = "") -> Paper:
    """A page from a vpype page-size name (``a4``, ``a3``, ``letter``...) or ``"WxH"`` with
    a unit (``"300x200mm"``), turned to ``orientation``: ``""`` is portrait for a named size
    and as written for ``WxH``.

    Examples
    --------
    >>> parse_paper("a4", "landscape").width
    0.297
    """
    import vpype as vp

    if orientation not in ("", "portrait", "landscape"):
        raise ConfigError(f"paper.orientation: {orientation!r} is neither portrait nor landscape")
    text = str(size).strip().lower()
    if text not in vp.PAGE_SIZES or text == "tight":
        match = re.fullmatch(r"([0-9.eE+-]+)([a-z]*)x([0-9.eE+-]+)([a-z]*)", text)
        if not match:
            known = ", ".join(k for k in vp.PAGE_SIZES if k != "tight")
            raise ConfigError(
                f"paper: cannot read {size!r}; give one of {known} or WxH ('300x200mm')"
            )
        unit = match.group(4) or match.group(2)
        if not unit:
            raise ConfigError(f"paper: {size!r} has no unit; write one, e.g. '{text}mm'")
    try:
        w_px, h_px = vp.convert_page_size(text)
    except ValueError:
        raise ConfigError(f"paper: cannot read {size!r} (try 'a4' or '300x200mm')") from None
    w, h = round(w_px / METRE_PX, 9), round(h_px / METRE_PX, 9)
    if not (math.isfinite(w) and math.isfinite(h) and w > 0 and h > 0):
        raise ConfigError(f"paper: {size!r} must have a positive width and height")
    if not orientation:
        orientation = "landscape" if w > h and text not in vp.PAGE_SIZES else "portrait"
    if (orientation == "landscape") != (w > h) and w != h:
        w, h = h, w
    return Paper(text, w, h, orientation)


def _device(section: dict[str, Any], sheet: Sheet) -> Device:
    presets = device_presets()
    name = str(section.get("name", "ur5"))
    if name not in presets:
        raise ConfigError(f"device: unknown device {name!r}; known: {', '.join(presets)}")
    d = {**presets[name], **section}
    kind = str(d["kind"])
    if kind not in ("robot", "plotter"):
        raise ConfigError(f"device.kind must be 'robot' or 'plotter', got {kind!r}")
    formats = tuple(str(f) for f in d["formats"])
    unknown = set(formats) - {"urscript", "svg", "gcode", "hpgl"}
    if not formats or unknown:
        raise ConfigError(f"device.formats: unknown format(s) {sorted(unknown)}")
    if kind == "robot":
        area = (sheet.width, sheet.height)
        zero = dict.fromkeys(("speed", "acceleration", "travel_speed", "cornering"), 0.0)
        d = {"pen_down_s": 0.0, "pen_up_s": 0.0, "rotate": False, **zero, **d}
    else:
        if not isinstance(d.get("area"), list | tuple) or len(d["area"]) != 2:
            raise ConfigError(f"device.area: expected [x, y] with units, got {d.get('area')!r}")
        area = (
            _positive(parse_length(d["area"][0], name="device.area"), "device.area", 10.0, "m"),
            _positive(parse_length(d["area"][1], name="device.area"), "device.area", 10.0, "m"),
        )
    plotter = kind == "plotter"
    limits = {
        "speed": (MAX_PLOTTER_SPEED, "m/s"),
        "acceleration": (MAX_PLOTTER_ACCELERATION, "m/s^2"),
        "travel_speed": (MAX_PLOTTER_SPEED, "m/s"),
    }
    speeds = {
        k: _positive(_number(d[k], f"device.{k}", unit), f"device.{k}", hi, unit)
        if plotter
        else _number(d[k], f"device.{k}", unit)
        for k, (hi, unit) in limits.items()
    }
    if not isinstance(d["rotate"], bool):
        raise ConfigError(f"device.rotate: expected true or false, got {d['rotate']!r}")
    return Device(
        name=name,
        kind=kind,
        label=str(d.get("label", name)),
        formats=formats,
        area=area,
        rotate=d["rotate"],
        speed=speeds["speed"],
        acceleration=speeds["acceleration"],
        travel_speed=speeds["travel_speed"],
        cornering=_mm(d["cornering"], "device.cornering", 0.0, MAX_SMALL_LENGTH),
        pen_down_s=_bounded(
            _number(d["pen_down_s"], "device.pen_down_s"),
            "device.pen_down_s",
            0.0,
            MAX_PEN_TIME,
            "s",
        ),
        pen_up_s=_bounded(
            _number(d["pen_up_s"], "device.pen_up_s"), "device.pen_up_s", 0.0, MAX_PEN_TIME, "s"
        ),
        gcode_profile=str(d.get("gcode_profile", "grbl_servo")),
        hpgl_device=str(d.get("hpgl_device", "hp7475a")),
    )


@dataclass(frozen=True)
class DrawingConfig:
    """Everything the drawing stage needs; build it with :func:`load_config`.

    For a plotter ``sheet`` is the paper (origin 0, x along its width), so placing and
    planning work the same for every device.
    """

    sheet: Sheet
    drawing: Drawing
    motion: Motion
    tool: Tool
    robot: Robot
    device: Device
    paper: Paper
    plotter: PlotterPort = PlotterPort()

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, size_on_paper: bool = True) -> DrawingConfig:
        """Build and validate from a merged TOML document.

        Every key is checked (type, unit, range) and a bad one is named in the message, e.g.
        ``motion.speed must be more than 0 and at most 1 m/s, got 50 m/s``; with
        ``size_on_paper`` false, not whether ``drawing.size`` can fit the paper (a size that
        replaces it is checked where the curve is placed).
        """
        names = ("sheet", "drawing", "motion", "tool", "robot")
        for name in names:
            if not isinstance(data.get(name), dict):
                raise ConfigError(f"configuration is missing the table [{name}]")
        s, d, m, t, r = (data[name] for name in names)
        try:
            sheet, drawing, motion = _sheet(s), _drawing(d), _motion(m)
            tool = Tool(
                tcp=_numbers(t["tcp"], 6, "tool.tcp"),  # type: ignore[arg-type]
                orientation=_numbers(t["orientation"], 3, "tool.orientation"),  # type: ignore[arg-type]
            )
            robot = _robot(r)
            plotter_port = _plotter_port(data.get("plotter", {}))
            device = _device(data.get("device", {}), sheet)
            p = data.get("paper", {})
            size, orientation = str(p.get("size", "")), str(p.get("orientation", ""))
            if size:
                paper = parse_paper(size, orientation)
            elif device.is_plotter:
                paper = parse_paper("a4", orientation)
            else:
                paper = Paper(
                    "sheet",
                    sheet.width,
                    sheet.height,
                    "landscape" if sheet.width > sheet.height else "portrait",
                )
            if device.is_plotter:
                # the plotter's paper is its sheet: origin at its lower-left corner, x across
                sheet = Sheet((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), paper.width, paper.height)
            elif size:  # the robot's sheet, resized to the paper on it
                sheet = Sheet(sheet.origin, sheet.x_axis, paper.width, paper.height)
        except KeyError as exc:
            raise ConfigError(f"configuration is missing the key {exc}") from None
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"configuration value is malformed: {exc}") from None
        if drawing.position is not None:
            x, y = drawing.position
            lo = drawing.margin
            if not (lo <= x <= sheet.width - lo and lo <= y <= sheet.height - lo):
                where = "paper" if device.is_plotter or size else "sheet"
                raise ConfigError(
                    f"drawing.position ({x * 1000:g}, {y * 1000:g}) mm is not on the {where} "
                    f"inside its {lo * 1000:g} mm margin (drawing.margin)"
                )
        if min(sheet.width, sheet.height) <= 2 * drawing.margin:
            raise ConfigError(
                f"drawing.margin {drawing.margin * 1000:g} mm leaves nothing of the "
                f"{sheet.width * 1000:g} x {sheet.height * 1000:g} mm "
                f"{'paper' if device.is_plotter else 'sheet'} to draw on"
            )
        # the long side can fit at most along the sheet's long side; placing the drawing checks
        # its real width and height and says the largest size that fits (place.to_sheet)
        usable = max(sheet.width, sheet.height) - 2 * drawing.margin
        if size_on_paper and not drawing.fit and drawing.size > usable + 1e-12:
            raise ConfigError(
                f"drawing.size {drawing.size * 1000:.0f} mm does not fit the "
                f"{sheet.width * 1000:.0f} x {sheet.height * 1000:.0f} mm "
                f"{'paper' if device.is_plotter else 'sheet'} inside its "
                f"{drawing.margin * 1000:.0f} mm margins (its long side: {usable * 1000:.0f} mm)"
            )
        return cls(sheet, drawing, motion, tool, robot, device, paper, plotter_port)


def _sheet(s: dict[str, Any]) -> Sheet:
    x_axis = _numbers(s["x_axis"], 3, "sheet.x_axis")
    if math.hypot(x_axis[0], x_axis[1]) < 1e-9:
        raise ConfigError("sheet.x_axis must not be vertical (nor zero)")
    return Sheet(
        origin=_vector(s["origin"], 3, "sheet.origin"),  # type: ignore[arg-type]
        x_axis=x_axis,  # type: ignore[arg-type]
        width=_positive(parse_length(s["width"], name="sheet.width"), "sheet.width", 10.0, "m"),
        height=_positive(parse_length(s["height"], name="sheet.height"), "sheet.height", 10.0, "m"),
    )


def _drawing(d: dict[str, Any]) -> Drawing:
    position = d.get("position", "center")
    if isinstance(position, str) and position != "center":
        raise ConfigError(f'drawing.position: expected "center" or [x, y], got {position!r}')
    fit = d.get("fit", False)
    if not isinstance(fit, bool):
        raise ConfigError(f"drawing.fit: expected true or false, got {fit!r}")
    if fit and position != "center":
        raise ConfigError(
            'drawing.fit centres the drawing inside the margins; drawing.position must be "center"'
        )
    return Drawing(
        size=_mm(d["size"], "drawing.size", MIN_DRAWING_SIZE, 10.0),
        margin=_mm(d["margin"], "drawing.margin", 0.0, 10.0),
        position=None if position == "center" else _vector(position, 2, "drawing.position"),  # type: ignore[arg-type]
        min_step=_mm(d["min_step"], "drawing.min_step", 0.0, MAX_SMALL_LENGTH),
        tolerance=_mm(d["tolerance"], "drawing.tolerance", 0.0, MAX_SMALL_LENGTH),
        pen=_mm(d.get("pen", "0.5mm"), "drawing.pen", MIN_PEN, MAX_SMALL_LENGTH),
        fit=fit,
    )


def _motion(m: dict[str, Any]) -> Motion:
    def speed(key: str) -> float:
        name = f"motion.{key}"
        return _bounded(_number(m[key], name, "m/s"), name, MIN_TOOL_SPEED, MAX_TOOL_SPEED, "m/s")

    joint_speed_limit = round(UR5_JOINT_SPEED_LIMIT, 4)  # scripts write it with 4 decimals
    pen_up = parse_length(m["pen_up"], name="motion.pen_up")
    return Motion(
        speed=speed("speed"),
        acceleration=_positive(
            _number(m["acceleration"], "motion.acceleration", "m/s^2"),
            "motion.acceleration",
            MAX_TOOL_ACCELERATION,
            "m/s^2",
        ),
        cornering=_mm(m["cornering"], "motion.cornering", 0.0, MAX_SMALL_LENGTH),
        blend=_mm(m["blend"], "motion.blend", 0.0, MAX_SMALL_LENGTH),
        pen_up=_bounded(pen_up, "motion.pen_up", MIN_PEN_UP, MAX_PEN_UP, "mm", scale=1000.0),
        approach_speed=speed("approach_speed"),
        travel_speed=speed("travel_speed"),
        joint_speed=_positive(
            _number(m["joint_speed"], "motion.joint_speed"),
            "motion.joint_speed",
            joint_speed_limit,
            "rad/s (a UR5 joint's top speed)",
        ),
    )


def _robot(r: dict[str, Any]) -> Robot:
    model, host = r["model"], r.get("host", "")
    if model != "ur5":
        raise ConfigError(f"robot.model {model!r} is not supported (only 'ur5')")
    if not isinstance(host, str):
        raise ConfigError(f"robot.host: expected an address as a string, got {host!r}")
    return Robot(
        model=model,
        host=host.strip(),
        port=_integer(r["port"], "robot.port", 1, 65535),
        dashboard_port=_integer(r["dashboard_port"], "robot.dashboard_port", 1, 65535),
        max_moves=_integer(r["max_moves"], "robot.max_moves", 10, MAX_MOVES_LIMIT),
    )


def _plotter_port(p: Any) -> PlotterPort:
    """``[plotter]``: the serial port checked for what can be told before it is opened (a
    URL's scheme, a socket's host and port), the baud rate, the device (a G-code plotter)."""
    if not isinstance(p, dict):
        raise ConfigError("[plotter] must be a table")
    default = PlotterPort()
    port = p.get("port", default.port)
    if not isinstance(port, str):
        raise ConfigError(f"plotter.port: expected a serial port as a string, got {port!r}")
    port = port.strip()
    if not port.isprintable() or len(port) > 200:
        raise ConfigError(f"plotter.port: not a serial port name or URL: {port[:60]!r}")
    url = re.fullmatch(r"([A-Za-z][A-Za-z0-9+.-]*)://(.*)", port)
    if url:
        scheme, rest = url.group(1).lower(), url.group(2)
        if scheme not in SERIAL_URL_SCHEMES:
            raise ConfigError(
                f"plotter.port: pyserial opens no {scheme}:// URL; give a device "
                f"(/dev/ttyUSB0) or one of {', '.join(s + '://' for s in SERIAL_URL_SCHEMES)}"
            )
        if scheme in ("socket", "rfc2217"):
            address = re.fullmatch(r"([^:/?#]+|\[[0-9A-Fa-f:.]+\]):(\d+)(?:[/?].*)?", rest)
            if not address or not 1 <= int(address.group(2)) <= 65535:
                raise ConfigError(
                    f"plotter.port: {port!r} is not {scheme}://HOST:PORT (a port 1..65535)"
                )
    device = p.get("device", default.device)
    presets = device_presets()
    gcode_plotters = [
        name
        for name, preset in presets.items()
        if preset.get("kind") == "plotter" and "gcode" in preset.get("formats", ())
    ]
    if device not in gcode_plotters:
        raise ConfigError(
            f"plotter.device: {device!r} is not a G-code plotter; "
            f"one of {', '.join(gcode_plotters)}"
        )
    return PlotterPort(
        port=port,
        baud=_integer(p.get("baud", default.baud), "plotter.baud", *BAUD_RANGE),
        device=device,
        timeout=_bounded(
            _number(p.get("timeout", default.timeout), "plotter.timeout", "s"),
            "plotter.timeout",
            *PLOTTER_TIMEOUT_RANGE,
            "s",
        ),
    )


def _merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def default_document() -> dict[str, Any]:
    """The packaged defaults as a TOML document."""
    text = resources.files("chitrakar.data").joinpath("robot.toml").read_text()
    return tomllib.loads(text)


def read_toml(path: Path, label: str, *, missing: str = "no such file") -> dict[str, Any]:
    """The TOML document in ``path``; a :class:`ConfigError` starting with ``label`` if it is
    missing, not a regular file, larger than ``READ_LIMITS["config"]`` (1 MB), unreadable, not
    UTF-8 or not TOML (:func:`chitrakar._fileio.read_input` reads it)."""
    from .._fileio import read_input

    data = read_input(Path(path), "config", error=ConfigError, label=label, missing=missing)
    try:
        return tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError:
        raise ConfigError(f"{label}: not valid TOML (not UTF-8 text)") from None
    except RecursionError:
        raise ConfigError(f"{label}: not valid TOML (nested too deeply)") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{label}: not valid TOML ({exc})") from None


def load_config(
    path: str | Path | None = None, *, size_on_paper: bool = True, **overrides: Any
) -> DrawingConfig:
    """Packaged defaults, then ``path`` (TOML), then ``overrides`` (``section={key: value}``);
    ``size_on_paper`` as :meth:`DrawingConfig.from_dict`.

    Raises
    ------
    ConfigError
        For a missing or malformed file, unknown sections, or impossible values.
    """
    data = default_document()
    if path is not None:
        path = Path(path)
        user = read_toml(path, str(path), missing="no such configuration file")
        unknown = set(user) - set(data)
        if unknown:
            raise ConfigError(f"{path}: unknown section(s) {sorted(unknown)}")
        for section, values in user.items():
            if not isinstance(values, dict):
                raise ConfigError(f"{path}: [{section}] must be a table")
            allowed = DEVICE_KEYS if section == "device" else set(data[section])
            extra = set(values) - allowed
            if extra:
                raise ConfigError(f"{path}: unknown key(s) in [{section}]: {sorted(extra)}")
        data = _merge(data, user)
    for section, values in overrides.items():
        if section not in data or not isinstance(values, dict):
            raise ConfigError(f"unknown configuration section {section!r} (or not a table)")
        extra = set(values) - (DEVICE_KEYS if section == "device" else set(data[section]))
        if extra:
            raise ConfigError(f"unknown key(s) in [{section}]: {sorted(extra)}")
    data = _merge(data, {k: v for k, v in overrides.items() if v})
    return DrawingConfig.from_dict(data, size_on_paper=size_on_paper)
