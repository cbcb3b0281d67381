from __future__ import annotations

import os
import re
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _harness import (
    assert_drawn_once,
    held_by_another_thread,
    pen_down_segments,
    usage_error_line,
    wait_until,
)
from fake_grbl import FakeGrbl

from chitrakar.devices import grbl
from chitrakar.machine import plotter
from chitrakar.machine.plan import plan_motion


def _gcode(n: int = 300) -> list[str]:
    rng = np.random.default_rng(3)
    angle = np.sort(rng.uniform(0, 2 * np.pi, n))
    radius = 0.05 * (1 + 0.2 * rng.uniform(-1, 1, n))
    xy = np.column_stack([0.1 + radius * np.cos(angle), 0.15 + radius * np.sin(angle)])
    plan = plan_motion(xy, speed=0.05, acceleration=0.5, cornering=1e-5)
    return grbl.gcode_lines(plotter.gcode_text(plan, header="a test"))


@pytest.fixture()
def fake(make_fake_grbl: Callable[..., FakeGrbl]) -> FakeGrbl:
    return make_fake_grbl()


def _port(fake: FakeGrbl) -> grbl.GrblPort:
    return grbl.GrblPort(fake.port, timeout=2.0)


def test_gcode_lines_drop_comments() -> None:
    text = "; header\nG21 ; millimetres\n\n(a comment) G90\nG1 X1 Y2 F300\n"
    assert grbl.gcode_lines(text) == ["G21", "G90", "G1 X1 Y2 F300"]
    assert grbl.gcode_lines("%\nG1X1.5Y-.5 F300\nM3 S90\n") == ["%", "G1X1.5Y-.5 F300", "M3 S90"]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("def chitrakar_001():\n", "is not G-code"),
        ("hello this is not an image\n", "is not G-code"),
        ("G21\n$H\n", "line 2 '$H' is a GRBL system command"),
        ("G1 X1 Y\n", "is not G-code"),
        ("G1 X1 ; é\nG1 Xé\n", "not ASCII"),
    ],
)
def test_gcode_lines_refuse_what_is_not_gcode(text: str, message: str) -> None:
    from chitrakar.errors import ParameterError

    with pytest.raises(ParameterError, match=re.escape(message)):
        grbl.gcode_lines(text)


def test_status_report_parsing() -> None:
    s = grbl.Status.parse("<Hold:0|MPos:1.000,2.500,0.000|FS:0,0>")
    assert s == grbl.Status("Hold", 0, (1.0, 2.5, 0.0))
    assert grbl.Status.parse("ok") is None


@pytest.mark.slow
def test_streams_every_line_once_in_order_by_character_counting(fake: FakeGrbl) -> None:
    lines = _gcode()
    port = _port(fake)
    seen: list[int] = []
    report = grbl.stream_gcode(
        port, lines, on_progress=lambda done, total, _: seen.append(done), status_interval=0.05
    )
    port.close()
    assert report.acknowledged == report.lines == len(lines) and not report.stopped
    assert fake.received == lines  # all of them, once each, in order
    assert not fake.overflow and fake.max_buffer <= grbl.RX_BUFFER_SIZE - 1
    assert report.peak_buffer > 90  # the buffer is kept full, not one line at a time
    assert seen == sorted(seen) and seen[-1] == len(lines)
    assert not fake.pen_down and fake.state == "Idle"


@pytest.mark.slow
def test_feed_hold_and_resume(fake: FakeGrbl) -> None:
    lines = _gcode()
    control = grbl.PlotControl()
    during: list[int] = []

    def hold_for_a_while() -> None:
        try:
            wait_until(fake.hold_at_rest.is_set, 10, "the hold to bring the machine to rest")
            during.append(len(fake.received))
            asked = fake.status_queries  # the streamer asks on through the hold
            wait_until(lambda: fake.status_queries >= asked + 5, 10, "5 status reports held")
            during.append(len(fake.received))
            assert fake.state == "Hold" and control.paused
        finally:
            control.resume()  # a failure above fails the test below, not hangs it

    def progress(done: int, total: int, status: grbl.Status | None) -> None:
        if done == 100 and not during and fake.holds == 0:
            control.pause()
            threading.Thread(target=hold_for_a_while, daemon=True).start()

    port = _port(fake)
    report = grbl.stream_gcode(
        port, lines, control=control, on_progress=progress, status_interval=0.05
    )
    port.close()
    assert fake.holds == 1 and fake.resumes == 1
    assert len(during) == 2 and during[0] == during[1]  # nothing executed while held
    assert 100 <= during[0] < len(lines)
    assert fake.received == lines and report.acknowledged == len(lines)


def test_an_error_answer_stops_and_lifts_the_pen(fake: FakeGrbl) -> None:
    lines = _gcode()
    bad = lines[150]
    fake.errors = {bad: 20}
    port = _port(fake)
    with pytest.raises(grbl.PlotterError, match=r"refused line 151 of \d+.*error:20 \(unsupported"):
        grbl.stream_gcode(port, lines, status_interval=0.05)
    port.close()
    # stopped soon after the bad line (what was in GRBL's buffer is flushed by the reset),
    # then the pen-up command, with no alarm (the machine had stopped before the reset)
    assert fake.received[-1] == "M3 S0" and not fake.pen_down
    executed = fake.received[:-1]
    assert executed[:151] == lines[:151] and len(executed) < 151 + 10
    assert fake.resets == 2 and not fake.alarm


def test_stop_request_holds_resets_and_lifts(fake: FakeGrbl) -> None:
    lines = _gcode()
    control = grbl.PlotControl()

    def progress(done: int, total: int, status: grbl.Status | None) -> None:
        if done == 80:
            control.stop()

    port = _port(fake)
    report = grbl.stream_gcode(port, lines, control=control, on_progress=progress, pen_up=["G0 Z5"])
    port.close()
    assert report.stopped and 80 <= report.acknowledged < len(lines)
    assert fake.received[-1] == "G0 Z5" and not fake.pen_down and fake.holds >= 1
    assert not fake.alarm  # reset only once the hold had brought the machine to rest


