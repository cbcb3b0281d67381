"""The Studio's robot (routes/robot.py, web/robot.py) through FastAPI's TestClient: a chosen
variant sent to a loopback fake UR controller, paused, played, stopped and resumed, and stopped
when the server shuts down."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from _harness import LOCAL, copy_of, wait_until
from fake_ur import FakeUR
from fastapi.testclient import TestClient

from chitrakar.web import create_app


def write_config(path: Path, fake: FakeUR) -> Path:
    path.write_text(
        f'[robot]\nhost = "127.0.0.1"\nport = {fake.secondary_port}\n'
        f"dashboard_port = {fake.dashboard_port}\n"
    )
    return path


def wait_robot(client: TestClient, states: set[str], timeout: float = 10.0) -> dict[str, Any]:
    seen: list[dict[str, Any]] = []

    def reached() -> bool:
        seen.append(client.get("/api/robot").json())
        return seen[-1]["state"] in states

    wait_until(reached, timeout, f"the robot's state to be one of {sorted(states)}")
    return dict(seen[-1])


def wait_first_program(fake: FakeUR, timeout: float = 5.0) -> None:
    wait_until(fake.program_arrived.is_set, timeout, "the first program at the robot")


@pytest.mark.slow
def test_pause_play_and_resume_on_the_robot(
    data_dir: Path, chosen_job: str, tmp_path: Path, make_fake_ur: Any
) -> None:
    import json

    fake = make_fake_ur(run_polls=3, program_polls={1: 10**9})  # the second runs until stopped
    try:
        config = write_config(tmp_path / "robot.toml", fake)
        data = copy_of(data_dir, tmp_path)
        app = create_app(data, config_path=config, robot_poll_interval=0.01)
        with TestClient(app, base_url=LOCAL) as robot:
            assert robot.post("/api/robot/pause").status_code == 409  # nothing drawn yet
            robot.post("/api/robot/send", json={"job": chosen_job, "confirm": True})
            wait_until(lambda: len(fake.programs) >= 2, 5, "the second program at the robot")
            assert robot.post("/api/robot/pause").status_code == 200
            wait_until(lambda: robot.get("/api/robot").json()["paused"], 5, "the Studio paused")
            assert fake.state == "PAUSED" and "pause" in fake.commands
            robot.post("/api/robot/play")
            wait_until(lambda: fake.state == "PLAYING", 5, "the robot playing again")
            assert "play" in fake.commands
            robot.post("/api/robot/stop")
            stopped = wait_robot(robot, {"stopped", "error", "done"})
            assert stopped["state"] == "stopped" and stopped["completed"] == 1, stopped
            state_file = data / "jobs" / chosen_job / "variant-02" / "draw.session.json"
            saved = json.loads(state_file.read_text())
            assert saved["status"] == "stopped" and saved["acknowledged"] == stopped["move"] > 0
            fake.program_polls = {}
            sent_before = len(fake.programs)
            robot.post("/api/robot/send", json={"job": chosen_job, "confirm": True, "resume": True})
            done = wait_robot(robot, {"done", "error"})
            assert done["state"] == "done" and done["resumed"] is True, done
            resumed = fake.programs[sent_before].decode()
            assert f"resume at vertex {saved['acknowledged']}" in resumed
    finally:
        fake.close()


@pytest.mark.slow
def test_send_to_a_fake_robot(
    data_dir: Path, chosen_job: str, tmp_path: Path, client: TestClient, make_fake_ur: Any
) -> None:
    fake = make_fake_ur(run_polls=2)
    try:
        config = write_config(tmp_path / "robot.toml", fake)
        app = create_app(copy_of(data_dir, tmp_path), config_path=config, robot_poll_interval=0.01)
        with TestClient(app, base_url=LOCAL) as robot:
            info = robot.get("/api/info").json()
            assert info["robot"] == {"configured": True, "host": "127.0.0.1"}
            refused = robot.post("/api/robot/send", json={"job": chosen_job})
            assert refused.status_code == 422 and "confirm" in refused.json()["detail"]
            status = robot.post("/api/robot/send", json={"job": chosen_job, "confirm": True})
            assert status.status_code == 200, status.text
            assert status.json()["variant"] == 2
            done = wait_robot(robot, {"done", "error", "stopped"})
            assert done["state"] == "done", done
            script = client.get(f"/api/jobs/{chosen_job}/variants/2/download/urscript").text
            assert b"".join(fake.programs) == script.encode()
            assert done["completed"] == done["programs"] == len(fake.programs) >= 2
            assert "stop" not in fake.commands
    finally:
        fake.close()


@pytest.mark.slow
def test_stop_stops_the_robot(
    data_dir: Path, chosen_job: str, tmp_path: Path, make_fake_ur: Any
) -> None:
    fake = make_fake_ur(run_polls=2, program_polls={0: 10**9})  # the first runs until stopped
    try:
        config = write_config(tmp_path / "robot.toml", fake)
        app = create_app(copy_of(data_dir, tmp_path), config_path=config, robot_poll_interval=0.01)
        with TestClient(app, base_url=LOCAL) as robot:
            robot.post("/api/robot/send", json={"job": chosen_job, "confirm": True})
            wait_first_program(fake)
            busy = robot.post("/api/robot/send", json={"job": chosen_job, "confirm": True})
            assert busy.status_code == 409 and "already drawing" in busy.json()["detail"]
            assert robot.post("/api/robot/stop").json()["state"] in ("stopping", "stopped")
            status = wait_robot(robot, {"stopped", "error", "done"})
            assert status["state"] == "stopped" and status["completed"] == 0, status
            # stopped, then the pen lifted where it stood by a program of one move
            assert "stop" in fake.commands and len(fake.programs) == 2
            assert fake.programs[1].startswith(b"def chitrakar_lift():")
    finally:
        fake.close()


@pytest.mark.slow
def test_shutdown_stops_a_drawing(
    data_dir: Path, chosen_job: str, tmp_path: Path, make_fake_ur: Any
) -> None:
    fake = make_fake_ur(run_polls=2, program_polls={0: 10**9})
    try:
        config = write_config(tmp_path / "robot.toml", fake)
        app = create_app(copy_of(data_dir, tmp_path), config_path=config, robot_poll_interval=0.01)
        with TestClient(app, base_url=LOCAL) as robot:
            robot.post("/api/robot/send", json={"job": chosen_job, "confirm": True})
            wait_first_program(fake)
        assert "stop" in fake.commands  # the server went away: the robot must not draw on
    finally:
        fake.close()
