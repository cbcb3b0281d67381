"""``chitrakar send`` and ``plot``: a planned file drawn by a live UR5 or a GRBL plotter."""

from __future__ import annotations

import shlex
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from ..errors import ChitrakarError, ParameterError
from ._common import (
    _VERBOSITY,
    SECONDS,
    _config_option,
    _gcode_options,
    _minutes,
    _OutputPath,
    _Path,
    _read_script,
    _refuse_other_files,
    _say,
    _timeout_option,
    _verbosity,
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
@_config_option("The configuration the script was planned with.")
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
    help="Continue the drawing where the arm stands on its line (read once no program "
    "runs), else from its last acknowledged vertex (see --state): the pen is lifted, moved "
    "above that point and lowered there.",
)
@click.option(
    "--new-sheet",
    is_flag=True,
    help="Draw from the first vertex although the state file records an unfinished drawing "
    "(stopped, interrupted or failed): on a fresh sheet.",
)
@click.option(
    "--state",
    "state_file",
    type=_OutputPath(dir_okay=False, path_type=Path),  # read to resume, and written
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
    new_sheet: bool,
    state_file: Path | None,
) -> None:
    """Send a planned URScript file to the robot to draw.

    It waits until the robot has drawn it.

    Before anything moves, the script must pass every check of `chitrakar check` against
    the configuration given (the one it was planned with), and the robot must be in a
    normal safety state with no program running; --dry-run also requires every pose to be
    at least pen_up above the paper (decided from the poses, not from comments). Each
    program is sent over the secondary interface (port 30002) and watched on the dashboard
    server (port 29999). The drawing is a session: its state file is first written before
    the first program goes (a send killed before the robot reports on it leaves a drawing
    that did not finish), then after every program (and as the arm is seen to reach them)
    its last acknowledged vertex is recorded. Ctrl-Z
    pauses the program (dashboard pause) and plays it again; Ctrl-C, SIGTERM and SIGHUP stop
    the robot and lift the pen where it stands (exit status 4), and so does a state file
    that cannot be written (a full disk); then `send --resume` continues from the last
    acknowledged vertex (its programs checked as well), or, once no program runs, from
    where the arm stands on the line (the controller runs on after a send killed or cut
    off: to the program's end, or to a stop on the pendant); it says which, and why. A
    drawing that did not finish is not sent again from its start without --new-sheet. A
    lost connection reconnects to stop it, and says so if that failed. After a protective
    stop nothing is resumed automatically.
    """
    from ..machine.config import load_config
    from ..machine.urscript_check import inspect_script

    config = load_config(config_path)
    text = _read_script(script)
    _refuse_other_files(script, text)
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
    if resume and new_sheet:
        raise ParameterError("--resume and --new-sheet exclude each other: choose one")
    expected = [p.seconds for p in programs]
    resumed: Any = False
    if resume:
        from ..devices import session_state
        from ..devices.resume import plan_resume

        # checked now; the session looks for the arm on the line before it sends (once the
        # controller runs nothing) and says where it goes on from (resuming, below)
        resumed = plan_resume(
            programs, text, config, state_file or session_state.state_path(script)
        )
    else:
        if not new_sheet:
            from ..devices import session_state

            session_state.check_new_drawing(state_file or session_state.state_path(script), text)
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

    def resuming(left: Any) -> None:
        # what is sent (what is left, not the whole drawing), then what the arm's position
        # said: where it was found, or why the last vertex acknowledged is kept
        if left.programs:
            part = f" + {left.fraction:.3f}" if left.fraction else ""
            _say(
                f"resuming at vertex {left.vertex:,}{part}: {len(left.programs)} of "
                f"{len(programs)} programs to {host} (planned {_minutes(sum(left.seconds))} "
                "left)"
            )
        if left.note:
            _say(left.note)

    report, state = _send_session(
        script,
        text,
        programs,
        host,
        config,
        options,
        resumed,
        state_file,
        shlex.join(again),
        new_sheet=new_sheet,
        on_resume=resuming,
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


def _catch_stop_signals(
    on_signal: Callable[[int, object], None], on_ctrl_z: Callable[[], None]
) -> Callable[[], None]:
    """Make STOP_SIGNALS call ``on_signal(signum, frame)`` and Ctrl-Z (SIGTSTP, where there is
    one: not Windows) call ``on_ctrl_z()`` instead of suspending the process, in the main thread
    (signals reach only that one); returns what puts the previous handlers back."""
    import signal

    previous: dict[int, Any] = {}
    main = threading.current_thread() is threading.main_thread()
    if main:
        for name in STOP_SIGNALS:
            number = getattr(signal, name, None)
            if number is not None:
                previous[number] = signal.signal(number, on_signal)
    ctrl_z = getattr(signal, "SIGTSTP", None) if main else None
    before_ctrl_z = None
    if ctrl_z is not None:
        before_ctrl_z = signal.signal(ctrl_z, lambda signum, frame: on_ctrl_z())

    def restore() -> None:
        if ctrl_z is not None:
            signal.signal(ctrl_z, signal.SIG_DFL if before_ctrl_z is None else before_ctrl_z)
        for number, handler in previous.items():
            signal.signal(number, handler)

    return restore


#: The bars' layout: no rate and no tqdm estimate of the time left. The description says the
#: planned time left, which holds still while paused; a second estimate from the rate so far
#: would disagree with it (and run on while paused).
_BAR_FORMAT = "{desc}{percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} {unit}s [{elapsed}]"


def _progress_bar(unit: str, total: int | None = None) -> Any:
    """A tqdm bar on standard error (shown on a terminal only), or None with --quiet."""
    if _VERBOSITY["level"] <= 0:
        return None
    from tqdm import tqdm

    return tqdm(
        total=total,
        unit=unit,
        file=sys.stderr,
        disable=None,
        leave=False,
        bar_format=_BAR_FORMAT,
    )


def _close_bar(bar: Any) -> None:
    if bar is not None:
        try:
            bar.close()
        except OSError:
            pass  # the terminal has gone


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
    *,
    new_sheet: bool = False,
    on_resume: Callable[[Any], None] | None = None,
) -> Any:
    """Run :func:`chitrakar.devices.session.draw_session` with a progress bar over the moves,
    Ctrl-Z as pause / play, and any of STOP_SIGNALS as stop (the robot first, then the pen
    lifted where it stands). ``resume`` is False, or the
    :class:`~chitrakar.devices.resume.Resumption` to send.

    Raises
    ------
    DrawingInterrupted
        After a signal, or a state file that could not be written, once the robot was
        stopped (exit status 4).
    """
    import signal

    from ..devices import session, session_state
    from ..errors import DrawingInterrupted

    control = session.SessionControl()
    caught: list[str] = []

    def on_signal(signum: int, frame: object) -> None:
        caught.append(signal.Signals(signum).name)
        control.stop()  # send_programs notices within 50 ms and sends stop

    bar = _progress_bar("move")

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

    restore_signals = _catch_stop_signals(on_signal, control.toggle)
    try:
        report, state = session.draw_session(
            programs,
            text,
            host,
            config,
            state_file=state_file or session_state.state_path(script),
            options=options,
            resume=resume,
            new_sheet=new_sheet,
            control=control,
            on_progress=progress,
            on_resume=on_resume,
        )
    except session_state.StateNotSaved as exc:
        then = f"continue with: {resume_command}" if exc.resumable else "send it again"
        raise DrawingInterrupted(f"{exc}; once there is room, {then}") from None
    finally:
        restore_signals()
        _close_bar(bar)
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


