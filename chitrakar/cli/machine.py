"""``chitrakar plan``, ``check``, ``send``, ``plot`` and ``timing-study``: curve to paper."""

from __future__ import annotations

import shlex
import sys
import threading
from pathlib import Path
from typing import Any

import click

from ..errors import ChitrakarError, ParameterError
from ..machine.config import device_presets
from ._common import (
    _VERBOSITY,
    SECONDS,
    _check_writable,
    _load_curve,
    _minutes,
    _Path,
    _regular_file,
    _say,
    _verbosity,
    _write_text,
)

#: The device a plotter format is drawn with when no --device is given (the packaged UR5
#: draws URScript): A4 portrait on the machine people use that format with.
FORMAT_DEVICES = {"urscript": "ur5", "svg": "axidraw-v3", "gcode": "grbl-servo", "hpgl": "hp7475a"}


SUFFIXES = {"urscript": ".script", "svg": ".svg", "gcode": ".gcode", "hpgl": ".hpgl"}


@click.command()
@click.argument("curve", type=_Path(dir_okay=False, allow_dash=True, path_type=Path))
@click.option(
    "-c",
    "--config",
    "config_path",
    type=_Path(dir_okay=False, path_type=Path),
    help="TOML file overriding the packaged device / paper / sheet / motion defaults.",
)
@click.option(
    "-o",
    "--out",
    "out_path",
    type=_Path(dir_okay=False, allow_dash=True, path_type=Path),
    help="Output file, '-' for standard output [default: draw.script, draw.svg, ...].",
)
@click.option(
    "-f",
    "--format",
    "fmt",
    type=click.Choice(list(SUFFIXES)),
    default=None,
    help="Robot program or plotter format [default: the device's first].",
)
@click.option(
    "-d",
    "--device",
    default=None,
    metavar="NAME",
    help=f"The machine that draws: {', '.join(device_presets())} [default: [device] name; "
    "for svg / gcode / hpgl: axidraw-v3 / grbl-servo / hp7475a].",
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
@click.option(
    "--gcode-profile",
    default=None,
    help="G-code dialect (grbl_servo, grbl_z, or one from --gcode-config) [default: the device's].",
)
@click.option(
    "--gcode-config",
    type=_Path(dir_okay=False, path_type=Path),
    help="G-code profile file with more dialects (vpype-gcode's format).",
)
@click.option("-s", "--size", default=None, help="Long side of the drawing, with a unit: 150mm.")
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
    dry_run: bool,
) -> None:
    """Plan how to draw CURVE (a curve.json, '-' for standard input): robot program or plotter
    file, and the time the device takes.

    Places the curve on the sheet or paper (never cropping: a drawing that does not fit is
    an error), simplifies it without creating a crossing, plans trapezoidal motion with
    look-ahead at the device's own limits, and writes URScript for the UR5 (every pose
    checked reachable, split into programs the controller accepts) or an SVG (mm) / G-code
    (each segment's feed from the plan) / HPGL file.
    """

    from ..machine.config import load_config
    from ..machine.job import plan_drawing

    read = _load_curve(curve)
    vertices, width, height = read.vertices, read.width, read.height
    overrides: dict[str, dict[str, str]] = {
        "drawing": {k: v for k, v in (("size", size), ("margin", margin)) if v},
        "paper": {k: v for k, v in (("size", paper), ("orientation", orientation)) if v},
    }
    configured = load_config(config_path).device.name
    if device is None and configured == "ur5" and fmt not in (None, "urscript"):
        device = FORMAT_DEVICES[fmt]  # the packaged robot does not draw a plotter file
    config = load_config(config_path, device={"name": device or configured}, **overrides)
    fmt = fmt or config.device.formats[0]
    if fmt not in config.device.formats:
        raise ChitrakarError(
            f"the {config.device.label} takes {', '.join(config.device.formats)}, not {fmt}"
        )
    if dry_run and fmt != "urscript":
        raise ChitrakarError("--dry-run plans a URScript with the pen lifted; it is for the robot")
    # before the work: the output file ('-': standard output) and the G-code profile
    target = out_path or Path(f"draw{SUFFIXES[fmt]}")
    to_stdout = str(target) == "-"
    if not to_stdout:
        _check_writable(target)
    if gcode_config is not None:
        _check_gcode_config(gcode_config)
    if fmt == "gcode":
        from ..machine.plotter import gcode_profile_table

        gcode_profile_table(gcode_profile or config.device.gcode_profile, gcode_config)
    job = plan_drawing(
        vertices,
        width,
        height,
        config,
        dry_run=dry_run,
        check_reach=fmt == "urscript",
    )
    from ..machine.plotter import drawing_file

    text = drawing_file(job, config, fmt, gcode_profile=gcode_profile, gcode_config=gcode_config)
    if fmt == "gcode":
        from ..devices.grbl import gcode_lines

        try:  # a file `plot` would refuse is not written (a profile's $H, a typo)
            gcode_lines(text)
        except ChitrakarError as exc:
            profile = gcode_profile or config.device.gcode_profile
            raise ChitrakarError(
                f"G-code profile {profile!r} writes what `chitrakar plot` refuses: {exc}"
            ) from None
    if to_stdout:
        sys.stdout.write(text)
        sys.stdout.flush()
        where = "standard output"
    else:
        _write_text(target, text)
        where = str(target)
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
            f"no motion that follows the line is faster than {_minutes(info['line_bound_s'])}); "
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


