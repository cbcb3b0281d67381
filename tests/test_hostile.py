"""Replayed hostile-input cases of issue 14, robot safety and exit codes (items 1-7 and 14).

Each test plays one thing a careless or hostile user did against the CLI or the sender (on
127.0.0.1 only, against ``fake_ur.FakeUR``) and checks that nothing unsafe reached the robot,
with a one-line error and the documented exit status. The data-integrity cases (items 8-13)
are in ``test_hostile_data.py``.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _harness import process_ended, wait_until
from _harness import run_cli as run
from fake_ur import FakeUR

from chitrakar.cli import main
from chitrakar.devices.send import send_programs
from chitrakar.errors import ConfigError, GeometryError, ParameterError, RobotError
from chitrakar.machine import config as config_module
from chitrakar.machine.urscript import inspect_script, split_programs

FAST = {"timeout": 1.0, "poll_interval": 0.01, "start_timeout": 0.5}
# commands a watcher may send; anything else (play, unlock protective stop, ...) acts on the robot
QUERIES = {"programState", "safetystatus", "safetymode", "robotmode"}


def one_line_error(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("chitrakar: error: "), err
    assert "Traceback" not in err
    return lines[0]


def wobbly_ring(n: int = 400, size: int = 300) -> np.ndarray:
    """A simple closed curve (a seven-lobed ring) in a ``size`` x ``size`` pixel image."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    r = size * (0.33 + 0.06 * np.sin(7 * t))
    return np.column_stack([size / 2 + r * np.cos(t), size / 2 + r * np.sin(t)])


