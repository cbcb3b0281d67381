"""``chitrakar plan``, ``check`` and ``timing-study``: a curve planned for a device, a planned
URScript checked, the drawing time studied.

``plan`` asks :func:`chitrakar.machine.request.plan_file` for the drawing (the Studio plans with
the same checks) and writes it.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import click

from ..errors import ChitrakarError
from ..machine.config import device_presets
from ._common import (
    _check_writable,
    _config_option,
    _device_default,
    _device_option,
    _folder_curve,
    _gcode_options,
    _load_curve,
    _minutes,
    _out_option,
    _Path,
    _read_script,
    _refuse_other_files,
    _say,
    _verbosity,
    _write_stdout,
    _write_text,
)

if TYPE_CHECKING:
    from ..machine.request import DrawingRequest, PlannedFile

#: The file ``plan`` writes without --out: draw.script, draw.svg, ...
SUFFIXES = {"urscript": ".script", "svg": ".svg", "gcode": ".gcode", "hpgl": ".hpgl"}


@click.command()
@click.argument("curve", type=_Path(allow_dash=True, path_type=Path))
@_config_option("TOML file overriding the packaged device / paper / sheet / motion defaults.")
@_out_option(
    "Output file, '-' for standard output [default: draw.script, draw.svg, ...].",
    allow_dash=True,
)
@click.option(
    "-f",
    "--format",
    "fmt",
    type=click.Choice(list(SUFFIXES)),
    default=None,
    help="Robot program or plotter format [default: the device's first].",
)
@_device_option(
    f"The machine that draws: {', '.join(device_presets())} "
    + _device_default("; for svg / gcode / hpgl: axidraw-v3 / grbl-servo / hp7475a instead of ur5")
    + "."
)
@click.option(
    "-p",
    "--paper",
    default=None,
    help="Paper: a4, a3, letter, ... or WxH with a unit (300x200mm) [default: A4 for a "
    "plotter, the robot's sheet].",
)
@click.option(
    "--orientation",
    type=click.Choice(["portrait", "landscape"]),
    default=None,
    help="Paper orientation [default: portrait; WxH as written].",
)
@click.option("-m", "--margin", default=None, help="Margin inside the paper, e.g. 20mm.")
@_gcode_options(
    "G-code dialect (grbl_servo, grbl_z, or one from --gcode-config) [default: the device's].",
    "G-code profile file with more dialects (vpype-gcode's format).",
)
@click.option(
    "-s",
    "--size",
    default=None,
    help="Long side of the drawing, with a unit: 150mm [default: the size the curve was made "
    "for, its portrait --size].",
)
@click.option(
    "--fit",
    is_flag=True,
    help="Scale the line to the largest that fits the paper inside the margin, centred "
    "(instead of --size).",
)
@click.option(
    "--pen",
    default=None,
    help="The pen's line width, with a unit: 0.3mm (the SVG's stroke width) [default: the pen "
    "the curve was made for, its portrait --pen].",
)
@click.option(
    "--speed-down",
    default=None,
    help="Pen-down (drawing) speed, with a unit: 50mm/s, 3000mm/min [default: the device's].",
)
@click.option(
    "--speed-up",
    default=None,
    help="Pen-up (travel) speed, with a unit: 100mm/s [default: the device's].",
)
@click.option(
    "--accel",
    default=None,
    help="Acceleration, with a unit: 500mm/s^2 [default: the device's].",
)
@click.option("--dry-run", is_flag=True, help="URScript that draws with the pen lifted by pen_up.")
@_verbosity
def plan(
    curve: Path,
    config_path: Path | None,
    out_path: Path | None,
    fmt: str | None,
    device: str | None,
    paper: str | None,
    orientation: str | None,
    margin: str | None,
    gcode_profile: str | None,
    gcode_config: Path | None,
    size: str | None,
    fit: bool,
    pen: str | None,
    speed_down: str | None,
    speed_up: str | None,
    accel: str | None,
    dry_run: bool,
) -> None:
    """Plan CURVE for a device: a robot program or plotter file.

    CURVE is a curve.json, '-' for standard input, or a portrait's folder (its
    chosen/curve.json or curve.json); the time the device takes is said too.

    Places the curve on the sheet or paper at the size and pen it was made for (or --size /
    --fit, --pen; never cropping: a drawing that does not fit is an error that gives the
    largest size that does), simplifies it without creating a crossing, plans trapezoidal
    motion with look-ahead at the device's own limits (or --speed-down, --speed-up, --accel),
    and writes URScript for the UR5 (every pose checked reachable, split into programs the
    controller accepts) or an SVG (mm, stroked at the pen's width) / G-code (each segment's
    feed from the plan) / HPGL file.
    """

    from ..machine.request import CurveDrawing, DrawingRequest, plan_file

    curve = curve_in(curve)
    read = _load_curve(curve)
    request = DrawingRequest(
        device=device,
        paper=paper,
        orientation=orientation,
        size=size,
        margin=margin,
        fmt=fmt,
        gcode_profile=gcode_profile,
        gcode_config=gcode_config,
        dry_run=dry_run,
        pen=pen,
        fit=fit,
        speed_down=speed_down,
        speed_up=speed_up,
        accel=accel,
    )
    to_stdout = str(out_path) == "-"

    def target(fmt: str) -> Path:
        return out_path or Path(f"draw{SUFFIXES[fmt]}")

    def check_output(fmt: str) -> None:  # before the work ('-': standard output)
        if not to_stdout:
            _check_writable(target(fmt))

    drawn = plan_file(
        read.vertices,
        read.width,
        read.height,
        request,
        config_path,
        before_work=check_output,
        curve=CurveDrawing(*read.drawing_mm),
    )
    job, config, fmt, text = drawn.job, drawn.config, drawn.fmt, drawn.text
    if to_stdout:
        _write_stdout(text)
        where = "standard output"
    else:
        _write_text(target(fmt), text)
        where = str(target(fmt))
    _say(f"{read.label}: {drawing_choices(drawn, request)}", err=True)
    info = job.summary()
    if config.device.is_plotter:
        d = config.device
        _say(
            f"{d.label}, {config.paper.label}: path {info['path_length_m']:.2f} m, "
            f"{info['moves']:,} moves, planned {_minutes(info['planned_s'])} "
            f"(look-ahead at {d.speed * 1000:g} mm/s, {d.acceleration * 1000:g} mm/s^2, "
            f"junction deviation {d.cornering * 1000:g} mm, with pen lifts and travel"
            f"{'; G-code feed per segment from this plan' if fmt == 'gcode' else ''}; "
            f"stop-and-go would take {_minutes(info['stop_and_go_s'])}) -> {where}",
            err=to_stdout,
        )
    else:
        _say(
            f"path {info['path_length_m']:.2f} m, {info['moves']:,} moves"
            f"{f' in {len(job.programs)} programs' if fmt == 'urscript' else ''}, "
            f"planned {_minutes(info['planned_s'])} (stop-and-go would take "
            f"{_minutes(info['stop_and_go_s'])}, {info['planned_s'] / info['stop_and_go_s']:.0%}; "
            f"no motion that follows the line, with the same pen lifts, is faster than "
            f"{_minutes(info['line_bound_s'])}); "
            f"IK: {info['ik_branch']} -> {where}",
            err=to_stdout,
        )
    _say(
        f"drawing {job.placement.scale * 1000:.4f} mm per px, centred at "
        f"({job.placement.centre[0] * 1000:.1f}, {job.placement.centre[1] * 1000:.1f}) mm; "
        f"{info['merged_vertices']} vertices merged, {info['simplified_vertices']} simplified",
        err=True,
        level=2,
    )


def curve_in(path: Path) -> Path:
    """The curve.json ``plan`` reads for ``path``: a portrait's folder holds it as
    ``chosen/curve.json`` (the variant ``pick`` chose) or ``curve.json``; any other path is
    the file itself."""
    from ..errors import InputImageError

    if str(path) == "-" or not path.is_dir():
        return path
    found = _folder_curve(path)
    if found is not None:
        return found
    raise InputImageError(
        f"{path} is a folder without a curve: neither {path / 'chosen' / 'curve.json'} nor "
        f"{path / 'curve.json'} is there (pick a variant, or give the curve.json)"
    )


def drawing_choices(drawn: PlannedFile, request: DrawingRequest) -> str:
    """The size, pen (and speeds, when the request sets any) a drawing was planned with and
    where each came from, in words: ``size 150 mm (the curve's own), pen 0.5 mm (the curve's
    own)``."""
    placement, config, chosen = drawn.job.placement, drawn.config, drawn.chosen

    def source(where: str) -> str:
        return {
            "the curve": "the curve's own",
            "the default": "the default: the curve records none",
        }.get(where, where if where.startswith("--") else f"from {where}")

    if placement.fitted:
        width, height = (v * 1000 for v in placement.line_size)
        size = (
            f"fitted inside the {config.drawing.margin * 1000:g} mm margin"
            f" ({source(chosen.size_from)}): the line {width:.1f} x {height:.1f} mm, "
            f"as --size {placement.size * 1000:.1f}mm"
        )
    else:
        size = f"size {placement.size * 1000:g} mm ({source(chosen.size_from)})"
    words = f"{size}, pen {config.drawing.pen * 1000:g} mm ({source(chosen.pen_from)})"
    if request.speed_down or request.speed_up or request.accel:
        d, m = config.device, config.motion
        down, up, acc = (
            (d.speed, d.travel_speed, d.acceleration)
            if d.is_plotter
            else (m.speed, m.travel_speed, m.acceleration)
        )
        words += (
            f"; pen down {down * 1000:g} mm/s, pen up {up * 1000:g} mm/s, {acc * 1000:g} mm/s^2"
        )
    return words


@click.command()
@click.argument("script", type=_Path(dir_okay=False, path_type=Path))
@_config_option("The configuration the script was planned with.")
@_verbosity
def check(script: Path, config_path: Path | None) -> None:
    """Check a URScript file before it is sent to the robot.

    It is checked statically (no robot needed) against the configuration it will be sent
    with (--config).

    \b
    The checks `send` also applies before anything moves:
    - structure: def ... end programs of only the statements we emit, ASCII, finite numbers;
    - set_tcp equal to [tool] tcp, every pose with the configured orientation;
    - the first program starts with movej, at most motion.joint_speed (a UR5 joint's
      180 deg/s at most) and 1.4 rad/s^2, to the joints that put the pen tip on the
      approach pose (forward kinematics);
    - every program starts pen_up above the paper, touches down straight, draws on the
      paper (or all pen_up above it: a dry run) and ends by lifting the pen straight up;
      a session's resume program may first lift the pen by pen_up where the arm stands
      (no movej), and its lift-only program is accepted only on its own;
    - tool speeds and accelerations within motion.speed / travel_speed / approach_speed /
      acceleration (+0.1 %), blends within motion.blend and 0.49 x the shorter segment,
      never overlapping; every pose inside the sheet box; at most robot.max_moves moves;
    - every pose reachable by the UR5 on the movej's IK branch, away from singularities,
      joints below 180 deg/s at the commanded speeds.
    """
    from ..machine.config import load_config
    from ..machine.urscript_check import inspect_script

    text = _read_script(script)
    _refuse_other_files(script, text)
    report = inspect_script(text, load_config(config_path))
    problems = report.problems
    if problems:
        for problem in problems[:20]:
            click.echo(f"{script}: {problem}", err=True)
        more = " (first 20 shown)" if len(problems) > 20 else ""
        raise ChitrakarError(f"{script}: {len(problems)} problem(s){more}")
    _say(f"{script}: ok ({report.programs} programs)")


@click.command("timing-study")
@_out_option(
    "Output directory.",
    dest="outdir",
    folder=True,
    default=Path("out/timing-study"),
    show_default=True,
)
@_config_option("Motion limits to study [default: the packaged ones].")
@_device_option(
    "Study this device's limits (ur5, axidraw-v3, grbl-servo, hp7475a, ...) "
    + _device_default()
    + "."
)
@_verbosity
def timing_study(outdir: Path, config_path: Path | None, device: str | None) -> None:
    """Reproduce the paper's drawing-time analysis (plot + JSON).

    With our planner, for the UR5 or a plotter's own limits.
    """
    import json

    from .._fileio import atomic_write
    from ..machine.config import load_config
    from ..study import run_study, study_figure

    config = load_config(config_path, device={"name": device} if device else {})
    for name in ("timing-study.png", "timing-study.json"):
        _check_writable(outdir / name)  # before the study, which takes a while
    result = run_study(
        config, on_step=lambda n: _say(f"portrait with {n:,} points", err=True, level=2)
    )
    png = study_figure(result)
    atomic_write(outdir / "timing-study.png", lambda f: f.write(png))
    doc = json.dumps(result.to_json(), indent=1)
    atomic_write(outdir / "timing-study.json", lambda f: f.write(doc.encode()))
    m, c = result.point_fits["planned"]
    ms, cs = result.point_fits["stop_and_go"]
    _say(
        f"{result.device}: 10,000 points at <= 10 mm strokes: planned {m * 10000 + c:.1f} min, "
        "stop-and-go "
        f"{ms * 10000 + cs:.1f} min (paper: 27 min, UR5) -> {outdir}/timing-study.png, "
        "timing-study.json"
    )