@click.command()
@click.argument("script", type=_Path(dir_okay=False, path_type=Path))
@click.option(
    "-c",
    "--config",
    "config_path",
    type=_Path(dir_okay=False, path_type=Path),
    help="The configuration the script was planned with.",
)
@_verbosity
def check(script: Path, config_path: Path | None) -> None:
    """Statically check a URScript file against the configuration it will be sent with.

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
      acceleration (+0.1 %), blends within motion.blend and 0.45 x the shorter segment,
      never overlapping; every pose inside the sheet box; at most robot.max_moves moves;
    - every pose reachable by the UR5 on the movej's IK branch, away from singularities,
      joints below 180 deg/s at the commanded speeds.
    """
    from ..machine.config import load_config
    from ..machine.urscript_check import inspect_script

    text = _read_script(script)
    report = inspect_script(text, load_config(config_path))
    problems = report.problems
    if problems:
        for problem in problems[:20]:
            click.echo(f"{script}: {problem}", err=True)
        more = " (first 20 shown)" if len(problems) > 20 else ""
        raise ChitrakarError(f"{script}: {len(problems)} problem(s){more}")
    _say(f"{script}: ok ({report.programs} programs)")


def _read_script(path: Path) -> str:
    """A URScript file's text (non-ASCII bytes as U+FFFD, for the check to report), refusing
    what is not a regular file (reading a FIFO would wait for a writer)."""
    from ..errors import InputImageError

    _regular_file(path)
    try:
        return path.read_bytes().decode("ascii", errors="replace")
    except OSError as exc:
        raise InputImageError(f"{path}: cannot read ({exc.strerror or exc})") from None


#: The keys of a ``[gwrite.NAME]`` G-code profile that must be text.
_GCODE_TEXT_KEYS = frozenset(
    ("document_start", "segment_first", "segment", "line_end", "document_end", "unit", "info")
)


def _check_gcode_config(path: Path) -> None:
    """Before the work: ``--gcode-config`` is a readable TOML file of ``[gwrite.NAME]`` tables."""
    from ..errors import ConfigError
    from ..machine.config import read_toml

    data = read_toml(path, f"--gcode-config {path}")
    profiles = data.get("gwrite")
    if not isinstance(profiles, dict) or not profiles:
        raise ConfigError(f"--gcode-config {path}: holds no [gwrite.NAME] profile")
    for name, profile in profiles.items():
        # the templates (and unit, info) are text; vpype-gcode's other settings, such as the
        # packaged profiles' vertical_flip, may be true/false or numbers
        if not isinstance(profile, dict) or not all(
            isinstance(v, str) if k in _GCODE_TEXT_KEYS else isinstance(v, (str, bool, int, float))
            for k, v in profile.items()
        ):
            raise ConfigError(
                f"--gcode-config {path}: [gwrite.{name}] must be a table of text templates"
            )