def write_curve(path: Path, vertices: object, size: int = 300) -> Path:
    doc = {"format": "chitrakar-curve", "version": 1, "width": size, "height": size}
    doc["vertices"] = vertices.tolist() if isinstance(vertices, np.ndarray) else vertices
    path.write_text(json.dumps(doc))
    return path


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A curve, a configuration with short programs, and its pen-down and dry-run scripts."""
    folder = tmp_path_factory.mktemp("hostile")
    cfg = folder / "robot.toml"
    cfg.write_text("[robot]\nmax_moves = 60\n")
    curve = write_curve(folder / "curve.json", wobbly_ring())
    paths = {"dir": folder, "config": cfg, "curve": curve}
    for name, extra in (("real", []), ("dry", ["--dry-run"])):
        script = folder / f"{name}.script"
        main(["plan", str(curve), "-c", str(cfg), "-o", str(script), *extra])
        paths[name] = script
    return paths


@pytest.fixture
def make_fake() -> Iterator[Any]:
    fakes: list[FakeUR] = []

    def make(**kwargs: Any) -> FakeUR:
        fakes.append(FakeUR(**kwargs))
        return fakes[-1]

    yield make
    for fake in fakes:
        fake.close()


def send_args(script: Path, fake: FakeUR, cfg: Path, *extra: str) -> list[str]:
    return [
        "send",
        str(script),
        "-c",
        str(cfg),
        "--host",
        "127.0.0.1",
        "--port",
        str(fake.secondary_port),
        "--dashboard-port",
        str(fake.dashboard_port),
        "--poll-interval",
        "0.01",
        *extra,
    ]


def edited(work: dict[str, Path], name: str, text: str) -> Path:
    path = work["dir"] / name
    path.write_text(text)
    return path


def refused_by_check_and_send(
    script: Path,
    work: dict[str, Path],
    make_fake: Any,
    capsys: pytest.CaptureFixture[str],
    message: str,
) -> None:
    """``check`` exits 2 naming ``message``; ``send`` exits 2 and the robot receives nothing."""
    code, _, err = run(["check", str(script), "-c", str(work["config"])], capsys)
    assert code == 2 and re.search(message, err), err
    fake = make_fake()
    code, _, err = run(send_args(script, fake, work["config"]), capsys)
    assert code == 2 and "fails its check" in one_line_error(err)
    assert fake.programs == [] and fake.commands == []


# --- 1. the check holds the script to its configuration ---------------------------------------


def test_planned_scripts_pass_the_check(work: dict[str, Path]) -> None:
    cfg = config_module.load_config(work["config"])
    for name in ("real", "dry"):
        report = inspect_script(work[name].read_text(), cfg)
        assert report.problems == [] and report.programs >= 3
        assert report.pen_up_only(cfg) == (name == "dry")


def test_tcp_must_equal_the_configured_one(
    work: dict[str, Path], make_fake: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    text = work["real"].read_text()
    bad = re.sub(r"set_tcp\(p\[[^\]]*\]\)", "set_tcp(p[0, 0, -0.5, 0, 0, 0])", text, count=1)
    assert bad != text
    refused_by_check_and_send(
        edited(work, "tcp.script", bad), work, make_fake, capsys, r"TCP differs from \[tool\]"
    )


def test_joint_move_within_ur5_limits_and_onto_the_approach(
    work: dict[str, Path], make_fake: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    text = work["real"].read_text()
    wild = re.sub(r"movej\(.*\)", "movej([0, 0, 0, 0, 0, 0], a=1000, v=1000)", text, count=1)
    cfg = config_module.load_config(work["config"])
    messages = [p.message for p in inspect_script(wild, cfg).problems]
    assert any("joint speed 1000 rad/s" in m for m in messages)
    assert any("joint acceleration 1000" in m for m in messages)
    assert any("movej puts the pen tip" in m for m in messages)
    refused_by_check_and_send(
        edited(work, "movej.script", wild), work, make_fake, capsys, "joint speed"
    )
    # slow and gentle, but to other joints: the pen would not arrive above the start
    joints = re.search(r"movej\(\[([^\]]*)\]", text)
    assert joints is not None
    q = [float(v) for v in joints.group(1).split(",")]
    q[1] += 0.05
    moved = text.replace(joints.group(1), ", ".join(f"{v:.6f}" for v in q), 1)
    problems = inspect_script(moved, cfg).problems
    assert len(problems) == 1 and "movej puts the pen tip" in problems[0].message
    # a second joint move, in a later program, could change the arm's branch mid-drawing
    movej = re.search(r"  movej\(.*\)\n", text)
    assert movej is not None
    second = text.index("def chitrakar_002():")
    tcp_end = text.index("\n", text.index("set_tcp", second)) + 1
    twice = text[:tcp_end] + movej.group(0) + text[tcp_end:]
    problems = inspect_script(twice, cfg).problems
    assert [p.message for p in problems][:1] == ["movej only at the start of the first program"]


def test_every_program_starts_with_the_approach_above_the_paper(
    work: dict[str, Path], make_fake: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    lines = work["real"].read_text().splitlines()
    approaches = [i for i, line in enumerate(lines) if "# above the start" in line]
    assert len(approaches) >= 3  # one per program
    for i in (approaches[0], approaches[1]):  # the first program's, and a later one's
        cut = "\n".join(lines[:i] + lines[i + 1 :]) + "\n"
        refused_by_check_and_send(
            edited(work, "no-approach.script", cut),
            work,
            make_fake,
            capsys,
            "does not start with the approach 10 mm above the paper",
        )
    touches = [i for i, line in enumerate(lines) if line.endswith("# touch down")]
    cut = "\n".join(lines[: touches[1]] + lines[touches[1] + 1 :]) + "\n"
    problems = inspect_script(cut, config_module.load_config(work["config"])).problems
    assert [p.message for p in problems] == [
        "program 2 moves the pen 0.000 mm above the paper with no straight touch-down from "
        "the approach"
    ]
    lifts = [i for i, line in enumerate(lines) if line.endswith("# lift")]
    cut = "\n".join(lines[: lifts[0]] + lines[lifts[0] + 1 :]) + "\n"
    problems = inspect_script(cut, config_module.load_config(work["config"])).problems
    assert any("does not end by lifting the pen" in p.message for p in problems)


def test_every_pose_must_be_reachable_on_the_joint_moves_branch(work: dict[str, Path]) -> None:
    cfg = config_module.load_config(work["config"])
    lines = work["real"].read_text().splitlines()
    i = next(k for k, line in enumerate(lines) if line.strip().startswith("movep(")) + 20
    # a far corner of the sheet: inside the sheet box, but not on the way the arm draws
    lines[i] = re.sub(r"p\[[^,]+, [^,]+,", "p[0.740000, 0.490000,", lines[i])
    problems = inspect_script("\n".join(lines) + "\n", cfg).problems
    assert len(problems) == 1 and problems[0].line == i + 1
    assert "the arm cannot draw this as written: point" in problems[0].message
    assert "(0.740, 0.490, 0.000) m needs a jump" in problems[0].message
    assert inspect_script("\n".join(lines) + "\n", cfg, kinematics=False).problems == []


def test_a_script_without_programs_is_refused(
    work: dict[str, Path], make_fake: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    for text in ("", "# only a comment\n"):
        refused_by_check_and_send(
            edited(work, "empty.script", text), work, make_fake, capsys, "no program"
        )


def test_tool_speeds_within_the_configured_ones_with_the_stated_tolerance(
    work: dict[str, Path],
) -> None:
    cfg = config_module.load_config(work["config"])
    text = work["real"].read_text()
    first = re.search(r"movep\(.*v=([0-9.]+), r=", text)
    assert first is not None

    def with_speed(v: str) -> list[str]:
        at = first.start(1)
        changed = text[:at] + v + text[first.end(1) :]
        return [p.message for p in inspect_script(changed, cfg).problems]

    # speed 0.25 m/s; written with 4 decimals, allowed up to 0.25 x 1.001 + 0.00005
    assert with_speed("0.2502") == []
    assert with_speed("0.2504") == ["speed 0.2504 m/s above motion.speed = 0.25 m/s"]
    assert with_speed("0.9") == ["speed 0.9 m/s above motion.speed = 0.25 m/s"]
    touch = text.replace("v=0.0200)  # touch down", "v=0.2000)  # touch down", 1)
    assert [p.message for p in inspect_script(touch, cfg).problems] == [
        "speed 0.2 m/s above motion.approach_speed = 0.02 m/s"
    ]
    accel = text.replace("a=1.2000, v=", "a=3.0000, v=", 1)
    assert [p.message for p in inspect_script(accel, cfg).problems] == [
        "acceleration 3 m/s^2 above motion.acceleration = 1.2 m/s^2"
    ]
    # the same script held to a slower configuration than it was planned with
    slow = config_module.load_config(work["config"], motion={"speed": 0.1})
    assert any("above motion.speed = 0.1" in p.message for p in inspect_script(text, slow).problems)


def test_plan_refuses_configuration_beyond_the_limits(
    work: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    fast = work["dir"] / "fast.toml"
    fast.write_text("[motion]\njoint_speed = 1e6\n")
    target = work["dir"] / "fast.script"
    code, _, err = run(["plan", str(work["curve"]), "-c", str(fast), "-o", str(target)], capsys)
    assert code == 2 and "motion.joint_speed" in one_line_error(err)
    assert not target.exists()


# --- 2. --dry-run decides from the poses -------------------------------------------------------


def test_dry_run_is_decided_from_the_poses_not_from_a_comment(
    work: dict[str, Path], make_fake: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    pen_down = work["real"].read_text()
    disguised = edited(
        work, "disguised.script", pen_down.replace("\n", "\n  # (dry run, pen up)\n", 1)
    )
    fake = make_fake()
    code, _, err = run(send_args(disguised, fake, work["config"], "--dry-run"), capsys)
    assert code == 2 and "not a dry run" in one_line_error(err) and "0.0 mm above" in err
    assert fake.programs == [] and fake.commands == []
    # a real dry run without the comment is still one
    plain = edited(
        work, "plain-dry.script", work["dry"].read_text().replace("(dry run, pen up)", "")
    )
    fake = make_fake(run_polls=1)
    code, out, err = run(send_args(plain, fake, work["config"], "--dry-run"), capsys)
    assert code == 0, err
    assert f"done: {len(fake.programs)}/{len(fake.programs)}" in out and len(fake.programs) >= 3


# --- 3. the dashboard connection lost mid-drawing ----------------------------------------------


def test_dashboard_lost_mid_drawing_reconnects_and_stops(make_fake: Any) -> None:
    fake = make_fake(run_polls=50, dashboard_lost=(0, 3))
    programs = ['def a():\n  textmsg("a")\nend\n', 'def b():\n  textmsg("b")\nend\n']
    with pytest.raises(RobotError) as info:
        send_programs(
            programs,
            "127.0.0.1",
            port=fake.secondary_port,
            dashboard_port=fake.dashboard_port,
            **FAST,
        )
    message = str(info.value)
    assert "closed the connection" in message and "the robot was stopped (stop sent)" in message
    assert "\n" not in message
    assert "stop" in fake.commands and fake.state == "STOPPED" and len(fake.programs) == 1


def test_dashboard_gone_says_the_arm_may_still_be_moving(make_fake: Any) -> None:
    fake = make_fake(run_polls=50, dashboard_lost=(0, 3), dashboard_returns=False)
    t0 = time.monotonic()
    with pytest.raises(RobotError) as info:
        send_programs(
            ['def a():\n  textmsg("a")\nend\n'],
            "127.0.0.1",
            port=fake.secondary_port,
            dashboard_port=fake.dashboard_port,
            stop_timeout=0.6,
            **FAST,
        )
    took = time.monotonic() - t0
    message = str(info.value)
    assert "could not stop the robot" in message and "THE ARM MAY STILL BE MOVING" in message
    assert "attempt(s) in 0.6 s" in message and "\n" not in message
    assert took < 2.0  # bounded: the stop is retried for stop_timeout, then given up
    assert fake.state == "PLAYING" and "stop" not in fake.commands


def test_cli_reports_a_lost_dashboard_with_exit_status_3(
    work: dict[str, Path], make_fake: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    fake = make_fake(run_polls=50, dashboard_lost=(1, 2))
    code, _, err = run(send_args(work["real"], fake, work["config"]), capsys)
    line = err.strip().splitlines()[-1]
    assert code == 3 and line.startswith("chitrakar: error: ") and "robot was stopped" in line
    assert len(fake.programs) == 2 and fake.state == "STOPPED"


# --- 4. SIGTERM and SIGHUP stop the robot ------------------------------------------------------


@pytest.mark.subprocess
@pytest.mark.parametrize("signame", ["SIGTERM", "SIGHUP"])
def test_signals_to_send_stop_the_robot(
    work: dict[str, Path], make_fake: Any, signame: str
) -> None:
    # the first program draws for ever; the one that lifts the pen after the stop runs briefly
    fake = make_fake(run_polls=1, program_polls={0: 1_000_000})
    args = send_args(work["real"], fake, work["config"])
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


# --- 5. an unreadable safety status is unsafe --------------------------------------------------


def test_unparseable_safety_status_before_sending(make_fake: Any) -> None:
    fake = make_fake(safety_reply="OK")
    with pytest.raises(RobotError, match=r"unrecognised answer 'OK' to 'safetystatus'.*unsafe"):
        send_programs(
            ['def a():\n  textmsg("a")\nend\n'],
            "127.0.0.1",
            port=fake.secondary_port,
            dashboard_port=fake.dashboard_port,
            **FAST,
        )
    assert fake.programs == [] and "stop" not in fake.commands


def test_unparseable_safety_status_mid_drawing_stops(make_fake: Any) -> None:
    fake = make_fake(run_polls=50)

    def garble(*_: object) -> None:
        fake.safety_reply = "Safetystatus"  # no colon, no status

    with pytest.raises(RobotError, match=r"unrecognised answer.*at program 1/1.*robot was stopped"):
        send_programs(
            ['def a():\n  textmsg("a")\nend\n'],
            "127.0.0.1",
            port=fake.secondary_port,
            dashboard_port=fake.dashboard_port,
            on_progress=garble,
            **FAST,
        )
    assert "stop" in fake.commands and fake.state == "STOPPED"


def test_unparseable_program_state_is_not_the_end_of_a_program(make_fake: Any) -> None:
    fake = make_fake(run_polls=50)

    def garble(*_: object) -> None:
        fake.state_reply = "OK"

    with pytest.raises(RobotError, match=r"unrecognised answer 'OK' to 'programState'"):
        send_programs(
            ['def a():\n  textmsg("a")\nend\n', 'def b():\n  textmsg("b")\nend\n'],
            "127.0.0.1",
            port=fake.secondary_port,
            dashboard_port=fake.dashboard_port,
            on_progress=garble,
            stop_timeout=0.3,
            **FAST,
        )
    assert len(fake.programs) == 1  # the second one is not sent over a running first one


def test_no_safety_information_at_all_is_unsafe(make_fake: Any) -> None:
    # neither safetystatus nor safetymode, and a secondary stream without robot mode data
    fake = make_fake(run_polls=1_000, safety_commands=[])
    with pytest.raises(RobotError, match=r"no safety status from 127\.0\.0\.1.*counts as unsafe"):
        send_programs(
            ['def a():\n  textmsg("a")\nend\n'],
            "127.0.0.1",
            port=fake.secondary_port,
            dashboard_port=fake.dashboard_port,
            **FAST,
        )
    assert "stop" in fake.commands and fake.state == "STOPPED"


# --- 6. plan verifies the curve read from disk -------------------------------------------------


def _swapped() -> list[list[float]]:
    v = wobbly_ring().tolist()
    v[10], v[11] = v[11], v[10]
    return v


@pytest.mark.parametrize(
    ("case", "vertices", "message"),
    [
        ("bowtie", [[50, 50], [250, 250], [250, 50], [50, 250]], "not a simple closed ring"),
        ("two swapped vertices", _swapped(), "not a simple closed ring"),
        ("two vertices", [[50, 50], [250, 250]], "at least 3 vertices"),
        ("three collinear", [[50, 50], [150, 150], [250, 250]], "not a simple closed ring"),
        ("NaN vertex", [[50, 50], [250, 50], [math.nan, 250]], "vertex 2 of the curve is not"),
        ("not pairs", [[50, 50, 1], [250, 50, 1], [50, 250, 1]], "must be \\[x, y\\] pairs"),
    ],
)
def test_plan_refuses_a_curve_that_is_not_a_simple_ring(
    case: str,
    vertices: list[list[float]],
    message: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    curve = write_curve(tmp_path / "curve.json", vertices)
    for fmt in ("urscript", "svg"):
        target = tmp_path / f"draw.{fmt}"
        code, _, err = run(["plan", str(curve), "-f", fmt, "-o", str(target)], capsys)
        assert code == 2 and re.search(message, one_line_error(err)), (case, err)
        assert not target.exists()


def test_plan_drawing_verifies_its_input() -> None:
    from chitrakar.machine.job import plan_drawing

    cfg = config_module.load_config()
    with pytest.raises(GeometryError, match=r"Self-intersection"):
        plan_drawing(np.array([[50, 50], [250, 250], [250, 50], [50, 250]]), 300, 300, cfg)


# --- 7. ports and configuration keys -----------------------------------------------------------


@pytest.mark.parametrize("option", ["--port", "--dashboard-port"])
@pytest.mark.parametrize("value", ["70000", "0", "-1"])
def test_send_port_out_of_range_is_refused(
    work: dict[str, Path], option: str, value: str, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["send", str(work["dry"]), "--host", "127.0.0.1", option, value]
    code, _, err = run(args, capsys)
    assert code == 2 and "1<=x<=65535" in one_line_error(err)


def test_serve_port_range_and_port_zero(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from chitrakar.web.server import open_server

    code, _, err = run(["serve", "--port", "70000", "--data", str(tmp_path)], capsys)
    assert code == 2 and "0<=x<=65535" in one_line_error(err)
    with pytest.raises(ParameterError, match="port must be from 0"):
        open_server("127.0.0.1", 70000, tmp_path)
    bound = open_server("127.0.0.1", 0, tmp_path)  # as documented: 0 means a free port
    try:
        assert 1 <= bound.port <= 65535 and bound.sock.getsockname()[1] == bound.port
        assert bound.url == f"http://127.0.0.1:{bound.port}/"
    finally:
        bound.sock.close()


@pytest.mark.parametrize("port", [70000, 0, -1, True, 3.0])
def test_library_ports_are_range_checked(port: object) -> None:
    with pytest.raises(ParameterError, match="port must be a port number from 1 to 65535"):
        send_programs(['def a():\n  textmsg("a")\nend\n'], "127.0.0.1", port=port)  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="dashboard_port must be"):
        send_programs(['def a():\n  textmsg("a")\nend\n'], "127.0.0.1", dashboard_port=port)  # type: ignore[arg-type]


def test_camera_url_port_out_of_range() -> None:
    from chitrakar.errors import CameraError
    from chitrakar.photo.camera import grab_frame

    for url in ("http://127.0.0.1:70000/snap.jpg", "http://127.0.0.1:0/snap.jpg"):
        with pytest.raises(CameraError, match="port") as info:
            grab_frame(url)
        assert info.value.exit_code == 2


CONFIG_CASES = {
    "[drawing]\nmargin = '-1mm'\n": "drawing.margin",
    "[drawing]\nmin_step = '-0.1mm'\n": "drawing.min_step",
    "[drawing]\ntolerance = -0.001\n": "drawing.tolerance",
    "[drawing]\nsize = '1e-9mm'\n": "drawing.size",
    "[drawing]\nposition = 'left'\n": "drawing.position",
    "[drawing]\nposition = ['600mm', '500mm']\n": "drawing.position",
    "[motion]\nspeed = 50\n": "motion.speed",
    "[motion]\nspeed = 'fast'\n": "motion.speed",
    "[motion]\nacceleration = 0\n": "motion.acceleration",
    "[motion]\nacceleration = nan\n": "motion.acceleration",
    "[motion]\ncornering = '-0.2mm'\n": "motion.cornering",
    "[motion]\nblend = '-1mm'\n": "motion.blend",
    "[motion]\npen_up = 0\n": "motion.pen_up",
    "[motion]\npen_up = 1\n": "motion.pen_up",
    "[motion]\napproach_speed = 0\n": "motion.approach_speed",
    "[motion]\ntravel_speed = 2\n": "motion.travel_speed",
    "[motion]\njoint_speed = 1e6\n": "motion.joint_speed",
    "[tool]\ntcp = [0, 0, 0.15]\n": "tool.tcp",
    "[tool]\ntcp = [0, 0, inf, 0, 0, 0]\n": "tool.tcp",
    "[tool]\norientation = ['down', 0, 0]\n": "tool.orientation",
    "[sheet]\nx_axis = [0, 0, 0]\n": "sheet.x_axis",
    "[sheet]\nwidth = '-5mm'\n": "sheet.width",
    "[sheet]\norigin = [0, 0]\n": "sheet.origin",
    "[robot]\nmax_moves = 1e9\n": "robot.max_moves",
    "[robot]\nmax_moves = 5\n": "robot.max_moves",
    "[robot]\nport = 70000\n": "robot.port",
    "[robot]\nport = 3.5\n": "robot.port",
    "[robot]\ndashboard_port = 0\n": "robot.dashboard_port",
    "[robot]\nhost = 5\n": "robot.host",
}


@pytest.mark.parametrize("text", list(CONFIG_CASES))
def test_every_config_key_is_validated_by_name(text: str, tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        config_module.load_config(path)
    assert CONFIG_CASES[text] in str(info.value) and "\n" not in str(info.value)


def test_unknown_override_keys_are_named() -> None:
    with pytest.raises(ConfigError, match=r"unknown key\(s\) in \[motion\]: \['sped'\]"):
        config_module.load_config(motion={"sped": 0.1})
    with pytest.raises(ConfigError, match="unknown configuration section 'colour'"):
        config_module.load_config(colour={"x": 1})


# --- 14. exit statuses -------------------------------------------------------------------------


def test_exit_statuses_are_documented_in_help(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(["--help"], capsys)
    assert code == 0 and "Exit status" in out
    for status in ("2  usage or input error", "3  robot, camera or network", "4  drawing"):
        assert status in out


def test_robot_and_camera_failures_exit_3(
    work: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        free = probe.getsockname()[1]
    args = ["send", str(work["dry"]), "-c", str(work["config"]), "--host", "127.0.0.1"]
    code, _, err = run([*args, "--dashboard-port", str(free)], capsys)
    assert code == 3 and "refused the connection" in one_line_error(err)
    photo = work["dir"] / "photo.jpg"
    code, _, err = run(["capture", f"http://127.0.0.1:{free}/snap.jpg", "-o", str(photo)], capsys)
    assert code == 3 and "refused" in one_line_error(err)
    assert not photo.exists()
    code, _, err = run(["capture", "ftp://camera/", "-o", str(photo)], capsys)
    assert code == 2 and "unknown camera" in one_line_error(err)


def test_ctrl_c_in_send_stops_and_exits_4(
    work: dict[str, Path], make_fake: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    fake = make_fake(run_polls=1, program_polls={0: 1_000_000})  # the pen lift: brief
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
        code, _, err = run(send_args(work["real"], fake, work["config"]), capsys)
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


def test_split_programs_matches_what_the_check_counts(work: dict[str, Path]) -> None:
    text = work["real"].read_text()
    cfg = config_module.load_config(work["config"])
    assert len(split_programs(text)) == inspect_script(text, cfg).programs