def test_silence_is_an_error_not_a_hang() -> None:
    master, slave = os.openpty()
    try:
        import tty

        tty.setraw(slave)
        port = grbl.GrblPort(os.ttyname(slave), timeout=0.3)
        started = time.monotonic()
        with pytest.raises(grbl.PlotterError, match="no GRBL greeting"):
            grbl.stream_gcode(port, ["G21"])
        assert time.monotonic() - started < 2
        port.close()
    finally:
        os.close(master)
        os.close(slave)
    with pytest.raises(grbl.PlotterError, match="cannot open the serial port"):
        grbl.GrblPort("/dev/chitrakar-no-such-port")


# hostile cases (issue 27): a GRBL that stalls, a door, an end that never comes, alarms


def _stream_within(
    seconds: float, port: grbl.GrblPort, lines: list[str], **options: Any
) -> grbl.StreamReport | BaseException:
    """stream_gcode's report or the error it raised, failing the test if it has not ended
    within ``seconds`` (it would wait for ever)."""
    outcome: list[grbl.StreamReport | BaseException] = []

    def stream() -> None:
        try:
            outcome.append(grbl.stream_gcode(port, lines, **options))
        except BaseException as exc:  # handed to the test
            outcome.append(exc)

    threading.Thread(target=stream, daemon=True).start()
    wait_until(lambda: bool(outcome), seconds, "stream_gcode to end instead of waiting")
    return outcome[0]


def _plotter_error(outcome: grbl.StreamReport | BaseException) -> str:
    assert isinstance(outcome, grbl.PlotterError), outcome
    return str(outcome)


def test_a_grbl_that_answers_status_but_never_ok_is_stopped(
    make_fake_grbl: Callable[..., FakeGrbl],
) -> None:
    fake = make_fake_grbl(stall_after=40)  # the pen is down by then
    port = grbl.GrblPort(fake.port, timeout=1.0)
    message = _plotter_error(_stream_within(15, port, _gcode(), status_interval=0.05))
    port.close()
    assert "no progress" in message and "Idle" in message, message
    assert "pen lifted" in message and "from line 3" not in message
    assert fake.received[-1] == "M3 S0" and not fake.pen_down


def test_an_open_safety_door_is_named_and_the_stream_ends(
    make_fake_grbl: Callable[..., FakeGrbl],
) -> None:
    fake = make_fake_grbl(line_time=0.01)

    def progress(done: int, total: int, status: grbl.Status | None) -> None:
        if done == 60 and not fake.door_open:
            fake.open_door()

    port = grbl.GrblPort(fake.port, timeout=1.0)
    outcome = _stream_within(15, port, _gcode(), on_progress=progress, status_interval=0.05)
    port.close()
    message = _plotter_error(outcome)
    assert "Door:1" in message and "safety door is open" in message, message
    # reset at rest (no alarm); GRBL takes no line with the door open, so none is sent
    assert fake.resets == 2 and not fake.alarm
    assert "pen-up was not sent" in message and "M3 S0" not in fake.received[60:]


@pytest.mark.parametrize("never_idle", ["still", "creeping"])
def test_a_plot_whose_end_never_comes_is_stopped(
    make_fake_grbl: Callable[..., FakeGrbl], never_idle: str
) -> None:
    fake = make_fake_grbl(never_idle=never_idle)
    # ending with short moves: what may still be planned is about a second of motion
    lines = ["G21", "G90", "M3 S90", "G1 X1 Y1 F3000"]
    lines += [f"G1 X{1 + 0.1 * k:.1f} Y1" for k in range(1, 20)]
    port = grbl.GrblPort(fake.port, timeout=1.0)
    started = time.monotonic()
    message = _plotter_error(_stream_within(30, port, lines, status_interval=0.05))
    port.close()
    assert "did not become idle" in message and "Run" in message, message
    if never_idle == "creeping":  # moving on and on: bounded by the motion that was planned
        assert "planned motion" in message and time.monotonic() - started < 20
    assert fake.received[-1] == "M3 S0" and not fake.pen_down


def test_progress_is_not_taken_for_a_stall(make_fake_grbl: Callable[..., FakeGrbl]) -> None:
    # each move longer than the timeout, a planner of two blocks, a dwell longer than the
    # timeout: no ok for longer than the timeout while the machine moves or dwells
    fake = make_fake_grbl(line_time=0.8, planner_blocks=2)
    lines = ["G21", "G90", "M3 S90", "G4 P0.9"] + [f"G1 X{k} Y{k} F600" for k in range(1, 5)]
    lines += ["M3 S0", "M2"]
    port = grbl.GrblPort(fake.port, timeout=0.5)
    outcome = _stream_within(30, port, lines, status_interval=0.05)
    port.close()
    assert isinstance(outcome, grbl.StreamReport), outcome
    assert outcome.acknowledged == len(lines) and fake.received == lines


def test_a_hard_limit_alarm_is_not_unlocked(make_fake_grbl: Callable[..., FakeGrbl]) -> None:
    fake = make_fake_grbl(line_time=0.01)

    def progress(done: int, total: int, status: grbl.Status | None) -> None:
        if done == 60 and not fake.alarm:
            fake.raise_alarm(1)

    port = grbl.GrblPort(fake.port, timeout=1.0)
    outcome = _stream_within(15, port, _gcode(), on_progress=progress, status_interval=0.05)
    port.close()
    message = _plotter_error(outcome)
    assert "ALARM:1" in message and "hard limit" in message.lower(), message
    assert fake.unlocks == 0 and fake.state == "Alarm"  # stays locked: $H or $X is the user's
    assert "lift the pen by hand" in message and "$X" in message