@click.command()
@click.argument("script", type=_Path(dir_okay=False, path_type=Path))
@click.option("--host", default=None, help="Robot controller address [default: robot.host].")
@click.option(
    "--port",
    type=click.IntRange(1, 65535),
    default=None,
    help="Secondary interface port [default: robot.port, 30002].",
)
@click.option(
    "--dashboard-port",
    type=click.IntRange(1, 65535),
    default=None,
    help="Dashboard server port [default: robot.dashboard_port, 29999].",
)
@click.option(
    "-c",
    "--config",
    "config_path",
    type=_Path(dir_okay=False, path_type=Path),
    help="The configuration the script was planned with.",
)
@click.option(
    "--dry-run",
    is_flag=True,
    help="Refuse unless every pose of the script is at least pen_up above the paper.",
)
@click.option(
    "--poll-interval",
    type=SECONDS,
    default=0.2,
    show_default=True,
    help="Seconds between dashboard status polls.",
)
@click.option(
    "--resume",
    is_flag=True,
    help="Continue the drawing from its last acknowledged vertex (see --state): the pen is "
    "lifted, moved above that vertex and lowered there.",
)
@click.option(
    "--state",
    "state_file",
    type=_Path(dir_okay=False, path_type=Path),
    default=None,
    help="The session's state file [default: SCRIPT.session.json beside the script].",
)
@_verbosity
def send(
    script: Path,
    host: str | None,
    port: int | None,
    dashboard_port: int | None,
    config_path: Path | None,
    dry_run: bool,
    poll_interval: float,
    resume: bool,
    state_file: Path | None,
) -> None:
    """Send a planned URScript file to the robot and wait until it has drawn it.

    Before anything moves, the script must pass every check of `chitrakar check` against
    the configuration given (the one it was planned with), and the robot must be in a
    normal safety state with no program running; --dry-run also requires every pose to be
    at least pen_up above the paper (decided from the poses, not from comments). Each
    program is sent over the secondary interface (port 30002) and watched on the dashboard
    server (port 29999). The drawing is a session: after every program (and as the arm is
    seen to reach them) its last acknowledged vertex is recorded in the state file. Ctrl-Z
    pauses the program (dashboard pause) and plays it again; Ctrl-C, SIGTERM and SIGHUP stop
    the robot and lift the pen where it stands (exit status 4); then `send --resume`
    continues from the last acknowledged vertex (its programs checked as well). A lost
    connection reconnects to stop it, and says so if that failed. After a protective stop
    nothing is resumed automatically.
    """
    from ..machine.config import load_config
    from ..machine.urscript_check import inspect_script

    config = load_config(config_path)
    text = _read_script(script)
    checked = inspect_script(text, config)
    if checked.problems:
        raise ChitrakarError(
            f"{script}: fails its check ({checked.problems[0]}); run chitrakar check"
        )
    if dry_run and not checked.pen_up_only(config):
        raise ChitrakarError(
            f"{script}: not a dry run: line {checked.lowest_line} puts the pen "
            f"{checked.lowest * 1000:.1f} mm above the paper (a dry run stays "
            f"{config.motion.pen_up * 1000:g} mm above it); plan it with --dry-run"
        )
    from ..machine.urscript_reader import read_programs

    programs = read_programs(text)
    host = host or config.robot.host
    if not host:
        raise ChitrakarError("no robot host: give --host or set [robot] host in the config")
    if resume and checked.pen_up_only(config):
        raise ChitrakarError("a dry run is not resumed: send it again from the start")
    expected = [p.seconds for p in programs]
    resumed: Any = False
    if resume:
        from ..devices import session

        # what is left, not the whole drawing: the session sends exactly this
        left = resumed = session.plan_resume(
            programs, text, config, state_file or session.state_path(script)
        )
        _say(
            f"resuming at vertex {left.vertex:,}: {len(left.programs)} of {len(programs)} "
            f"programs to {host} (planned {_minutes(sum(left.seconds or [0.0]))} left)"
        )
    else:
        _say(f"sending {len(programs)} programs to {host} (planned {_minutes(sum(expected))})")
    # the command that continues this drawing: the options given here, so that it reaches
    # the same robot (a host given on the command line is not in any file)
    given = {
        "--host": None if host == config.robot.host else host,
        "--port": port,
        "--dashboard-port": dashboard_port,
        "-c": config_path,
        "--state": state_file,
    }
    again = ["chitrakar", "send", str(script), "--resume"]
    again += [str(a) for k, v in given.items() if v is not None for a in (k, v)]
    from ..devices.send import SendOptions

    options = SendOptions(
        port=config.robot.port if port is None else port,
        dashboard_port=config.robot.dashboard_port if dashboard_port is None else dashboard_port,
        poll_interval=poll_interval,
    )
    report, state = _send_session(
        script, text, programs, host, config, options, resumed, state_file, shlex.join(again)
    )
    where = f"vertex {state.acknowledged:,} of {state.vertices:,}"
    try:
        _say(
            f"done: {report.completed}/{report.programs} programs in "
            f"{_minutes(report.seconds)} ({where})"
        )
    except OSError:
        pass  # the terminal has gone; the drawing is done


#: Signals that stop a drawing: Ctrl-C, ``kill``, and a closed terminal or SSH session.
STOP_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")


def _catch_ctrl_z(callback: Any) -> Any:
    """Make Ctrl-Z (SIGTSTP) call ``callback()`` instead of suspending the process; returns
    what :func:`_restore_ctrl_z` needs (nothing to do where there is no SIGTSTP: Windows)."""
    import signal

    if not hasattr(signal, "SIGTSTP"):
        return None
    return signal.signal(signal.SIGTSTP, lambda signum, frame: callback())


