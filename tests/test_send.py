from __future__ import annotations

import itertools
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import fields
from pathlib import Path
from typing import Any

import pytest
from _harness import (
    edited,
    error_line,
    held_by_another_thread,
    process_ended,
    run_cli,
    send_args,
    wait_until,
)
from fake_ur import FakeUR

from chitrakar.devices.send import SendOptions, SendReport, send_programs
from chitrakar.devices.ur import dashboard_query
from chitrakar.errors import ParameterError, RobotError

PROGRAMS = [
    'def chitrakar_001():\n  textmsg("one")\nend\n',
    'def chitrakar_002():\n  textmsg("two")\nend\n',
]
FAST = {"timeout": 1.0, "poll_interval": 0.01, "start_timeout": 0.5}
OPTIONS = {f.name for f in fields(SendOptions)}
# commands a watcher may send; anything else (play, unlock protective stop, ...) acts on the robot
QUERIES = {"programState", "safetystatus", "safetymode", "robotmode"}


def send(fake: FakeUR, programs: list[str] = PROGRAMS, **kwargs: Any) -> SendReport:
    settings = {**FAST, **{k: v for k, v in kwargs.items() if k in OPTIONS}}
    options = SendOptions(port=fake.secondary_port, dashboard_port=fake.dashboard_port, **settings)
    callbacks = {k: v for k, v in kwargs.items() if k not in OPTIONS}
    watchdog = None
    if "stop_event" not in callbacks:
        # a regression that waits forever ends as a stopped report (a failure), not a hang
        callbacks["stop_event"] = threading.Event()
        watchdog = threading.Timer(3.0, callbacks["stop_event"].set)
        watchdog.start()
    try:
        report = send_programs(programs, "127.0.0.1", options, **callbacks)
    finally:
        if watchdog is not None:
            watchdog.cancel()
    assert watchdog is None or not report.stopped, "send_programs hung; the watchdog stopped it"
    return report


def unused_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def test_programs_sent_in_order_byte_exact(make_fake_ur: Any) -> None:
    fake = make_fake_ur()
    report = send(fake)
    assert report.programs == 2 and report.completed == 2 and not report.stopped
    assert fake.programs == [p.encode() for p in PROGRAMS]
    # one connection per program, nothing else on it; each sent after the previous one ended
    assert fake.wait_connections(2) == [p.encode() for p in PROGRAMS]
    assert fake.state_at_arrival == ["STOPPED", "STOPPED"]
    assert set(fake.commands) <= QUERIES
    assert 0 < report.seconds < 1


def test_greeting_read_before_sending(make_fake_ur: Any) -> None:
    fake = make_fake_ur(greeting_delay=0.15)
    send(fake, PROGRAMS[:1])
    assert fake.programs == [PROGRAMS[0].encode()]
    assert not fake.early_bytes


def test_fake_notices_a_client_that_does_not_wait_for_the_greeting(make_fake_ur: Any) -> None:
    fake = make_fake_ur(greeting_delay=0.15)
    with socket.create_connection(("127.0.0.1", fake.secondary_port), timeout=1) as naive:
        naive.sendall(PROGRAMS[0].encode())
        naive.recv(1024)  # the greeting, late
    assert fake.early_bytes


def test_missing_final_newline_is_added(make_fake_ur: Any) -> None:
    fake = make_fake_ur()
    send(fake, [PROGRAMS[0].rstrip("\n")])
    assert fake.programs == [PROGRAMS[0].encode()]


def test_progress_time_left_decreases(make_fake_ur: Any) -> None:
    fake = make_fake_ur(run_polls=4)
    calls: list[tuple[int, int, float, float]] = []
    send(fake, expected_seconds=[10.0, 20.0], on_progress=lambda *a: calls.append(a))
    assert [c[0] for c in calls] == sorted(c[0] for c in calls)
    assert {c[0] for c in calls} == {0, 1} and {c[1] for c in calls} == {2}
    elapsed = [c[2] for c in calls]
    left = [c[3] for c in calls]
    assert all(b > a for a, b in itertools.pairwise(elapsed))
    assert all(b < a for a, b in itertools.pairwise(left))
    assert 29.0 < left[0] <= 30.0 and 19.0 < left[-1] <= 20.0


def test_the_time_left_holds_still_while_paused(make_fake_ur: Any) -> None:
    fake = make_fake_ur(run_polls=2, program_polls={0: 10**9})  # runs until stopped
    calls: list[tuple[int, int, float, float]] = []
    stop = threading.Event()

    def progress(*call: Any) -> None:
        calls.append(call)
        if len(calls) == 3:
            fake.answer("pause")  # the pendant's pause (or the Studio's)
        if len(calls) == 15:
            stop.set()

    send_programs(
        PROGRAMS,
        "127.0.0.1",
        SendOptions(
            port=fake.secondary_port, dashboard_port=fake.dashboard_port, poll_interval=0.01
        ),
        expected_seconds=[10.0, 20.0],
        on_progress=progress,
        stop_event=stop,
    )
    paused = calls[4:]  # from the second poll that saw PAUSED on (the pause began before it)
    assert len(paused) >= 10
    assert len({c[3] for c in paused}) == 1, [c[3] for c in paused]  # not one tick down
    assert all(b[2] > a[2] for a, b in itertools.pairwise(paused))  # while the clock runs


