"""A drawing request: a curve and the choices it is drawn with, checked and planned in one place.

``chitrakar plan`` and the Studio ask for a drawing with the same choices (device, paper and its
orientation, size, margin, file format, G-code profile, dry run): :func:`request_config` makes
the configuration they ask for, :func:`file_format` checks the format against the device,
:func:`plan_for` plans the curve for that format (:func:`chitrakar.machine.job.plan_drawing`) and
:func:`chitrakar.machine.plotter.drawing_file` writes the planned drawing's file (refusing a G-code
file that ``chitrakar plot`` would refuse). :func:`plan_file` does all of it for one curve, in
that order.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import ChitrakarError, ConfigError, ReachabilityError, param_word

if TYPE_CHECKING:
    import numpy as np

    from .config import DrawingConfig
    from .job import DrawingJob

#: The device a plotter format is drawn with when no device is given (the packaged UR5
#: draws URScript): A4 portrait on the machine people use that format with.
FORMAT_DEVICES = {"urscript": "ur5", "svg": "axidraw-v3", "gcode": "grbl-servo", "hpgl": "hp7475a"}


@dataclass(frozen=True)
class DrawingRequest:
    """The choices a drawing is asked for with; None (or false) leaves the configuration's.

    ``paper`` is a page name (``a4``) or ``WxH`` with a unit, ``size`` and ``margin`` are lengths
    with a unit (``150mm``), ``fmt`` one of ``urscript``, ``svg``, ``gcode``, ``hpgl``;
    ``gcode_config`` a file of more G-code profiles (vpype-gcode's format). With
    ``device_paper`` the page is the device's own unless ``paper`` / ``orientation`` name another
    (the Studio's device choice); without it a configuration file's ``[paper]`` is kept (``plan``).
    """

    device: str | None = None
    paper: str | None = None
    orientation: str | None = None
    size: str | None = None
    margin: str | None = None
    fmt: str | None = None
    gcode_profile: str | None = None
    gcode_config: Path | None = None
    dry_run: bool = False
    device_paper: bool = False
    # the pen, the fit and the machine's speeds (lengths and rates with units: "0.3mm",
    # "50mm/s", "500mm/s^2"); see :func:`request_config`
    pen: str | None = None
    fit: bool = False
    speed_down: str | None = None
    speed_up: str | None = None
    accel: str | None = None


@dataclass(frozen=True)
class CurveDrawing:
    """The size and pen a curve was made for (``curve.json``'s ``drawing``: ``portrait --size``
    and ``--pen``), mm; None where it records none."""

    size_mm: float | None = None
    pen_mm: float | None = None


def request_config(
    request: DrawingRequest,
    config_path: Path | None = None,
    curve: CurveDrawing | None = None,
) -> DrawingConfig:
    """The configuration ``request`` asks for: the packaged one, the file ``config_path``, then
    the request's choices. A plotter format asked for without a device, where the configured
    device is the packaged UR5, is drawn on the device of :data:`FORMAT_DEVICES`.

    The size and the pen are the request's if it gives them, else a configuration file's if it
    sets them, else the ``curve``'s own (the size and pen it was made for), else the packaged
    defaults (:func:`chosen` says which); ``fit`` fills the paper inside the margin instead of
    any size. The speeds (``speed_down``, ``speed_up``, ``accel``) are the device's (a plotter)
    or ``[motion]``'s (the robot), held to the configuration's limits.

    Raises
    ------
    ConfigError
        The file, the device or a choice (paper, size, margin, pen, speed) is wrong.
    """
    from .config import MIN_DRAWING_SIZE, load_config
    from .units import parse_length

    choice = chosen(request, config_path, curve)
    drawing = {k: v for k, v in (("margin", request.margin), ("pen", choice.pen)) if v is not None}
    overrides: dict[str, dict[str, object]] = {
        "drawing": {**drawing, **({"fit": True} if request.fit else {})},
        "paper": {
            k: v for k, v in (("size", request.paper), ("orientation", request.orientation)) if v
        },
    }
    if request.device_paper:  # "" is the device's own page
        overrides["paper"] = {"size": request.paper or "", "orientation": request.orientation or ""}
    device = request.device
    configured = load_config(config_path).device.name
    if device is None and configured == "ur5" and request.fmt not in (None, "urscript"):
        device = FORMAT_DEVICES[request.fmt]  # the packaged robot does not draw a plotter file
    overrides["device"] = {"name": device or configured}
    # a size of the request's or the curve's replaces the configuration's: not checked there
    own_size = choice.size is not None
    config = load_config(config_path, size_on_paper=not own_size, **overrides)
    if choice.size is not None:
        # set after the configuration's own check, which knows no curve: placing it says
        # whether this size fits, and the largest that does (place.to_sheet)
        size = parse_length(choice.size, name="drawing.size")
        if not MIN_DRAWING_SIZE <= size <= 10.0:
            raise ConfigError(
                f"drawing.size must be from {MIN_DRAWING_SIZE * 1000:g} to 10000 mm, "
                f"got {size * 1000:g} mm"
            )
        config = dataclasses.replace(config, drawing=dataclasses.replace(config.drawing, size=size))
    speeds = _speeds(request)
    if not speeds:
        return config
    # a plotter's limits are its [device] keys, the robot's [motion]'s: both checked there
    section = "device" if config.device.is_plotter else "motion"
    limits = {**overrides.get(section, {}), **{key: v for key, (v, _) in speeds.items()}}
    try:
        faster = load_config(
            config_path, size_on_paper=not own_size, **{**overrides, section: limits}
        )
        return dataclasses.replace(faster, drawing=config.drawing)
    except ConfigError as exc:
        param = next((p for key, (_, p) in speeds.items() if f"{section}.{key} " in str(exc)), None)
        if param is None:
            raise
        raise ConfigError(f"{param_word(param)}: {exc}", param=param) from None


@dataclass(frozen=True)
class Chosen:
    """Where the size and the pen of a drawing come from (:func:`request_config`): ``"--size"``
    / ``"--pen"`` / ``"--fit"`` (the request), ``"the curve"`` (:class:`CurveDrawing`), the
    configuration file that sets it, or ``"the default"`` (the packaged configuration); and the
    override each makes (a length with its unit; None: the configuration's)."""

    size_from: str
    pen_from: str
    size: str | None = None
    pen: str | None = None


def chosen(
    request: DrawingRequest, config_path: Path | None = None, curve: CurveDrawing | None = None
) -> Chosen:
    """Where the size and the pen :func:`request_config` plans with come from.

    Raises
    ------
    ConfigError
        Both a size and fit asked for, or the configuration file is unreadable.
    """
    from .config import read_toml

    if request.fit and request.size:
        raise ConfigError("fit chooses the size: give a size or fit, not both", param="fit")
    sets: dict[str, object] = {}
    if config_path is not None:
        table = read_toml(Path(config_path), str(config_path)).get("drawing")
        sets = table if isinstance(table, dict) else {}
    curve = curve or CurveDrawing()

    def source(flag: str, asked: str | None, key: str, mm: float | None) -> tuple[str, str | None]:
        if asked:
            return flag, asked
        if key in sets:
            return str(config_path), None
        if mm is not None:
            return "the curve", f"{mm:.12g}mm"
        return "the default", None

    size_from, size = source("--size", request.size, "size", curve.size_mm)
    pen_from, pen = source("--pen", request.pen, "pen", curve.pen_mm)
    if request.fit:
        size_from, size = "--fit", None
    elif sets.get("fit") is True:
        size_from, size = str(config_path), None
    return Chosen(size_from, pen_from, size, pen)


def _speeds(request: DrawingRequest) -> dict[str, tuple[float, str]]:
    """The request's speeds as configuration keys: ``{key: (value in SI units, parameter)}``."""
    from .units import parse_rate

    out: dict[str, tuple[float, str]] = {}
    for key, param, value, squared in (
        ("speed", "speed_down", request.speed_down, False),
        ("travel_speed", "speed_up", request.speed_up, False),
        ("acceleration", "accel", request.accel, True),
    ):
        if value:
            try:
                out[key] = (parse_rate(value, name=param_word(param), squared=squared), param)
            except ConfigError as exc:
                raise ConfigError(str(exc), param=param) from None
    return out


def file_format(request: DrawingRequest, config: DrawingConfig) -> str:
    """The format ``request`` asks for (the device's first if none), checked against the
    device and the dry run."""
    fmt = request.fmt or config.device.formats[0]
    check_format(fmt, config)
    if request.dry_run and fmt != "urscript":
        raise ChitrakarError(
            "dry run plans a URScript with the pen lifted; it is for the robot", param="dry_run"
        )
    return fmt


def check_format(fmt: str, config: DrawingConfig) -> None:
    """Refuse a file format the configured device does not take."""
    if fmt not in config.device.formats:
        raise ChitrakarError(
            f"the {config.device.label} takes {', '.join(config.device.formats)}, not {fmt}"
        )


def check_gcode_choices(request: DrawingRequest, config: DrawingConfig, fmt: str) -> None:
    """Before the work: the request's G-code profile file is one, and a G-code file's profile
    is known."""
    from .plotter import check_gcode_config, gcode_profile_table

    if request.gcode_config is not None:
        check_gcode_config(request.gcode_config)
    if fmt == "gcode":
        gcode_profile_table(
            request.gcode_profile or config.device.gcode_profile, request.gcode_config
        )


def plan_for(
    vertices: np.ndarray,
    width: int,
    height: int,
    config: DrawingConfig,
    fmt: str,
    *,
    dry_run: bool = False,
) -> DrawingJob:
    """The plan of a curve (``vertices`` in a ``width`` x ``height`` px image) for a file of
    ``fmt``: the arm's reach is checked for URScript (a plotter file of the robot's sheet needs
    no arm).

    Raises
    ------
    GeometryError, ReachabilityError
        As :func:`chitrakar.machine.job.plan_drawing`.
    """
    from .job import plan_drawing

    return plan_drawing(
        vertices,
        width,
        height,
        config,
        dry_run=dry_run,
        check_reach=fmt == "urscript",
    )


@dataclass(frozen=True)
class PlannedFile:
    """A planned drawing and its file, as a request asked for them."""

    config: DrawingConfig
    fmt: str
    job: DrawingJob
    text: str
    chosen: Chosen = Chosen("the default", "the default")


def plan_file(
    vertices: np.ndarray,
    width: int,
    height: int,
    request: DrawingRequest,
    config_path: Path | None = None,
    *,
    before_work: Callable[[str], None] | None = None,
    curve: CurveDrawing | None = None,
) -> PlannedFile:
    """Check ``request`` and plan the curve (as :func:`plan_for`) with it: the configuration,
    the format, the G-code choices, the plan and the file. ``before_work(fmt)`` is called once
    the format is known and before anything else is read or planned (the command line checks its
    output file there). ``curve`` is the size and pen the curve was made for
    (:func:`request_config`).

    Raises
    ------
    ChitrakarError
        A choice the device does not take, a wrong configuration or G-code profile, a curve
        that is not a simple ring, a drawing that does not fit or that the arm cannot reach.
    """
    from .plotter import drawing_file

    choice = chosen(request, config_path, curve)
    config = request_config(request, config_path, curve)
    fmt = file_format(request, config)
    if before_work is not None:
        before_work(fmt)
    check_gcode_choices(request, config, fmt)
    try:
        job = plan_for(vertices, width, height, config, fmt, dry_run=request.dry_run)
    except ReachabilityError as exc:
        about_size = any(w in str(exc.args[0]) for w in ("does not fit", "work area"))
        if choice.size_from != "the curve" or not about_size:
            raise
        # the size nobody asked for here: say where it came from
        raise ReachabilityError(
            f"{exc.args[0]}; {config.drawing.size * 1000:g} mm is the size the curve was made for",
            param=exc.param,
            advice=exc.advice,
        ) from None
    text = drawing_file(
        job, config, fmt, gcode_profile=request.gcode_profile, gcode_config=request.gcode_config
    )
    return PlannedFile(config, fmt, job, text, choice)