def test_an_alarm_at_the_start_is_refused_not_unlocked(
    make_fake_grbl: Callable[..., FakeGrbl],
) -> None:
    fake = make_fake_grbl(alarm=True)  # GRBL with homing enabled, after power-up
    port = grbl.GrblPort(fake.port, timeout=1.0)
    message = _plotter_error(_stream_within(15, port, _gcode(), status_interval=0.05))
    port.close()
    assert "in alarm" in message and "'$H'|'$X' to unlock" in message, message
    assert "nothing was sent" in message
    assert fake.unlocks == 0 and fake.received == []


def test_an_alarm_raised_by_our_own_reset_is_unlocked_and_said(
    make_fake_grbl: Callable[..., FakeGrbl],
) -> None:
    lines = _gcode()
    # a hold that never comes to rest within the timeout: the reset stops it moving
    fake = make_fake_grbl(errors={lines[150]: 20}, hold_delay=60)
    port = grbl.GrblPort(fake.port, timeout=0.5)
    message = _plotter_error(_stream_within(15, port, lines, status_interval=0.05))
    port.close()
    assert "refused line 151" in message and "ALARM:3" in message, message
    assert "unlocked it ($X)" in message and "home" in message
    assert fake.unlocks == 1 and fake.received[-1] == "M3 S0"


# hostile files (issue 27): checked whole, against what GRBL 1.1 takes, before the port opens

_NOWHERE = ["--port", "/dev/chitrakar-none"]  # a refusal must come before opening it


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("G21\nM0\nG1 X1 Y1 F300\n", "line 2 'M0' is a program pause (M0)"),
        ("G21\nM3 S90\nM1\nG1 X1 Y1 F300\n", "line 3 'M1' is an optional stop"),
        ("G21\nG1 X1 Y1 F300\nM2\nG1 X2 Y2\nM2\n", "line 3 'M2' is a program end (M2), before"),
        ("G21\nG1 X" + "1" * 124 + " Y1 F300\n", "is 136 characters long: GRBL's line buffer"),
        ("G21\nG1 X1 Y0000000012.5 F300\n", "Y0000000012.5 has 10 digits before its point"),
        ("G21\nG1 X1234567.89 Y1 F300\n", "GRBL would read X1234567.89 as X1234567.8"),
        ("G21\nG1 X1 Y1 F300 !\n", "line 2 'G1 X1 Y1 F300 !' holds '!', GRBL's real-time feed"),
        ("G21\nG1 X1 ~ Y1 F300\n", "real-time cycle start"),
    ],
)
def test_plot_refuses_lines_grbl_would_refuse_or_stall_on(
    tmp_path: Path, cli: Callable[[list[str]], tuple[int, str, str]], text: str, message: str
) -> None:
    target = tmp_path / "draw.gcode"
    target.write_text(text)
    line = usage_error_line(*cli(["plot", str(target), *_NOWHERE])[::2])
    assert message in line, line


def test_plot_refuses_a_file_over_its_size_limit(
    tmp_path: Path, cli: Callable[[list[str]], tuple[int, str, str]], monkeypatch: Any
) -> None:
    huge = tmp_path / "huge.gcode"
    with huge.open("wb") as file:
        file.truncate(grbl.MAX_GCODE_BYTES + 1)  # sparse: refused by its size, not read
    line = usage_error_line(*cli(["plot", str(huge), *_NOWHERE])[::2])
    assert "larger than the 32 MiB plot reads" in line, line
    monkeypatch.setattr(grbl, "MAX_GCODE_BYTES", 1000, raising=False)
    body = "G1 X1 Y1 F300\n" * 100
    big = tmp_path / "big.gcode"
    big.write_text(body)
    line = usage_error_line(*cli(["plot", str(big), *_NOWHERE])[::2])
    assert "(1,400 bytes or more)" in line, line
    _stdin(monkeypatch, body.encode())
    line = usage_error_line(*cli(["plot", "-", *_NOWHERE])[::2])
    assert "(1,001 bytes or more)" in line, line  # read no further than the limit


@pytest.mark.parametrize(
    "data",
    [
        b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR" + bytes(range(256)) * 4,
        "G1 X1 Y1 F300\nG1 Xé Y\u4e2d\u6587\u202e\u200f F300\n".encode(),
        b"G1 X1 Y1 F300\n\x1b[2J\x1b]0;owned\x07\n",
    ],
)
def test_plot_never_echoes_binary_or_odd_input(
    tmp_path: Path,
    cli: Callable[[list[str]], tuple[int, str, str]],
    monkeypatch: Any,
    data: bytes,
) -> None:
    target = tmp_path / "odd.gcode"
    target.write_bytes(data)
    _stdin(monkeypatch, data)
    for source in (str(target), "-"):
        line = usage_error_line(*cli(["plot", source, *_NOWHERE])[::2])
        # a short, escaped excerpt: ASCII, printable, nothing a terminal would act on
        assert line.isascii() and line.isprintable() and len(line) < 300, line
        if data.startswith(b"\x89PNG"):
            assert "binary data, not a G-code text file" in line, line


def _stdin(monkeypatch: Any, data: bytes) -> None:
    import io
    import sys

    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(data), encoding="utf-8"))


@pytest.mark.slow
def test_plot_lifts_the_pen_of_a_file_that_ends_with_it_down(
    tmp_path: Path, cli: Callable[[list[str]], tuple[int, str, str]], make_fake_grbl: Any
) -> None:
    servo = tmp_path / "servo.gcode"
    servo.write_text("G21\nG90\nM3 S0\nG0 X1 Y1\nM3 S90\nG1 X2 Y2 F600\nG1 X3 Y1\nM2\n")
    z_axis = tmp_path / "z.gcode"
    z_axis.write_text("G21\nG90\nG0 Z5\nG0 X1 Y1\nG1 Z0 F300\nG1 X2 Y2 F600\n")
    fake = make_fake_grbl(line_time=0.0)
    code, out, err = cli(["plot", str(servo), "--port", fake.port])
    assert code == 0, err
    assert "ends with the pen down (its last pen command is 'M3 S90')" in out, out
    assert fake.received[-3:] == ["M3 S0", "G4 P0.3", "M2"] and not fake.pen_down
    code, out, err = cli(["plot", str(z_axis), "--port", fake.port, "--gcode-profile", "grbl_z"])
    assert code == 0 and "'G1 Z0 F300'" in out, err
    assert fake.received[-1] == "G0 Z5" and not fake.pen_down