def _restore_ctrl_z(previous: Any) -> None:
    import signal

    if hasattr(signal, "SIGTSTP"):
        signal.signal(signal.SIGTSTP, signal.SIG_DFL if previous is None else previous)


def _send_session(
    script: Path,
    text: str,
    programs: list[Any],
    host: str,
    config: Any,
    options: Any,
    resume: Any,
    state_file: Path | None,
    resume_command: str,
) -> Any:
    """Run :func:`chitrakar.session.draw_session` with a progress bar over the moves,
    Ctrl-Z as pause / play, and any of STOP_SIGNALS as stop (the robot first, then the pen
    lifted where it stands). ``resume`` is False, or the :class:`session.Resumption` to send.

    Raises
    ------
    DrawingInterrupted
        After a signal, once the robot was stopped (exit status 4).
    """
    import signal

    from ..devices import session
    from ..errors import DrawingInterrupted

    control = session.SessionControl()
    caught: list[str] = []

    def on_signal(signum: int, frame: object) -> None:
        caught.append(signal.Signals(signum).name)
        control.stop()  # send_programs notices within 50 ms and sends stop

    bar = None
    if _VERBOSITY["level"] > 0:
        from tqdm import tqdm

        bar = tqdm(unit="move", file=sys.stderr, disable=None, leave=False)

    def progress(p: Any) -> None:
        if bar is None:
            return
        try:
            bar.total, bar.n = p.moves, p.move
            paused = " (paused: Ctrl-Z plays)" if control.paused else ""
            bar.set_description(
                f"program {p.program + 1}/{p.programs}, ~{_minutes(p.left)} left{paused}"
            )
            bar.refresh()
        except OSError:
            pass  # no terminal any more (SIGHUP): keep drawing until the signal stops it

    previous: dict[int, Any] = {}
    ctrl_z = None
    if threading.current_thread() is threading.main_thread():
        for name in STOP_SIGNALS:
            number = getattr(signal, name, None)
            if number is not None:
                previous[number] = signal.signal(number, on_signal)
        ctrl_z = _catch_ctrl_z(control.toggle)
    try:
        report, state = session.draw_session(
            programs,
            text,
            host,
            config,
            state_file=state_file or session.state_path(script),
            options=options,
            resume=resume,
            control=control,
            on_progress=progress,
        )
    finally:
        if threading.current_thread() is threading.main_thread():
            _restore_ctrl_z(ctrl_z)
        for number, handler in previous.items():
            signal.signal(number, handler)
        if bar is not None:
            try:
                bar.close()
            except OSError:
                pass
    if report.stopped:
        what = caught[0] if caught else "a stop request"
        if report.programs:
            sent = (
                f"at program {report.programs}/{len(programs)}, {report.completed} completed; "
                f"the robot was stopped and the pen lifted at vertex {state.acknowledged:,} of "
                f"{state.vertices:,}; continue with: {resume_command}"
            )
        else:
            sent = "before any program was sent"
        raise DrawingInterrupted(f"drawing interrupted by {what} {sent}")
    return report, state