def test_progress_without_expected_times(make_fake_ur: Any) -> None:
    fake = make_fake_ur()
    calls: list[tuple[int, int, float, float]] = []
    send(fake, on_progress=lambda *a: calls.append(a))
    assert all(math.isnan(c[3]) for c in calls if c[0] == 0)
    assert all(math.isfinite(c[3]) and c[3] >= 0 for c in calls if c[0] == 1)


def test_protective_stop_raises_and_never_resumes(make_fake_ur: Any) -> None:
    fake = make_fake_ur(run_polls=5, protective_stop=(0, 2))
    with pytest.raises(RobotError, match=r"protective stop at program 1/2") as info:
        send(fake)
    assert "teach pendant" in str(info.value) and "\n" not in str(info.value)
    assert fake.programs == [PROGRAMS[0].encode()]
    assert set(fake.commands) <= QUERIES  # no stop, play, unpause or unlock
    assert fake.state == "PAUSED"


def test_protective_stop_before_sending(make_fake_ur: Any) -> None:
    fake = make_fake_ur(safety="PROTECTIVE_STOP")
    with pytest.raises(RobotError, match="not ready to draw: protective stop"):
        send(fake)
    assert fake.programs == []


def test_emergency_stop(make_fake_ur: Any) -> None:
    fake = make_fake_ur(safety="ROBOT_EMERGENCY_STOP")
    with pytest.raises(RobotError, match="emergency stop"):
        send(fake)


def test_reduced_mode_is_not_a_stop(make_fake_ur: Any) -> None:
    fake = make_fake_ur(safety="REDUCED")
    assert send(fake).completed == 2


def test_safetymode_fallback(make_fake_ur: Any) -> None:
    fake = make_fake_ur(safety_commands=["safetymode"])
    assert send(fake).completed == 2
    assert fake.commands.count("safetystatus") == 1  # asked once, then safetymode only
    assert fake.commands.count("safetymode") > 2


def test_safetymode_fallback_sees_protective_stop(make_fake_ur: Any) -> None:
    fake = make_fake_ur(safety_commands=["safetymode"], protective_stop=(1, 1))
    with pytest.raises(RobotError, match=r"protective stop at program 2/2 \(Safetymode: PROT"):
        send(fake)
    assert len(fake.programs) == 2


def test_stream_protective_flag_without_dashboard_safety(make_fake_ur: Any) -> None:
    fake = make_fake_ur(safety_commands=[], stream_state=True, protective_stop=(0, 1))
    with pytest.raises(RobotError, match=r"protective stop at program 1/2 \(robot mode data\)"):
        send(fake)


def test_stream_running_flag_when_dashboard_misses_scripts(make_fake_ur: Any) -> None:
    fake = make_fake_ur(dashboard_shows_scripts=False, stream_state=True)
    report = send(fake)
    assert report.completed == 2
    assert fake.state_at_arrival == ["STOPPED", "STOPPED"]


def test_stop_event(make_fake_ur: Any) -> None:
    fake = make_fake_ur(run_polls=50)
    stop = threading.Event()
    report = send(fake, on_progress=lambda *a: stop.set(), stop_event=stop)
    assert report.stopped and report.programs == 1 and report.completed == 0
    assert "stop" in fake.commands and fake.state == "STOPPED"
    assert fake.programs == [PROGRAMS[0].encode()]


def test_on_send_comes_before_each_program_and_its_stop_before_the_bytes(
    make_fake_ur: Any,
) -> None:
    # a session writes its state there: the controller runs what it takes, whatever becomes
    # of the sender after
    fake = make_fake_ur(run_polls=1)
    told: list[tuple[int, int]] = []  # (index, programs the controller had then)
    report = send(fake, on_send=lambda k: told.append((k, len(fake.programs))))
    assert report.completed == 2 and told == [(0, 0), (1, 1)]
    # a stop asked for there (the state not saved) is taken before the program goes
    fake = make_fake_ur(run_polls=1)
    stop = threading.Event()
    report = send(fake, on_send=lambda k: stop.set() if k == 0 else None, stop_event=stop)
    assert report.stopped and report.programs == 0 and fake.programs == []
    assert "stop" not in fake.commands and fake.accepted == 1  # connected, nothing sent


def test_stop_event_set_from_another_thread(make_fake_ur: Any) -> None:
    fake = make_fake_ur(run_polls=10_000)
    stop = threading.Event()
    timer = threading.Timer(0.1, stop.set)
    timer.start()
    try:
        report = send(fake, stop_event=stop, poll_interval=0.5)  # stop comes mid-wait
    finally:
        timer.cancel()
    assert report.stopped and report.seconds < 0.4
    assert "stop" in fake.commands and fake.state == "STOPPED"


def test_keyboard_interrupt_stops_robot_and_propagates(make_fake_ur: Any) -> None:
    fake = make_fake_ur(run_polls=50)

    def interrupt(*_: object) -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        send(fake, on_progress=interrupt)
    assert "stop" in fake.commands and fake.state == "STOPPED"
    # the first poll answered while the fake's own thread may still be reading the program's
    # bytes (a loaded CI machine): wait for it rather than race it
    assert fake.program_arrived.wait(5)
    assert fake.programs == [PROGRAMS[0].encode()]


