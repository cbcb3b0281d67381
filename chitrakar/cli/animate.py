"""``chitrakar animate``: a time-lapse (GIF or MP4) of the line drawn as the machine draws it.

The curve is planned for the device as ``plan`` plans it (the motion alone:
``plan_drawing(motion_only=True)``), and :func:`chitrakar.output.animate.write_animation`
draws and encodes the frames.
"""

from __future__ import annotations

from pathlib import Path

import click

from ..errors import InputImageError
from ..machine.config import device_presets
from ._common import (
    _VERBOSITY,
    SECONDS,
    _check_writable,
    _config_option,
    _curve_label,
    _device_default,
    _device_option,
    _file_size,
    _folder_curve,
    _interrupt_on_termination,
    _load_curve,
    _minutes,
    _out_option,
    _Path,
    _say,
    _verbosity,
)


@click.command()
@click.argument("curve", type=_Path(allow_dash=True, path_type=Path))
@_out_option(
    "The time-lapse: a .gif (needs nothing more) or an .mp4 (the video extra).",
    default=Path("timelapse.gif"),
    show_default=True,
)
@click.option(
    "--duration",
    type=SECONDS,
    default=20.0,
    show_default=True,
    help="Seconds of video, the finished drawing's hold at the end included.",
)
@click.option(
    "--fps", type=SECONDS, default=30.0, show_default=True, help="Frames per second (at most 50)."
)
@click.option(
    "--resolution",
    type=int,
    default=1080,
    show_default=True,
    metavar="PX",
    help="The drawing's long side in the video, pixels (a strip for the clock is added).",
)
@_device_option(
    f"The machine whose pace is shown: {', '.join(device_presets())} {_device_default()}."
)
@_config_option("TOML file overriding the packaged device / paper / sheet / motion defaults.")
@click.option(
    "-p", "--paper", default=None, help="Paper for a plotter: a4, a3, ... or WxH with a unit."
)
@click.option(
    "-s",
    "--size",
    default=None,
    help="Long side of the drawing, with a unit [default: the size the curve was made for].",
)
@_verbosity
def animate(
    curve: Path,
    out_path: Path,
    duration: float,
    fps: float,
    resolution: int,
    device: str | None,
    config_path: Path | None,
    paper: str | None,
    size: str | None,
) -> None:
    """Make a time-lapse (GIF or MP4) of CURVE being drawn.

    CURVE is a curve.json, a portrait folder or '-' for standard input. The video shows the line
    at the pen's width, in the order and at the relative pace the device draws it (its motion
    plan, as `plan` makes it), compressed into --duration, with the planned time in a corner and
    the finished drawing held at the end.

    A portrait folder stands for its chosen variant (FOLDER/chosen/curve.json), else its own
    FOLDER/curve.json. The pen and size are the curve's own (curve.json's drawing record).
    """
    from ..machine.job import plan_drawing
    from ..machine.request import DrawingRequest, request_config
    from ..output.animate import (
        AnimationSettings,
        animation_format,
        check_encoder,
        drawn_with,
        timeline_from_plan,
        write_animation,
    )

    check_encoder(animation_format(out_path))  # before any work: the suffix and the encoder
    _check_writable(out_path)
    read = _load_curve(_curve_file(curve))
    size_mm, pen_mm = drawn_with(read.doc)
    request = DrawingRequest(device=device, paper=paper, size=size or f"{size_mm:g}mm")
    config = request_config(request, config_path)
    drawn_mm = config.drawing.size * 1000
    settings = AnimationSettings(
        duration_s=duration,
        fps=fps,
        long_side_px=resolution,
        caption=f"{config.device.label}, {drawn_mm:g} mm, {pen_mm:g} mm pen",
    )
    job = plan_drawing(
        read.vertices, read.width, read.height, config, check_reach=False, motion_only=True
    )
    timeline = timeline_from_plan(
        job.plan, job.placement, read.width, read.height, pen_mm=pen_mm, pauses=job.pauses
    )
    bar = _frames_bar(settings.frames)
    try:
        with _interrupt_on_termination():
            report = write_animation(
                out_path, timeline, settings, on_frame=None if bar is None else bar.update_to
            )
    finally:
        if bar is not None:
            bar.close()
    w, h = report.size
    _say(
        f"time-lapse of the {config.device.label}'s {_minutes(report.planned_s)} of drawing "
        f"({len(job.plan.path) - 1:,} moves, {drawn_mm:g} mm, {pen_mm:g} mm pen): "
        f"{report.frames} frames, {report.duration_s:g} s at {fps:g} fps, {w} x {h} px -> "
        f"{out_path} ({_file_size(report.bytes)})"
    )


def _curve_file(given: Path) -> Path:
    """The curve.json ``given`` names: itself, or a portrait folder's
    (:data:`chitrakar.cli._common.FOLDER_CURVES`)."""
    if str(given) == "-" or not given.is_dir():
        return given
    found = _folder_curve(given)
    if found is not None:
        return found
    raise InputImageError(
        f"{_curve_label(given)}: a folder without a curve.json or chosen/curve.json; give a "
        "curve.json, or choose a variant first (chitrakar pick FOLDER N)"
    )


class _FramesBar:
    """A tqdm bar of the frames encoded (on a terminal only)."""

    def __init__(self, total: int) -> None:
        import sys

        from tqdm import tqdm

        self._bar = tqdm(
            total=total, unit="frame", desc="time-lapse", leave=False, file=sys.stderr, disable=None
        )

    def update_to(self, k: int) -> None:
        self._bar.update(k + 1 - self._bar.n)

    def close(self) -> None:
        self._bar.close()


def _frames_bar(total: int) -> _FramesBar | None:
    return None if _VERBOSITY["level"] <= 0 else _FramesBar(total)