def test_a_device_that_stops_reading_fails_the_write_not_hangs() -> None:
    master, slave = os.openpty()  # nobody reads the master: the pty's buffer fills
    try:
        import tty

        tty.setraw(slave)
        port = grbl.GrblPort(os.ttyname(slave), timeout=0.3)
        failed: list[BaseException] = []

        def flood() -> None:
            try:
                for _ in range(1000):
                    port.write(b"G1 X1 Y1 F300\n" * 100)
            except grbl.PlotterError as exc:
                failed.append(exc)

        threading.Thread(target=flood, daemon=True).start()
        wait_until(lambda: bool(failed), 10, "the write to fail instead of blocking")
        assert "lost the connection" in str(failed[0])
        port.close()
    finally:
        os.close(master)
        os.close(slave)


# plot --resume (issue 30): a session kept from the positions GRBL reports --------------------


def _session_plot(fake: FakeGrbl, lines: list[str], text: str, state: Path, **kw: Any) -> Any:
    from chitrakar.devices import plot_session

    port = _port(fake)
    try:
        return plot_session.plot_session(
            port,
            lines,
            text,
            state_file=state,
            pen_up=["M3 S0", "G4 P0.3"],
            status_interval=0.03,
            **kw,
        )
    finally:
        port.close()


def test_a_machine_at_rest_is_placed_on_the_nearest_leg_where_the_path_turns_back() -> None:
    # a spike: out along y = 0 and back along y = 0.02 mm, both within the slack of a point
    # on the way back; a report while moving goes on the earliest (behind the pen), the rest
    # report on the nearest (where the pen stands), so the resume draws nothing twice
    from chitrakar.devices.plot_session import LineTracker

    lines = ["G21", "G90", "G1 X0 Y0 F600", "G1 X10 Y0", "G1 X0 Y0.02", "G1 X0 Y5"]
    states = grbl.trace_gcode(lines)
    moving = LineTracker.placed(states, 3, None, (0.0, 0.0))
    resting = LineTracker.placed(states, 3, None, (0.0, 0.0))
    assert moving.see((5.0, 0.012)) == 3  # placed on the way out: behind
    assert resting.see_at_rest((5.0, 0.012)) == 4  # on the way back, where it is
    assert resting.position is not None and resting.position[0] == pytest.approx(5.0)


@pytest.mark.slow
@pytest.mark.parametrize("how", ["stop", "alarm", "port lost"])
@pytest.mark.parametrize("at", [25, 38, 70])
def test_plot_resume_draws_every_line_once(
    tmp_path: Path, make_fake_grbl: Callable[..., FakeGrbl], how: str, at: int
) -> None:
    from chitrakar.devices import session_state

    text = plotter.gcode_text(
        plan_motion(_points(90), speed=0.05, acceleration=0.5, cornering=1e-5), header="resume"
    )
    lines = grbl.lift_at_the_end(grbl.gcode_lines(text), ["M3 S0", "G4 P0.3"])
    state = tmp_path / "drawing.gcode.session.json"
    fake = make_fake_grbl(line_time=0.02)
    control = grbl.PlotControl()

    def interrupt(done: int, total: int, status: grbl.Status | None) -> None:
        if len(fake.received) >= at and not interrupted:
            interrupted.append(done)
            if how == "stop":
                control.stop()
            elif how == "alarm":
                fake.raise_alarm(1)
            else:
                fake.lose_port()

    interrupted: list[int] = []
    outcome: Any
    try:
        outcome = _session_plot(fake, lines, text, state, control=control, on_progress=interrupt)
    except grbl.PlotterError as exc:
        outcome = exc
    assert interrupted, outcome
    first = session_state.load_state(state, text, format=session_state.PLOT_FORMAT)
    assert first.status == ("stopped" if how == "stop" else "failed"), first
    assert 0 < first.acknowledged < len(lines)
    # a plain plot over it is refused, before anything is sent
    wait_until(lambda: fake.state in ("Idle", "Alarm"), 10, "the machine to come to rest")
    received = len(fake.received)
    with pytest.raises(session_state.UnfinishedSession, match=r"unfinished, .* at line"):
        _session_plot(fake, lines, text, state)
    assert len(fake.received) == received
    if how == "alarm":
        port = _port(fake)
        port.command("$X")  # the operator unlocks it (plot never does)
        port.close()
    resumed: list[Any] = []
    report, last = _session_plot(fake, lines, text, state, resume=True, on_resume=resumed.append)
    assert not report.stopped and last.status == "done"
    assert resumed and resumed[0].line >= first.acknowledged
    assert_drawn_once(fake.drawn(), pen_down_segments(lines))
    assert not fake.pen_down
    with pytest.raises(session_state.SessionError, match="already finished"):
        _session_plot(fake, lines, text, state, resume=True)


def test_the_state_file_bounds_the_lines_grbl_took_at_every_moment(
    tmp_path: Path, make_fake_grbl: Callable[..., FakeGrbl]
) -> None:
    """A SIGKILL writes no last state: the ``sent`` on disk must cover every line written to
    GRBL already (GRBL runs them all), not lag them by the saver's half second."""
    from chitrakar.devices import session_state

    text = plotter.gcode_text(
        plan_motion(_points(60), speed=0.05, acceleration=0.5, cornering=1e-5), header="bound"
    )
    lines = grbl.lift_at_the_end(grbl.gcode_lines(text), ["M3 S0", "G4 P0.3"])
    state = tmp_path / "drawing.gcode.session.json"
    fake = make_fake_grbl(line_time=0.01)
    short: list[tuple[int, int]] = []

    def check(done: int, total: int, status: grbl.Status | None) -> None:
        if not state.exists():  # written before the first line went
            short.append((-1, len(fake.received)))
            return
        on_disk = session_state.load_state(state, text, format=session_state.PLOT_FORMAT).sent
        if on_disk < len(fake.received):
            short.append((on_disk, len(fake.received)))

    report, last = _session_plot(fake, lines, text, state, on_progress=check)
    assert not report.stopped and last.status == "done"
    assert not short, short[:5]