@click.command()
@click.argument("gcode", type=_Path(dir_okay=False, allow_dash=True, path_type=Path))
@click.option(
    "--port",
    "serial_port",
    required=True,
    help="The plotter's serial port: /dev/ttyUSB0, /dev/ttyACM0, COM3...",
)
@click.option(
    "--baud", type=click.IntRange(min=1), default=115_200, show_default=True, help="Baud rate."
)
@click.option(
    "--gcode-profile",
    default=None,
    help="The dialect the file was written in: its pen-up command is sent after a stop "
    "[default: the one a file from `plan` names, else grbl_servo].",
)
@click.option(
    "--gcode-config",
    type=_Path(dir_okay=False, path_type=Path),
    help="G-code profile file with more dialects.",
)
@click.option(
    "--timeout", type=SECONDS, default=5.0, show_default=True, help="Seconds to wait for answers."
)
@_verbosity
def plot(
    gcode: Path,
    serial_port: str,
    baud: int,
    gcode_profile: str | None,
    gcode_config: Path | None,
    timeout: float,
) -> None:
    """Draw a G-code file (from `plan -f gcode`; '-' for standard input) on a GRBL plotter.

    Streams it over the serial port with GRBL's character-counting protocol and shows the
    progress. Ctrl-Z holds the feed (and resumes it); Ctrl-C, SIGTERM and SIGHUP (exit
    status 4), or an error answer or alarm from GRBL (exit status 3), stop: feed hold, soft
    reset once the machine is at rest, and the pen lifted.
    """

    from ..devices.grbl import GrblPort, PlotControl, gcode_lines, stream_gcode
    from ..machine import plotter

    from_stdin = str(gcode) == "-"
    if not from_stdin:
        _regular_file(gcode)
    try:
        text = sys.stdin.read() if from_stdin else gcode.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ChitrakarError(f"{gcode}: cannot read ({exc})") from None
    try:
        lines = gcode_lines(text)
    except ChitrakarError as exc:
        raise ChitrakarError(f"{gcode}: {exc}") from None
    if not lines:
        raise ChitrakarError(f"{gcode}: no G-code in it")
    if gcode_config is not None:
        _check_gcode_config(gcode_config)
    written = plotter.gcode_file_profile(text)
    if gcode_profile is not None and written is not None and gcode_profile != written:
        # the pen-up after a stop must be the file's: a servo's M3 S0 leaves a Z pen down
        raise ParameterError(
            f"{gcode} was written for the G-code profile {written!r}, not {gcode_profile!r}",
            param="gcode_profile",
            advice="leave out --gcode-profile, or plan the file again with the profile",
        )
    try:
        pen_up = plotter.pen_up_lines(gcode_profile or written or "grbl_servo", gcode_config)
    except ChitrakarError:
        if gcode_profile is not None or written is None:
            raise
        raise ChitrakarError(
            f"{gcode} names the G-code profile {written!r} (its header); give the file that "
            "defines it with --gcode-config"
        ) from None
    control = PlotControl()
    port = GrblPort(serial_port, baudrate=baud, timeout=timeout)
    bar = None
    if _VERBOSITY["level"] > 0:
        from tqdm import tqdm

        bar = tqdm(total=len(lines), unit="line", file=sys.stderr, disable=None, leave=False)

    def progress(done: int, total: int, status: Any) -> None:
        if bar is not None:
            try:
                bar.n = done
                bar.set_description("held (Ctrl-Z resumes)" if control.paused else "drawing")
                bar.refresh()
            except OSError:
                pass  # no terminal any more (SIGHUP): the signal stops the drawing

    import signal

    from ..errors import DrawingInterrupted

    caught: list[str] = []

    def on_signal(signum: int, frame: object) -> None:
        caught.append(signal.Signals(signum).name)
        control.stop()  # feed hold, reset at rest, pen up: then stream_gcode returns

    previous: dict[int, Any] = {}
    ctrl_z = None
    if threading.current_thread() is threading.main_thread():
        for name in STOP_SIGNALS:
            number = getattr(signal, name, None)
            if number is not None:
                previous[number] = signal.signal(number, on_signal)
        ctrl_z = _catch_ctrl_z(control.toggle)
    try:
        report = stream_gcode(port, lines, pen_up=pen_up, control=control, on_progress=progress)
    finally:
        if threading.current_thread() is threading.main_thread():
            _restore_ctrl_z(ctrl_z)
        for number, handler in previous.items():
            signal.signal(number, handler)
        port.close()
        if bar is not None:
            try:
                bar.close()
            except OSError:
                pass
    if report.stopped:
        raise DrawingInterrupted(
            f"drawing interrupted by {caught[0] if caught else 'a stop request'} after "
            f"{report.acknowledged:,} of {report.lines:,} lines; the plotter was stopped and "
            "the pen lifted"
        )
    try:
        _say(f"done: {report.acknowledged:,} lines in {_minutes(report.seconds)} on {serial_port}")
    except OSError:
        pass  # the terminal has gone; the drawing is done


@click.command("timing-study")
@click.option(
    "-o",
    "--out",
    "outdir",
    type=_Path(file_okay=False, path_type=Path),
    default=Path("out/timing-study"),
    show_default=True,
    help="Output directory.",
)
@click.option(
    "-c",
    "--config",
    "config_path",
    type=_Path(dir_okay=False, path_type=Path),
    help="Motion limits to study [default: the packaged ones].",
)
@click.option(
    "-d",
    "--device",
    default=None,
    metavar="NAME",
    help="Study this device's limits (ur5, axidraw-v3, grbl-servo, hp7475a, ...) "
    "[default: [device] name].",
)
@_verbosity
def timing_study(outdir: Path, config_path: Path | None, device: str | None) -> None:
    """Reproduce the paper's drawing-time analysis with our planner (plot + JSON), for the
    UR5 or a plotter's own limits."""
    import json

    from .._fileio import atomic_write
    from ..machine.config import load_config
    from ..study import run_study, study_figure

    config = load_config(config_path, device={"name": device} if device else {})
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