def test_program_never_starts(make_fake_ur: Any) -> None:
    fake = make_fake_ur(starts=False)
    t0 = time.monotonic()
    with pytest.raises(RobotError, match=r"did not start program 1/2 within 0.2 s"):
        send(fake, start_timeout=0.2)
    assert 0.2 <= time.monotonic() - t0 < 0.6
    assert fake.programs == [PROGRAMS[0].encode()]
    assert "stop" in fake.commands  # a late start must not move the arm unattended


@pytest.mark.parametrize("when", ["arrival", "end"])
def test_runtime_exception_is_reported(make_fake_ur: Any, when: str) -> None:
    fake = make_fake_ur(runtime_exception=(0, when))
    with pytest.raises(RobotError, match=r"aborted program 1/2 .* line 2, column 3: compile_err"):
        send(fake)
    assert len(fake.programs) == 1


def test_program_already_running(make_fake_ur: Any) -> None:
    fake = make_fake_ur(initial_state="PLAYING")
    with pytest.raises(RobotError, match="already under way"):
        send(fake)
    assert fake.programs == [] and "stop" not in fake.commands


def test_connection_refused_is_quick() -> None:
    port = unused_port()
    t0 = time.monotonic()
    with pytest.raises(RobotError, match=rf"127\.0\.0\.1:{port} refused"):
        send_programs(PROGRAMS, "127.0.0.1", SendOptions(port, port, timeout=2.0))
    assert time.monotonic() - t0 < 0.5


def test_unreachable_host_is_quick() -> None:
    # TEST-NET-1 is never routed: a timeout or "network unreachable", both within the timeout
    t0 = time.monotonic()
    with pytest.raises(RobotError, match=r"192\.0\.2\.1:29999"):
        send_programs(PROGRAMS, "192.0.2.1", SendOptions(timeout=0.2))
    assert time.monotonic() - t0 < 1.0


def test_secondary_refused(make_fake_ur: Any) -> None:
    fake = make_fake_ur()
    port = unused_port()
    with pytest.raises(RobotError, match=rf"127\.0\.0\.1:{port} refused .* secondary interface"):
        send_programs(PROGRAMS, "127.0.0.1", SendOptions(port, fake.dashboard_port))
    assert "stop" not in fake.commands  # nothing was sent


def test_silent_servers_time_out(make_fake_ur: Any) -> None:
    fake = make_fake_ur()
    with socket.socket() as silent:  # accepts connections (backlog) but never says anything
        silent.bind(("127.0.0.1", 0))
        silent.listen(4)
        port = silent.getsockname()[1]
        with pytest.raises(RobotError, match=rf"no greeting from .*{port} within 0.2 s"):
            send_programs(PROGRAMS, "127.0.0.1", SendOptions(dashboard_port=port, timeout=0.2))
        with pytest.raises(RobotError, match=rf"{port} sent no greeting within 0.2 s"):
            send_programs(
                PROGRAMS, "127.0.0.1", SendOptions(port, fake.dashboard_port, timeout=0.2)
            )
    assert fake.programs == []


def test_not_a_secondary_interface(make_fake_ur: Any) -> None:
    fake = make_fake_ur()
    with pytest.raises(RobotError, match="does not speak the UR secondary-interface protocol"):
        send_programs(PROGRAMS, "127.0.0.1", SendOptions(fake.dashboard_port, fake.dashboard_port))


def test_dashboard_query(make_fake_ur: Any) -> None:
    fake = make_fake_ur()
    assert dashboard_query("127.0.0.1", "robotmode", port=fake.dashboard_port) == (
        "Robotmode: RUNNING"
    )
    assert dashboard_query("127.0.0.1", "programState", port=fake.dashboard_port) == (
        "STOPPED <unnamed>"
    )


def test_bad_arguments() -> None:
    with pytest.raises(ParameterError, match="not one string"):
        send_programs(PROGRAMS[0], "127.0.0.1")
    with pytest.raises(ParameterError, match="non-ASCII"):
        send_programs(['def a():\n  textmsg("é")\nend\n'], "127.0.0.1")
    with pytest.raises(ParameterError, match="empty"):
        send_programs(["  \n"], "127.0.0.1")
    with pytest.raises(ParameterError, match="2 programs"):
        send_programs(PROGRAMS, "127.0.0.1", expected_seconds=[1.0])
    with pytest.raises(ParameterError, match="poll_interval"):
        send_programs(PROGRAMS, "127.0.0.1", SendOptions(poll_interval=0))
    with pytest.raises(ParameterError, match="timeout"):
        dashboard_query("127.0.0.1", "robotmode", timeout=math.inf)


def test_no_programs_is_a_no_op() -> None:
    report = send_programs([], "127.0.0.1", SendOptions(dashboard_port=unused_port()))
    assert report == SendReport(programs=0, completed=0, stopped=False, seconds=report.seconds)


# hostile inputs (from the hostile passes)