@pytest.mark.slow
@pytest.mark.parametrize("how", ["killed", "port lost"])
def test_a_plot_cut_off_before_grbls_first_ok_is_refused_then_resumed(
    tmp_path: Path,
    make_fake_grbl: Callable[..., FakeGrbl],
    cli: Callable[[list[str]], tuple[int, str, str]],
    how: str,
) -> None:
    """GRBL runs the lines written to it before it has answered one: the sheet is no longer
    blank. The state is on disk before the first line goes, so after the sender is killed
    (SIGKILL) or cut off from its port then, a plain plot is refused and the resume goes on
    from where GRBL stood, every segment drawn once."""
    import signal

    from _harness import chitrakar_process, process_ended

    from chitrakar.devices import session_state

    text = plotter.gcode_text(
        plan_motion(_points(60), speed=0.05, acceleration=0.5, cornering=1e-5), header="first"
    )
    drawing = tmp_path / "drawing.gcode"
    drawing.write_text(text)
    lines = grbl.gcode_lines(text)  # as plot sends them: the file ends with the pen up
    assert grbl.pen_left_down(lines, plotter.pen_up_lines()) is None
    state_file = session_state.state_path(drawing)
    first = grbl.fitting(lines, 0)  # the lines written before any answer
    fake = make_fake_grbl(line_time=0.02)
    fake.hold_parsing()  # GRBL takes the lines in, and answers none yet
    on_disk: list[session_state.SessionState] = []

    def written() -> None:
        # the first line has reached GRBL: its state was written before it went
        on_disk.append(session_state.load_state(state_file, text, format=session_state.PLOT_FORMAT))

    if how == "killed":
        plot = chitrakar_process("plot", str(drawing), "--port", fake.port, "--timeout", "60")
        try:
            ended = process_ended(plot)
            wait_until(fake.line_waiting.is_set, 120, "the first line written", unless=ended)
            written()
            wait_until(lambda: fake.waiting == first, 30, "the first lines written", unless=ended)
        finally:
            plot.send_signal(signal.SIGKILL)
            plot.communicate(timeout=30)
        assert plot.returncode == -signal.SIGKILL
    else:

        def cut(done: int, total: int, status: grbl.Status | None) -> None:
            if fake.line_waiting.is_set() and not on_disk:
                written()
                wait_until(lambda: fake.waiting == first, 30, "the first lines written")
                fake.lose_port()

        with pytest.raises(grbl.PlotterError, match="lost the connection"):
            _session_plot(fake, lines, text, state_file, on_progress=cut)
    assert on_disk and on_disk[0].status == "running" and on_disk[0].acknowledged == 0
    assert on_disk[0].sent >= first and on_disk[0].origin == [0.0, 0.0]
    fake.release_parsing()  # GRBL answers, and runs what it took: the pen comes down
    wait_until(lambda: fake.settled, 30, "GRBL to run the lines it took")
    assert fake.received == lines[:first] and fake.drawn()
    # a plain plot is refused, before anything is sent
    code, _, err = cli(["plot", str(drawing), "--port", fake.port])
    refused = usage_error_line(code, err)
    assert "this drawing is unfinished" in refused and "at line 0 of" in refused, refused
    assert "--resume" in refused and "--new-sheet" in refused, refused
    assert len(fake.received) == first
    code, out, err = cli(["plot", str(drawing), "--port", fake.port, "--resume"])
    assert code == 0, err
    found = re.search(r"resuming at line ([\d,]+) of", out)
    assert found, out
    assert 0 < int(found.group(1).replace(",", "")) - 1 <= on_disk[0].sent
    assert_drawn_once(fake.drawn(), pen_down_segments(lines))
    assert not fake.pen_down


#: A spike: out along y = 0 (lines 5-14), back along y = 0.02 mm (lines 15-25), within the
#: slack of the way out, then up the side (lines 26-30).
SPIKE = [
    "G21",
    "G90",
    "G0 X0 Y0",
    "M3 S90",
    "G4 P0.05",
    *(f"G1 X{x} Y0 F600" for x in range(1, 11)),
    "G1 X10 Y0.02",
    *(f"G1 X{x} Y0.02" for x in range(9, -1, -1)),
    *(f"G1 X0 Y{y}" for y in range(1, 6)),
    "M3 S0",
    "G4 P0.05",
    "M2",
]


def _cut_off(fake: FakeGrbl, at: int, then: Callable[[], None] = lambda: None) -> Any:
    """A callback that pulls the fake's cable once GRBL has parsed ``at`` lines (``then``
    runs there too)."""
    cut: list[int] = []

    def progress(done: int, total: int, status: grbl.Status | None) -> None:
        if len(fake.received) >= at and not cut:
            cut.append(done)
            fake.lose_port()
            then()

    return progress