def _resumable(state_file: Path | None, text: str) -> bool:
    """``state_file`` keeps an unfinished plot of ``text``: ``plot --resume`` goes on from it."""
    from ..devices import session_state

    if state_file is None:
        return False
    try:
        state = session_state.load_state(state_file, text, format=session_state.PLOT_FORMAT)
    except ChitrakarError:
        return False
    return state.status != "done" and state.acknowledged < state.vertices


def _read_gcode(gcode: Path) -> str:
    """The text of the G-code file ``gcode`` ('-': standard input), read only from a regular
    file and only up to :data:`~chitrakar.devices.grbl.MAX_GCODE_BYTES`, binary refused
    (:func:`~chitrakar.devices.grbl.gcode_text`)."""
    import os

    from .._fileio import open_input
    from ..devices.grbl import MAX_GCODE_BYTES, check_gcode_size, gcode_text

    name = str(gcode)
    try:
        if name == "-":
            stdin = getattr(sys.stdin, "buffer", None)
            if stdin is None:  # a text stream without its bytes
                data = sys.stdin.read(MAX_GCODE_BYTES + 1).encode("utf-8", "surrogateescape")
            else:
                data = stdin.read(MAX_GCODE_BYTES + 1)
        else:
            # the one reader's checks: a regular file (never a pipe or a device), not blocking
            with open_input(gcode, "script") as file:
                check_gcode_size(os.fstat(file.fileno()).st_size, name)
                data = file.read(MAX_GCODE_BYTES + 1)
    except OSError as exc:
        raise ChitrakarError(f"{gcode}: cannot read ({exc.strerror or exc})") from None
    return gcode_text(data, name)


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
@_gcode_options(
    "The dialect the file was written in: its pen-up command is sent after a stop "
    "[default: the one a file from `plan` names, else grbl_servo].",
    "G-code profile file with more dialects.",
)
@_timeout_option("Seconds to wait for an answer, or for progress while lines are unanswered.")
@click.option(
    "--resume",
    is_flag=True,
    help="Continue the plot where it stopped (see --state): the pen is lifted, moved above "
    "that point and lowered there.",
)
@click.option(
    "--new-sheet",
    is_flag=True,
    help="Plot from the first line although the state file records an unfinished plot "
    "(stopped, interrupted or failed): on a fresh sheet.",
)
@click.option(
    "--state",
    "state_file",
    type=_OutputPath(dir_okay=False, path_type=Path),  # read to resume, and written
    default=None,
    help="The session's state file [default: GCODE.session.json beside the file; none for "
    "standard input].",
)
@_verbosity
def plot(
    gcode: Path,
    serial_port: str,
    baud: int,
    gcode_profile: str | None,
    gcode_config: Path | None,
    timeout: float,
    resume: bool,
    new_sheet: bool,
    state_file: Path | None,
) -> None:
    """Draw a G-code file on a GRBL plotter.

    GCODE is a file from `plan -f gcode` ('-' for standard input).

    Before the port is opened the whole file is checked: at most 32 MiB of text, every line
    one GRBL 1.1 takes as it is (no $ command, M0 or M1 pause, real-time byte, line over 79
    characters or number over 8 digits; M2/M30 only last). A file that ends with the pen
    down is lifted at the end, and plot says so. GRBL must be idle after its reset: an alarm
    is named and never unlocked. Streams with GRBL's character-counting protocol and shows
    the progress. Ctrl-Z holds the feed (and resumes it); Ctrl-C, SIGTERM and SIGHUP (exit
    status 4), or an error answer, an alarm, or GRBL making no progress for --timeout
    seconds (its state named: a safety door, a hold...; exit status 3), stop: feed hold,
    soft reset once the machine is at rest, and the pen lifted, or the message says why not.

    The plot is a session: the lines run to their end (read from the positions GRBL reports,
    not from its `ok`, which only says a line was parsed) and, after a stop, the point where
    the pen came to rest are kept in the state file. `plot --resume` then lifts the pen,
    moves above that point, lowers the pen and goes on. A plot that did not finish is not
    plotted again from its start without --new-sheet.
    """

    from ..devices import grbl, plot_session, session_state
    from ..devices.grbl import GrblPort, PlotControl, gcode_lines
    from ..machine import plotter

    if resume and new_sheet:
        raise ParameterError("--resume and --new-sheet exclude each other: choose one")
    if state_file is None and str(gcode) != "-":
        state_file = session_state.state_path(gcode)
    if resume and state_file is None:
        raise ParameterError("--resume of standard input needs the --state file of its plot")

    # the whole file is checked before the port is opened: its size, its text, every line
    text = _read_gcode(gcode)
    try:
        lines = gcode_lines(text)
    except ChitrakarError as exc:
        raise ChitrakarError(f"{gcode}: {exc}") from None
    if not lines:
        raise ChitrakarError(f"{gcode}: no G-code in it")
    if gcode_config is not None:
        plotter.check_gcode_config(gcode_config)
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
    profile = gcode_profile or written or "grbl_servo"
    try:
        gcode_lines("\n".join(pen_up))
    except ChitrakarError as exc:
        raise ChitrakarError(f"G-code profile {profile!r}: its pen-up (line_end): {exc}") from None
    left_down = grbl.pen_left_down(lines, pen_up)
    if left_down is not None:
        lines = grbl.lift_at_the_end(lines, pen_up)
        _say(
            f"{gcode} ends with the pen down (its last pen command is {left_down!r}): plot "
            f"lifts it at the end ({'; '.join(pen_up)})"
        )
    control = PlotControl()
    port = GrblPort(serial_port, baudrate=baud, timeout=timeout)
    bar = _progress_bar("line", len(lines))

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

    given: dict[str, object] = {"--baud": None if baud == 115_200 else baud}
    given["--gcode-profile"] = gcode_profile
    given |= {"--gcode-config": gcode_config, "--timeout": timeout, "--state": state_file}
    again = ["chitrakar", "plot", str(gcode), "--port", serial_port, "--resume"]
    again += [str(a) for k, v in given.items() if v is not None for a in (k, v)]

    def resuming(plan: Any) -> None:
        at = "" if plan.position is None else " at ({:.3f}, {:.3f}) mm".format(*plan.position)
        _say(
            f"resuming at line {plan.line + 1:,} of {len(lines):,}{at}: the pen lifted, "
            "moved there and lowered"
        )

    if not resume and not new_sheet and state_file is not None:
        session_state.check_new_drawing(state_file, text)  # before the port is opened
    restore_signals = _catch_stop_signals(on_signal, control.toggle)
    try:
        if state_file is None:
            report = grbl.stream_gcode(
                port, lines, pen_up=pen_up, control=control, on_progress=progress
            )
            done = report.acknowledged
        else:
            report, state = plot_session.plot_session(
                port,
                lines,
                text,
                state_file=state_file,
                pen_up=pen_up,
                resume=resume,
                new_sheet=new_sheet,
                control=control,
                on_progress=progress,
                on_resume=resuming,
            )
            done = state.acknowledged
    except grbl.PlotterNotReady as exc:
        # refused for the machine's state, nothing sent: its own advice says what to do; a
        # plot on a new sheet is not told to resume, a resume is told how, once the machine is
        if not resume or not _resumable(state_file, text):
            raise
        # "..., and plot again" would tell a resume to start over: it is told how to go on
        raise type(exc)(f"{exc.without_again()}; then continue with: {shlex.join(again)}") from None
    except plot_session.PlotterError as exc:
        if not _resumable(state_file, text):
            raise
        raise type(exc)(f"{exc}; continue with: {shlex.join(again)}") from None
    finally:
        restore_signals()
        port.close()
        _close_bar(bar)
    if report.stopped:
        then = "" if state_file is None else f"; continue with: {shlex.join(again)}"
        raise DrawingInterrupted(
            f"drawing interrupted by {caught[0] if caught else 'a stop request'} after "
            f"{done:,} of {len(lines):,} lines; {report.note}{then}"
        )
    try:
        _say(f"done: {len(lines):,} lines in {_minutes(report.seconds)} on {serial_port}")
    except OSError:
        pass  # the terminal has gone; the drawing is done
