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

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import ChitrakarError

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


def request_config(request: DrawingRequest, config_path: Path | None = None) -> DrawingConfig:
    """The configuration ``request`` asks for: the packaged one, the file ``config_path``, then
    the request's choices. A plotter format asked for without a device, where the configured
    device is the packaged UR5, is drawn on the device of :data:`FORMAT_DEVICES`.

    Raises
    ------
    ConfigError
        The file, the device or a choice (paper, size, margin) is wrong.
    """
    from .config import load_config

    overrides: dict[str, dict[str, str]] = {
        "drawing": {k: v for k, v in (("size", request.size), ("margin", request.margin)) if v},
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
    return load_config(config_path, device={"name": device or configured}, **overrides)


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


def plan_file(
    vertices: np.ndarray,
    width: int,
    height: int,
    request: DrawingRequest,
    config_path: Path | None = None,
    *,
    before_work: Callable[[str], None] | None = None,
) -> PlannedFile:
    """Check ``request`` and plan the curve (as :func:`plan_for`) with it: the configuration,
    the format, the G-code choices, the plan and the file. ``before_work(fmt)`` is called once
    the format is known and before anything else is read or planned (the command line checks its
    output file there).

    Raises
    ------
    ChitrakarError
        A choice the device does not take, a wrong configuration or G-code profile, a curve
        that is not a simple ring, a drawing that does not fit or that the arm cannot reach.
    """
    from .plotter import drawing_file

    config = request_config(request, config_path)
    fmt = file_format(request, config)
    if before_work is not None:
        before_work(fmt)
    check_gcode_choices(request, config, fmt)
    job = plan_for(vertices, width, height, config, fmt, dry_run=request.dry_run)
    text = drawing_file(
        job, config, fmt, gcode_profile=request.gcode_profile, gcode_config=request.gcode_config
    )
    return PlannedFile(config, fmt, job, text)