def test_dry_run_is_decided_from_the_poses_not_from_a_comment(
    scripts: dict[str, Path], make_fake_ur: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    pen_down = scripts["real"].read_text()
    disguised = edited(
        scripts, "disguised.script", pen_down.replace("\n", "\n  # (dry run, pen up)\n", 1)
    )
    fake = make_fake_ur()
    code, _, err = run_cli(send_args(disguised, fake, scripts["config"], "--dry-run"), capsys)
    assert code == 2 and "not a dry run" in error_line(err) and "0.0 mm above" in err
    assert fake.programs == [] and fake.commands == []
    # a real dry run without the comment is still one
    plain = edited(
        scripts, "plain-dry.script", scripts["dry"].read_text().replace("(dry run, pen up)", "")
    )
    fake = make_fake_ur(run_polls=1)
    code, out, err = run_cli(send_args(plain, fake, scripts["config"], "--dry-run"), capsys)
    assert code == 0, err
    assert f"done: {len(fake.programs)}/{len(fake.programs)}" in out and len(fake.programs) >= 3


def test_dashboard_lost_mid_drawing_reconnects_and_stops(make_fake_ur: Any) -> None:
    fake = make_fake_ur(run_polls=50, dashboard_lost=(0, 3))
    programs = ['def a():\n  textmsg("a")\nend\n', 'def b():\n  textmsg("b")\nend\n']
    with pytest.raises(RobotError) as info:
        send_programs(
            programs,
            "127.0.0.1",
            SendOptions(port=fake.secondary_port, dashboard_port=fake.dashboard_port, **FAST),
        )
    message = str(info.value)
    assert "closed the connection" in message and "the robot was stopped (stop sent)" in message
    assert "\n" not in message
    assert "stop" in fake.commands and fake.state == "STOPPED" and len(fake.programs) == 1


def _could_not_stop(fake: FakeUR, stop_timeout: float) -> str:
    """The error of a one-program send whose drawing's dashboard is lost (``fake``'s
    ``dashboard_lost``), so that its stop has to reconnect; checked to say the arm may move."""
    with pytest.raises(RobotError) as info:
        send_programs(
            ['def a():\n  textmsg("a")\nend\n'],
            "127.0.0.1",
            SendOptions(
                port=fake.secondary_port,
                dashboard_port=fake.dashboard_port,
                stop_timeout=stop_timeout,
                **FAST,
            ),
        )
    message = str(info.value)
    assert "could not stop the robot" in message and "THE ARM MAY STILL BE MOVING" in message
    assert "\n" not in message and fake.state == "PLAYING"
    return message


def test_dashboard_gone_says_the_arm_may_still_be_moving(make_fake_ur: Any) -> None:
    fake = make_fake_ur(run_polls=50, dashboard_lost=(0, 3), dashboard_returns=False)
    t0 = time.monotonic()
    message = _could_not_stop(fake, 0.6)
    took = time.monotonic() - t0
    assert "attempt(s) in 0.6 s" in message
    assert took < 2.0  # bounded: the stop is retried for stop_timeout, then given up
    assert "stop" not in fake.commands


def test_a_stop_that_hangs_gives_up_by_its_deadline(make_fake_ur: Any) -> None:
    # the controller greets the stop's connection late and never answers "stop": the connect,
    # the greeting and the answer each used to get the time left when the attempt began, so
    # this stop took 1.9 s of a stop_timeout of 1 s; the attempt as a whole now ends by then
    fake = make_fake_ur(
        run_polls=50, dashboard_lost=(0, 3), dashboard_returns=False, dashboard_stall=0.9
    )
    message = _could_not_stop(fake, 1.0)
    took = time.monotonic() - fake.stalled_at[0]
    assert "no answer to 'stop'" in message and "1 attempt(s) in 1 s" in message, message
    assert took < 1.5, took  # the stop_timeout, and scheduling's slack (it was 1.9 s)


@pytest.mark.slow
def test_cli_reports_a_lost_dashboard_with_exit_status_3(
    scripts: dict[str, Path], make_fake_ur: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    fake = make_fake_ur(run_polls=50, dashboard_lost=(1, 2))
    code, _, err = run_cli(send_args(scripts["real"], fake, scripts["config"]), capsys)
    line = err.strip().splitlines()[-1]
    assert code == 3 and line.startswith("chitrakar: error: ") and "robot was stopped" in line
    assert len(fake.programs) == 2 and fake.state == "STOPPED"


@pytest.mark.subprocess
@pytest.mark.parametrize("signame", ["SIGTERM", "SIGHUP"])
def test_signals_to_send_stop_the_robot(
    scripts: dict[str, Path], make_fake_ur: Any, signame: str
) -> None:
    # the first program draws for ever; the one that lifts the pen after the stop runs briefly
    fake = make_fake_ur(run_polls=1, program_polls={0: 1_000_000})
    args = send_args(scripts["real"], fake, scripts["config"])
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "chitrakar", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        wait_until(fake.program_arrived.is_set, 60, "the program", unless=process_ended(proc))
        assert fake.state == "PLAYING"
        proc.send_signal(getattr(signal, signame))
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 4, err
    assert "stop" in fake.commands and fake.state == "STOPPED" and len(fake.programs) == 2
    # after the stop, only the pen lifted where it stands (issue 16: a session's stop)
    assert fake.programs[1].startswith(b"def chitrakar_lift():")
    last = err.strip().splitlines()[-1]
    assert last.startswith("chitrakar: error: drawing interrupted by " + signame)
    assert "the robot was stopped" in last and "Traceback" not in err


def test_unparseable_safety_status_before_sending(make_fake_ur: Any) -> None:
    fake = make_fake_ur(safety_reply="OK")
    with pytest.raises(RobotError, match=r"unrecognised answer 'OK' to 'safetystatus'.*unsafe"):
        send_programs(
            ['def a():\n  textmsg("a")\nend\n'],
            "127.0.0.1",
            SendOptions(port=fake.secondary_port, dashboard_port=fake.dashboard_port, **FAST),
        )
    assert fake.programs == [] and "stop" not in fake.commands


def test_unparseable_safety_status_mid_drawing_stops(make_fake_ur: Any) -> None:
    fake = make_fake_ur(run_polls=50)

    def garble(*_: object) -> None:
        fake.safety_reply = "Safetystatus"  # no colon, no status

    with pytest.raises(RobotError, match=r"unrecognised answer.*at program 1/1.*robot was stopped"):
        send_programs(
            ['def a():\n  textmsg("a")\nend\n'],
            "127.0.0.1",
            SendOptions(port=fake.secondary_port, dashboard_port=fake.dashboard_port, **FAST),
            on_progress=garble,
        )
    assert "stop" in fake.commands and fake.state == "STOPPED"


def test_unparseable_program_state_is_not_the_end_of_a_program(make_fake_ur: Any) -> None:
    fake = make_fake_ur(run_polls=50)

    def garble(*_: object) -> None:
        fake.state_reply = "OK"

    with pytest.raises(RobotError, match=r"unrecognised answer 'OK' to 'programState'"):
        send_programs(
            ['def a():\n  textmsg("a")\nend\n', 'def b():\n  textmsg("b")\nend\n'],
            "127.0.0.1",
            SendOptions(
                port=fake.secondary_port,
                dashboard_port=fake.dashboard_port,
                stop_timeout=0.3,
                **FAST,
            ),
            on_progress=garble,
        )
    assert len(fake.programs) == 1  # the second one is not sent over a running first one


def test_no_safety_information_at_all_is_unsafe(make_fake_ur: Any) -> None:
    # a dashboard that understands neither safetystatus nor safetymode, and a secondary stream
    # without robot mode data: no safety state can be read, so nothing is sent (issue 27: the
    # program used to be sent, and stopped only after start_timeout)
    fake = make_fake_ur(run_polls=1_000, safety_commands=[])
    with pytest.raises(RobotError) as info:
        send(fake)
    message = str(info.value)
    assert "the robot's safety state could not be read" in message, message
    assert "understands neither safetystatus nor safetymode" in message
    assert "nothing was sent" in message and "\n" not in message
    assert fake.programs == [] and "stop" not in fake.commands


@pytest.mark.parametrize("option", ["--port", "--dashboard-port"])
@pytest.mark.parametrize("value", ["70000", "0", "-1"])
def test_send_port_out_of_range_is_refused(
    scripts: dict[str, Path], option: str, value: str, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["send", str(scripts["dry"]), "--host", "127.0.0.1", option, value]
    code, _, err = run_cli(args, capsys)
    assert code == 2 and "1<=x<=65535" in error_line(err)


@pytest.mark.parametrize("port", [70000, 0, -1, True, 3.0])
def test_library_ports_are_range_checked(port: object) -> None:
    with pytest.raises(ParameterError, match="port must be a port number from 1 to 65535"):
        send_programs(['def a():\n  textmsg("a")\nend\n'], "127.0.0.1", SendOptions(port=port))  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="dashboard_port must be"):
        send_programs(
            ['def a():\n  textmsg("a")\nend\n'],
            "127.0.0.1",
            SendOptions(dashboard_port=port),  # type: ignore[arg-type]
        )


def test_ctrl_c_in_send_stops_and_exits_4(
    scripts: dict[str, Path], make_fake_ur: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    fake = make_fake_ur(run_polls=1, program_polls={0: 1_000_000})  # the pen lift: brief
    done = threading.Event()
    # what Ctrl-C did before send (the default handler; SIG_IGN when pytest runs in the
    # background of a shell without job control)
    before = signal.getsignal(signal.SIGINT)

    def ctrl_c_once_drawing() -> None:
        # the handlers are in place once a program has arrived (after 30 s: press anyway,
        # so that a regression fails instead of drawing for hours)
        fake.program_arrived.wait(30)
        if not done.is_set():
            os.kill(os.getpid(), signal.SIGINT)

    presser = threading.Thread(target=ctrl_c_once_drawing, daemon=True)
    presser.start()
    try:
        code, _, err = run_cli(send_args(scripts["real"], fake, scripts["config"]), capsys)
    finally:
        done.set()
        fake.program_arrived.set()  # a run that ended with no program: the presser need not wait
        presser.join(5)
    assert code == 4 and "interrupted by SIGINT" in err.strip().splitlines()[-1]
    assert "stop" in fake.commands and fake.state == "STOPPED"
    assert len(fake.programs) == 2 and fake.programs[1].startswith(b"def chitrakar_lift():")
    # the handlers are put back: Ctrl-C does again what it did before send
    assert signal.getsignal(signal.SIGINT) is before
    assert set(fake.commands) <= QUERIES | {"stop"}


def test_a_closed_connection_is_not_blamed_on_the_arms_power() -> None:
    from fake_ur import FakeUR

    from chitrakar.devices.send import SendOptions, send_programs
    from chitrakar.errors import RobotError

    class DroppingUR(FakeUR):
        """Takes the program, then drops the connection; the dashboard stays up."""

        def _program_arrived(self, conn: socket.socket, received: bytes) -> None:
            with self.lock:
                self.programs.append(received)
            conn.shutdown(socket.SHUT_RDWR)

    fake = DroppingUR(starts=False)
    try:
        with pytest.raises(RobotError) as error:
            send_programs(
                ["def p():\n  textmsg(1)\nend\n"],
                "127.0.0.1",
                SendOptions(
                    port=fake.secondary_port,
                    dashboard_port=fake.dashboard_port,
                    poll_interval=0.01,
                    start_timeout=0.3,
                ),
            )
    finally:
        fake.close()
    message = str(error.value)
    assert "connection to 127.0.0.1" in message and "was closed" in message
    assert "powered on" not in message


# issue 27: one sender per robot, a known safety state, waits that a stop interrupts


@pytest.fixture(autouse=True)
def private_lock_folder(tmp_path_factory: pytest.TempPathFactory, monkeypatch: Any) -> None:
    # the locks of this module's sends apart from those of anything else on the machine
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path_factory.getbasetemp()))


def test_two_senders_on_one_robot_one_draws_the_other_is_refused(make_fake_ur: Any) -> None:
    gate = threading.Event()  # greetings held back: both would have passed their checks
    fake = make_fake_ur(greeting_gate=gate)
    outcomes: dict[str, SendReport | RobotError] = {}

    def sender(name: str) -> None:
        try:
            outcomes[name] = send(fake, timeout=5.0)
        except RobotError as exc:
            outcomes[name] = exc

    threads = [threading.Thread(target=sender, args=(name,)) for name in ("a", "b")]
    for thread in threads:
        thread.start()
    try:
        wait_until(
            lambda: fake.accepted >= 2 or any(isinstance(o, RobotError) for o in outcomes.values()),
            10,
            "a sender refused, or both connected to send",
        )
    finally:
        gate.set()
        for thread in threads:
            thread.join(10)
    refused = [o for o in outcomes.values() if isinstance(o, RobotError)]
    drawn = [o for o in outcomes.values() if isinstance(o, SendReport)]
    assert not fake.program_replaced.is_set() and fake.replaced == []
    assert len(refused) == 1 and len(drawn) == 1, outcomes
    assert drawn[0].completed == 2 and fake.programs == [p.encode() for p in PROGRAMS]
    assert fake.state_at_arrival == ["STOPPED", "STOPPED"]
    message = str(refused[0])
    assert f"the robot at 127.0.0.1:{fake.dashboard_port} is in use by pid {os.getpid()}" in message
    assert "nothing was sent" in message and "\n" not in message


@pytest.mark.subprocess
def test_a_sender_in_another_process_holds_the_robot_until_it_dies(make_fake_ur: Any) -> None:
    fake = make_fake_ur()
    holder = (
        "import sys\n"
        "from chitrakar.devices.send import controller_lock\n"
        "held = controller_lock('127.0.0.1', int(sys.argv[1]))\n"
        "print('held', flush=True)\n"
        "sys.stdin.read()\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", holder, str(fake.dashboard_port)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline() == "held\n", proc.communicate()
        t0 = time.monotonic()
        with pytest.raises(RobotError) as info:
            send(fake)
        assert time.monotonic() - t0 < 0.5  # refused at once, not after a timeout
        message = str(info.value)
        assert f"in use by pid {proc.pid} (" in message and ", since " in message
        assert fake.commands == [] and fake.programs == []
        proc.kill()  # SIGKILL: nothing of the holder runs; the kernel lets go of its lock
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate()
    assert send(fake).completed == 2


def test_a_foreign_program_between_ours_is_not_sent_over(make_fake_ur: Any) -> None:
    fake = make_fake_ur()
    theirs = b'def theirs():\n  textmsg("someone else")\nend\n'

    def another_client_starts_a_program(number: int) -> None:
        if number != 1:  # 1: our second program's connection, its greeting not yet sent
            return
        with socket.create_connection(("127.0.0.1", fake.secondary_port), timeout=2) as other:
            other.recv(4096)
            other.sendall(theirs)
            wait_until(lambda: len(fake.programs) == 2, 5, "the other client's program")

    fake.on_secondary_connect = another_client_starts_a_program
    with pytest.raises(RobotError) as info:
        send(fake)
    message = str(info.value)
    assert fake.programs == [PROGRAMS[0].encode(), theirs] and fake.replaced == []
    assert "a program this send did not start is running" in message
    assert "program 2/2 was not sent" in message and "1 of 2 programs completed" in message
    # it is not ours to stop: its sender watches it (stopping it would abandon its pen on paper)
    assert "stop" not in fake.commands and fake.state == "PLAYING"


def test_a_program_seen_only_in_a_lost_stream_has_not_ended(make_fake_ur: Any) -> None:
    # the dashboard never shows scripts; the stream that showed this one running is cut
    fake = make_fake_ur(
        dashboard_shows_scripts=False, stream_state=True, run_polls=50, secondary_lost=(0, 3)
    )
    with pytest.raises(RobotError, match=r"cannot tell whether program 1/2 has ended"):
        send(fake)
    assert len(fake.programs) == 1 and fake.replaced == []
    assert "stop" in fake.commands and fake.state == "STOPPED"


def test_safety_seen_only_in_a_lost_stream_is_unsafe(make_fake_ur: Any) -> None:
    # a dashboard without safetystatus or safetymode: the stream's flags are the only safety
    # state, and its connection is cut mid-program
    fake = make_fake_ur(safety_commands=[], stream_state=True, run_polls=50, secondary_lost=(0, 3))
    with pytest.raises(
        RobotError, match=r"safety state could not be read: .*closed its stream.*at program 1/2"
    ):
        send(fake)
    assert len(fake.programs) == 1
    assert "stop" in fake.commands and fake.state == "STOPPED"


def test_a_stream_with_the_safety_flags_is_a_safety_state(make_fake_ur: Any) -> None:
    fake = make_fake_ur(safety_commands=[], stream_state=True)
    assert send(fake).completed == 2


@pytest.mark.parametrize(
    "wait", ["connect", "dashboard greeting", "dashboard answer", "secondary greeting"]
)
def test_a_stop_while_connecting_is_prompt(make_fake_ur: Any, wait: str) -> None:
    stop, finished = threading.Event(), threading.Event()
    with socket.socket() as server, socket.socket() as filler:
        server.bind(("127.0.0.1", 0))
        server.listen(0)
        port = server.getsockname()[1]
        if wait == "connect":
            filler.connect(("127.0.0.1", port))  # the backlog is full: the next connect hangs
        if wait == "dashboard answer":  # greets, then never answers

            def greet() -> None:
                conn, _ = server.accept()
                conn.sendall(b"Connected: Universal Robots Dashboard Server\n")
                finished.wait(10)
                conn.close()

            threading.Thread(target=greet, daemon=True).start()
        secondary, dashboard = port, port
        if wait == "secondary greeting":
            fake = make_fake_ur(greeting_gate=threading.Event())  # never greets
            secondary, dashboard = fake.secondary_port, fake.dashboard_port
        timer = threading.Timer(0.2, stop.set)
        timer.start()
        t0 = time.monotonic()
        try:
            report = send_programs(
                PROGRAMS,
                "127.0.0.1",
                SendOptions(secondary, dashboard, timeout=5.0),
                stop_event=stop,
            )
        finally:
            timer.cancel()
            finished.set()
    assert report.stopped and report.programs == 0
    assert time.monotonic() - t0 < 1.5


def test_a_slow_name_lookup_is_bounded_and_interruptible(monkeypatch: Any) -> None:
    release = threading.Event()
    lookup = socket.getaddrinfo

    def stuck_resolver(host: str, *args: Any, **kwargs: Any) -> Any:
        if host == "robot.invalid":
            release.wait(5)  # a resolver that takes its time (its own retries run to seconds)
        return lookup(host, *args, **kwargs)

    monkeypatch.setattr(socket, "getaddrinfo", stuck_resolver)
    try:
        t0 = time.monotonic()
        with pytest.raises(RobotError, match=r"'robot\.invalid' .*within 0\.3 s"):
            send_programs(PROGRAMS, "robot.invalid", SendOptions(timeout=0.3))
        assert time.monotonic() - t0 < 1.0
        stop = threading.Event()
        timer = threading.Timer(0.2, stop.set)
        timer.start()
        t0 = time.monotonic()
        report = send_programs(PROGRAMS, "robot.invalid", SendOptions(timeout=5.0), stop_event=stop)
        assert report.stopped and report.programs == 0 and time.monotonic() - t0 < 1.0
    finally:
        release.set()


@pytest.mark.subprocess
def test_sigterm_while_connecting_names_the_signal(scripts: dict[str, Path]) -> None:
    with socket.socket() as silent:  # accepts the dashboard connection, never greets
        silent.bind(("127.0.0.1", 0))
        silent.listen(4)
        silent.settimeout(60)
        port = silent.getsockname()[1]
        args = ["send", str(scripts["real"]), "-c", str(scripts["config"]), "--host", "127.0.0.1"]
        args += ["--port", str(unused_port()), "--dashboard-port", str(port), "--new-sheet"]
        proc = subprocess.Popen(
            [sys.executable, "-m", "chitrakar", *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            conn, _ = silent.accept()  # send is connecting: its handlers are in place
            with conn:
                t0 = time.monotonic()
                proc.send_signal(signal.SIGTERM)
                _, err = proc.communicate(timeout=30)
                took = time.monotonic() - t0
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
    last = err.strip().splitlines()[-1]
    assert proc.returncode == 4, err
    assert last == "chitrakar: error: drawing interrupted by SIGTERM before any program was sent"
    assert took < 3.0  # not the 5 s the greeting may take


def test_cli_send_to_a_robot_in_use_exits_3_naming_its_holder(
    scripts: dict[str, Path], make_fake_ur: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    from chitrakar.devices.send import controller_lock

    fake = make_fake_ur()
    # e.g. the Studio of this process, drawing
    with held_by_another_thread(lambda: controller_lock("127.0.0.1", fake.dashboard_port)):
        code, _, err = run_cli(send_args(scripts["real"], fake, scripts["config"]), capsys)
    line = error_line(err)
    assert code == 3 and f"is in use by pid {os.getpid()}" in line and "nothing was sent" in line
    assert fake.commands == [] and fake.programs == []


def test_one_robot_is_one_lock_whatever_name_it_is_given() -> None:
    """``localhost`` and ``127.0.0.1`` are one controller: a sender holding it by one name
    refuses another by the other (they were two locks, and both would have sent)."""
    from chitrakar.devices.lock import LockHeld
    from chitrakar.devices.send import controller_lock

    with held_by_another_thread(lambda: controller_lock("LocalHost ", 29_999)):
        for name in ("127.0.0.1", "localhost"):
            with pytest.raises(LockHeld, match=f"the robot at {name}:29999 is in use by"):
                controller_lock(name, 29_999)
        with controller_lock("127.0.0.1", 30_002):  # another dashboard port: another lock
            pass


def test_a_robot_named_by_its_address_and_a_name_for_it_is_one_lock(
    make_fake_ur: Any, monkeypatch: Any
) -> None:
    """A name is one robot with the address it resolves to: a send by the name is refused,
    nothing sent, while the robot is drawn by its address (they were two locks)."""
    from chitrakar.devices.send import controller_lock

    lookup = socket.getaddrinfo

    def lab_resolver(host: str, *args: Any, **kwargs: Any) -> Any:
        return lookup("127.0.0.1" if host == "ur5.lab" else host, *args, **kwargs)

    monkeypatch.setattr(socket, "getaddrinfo", lab_resolver)
    fake = make_fake_ur()
    options = SendOptions(port=fake.secondary_port, dashboard_port=fake.dashboard_port, **FAST)
    with held_by_another_thread(lambda: controller_lock("127.0.0.1", fake.dashboard_port)):
        with pytest.raises(RobotError, match=r"the robot at ur5\.lab:\d+ is in use by.*nothing"):
            send_programs(PROGRAMS, "ur5.lab", options)
        assert fake.commands == [] and fake.programs == []
    report = send_programs(PROGRAMS, "ur5.lab", options)  # the name reaches the robot
    assert report.completed == len(PROGRAMS) and len(fake.programs) == len(PROGRAMS)


def test_pen_tip_turns_another_tcps_pose_into_the_pen_tips() -> None:
    """The pose of the active TCP composed with its inverse (the flange), then with the pen's
    TCP, worked by hand: the tool pointing down (rotation y by pi: x -> -x, z -> -z), the
    active TCP 0.1 m along the flange axis and turned 90 degrees about it, the pen 0.15 m
    along it and 0.01 m along the flange's x. The flange is 0.1 m above the reported point
    (0.4, 0.1, 0.3); the pen's offset in the flange, (0.01, 0, 0.15), is (0, -0.01, 0.15) in
    the active TCP's axes turned back, and in the base (0, -0.01, -0.15)."""
    from chitrakar.devices.ur import pen_tip

    down = (0.4, 0.1, 0.2, 0.0, math.pi, 0.0)
    active = (0.0, 0.0, 0.1, 0.0, 0.0, math.pi / 2)
    pen = (0.01, 0.0, 0.15, 0.0, 0.0, 0.0)
    assert pen_tip(down, active, pen) == pytest.approx((0.4, 0.09, 0.15), abs=1e-12)
    assert pen_tip(down, pen, pen) == pytest.approx(down[:3], abs=1e-12)  # the pen's: as is
    flange = (0.4, 0.1, 0.35, 0.0, math.pi, 0.0)  # the flange's default TCP, no offset
    assert pen_tip(flange, (0.0,) * 6, pen) == pytest.approx((0.39, 0.1, 0.2), abs=1e-12)


@pytest.mark.parametrize("offset", [(0.0,) * 6, None, (0.0, 0.0, 0.15, 0.0, 0.0, 0.0)])
def test_the_secondary_stream_gives_the_pen_tips_position(
    offset: tuple[float, ...] | None,
) -> None:
    """Cartesian info of the flange (the default TCP, its offset zero) is turned into the pen
    tip's position; without the offset (a controller that reports none) or with the pen's
    own, the position is the one reported."""
    from fake_ur import robot_state, version_message

    from chitrakar.devices.ur import Secondary

    pen = (0.0, 0.0, 0.15, 0.0, 0.0, 0.0)
    flange = (0.4, 0.1, 0.35, 0.0, math.pi, 0.0)
    greeting = version_message() + robot_state(running=False, pose=flange, tcp_offset=offset)
    accepted: list[socket.socket] = []

    def serve() -> None:
        accepted.append(server.accept()[0])
        accepted[0].sendall(greeting)

    with socket.create_server(("127.0.0.1", 0)) as server:
        serving = threading.Thread(target=serve)
        serving.start()
        stream = Secondary("127.0.0.1", server.getsockname()[1], 2.0, pen_tcp=pen)
        serving.join()
    try:
        deadline = time.monotonic() + 2.0
        while stream.tcp is None and time.monotonic() < deadline:
            stream.pump(0.05)
    finally:
        stream.close()
        accepted[0].close()
    assert stream.pose == flange and stream.tcp_offset == offset
    if offset == (0.0,) * 6:
        assert stream.tcp == pytest.approx((0.4, 0.1, 0.2), abs=1e-12)
    else:
        assert stream.tcp == flange[:3]
