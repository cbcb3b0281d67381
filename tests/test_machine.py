"""cli/machine.py: the send and plot commands, a planned file drawn by a loopback UR controller
or a GRBL on a pty (resumed, stopped), and their checks before the work."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from _harness import process_ended, usage_error_line, wait_until
from _harness import run_cli as run


@pytest.mark.slow
def test_send_to_a_loopback_controller(
    curve_json: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], make_fake_ur: Any
) -> None:
    from chitrakar.machine.urscript_reader import split_programs

    script = tmp_path / "dry.script"
    code, _, err = run(["plan", str(curve_json), "--dry-run", "-o", str(script)], capsys)
    assert code == 0, err
    fake = make_fake_ur(run_polls=1)
    try:
        args = [
            "send",
            str(script),
            "--host",
            "127.0.0.1",
            "--port",
            str(fake.secondary_port),
            "--dashboard-port",
            str(fake.dashboard_port),
            "--dry-run",
            "--poll-interval",
            "0.02",
        ]
        code, out, err = run(args, capsys)
        assert code == 0, err
        assert "done: 3/3 programs" in out
        sent = [p.decode() for p in fake.programs]
        assert sent == split_programs(script.read_text())
    finally:
        fake.close()
    protective = make_fake_ur(run_polls=5, protective_stop=(1, 2))
    try:
        args[5], args[7] = str(protective.secondary_port), str(protective.dashboard_port)
        code, _, err = run(args, capsys)
        assert code == 3 and "protective stop" in err
        assert len(protective.programs) == 2  # the third program is never sent
    finally:
        protective.close()


@pytest.mark.slow
def test_send_is_a_session_that_resumes_after_a_protective_stop(
    curve_json: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], make_fake_ur: Any
) -> None:
    import json

    from chitrakar.machine.urscript_reader import split_programs

    script = tmp_path / "draw.script"
    code, _, err = run(["plan", str(curve_json), "-o", str(script)], capsys)
    assert code == 0, err
    programs = split_programs(script.read_text())
    fake = make_fake_ur(run_polls=3, protective_stop=(1, 2))
    base = ["send", str(script), "--host", "127.0.0.1", "--poll-interval", "0.02"]
    try:
        ports = ["--port", str(fake.secondary_port), "--dashboard-port", str(fake.dashboard_port)]
        code, _, err = run([*base, *ports], capsys)
        assert code == 3 and "protective stop" in err  # a robot failure (exit status 3)
    finally:
        fake.close()
    state = json.loads((tmp_path / "draw.script.session.json").read_text())
    assert state["status"] == "failed" and state["completed"] == 1
    assert state["acknowledged"] == 1000  # the end of the first program
    fake = make_fake_ur(run_polls=1)
    try:
        ports = ["--port", str(fake.secondary_port), "--dashboard-port", str(fake.dashboard_port)]
        code, out, err = run([*base, *ports, "--resume"], capsys)
        assert code == 0, err
        n = int(programs[-1].split(" of ")[2].split()[0])  # "vertices a..b of N"
        assert out.startswith("resuming") and f"(vertex {n:,} of {n:,})" in out
        # what is left is announced, not the whole drawing: from vertex 1000, 2 of 3 programs
        first = out.splitlines()[0]
        assert first.startswith(f"resuming at vertex 1,000: {len(programs) - 1} of {len(programs)}")
        assert f"done: {len(programs) - 1}/{len(programs) - 1} programs" in out
        sent = [p.decode() for p in fake.programs]
        assert len(sent) == len(programs) - 1  # the second program, resumed, and the third
        assert "resume at vertex 1000" in sent[0] and sent[1:] == programs[2:]
        code, _, err = run([*base, *ports, "--resume"], capsys)
        assert code == 2 and "already finished" in err
    finally:
        fake.close()


@pytest.mark.slow
def test_send_refuses_unchecked_or_unplanned(
    curve_json: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    script = tmp_path / "real.script"
    run(["plan", str(curve_json), "-o", str(script)], capsys)
    code, _, err = run(["send", str(script), "--host", "127.0.0.1", "--dry-run"], capsys)
    assert code == 2 and "not a dry run" in err
    code, _, err = run(["send", str(script)], capsys)
    assert code == 2 and "no robot host" in err
    bad = tmp_path / "bad.script"
    bad.write_text(script.read_text().replace("movep(p[0.", "movep(p[9.", 1))
    code, _, err = run(["send", str(bad), "--host", "127.0.0.1"], capsys)
    assert code == 2 and "fails its check" in err


@pytest.mark.slow
def test_plot_streams_gcode_to_a_grbl_on_a_pty(
    curve_json: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], make_fake_grbl: Any
) -> None:
    from chitrakar.devices.grbl import gcode_lines

    target = tmp_path / "draw.gcode"
    code, _, err = run(
        ["plan", str(curve_json), "-f", "gcode", "-s", "60mm", "-o", str(target)], capsys
    )
    assert code == 0, err
    lines = gcode_lines(target.read_text())
    fake = make_fake_grbl(line_time=0.0)
    try:
        code, out, err = run(["plot", str(target), "--port", fake.port], capsys)
        assert code == 0, err
        assert f"done: {len(lines):,} lines" in out
        assert fake.received == lines and not fake.pen_down and not fake.overflow
        fake.errors = {lines[40]: 2}
        code, out, err = run(["plot", str(target), "--port", fake.port, "-q"], capsys)
        assert code == 3 and "refused line 41" in err and err.count("\n") == 1
        assert fake.received[-2:] == ["M3 S0", "G4 P0.3"] and not fake.pen_down
        # a Z-axis file: the pen goes up the file's way (its header names its dialect)
        z_file = tmp_path / "z.gcode"
        code, _, err = run(
            ["plan", str(curve_json), "-f", "gcode", "-d", "grbl-z", "-o", str(z_file)], capsys
        )
        assert code == 0, err
        z_lines = gcode_lines(z_file.read_text())
        fake.errors = {z_lines[40]: 2}
        code, out, err = run(["plot", str(z_file), "--port", fake.port, "-q"], capsys)
        assert code == 3 and fake.received[-1] == "G0 Z5", fake.received[-3:]
        sent = len(fake.received)
        code, _, err = run(
            ["plot", str(z_file), "--port", fake.port, "--gcode-profile", "grbl_servo"], capsys
        )
        assert code == 2 and "written for the G-code profile 'grbl_z'" in err
        # not G-code (a URScript program, a settings change): refused before a byte is sent
        script = tmp_path / "draw.script"
        script.write_text("def chitrakar_001():\n  movel(p[0,0,0,0,0,0])\nend\n")
        settings = tmp_path / "settings.gcode"
        settings.write_text("G21\n$110=5000\nG1 X1 Y1\n")
        for wrong, message in ((script, "line 1 "), (settings, "GRBL system command")):
            code, _, err = run(["plot", str(wrong), "--port", fake.port], capsys)
            assert code == 2 and message in err and err.count("\n") == 1, err
        assert len(fake.received) == sent
    finally:
        fake.close()
    code, _, err = run(["plot", str(target), "--port", "/dev/chitrakar-none"], capsys)
    assert code == 3 and "cannot open the serial port" in err  # a device failure
    code, _, err = run(
        ["plot", str(target), "--port", "/dev/chitrakar-none", "--baud", "0"], capsys
    )
    assert code == 2 and "--baud" in err  # a usage mistake, before any port is opened


@pytest.mark.subprocess
def test_plot_ctrl_z_holds_and_ctrl_c_stops_with_the_pen_up(
    curve_json: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], make_fake_grbl: Any
) -> None:
    import signal
    import subprocess
    import sys

    target = tmp_path / "draw.gcode"
    code, _, err = run(["plan", str(curve_json), "-f", "gcode", "-o", str(target)], capsys)
    assert code == 0, err
    fake = make_fake_grbl(line_time=0.002)  # about 6 s for the whole file
    try:
        command = [sys.executable, "-m", "chitrakar", "plot", str(target), "--port", fake.port]
        proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE)

        ended = process_ended(proc)
        wait_until(lambda: len(fake.received) > 100, 20, "100 lines plotted", unless=ended)
        proc.send_signal(signal.SIGTSTP)  # Ctrl-Z: a feed hold, the process goes on
        wait_until(fake.hold_at_rest.is_set, 20, "the hold at rest", unless=ended)
        held, asked = len(fake.received), fake.status_queries
        wait_until(lambda: fake.status_queries > asked, 20, "a status query in the hold")
        assert len(fake.received) == held and proc.poll() is None and fake.holds == 1
        proc.send_signal(signal.SIGTSTP)  # again: resume
        wait_until(
            lambda: fake.resumes == 1 and len(fake.received) > held + 50, 20, "50 lines resumed"
        )
        proc.send_signal(signal.SIGINT)  # Ctrl-C: hold, reset at rest, pen up
        _, stderr = proc.communicate(timeout=30)
        assert proc.returncode == 4, stderr  # a drawing interrupted (and stopped)
        assert b"drawing interrupted by SIGINT" in stderr and b"pen lifted" in stderr
        assert fake.received[-2:] == ["M3 S0", "G4 P0.3"] and not fake.pen_down
        assert not fake.alarm and fake.resets == 2
    finally:
        if proc.poll() is None:
            proc.kill()
        fake.close()


@pytest.mark.subprocess
def test_send_ctrl_c_stops_lifts_the_pen_and_resumes(
    curve_json: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], make_fake_ur: Any
) -> None:
    import json
    import shlex
    import signal
    import subprocess
    import sys

    script = tmp_path / "draw.script"
    code, _, err = run(["plan", str(curve_json), "-o", str(script)], capsys)
    assert code == 0, err
    fake = make_fake_ur(run_polls=5, program_polls={1: 10**9}, stream_state=True, stream_poses=True)
    try:
        ports = ["--port", str(fake.secondary_port), "--dashboard-port", str(fake.dashboard_port)]
        command = [sys.executable, "-m", "chitrakar", "send", str(script), "--host", "127.0.0.1"]
        proc = subprocess.Popen(
            [*command, *ports, "--poll-interval", "0.02"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
        )
        wait_until(
            lambda: len(fake.programs) >= 2 and fake.polls >= 10,
            30,
            "the second program, polled 10 times",
            unless=process_ended(proc),
        )
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=30)
        assert proc.returncode == 4, stderr  # a drawing interrupted (and stopped)
        last = stderr.decode().strip().splitlines()[-1]
        assert last.startswith("chitrakar: error: drawing interrupted by SIGINT")
        assert "pen lifted" in last and "--resume" in last
        # the command it names reaches the same robot: the host and ports given here
        again = shlex.split(last.split("continue with: ", 1)[1])
        assert again[:4] == ["chitrakar", "send", str(script), "--resume"]
        assert again[4:] == ["--host", "127.0.0.1", *ports]
        assert "stop" in fake.commands and fake.programs[-1].startswith(b"def chitrakar_lift():")
    finally:
        if proc.poll() is None:
            proc.kill()
        fake.close()
    state = json.loads((tmp_path / "draw.script.session.json").read_text())
    assert state["status"] == "stopped" and state["completed"] == 1
    k = state["acknowledged"]
    assert k >= 1000  # the first program, and whatever of the second the arm was seen at
    fake = make_fake_ur(run_polls=1)
    try:
        ports = ["--port", str(fake.secondary_port), "--dashboard-port", str(fake.dashboard_port)]
        code, _, err = run([*command[3:], *ports, "--resume", "--poll-interval", "0.02"], capsys)
        assert code == 0, err
        assert f"resume at vertex {k}," in fake.programs[0].decode()
    finally:
        fake.close()


# hostile inputs (from the hostile passes)


def test_plot_refuses_a_fifo_and_an_empty_path(
    tmp_path: Path, cli: Callable[[list[str]], tuple[int, str, str]]
) -> None:
    fifo = tmp_path / "draw.gcode"
    os.mkfifo(fifo)
    code, _, err = cli(["plot", str(fifo), "--port", "/dev/chitrakar-none"])
    line = usage_error_line(code, err)
    assert "not a regular file" in line
    code, _, err = cli(["plot", "", "--port", "/dev/chitrakar-none"])
    assert "must not be empty" in usage_error_line(code, err)