def test_a_plot_cut_off_is_resumed_from_where_grbl_came_to_rest_on_the_path_turning_back(
    tmp_path: Path, make_fake_grbl: Callable[..., FakeGrbl]
) -> None:
    """The port lost on the way out, GRBL runs on and comes to rest on the way back, 0.02 mm
    from the way out: the resume places it there (the nearest leg, at rest), not on the way
    out (the earliest within reach), which drew the rest of the way out and back again."""
    from chitrakar.devices import session_state

    lines, text = SPIKE, "\n".join(SPIKE) + "\n"
    state = tmp_path / "spike.gcode.session.json"
    # a short planner: cut off at line 12, GRBL is on the way out (line 8 or so) and has
    # taken the lines to the way back; it parses no more than 20 (it rests at X6 Y0.02)
    fake = make_fake_grbl(line_time=0.05, planner_blocks=4, stall_after=20)
    with pytest.raises(grbl.PlotterError, match="lost the connection"):
        _session_plot(fake, lines, text, state, on_progress=_cut_off(fake, 12))
    first = session_state.load_state(state, text, format=session_state.PLOT_FORMAT)
    assert first.status == "failed" and first.sent >= 20 and first.acknowledged <= 10, first
    wait_until(lambda: fake.state == "Idle", 10, "GRBL to run the lines it took")
    assert len(fake.received) == 20 and fake.position[:2] == [6.0, 0.02]
    fake.stall_after = None  # it parses again once reset
    resumed: list[Any] = []
    report, last = _session_plot(fake, lines, text, state, resume=True, on_resume=resumed.append)
    assert not report.stopped and last.status == "done"
    assert resumed[0].line == 20 and resumed[0].position is None  # X6 Y0.02, line 20's start
    assert_drawn_once(fake.drawn(), pen_down_segments(lines))
    assert not fake.pen_down


#: A path that crosses itself where GRBL comes to rest: on to X5.0004 Y0.0004 (line 6; its
#: report, rounded to 0.001 mm, is X5 Y0), away, and back down X5 (line 10) through X5 Y0.
CROSSING = [
    "G21",
    "G90",
    "G0 X6 Y-1",
    "M3 S90",
    "G4 P0.05",
    "G1 X5.5004 Y-0.4996 F600",
    "G1 X5.0004 Y0.0004",
    "G1 X4 Y1",
    "G1 X4 Y3",
    "G1 X5 Y3",
    "G1 X5 Y-3",
    "G1 X7 Y-3",
    "M3 S0",
    "G4 P0.05",
    "M2",
]


@pytest.mark.parametrize("how", ["stalled", "port lost"])
def test_a_machine_at_rest_where_a_later_pass_crosses_is_placed_on_the_first_pass(
    tmp_path: Path, make_fake_grbl: Callable[..., FakeGrbl], how: str
) -> None:
    """GRBL comes to rest at the end of line 6 (it parses no more); the path's later pass
    down X5 goes through its rounded report, nearer it than line 6: the rest is placed on
    the first pass within reach (after our stop, on the whole file ahead; after a lost port,
    on the lines it took), not the nearest of all, which skipped lines 7 to 9."""
    from chitrakar.devices import session_state

    lines, text = CROSSING, "\n".join(CROSSING) + "\n"
    state = tmp_path / "crossing.gcode.session.json"
    fake = make_fake_grbl(line_time=0.05, stall_after=7)
    if how == "stalled":  # no ok comes: stopped at rest
        with pytest.raises(grbl.PlotterError, match="made no progress"):
            _session_plot(fake, lines, text, state)
    else:
        with pytest.raises(grbl.PlotterError, match="lost the connection"):
            _session_plot(fake, lines, text, state, on_progress=_cut_off(fake, 7))
        wait_until(lambda: fake.state == "Idle", 10, "GRBL to run the lines it took")
        assert session_state.load_state(state, text, format=session_state.PLOT_FORMAT).sent > 10
    assert fake.received[:7] == lines[:7] and lines[7] not in fake.received  # to line 6
    assert fake.position[:2] == [5.0004, 0.0004]
    fake.stall_after = None  # it parses again once reset
    resumed: list[Any] = []
    report, last = _session_plot(fake, lines, text, state, resume=True, on_resume=resumed.append)
    assert not report.stopped and last.status == "done"
    assert resumed[0].line in (6, 7), resumed[0]  # at X5.0004 Y0.0004, not on line 10
    assert_drawn_once(fake.drawn(), pen_down_segments(lines))
    assert not fake.pen_down


@pytest.mark.parametrize("plot", ["resume", "new sheet", "no session"])
@pytest.mark.parametrize("how", ["running", "held"])
def test_a_plot_while_grbl_still_runs_what_it_took_is_refused_not_reset(
    tmp_path: Path, make_fake_grbl: Callable[..., FakeGrbl], how: str, plot: str
) -> None:
    """After a lost port GRBL runs on with the lines it took: a plot must not soft-reset it
    under them (it stops mid-move, ALARM:3, the position lost), nor while a hold keeps moves
    in its planner, be it a resume, a fresh plot on a new sheet or one with no session; it
    is refused, nothing sent, and resumes once GRBL is idle."""
    from chitrakar.devices import session_state

    text = plotter.gcode_text(
        plan_motion(_points(60), speed=0.05, acceleration=0.5, cornering=1e-5), header="busy"
    )
    lines = grbl.gcode_lines(text)
    state = tmp_path / "busy.gcode.session.json"
    fake = make_fake_grbl(line_time=0.01, report_buffer=True)

    def slow_down() -> None:
        fake.line_time = 3600.0  # the block under way, and the rest, take their time

    with pytest.raises(grbl.PlotterError, match="lost the connection"):
        _session_plot(fake, lines, text, state, on_progress=_cut_off(fake, 30, slow_down))
    cut = session_state.load_state(state, text, format=session_state.PLOT_FORMAT)
    operator = _port(fake)  # the machine's own panel, or a serial terminal
    try:
        if how == "held":
            operator.write(grbl.HOLD)
            wait_until(lambda: operator.status().substate == 0, 10, "the hold to come to rest")
        wait_until(lambda: fake.state == ("Hold" if how == "held" else "Run"), 10, "GRBL busy")
        received, resets = len(fake.received), fake.resets
        with pytest.raises(grbl.PlotterError) as refused:
            if plot == "no session":
                port = _port(fake)
                try:
                    grbl.stream_gcode(port, lines)
                finally:
                    port.close()
            else:
                _session_plot(fake, lines, text, state, **{plot.replace(" ", "_"): True})
        message = str(refused.value)
        assert "\n" not in message and "still running lines it took" in message, message
        assert "it was not reset" in message and "wait until it is idle, or stop it" in message
        then = "then resume" if plot == "resume" else "then plot"
        assert message.endswith(then) and ("cut off" in message) == (plot == "resume"), message
        if how == "held":
            assert "Hold:0" in message and "moves left in its planner" in message, message
        else:
            assert "it reports Run" in message, message
        # nothing sent, no reset: GRBL goes on as it was, and the state is as the cut left it
        assert fake.resets == resets and len(fake.received) == received and not fake.alarm
        assert session_state.load_state(state, text, format=session_state.PLOT_FORMAT) == cut
        fake.line_time = 0.01
        if how == "held":
            operator.write(grbl.RESUME)  # the operator lets it finish
    finally:
        operator.close()
    wait_until(lambda: fake.settled, 30, "GRBL to run the lines it took")
    report, last = _session_plot(fake, lines, text, state, resume=True)
    assert not report.stopped and last.status == "done"
    assert_drawn_once(fake.drawn(), pen_down_segments(lines))
    assert not fake.pen_down and not fake.alarm


def _points(n: int) -> np.ndarray:
    rng = np.random.default_rng(5)
    angle = np.sort(rng.uniform(0, 2 * np.pi, n))
    radius = 0.05 * (1 + 0.2 * rng.uniform(-1, 1, n))
    return np.column_stack([0.1 + radius * np.cos(angle), 0.15 + radius * np.sin(angle)])


# against GRBL 1.1 itself: its firmware compiled with its simulator (tests/grbl_sim.py) ------


@pytest.fixture()
def grbl_simulator(tmp_path: Path) -> Any:
    import grbl_sim

    exe = grbl_sim.executable()
    if exe is None:
        pytest.skip(grbl_sim.skip_reason())
    sim = grbl_sim.GrblSim(exe, tmp_path)
    try:
        port = grbl.GrblPort(sim.port, timeout=30.0)
        port.wake()
        # a pen plotter's rates (GRBL's defaults, 500 mm/min and 10 mm/s^2, are a mill's)
        for setting in ("$110=6000", "$111=6000", "$120=500", "$121=500"):
            port.command(setting)
        port.close()
        yield sim
    finally:
        sim.close()


def _sim_status(sim: Any) -> grbl.Status:
    port = grbl.GrblPort(sim.port, timeout=30.0)
    try:
        return port.status()
    finally:
        port.close()


@pytest.mark.slow
@pytest.mark.subprocess
def test_plot_a_portrait_and_resume_it_after_a_kill_on_grbl_itself(
    tmp_path: Path, cli: Callable[[list[str]], tuple[int, str, str]], grbl_simulator: Any
) -> None:
    import signal
    import subprocess
    import sys

    from chitrakar.devices import session_state

    sim = grbl_simulator
    code, _, err = cli(
        [
            "portrait",
            "sample:camera",
            "-o",
            str(tmp_path / "p"),
            "-n",
            "150",
            "--seed",
            "1",
            "--max-size",
            "200",
            "--no-stages",
            "-q",
        ]
    )
    assert code == 0, err
    drawing = tmp_path / "drawing.gcode"
    code, _, err = cli(
        ["plan", str(tmp_path / "p" / "curve.json"), "-f", "gcode", "-o", str(drawing), "-q"]
    )
    assert code == 0, err
    text = drawing.read_text()
    lines = grbl.lift_at_the_end(grbl.gcode_lines(text), plotter.pen_up_lines())
    # to the end (a timeout for a simulator that runs slower than real time on a shared machine)
    code, out, err = cli(["plot", str(drawing), "--port", sim.port, "--timeout", "60"])
    assert code == 0, err
    assert "done:" in out and _sim_status(sim).state == "Idle"
    assert sim.holds_sent == 0  # no hold: none was sent, and GRBL made none of its own
    # again on a new sheet, the sender killed (SIGKILL) mid-plot: GRBL runs on with what it took
    state_file = session_state.state_path(drawing)
    plot = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "chitrakar",
            "plot",
            str(drawing),
            "--port",
            sim.port,
            "--timeout",
            "60",
            "--new-sheet",
            "-q",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:

        def drawn_a_third() -> bool:
            try:
                state = session_state.load_state(state_file, text, format=session_state.PLOT_FORMAT)
            except session_state.SessionError:
                return False
            return state.status == "running" and state.acknowledged >= len(lines) // 3

        wait_until(drawn_a_third, 600, "a third of the plot drawn")
    finally:
        plot.send_signal(signal.SIGKILL)
        plot.wait(timeout=30)
        if plot.stderr is not None:
            plot.stderr.close()  # else an unclosed-file warning fails the session at its end
    killed = session_state.load_state(state_file, text, format=session_state.PLOT_FORMAT)
    wait_until(lambda: _sim_status(sim).state == "Idle", 120, "GRBL to finish what it took")
    rest = _sim_status(sim)
    code, out, err = cli(["plot", str(drawing), "--port", sim.port, "--timeout", "60"])
    assert code == 2 and "unfinished" in err, err  # a plain plot is refused
    code, out, err = cli(["plot", str(drawing), "--port", sim.port, "--timeout", "60", "--resume"])
    assert code == 0, err
    found = re.search(r"resuming at line ([\d,]+) of", out)
    assert found, out
    line = int(found.group(1).replace(",", "")) - 1
    assert killed.acknowledged <= line <= killed.sent
    # it went on from where GRBL stood: the end of the last line it had run, or a point on the
    # next within GRBL's steps of it (the report rounds to a step: 0.004 mm at 250 steps/mm)
    at = re.search(r"resuming at line [\d,]+ of [\d,]+ at \(([-\d.]+), ([-\d.]+)\) mm", out)
    before = (
        (float(at.group(1)), float(at.group(2)))
        if at
        else grbl.trace_gcode(lines)[line - 1].position[:2]
    )
    offset = rest.offset or (0.0, 0.0)
    stood = (rest.position[0] - offset[0], rest.position[1] - offset[1])
    assert np.allclose(before, stood, atol=0.01), (before, stood)
    assert sim.holds_sent == 0


def _plot_until_an_alarm(
    tmp_path: Path,
    cli: Callable[[list[str]], tuple[int, str, str]],
    make_fake_grbl: Any,
    *,
    points: int,
    at: int,
) -> tuple[str, Path, Any, tuple[int, str, str]]:
    """``chitrakar plot`` of a drawing of ``points`` points, cut off by GRBL's hard-limit
    alarm once it has taken ``at`` lines: (its G-code, its file, the fake, what plot said)."""
    text = plotter.gcode_text(
        plan_motion(_points(points), speed=0.05, acceleration=0.5, cornering=1e-5), header="cli"
    )
    drawing = tmp_path / "drawing.gcode"
    drawing.write_text(text)
    fake = make_fake_grbl(line_time=0.02)

    def alarm() -> None:
        wait_until(lambda: len(fake.received) >= at, 30, f"{at} lines taken")
        fake.raise_alarm(1)

    threading.Thread(target=alarm, daemon=True).start()
    return text, drawing, fake, cli(["plot", str(drawing), "--port", fake.port])


@pytest.mark.slow
def test_plot_resume_on_the_command_line(
    tmp_path: Path, cli: Callable[[list[str]], tuple[int, str, str]], make_fake_grbl: Any
) -> None:
    text, drawing, fake, (code, out, err) = _plot_until_an_alarm(
        tmp_path, cli, make_fake_grbl, points=60, at=30
    )
    assert code == 3 and "ALARM:1" in err, err
    assert f"continue with: chitrakar plot {drawing} --port {fake.port} --resume" in err, err
    assert (tmp_path / "drawing.gcode.session.json").is_file()
    received = len(fake.received)
    code, out, err = cli(["plot", str(drawing), "--port", fake.port])
    assert code == 2 and "this drawing is unfinished, failed at line" in err, err
    assert "--resume" in err and "--new-sheet" in err and len(fake.received) == received
    code, _, err = cli(["plot", str(drawing), "--port", fake.port, "--resume", "--new-sheet"])
    assert code == 2 and "exclude each other" in err, err
    code, _, err = cli(["plot", "-", "--port", fake.port, "--resume"])
    assert code == 2 and "--state" in err, err
    # in alarm, refused for the machine's state: a new sheet is not told to resume, a
    # resume is told how once the machine is unlocked (it used to be told either way)
    received = len(fake.received)
    code, _, err = cli(["plot", str(drawing), "--port", fake.port, "--new-sheet"])
    line = err.strip().splitlines()[-1]
    assert code == 3 and "in alarm" in line and line.endswith(", and plot again"), err
    assert "--resume" not in err and len(fake.received) == received
    code, _, err = cli(["plot", str(drawing), "--port", fake.port, "--resume"])
    line = err.strip().splitlines()[-1]
    assert code == 3 and "in alarm" in line, err  # the operator unlocks it, never plot
    # told how to go on, not also to "plot again" (a fresh plot)
    then = f"serial terminal on {fake.port}; then continue with: chitrakar plot {drawing} --port"
    assert f"{then} {fake.port} --resume " in line and "plot again" not in line, err
    port = _port(fake)
    port.command("$X")
    port.close()
    code, out, err = cli(["plot", str(drawing), "--port", fake.port, "--resume"])
    assert code == 0, err
    assert re.search(r"resuming at line \d+ of [\d,]+ at \([\d.]+, [\d.]+\) mm", out), out
    lines = grbl.lift_at_the_end(grbl.gcode_lines(text), plotter.pen_up_lines())
    assert_drawn_once(fake.drawn(), pen_down_segments(lines))
    code, _, err = cli(["plot", str(drawing), "--port", fake.port, "--resume"])
    assert code == 2 and "already finished" in err, err
    code, out, err = cli(["plot", str(drawing), "--port", fake.port])  # a finished one: again
    assert code == 0, err


def test_a_plot_refused_because_the_plotter_is_in_use_is_not_told_to_resume(
    tmp_path: Path, cli: Callable[[list[str]], tuple[int, str, str]], make_fake_grbl: Any
) -> None:
    """Another sender holding the port: a new sheet is refused in one line and not told to
    continue with --resume (it was, when an unfinished plot of the file was on disk). The
    port is one lock under any name: a link to the device (as /dev/serial/by-id/... is) too."""
    from chitrakar.devices.lock import acquire
    from chitrakar.devices.plot_session import port_identity

    _, drawing, fake, (code, _, err) = _plot_until_an_alarm(
        tmp_path, cli, make_fake_grbl, points=40, at=20
    )
    assert code == 3 and "--resume" in err, err  # an unfinished plot of this file on disk
    received = len(fake.received)
    link = tmp_path / "usb-plotter"  # the same device by another name
    link.symlink_to(fake.port)
    lock = f"plotter-{port_identity(fake.port)}"
    with held_by_another_thread(lambda: acquire(lock, f"the plotter on {fake.port}")):
        code, _, err = cli(["plot", str(drawing), "--port", str(link), "--new-sheet"])
        line = err.strip().splitlines()[-1]
        assert code == 3 and "is in use by" in line and "nothing was sent" in line, err
        assert "--resume" not in err, err
        code, _, err = cli(["plot", str(drawing), "--port", fake.port, "--resume"])
        line = err.strip().splitlines()[-1]
        assert code == 3 and "is in use by" in line, err
        assert f"then continue with: chitrakar plot {drawing} --port {fake.port} --resume" in line
    assert len(fake.received) == received  # nothing went to the plotter meanwhile
