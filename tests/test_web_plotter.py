"""The Studio's GRBL plotter (web/plotter.py, through routes/robot.py) with FastAPI's TestClient:
the chosen variant's G-code streamed to a fake GRBL on a pseudo-terminal (or, through a
pyserial ``socket://`` URL, on a TCP port of 127.0.0.1), held, started again and stopped with
the pen lifted; the device a send names is the device that draws, and one device's plan is
never drawn on another."""

from __future__ import annotations

import os
import select
import socket
import threading
import tty
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from _harness import (
    LOCAL,
    assert_drawn_once,
    finished_job,
    pen_down_segments,
    robot_config,
    robot_toml,
    sheet_of,
    wait_until,
)
from fake_grbl import FakeGrbl
from fake_ur import FakeUR
from fastapi.testclient import TestClient

from chitrakar.devices.grbl import gcode_lines
from chitrakar.devices.session_state import PLOT_FORMAT
from chitrakar.web import create_app
from chitrakar.web.queue import read_state

#: The set-up the page names for the plotter: its device, paper and orientation.
PLOTTER = {"device": "grbl-servo", "paper": "a4", "orientation": "portrait"}


def plotter_config(path: Path, port: str, robot: FakeUR | None = None) -> Path:
    text = f'[plotter]\nport = "{port}"\ntimeout = 2.0\n'
    if robot is not None:
        text += robot_toml(robot)
    path.write_text(text)
    return path


def plan_of(client: TestClient, job: str, variant: int, setup: dict[str, str]) -> dict[str, Any]:
    answer = client.get(f"/api/jobs/{job}/variants/{variant}/plan", params=setup)
    assert answer.status_code == 200, answer.text
    return dict(answer.json())


def send(client: TestClient, job: str, variant: int, setup: dict[str, str], **extra: Any) -> Any:
    """``POST /api/robot/send`` as the page sends it: the device shown and its plan's digest."""
    digest = plan_of(client, job, variant, setup)["digest"]
    body = {"job": job, "variant": variant, "plan": digest, "confirm": True, **setup, **extra}
    return client.post("/api/robot/send", json=body)


def wait_plotter(client: TestClient, states: set[str], timeout: float = 20.0) -> dict[str, Any]:
    seen: list[dict[str, Any]] = []

    def reached() -> bool:
        seen.append(client.get("/api/robot").json())
        return seen[-1]["state"] in states

    wait_until(reached, timeout, f"the plotter's state to be one of {sorted(states)}")
    return dict(seen[-1])


def wait_line(client: TestClient, line: int, timeout: float = 20.0) -> dict[str, Any]:
    """The plotter's status once ``line`` lines are drawn (run to their end)."""
    seen: list[dict[str, Any]] = []

    def reached() -> bool:
        seen.append(client.get("/api/robot").json())
        return int(seen[-1].get("line") or 0) >= line

    wait_until(reached, timeout, f"{line} lines drawn on the plotter")
    return dict(seen[-1])


@pytest.fixture
def job(tmp_path: Path) -> str:
    """A finished job, variant 1 chosen (no pipeline: small rings)."""
    return finished_job(tmp_path / "data", 1, chosen=1)


@pytest.fixture
def slow_grbl(make_fake_grbl: Callable[..., FakeGrbl]) -> FakeGrbl:
    """A fake GRBL that takes 30 ms a line: a few seconds a drawing, time to hold and stop it."""
    return make_fake_grbl(line_time=0.03)


@pytest.fixture
def plotting(tmp_path: Path, job: str, slow_grbl: FakeGrbl) -> Iterator[TestClient]:
    config = plotter_config(tmp_path / "plotter.toml", slow_grbl.port)
    with TestClient(create_app(tmp_path / "data", config_path=config), base_url=LOCAL) as client:
        yield client


class SocketBridge:
    """A TCP port on 127.0.0.1 relaying bytes to and from a pty (the fake GRBL's port): the
    plotter behind a serial-to-network bridge, reached with pyserial's ``socket://`` URL."""

    def __init__(self, tty_path: str) -> None:
        self.tty_path = tty_path
        self.server = socket.create_server(("127.0.0.1", 0))
        self.server.settimeout(0.05)
        self.url = f"socket://127.0.0.1:{self.server.getsockname()[1]}"
        self.connections = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self.server.accept()
            except (TimeoutError, OSError):
                continue
            self.connections += 1
            fd = os.open(self.tty_path, os.O_RDWR | os.O_NOCTTY)
            tty.setraw(fd)
            try:
                while not self._stop.is_set():
                    ready, _, _ = select.select([conn, fd], [], [], 0.05)
                    if conn in ready:
                        data = conn.recv(4096)
                        if not data:
                            break
                        os.write(fd, data)
                    if fd in ready:
                        conn.sendall(os.read(fd, 4096))
            finally:
                os.close(fd)
                conn.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.server.close()


def test_the_plotter_draws_the_gcode_of_its_own_plan(
    tmp_path: Path, job: str, make_fake_grbl: Callable[..., FakeGrbl]
) -> None:
    fake = make_fake_grbl()
    config = plotter_config(tmp_path / "plotter.toml", fake.port)
    with TestClient(create_app(tmp_path / "data", config_path=config), base_url=LOCAL) as client:
        info = client.get("/api/info").json()
        assert info["plotter"] == {
            "configured": True,
            "device": "grbl-servo",
            "label": "GRBL pen plotter, servo pen lift",
            "port": fake.port,
        }
        # no robot here: the pages follow the plotter from the start
        idle = client.get("/api/robot").json()
        assert idle["kind"] == "plotter" and idle["state"] == "idle" and idle["configured"]
        started = send(client, job, 1, PLOTTER)
        assert started.status_code == 200, started.text
        assert started.json()["device"] == "grbl-servo" and started.json()["state"] == "sending"
        done = wait_plotter(client, {"done", "error", "stopped"})
        assert done["state"] == "done", done
        # what `chitrakar plan -f gcode` writes for that set-up, every line once, in order
        gcode = client.get(f"/api/jobs/{job}/variants/1/download/gcode", params=PLOTTER).text
        assert fake.received == gcode_lines(gcode)
        assert not fake.overflow and not fake.pen_down
        assert done["line"] == done["lines"] == len(fake.received) and done["left_s"] == 0.0
        assert done["move"] == done["moves"] > 100 and done["kind"] == "plotter"
        # the pushed status says the same, and which device
        _, pushed = client.app.state.studio.robot.feed.latest()  # type: ignore[attr-defined]
        assert pushed["state"] == "done" and pushed["device_label"].startswith("GRBL pen plotter")


def test_the_plotters_preview_clock_ends_at_its_planned_time(
    plotting: TestClient, job: str
) -> None:
    # the plotter's plan (the Drawing panel's when no robot is configured, and the downloads')
    # holds the pen at the start (the travel there, the pen lowered) and at the end (lifted,
    # the travel back): its preview's clock ends at the time the downloads say
    plan = plan_of(plotting, job, 1, PLOTTER)
    preview = plan["preview"]
    t, held, path = preview["t"], preview["held"], preview["path_mm"]
    assert plan["device"] == "grbl-servo" and plan["sheet_mm"] == [210.0, 297.0]
    assert held == [0, len(path) - 1] and len(t) == len(path) + 2
    assert t[-1] == pytest.approx(plan["planned_s"], abs=1e-3)
    assert plan["planned_s"] > plan["drawing_s"] + 1
    assert t[1] - t[0] + t[-1] - t[-2] == pytest.approx(plan["planned_s"] - plan["drawing_s"], 1e-3)
    # the robot's plan (not drawn here) is another: the panel must not show it
    robot = plan_of(plotting, job, 1, {})
    assert robot["device"] == "ur5" and robot["planned_s"] != plan["planned_s"]


def test_the_plotters_status_names_the_plan_it_draws(
    tmp_path: Path, job: str, make_fake_grbl: Callable[..., FakeGrbl]
) -> None:
    # the display draws the plan the status names and places the pen by its vertex in it: the
    # plotter's on the paper and size the page chose (here 40 mm, of another vertex count than
    # the robot's plan at the job's 150 mm, which the display drew whatever drew)
    fake = make_fake_grbl()
    config = plotter_config(tmp_path / "plotter.toml", fake.port)
    setup = {**PLOTTER, "size": "40mm"}
    with TestClient(create_app(tmp_path / "data", config_path=config), base_url=LOCAL) as client:
        started = send(client, job, 1, setup)
        assert started.status_code == 200, started.text
        assert started.json()["setup"] == setup
        done = wait_plotter(client, {"done", "error", "stopped"})
        assert done["state"] == "done" and done["setup"] == setup, done
        plan = plan_of(client, job, 1, done["setup"])
        path = plan["preview"]["path_mm"]
        assert done["plan"] == plan["digest"] and done["size_mm"] == plan["size_mm"] == [40, 40]
        assert done["move"] == done["moves"] == len(path) - 1
        robot = plan_of(client, job, 1, {})
        assert robot["digest"] != done["plan"]
        assert len(robot["preview"]["path_mm"]) > len(path)  # the old display's pen: elsewhere
        assert done["planned_s"] == pytest.approx(plan["planned_s"])


def test_a_plotter_drawing_holds_starts_again_and_stops_with_the_pen_lifted(
    plotting: TestClient, job: str, slow_grbl: FakeGrbl
) -> None:
    client, fake = plotting, slow_grbl
    assert client.post("/api/robot/pause").status_code == 409  # nothing drawn yet
    assert send(client, job, 1, PLOTTER).status_code == 200
    # "line": the lines run to their end, read from where the machine reports it is
    progress = wait_line(client, 1)
    assert progress["state"] == "sending" and 0 < progress["line"] < progress["lines"]
    assert 0 < progress["left_s"] < progress["planned_s"]
    # pause: a feed hold (!), nothing executed while held, the time left holds still
    assert client.post("/api/robot/pause").status_code == 200
    wait_until(fake.hold_at_rest.is_set, 10, "the hold to bring the plotter to rest")
    wait_until(lambda: client.get("/api/robot").json()["paused"], 10, "the Studio paused")
    held = client.get("/api/robot").json()
    executed = len(fake.received)
    asked = fake.status_queries
    wait_until(lambda: fake.status_queries >= asked + 3, 10, "3 status reports while held")
    still = client.get("/api/robot").json()
    assert len(fake.received) == executed and still["left_s"] == held["left_s"]
    assert fake.holds == 1 and fake.state == "Hold"
    # play: a cycle start (~)
    assert client.post("/api/robot/play").status_code == 200
    wait_until(lambda: fake.resumes == 1, 10, "the cycle start")
    wait_until(lambda: len(fake.received) > executed + 5, 10, "the drawing going on")
    wait_until(lambda: not client.get("/api/robot").json()["paused"], 10, "the Studio playing")
    # stop: hold, reset at rest, the profile's pen-up command; no alarm
    stopping = client.post("/api/robot/stop").json()
    assert stopping["state"] in ("stopping", "stopped")
    stopped = wait_plotter(client, {"stopped", "done", "error"})
    assert stopped["state"] == "stopped" and stopped["pen_up"] is True, stopped
    assert "M3 S0" in fake.received[-2:] and not fake.pen_down and not fake.alarm
    assert 0 < stopped["line"] < stopped["lines"] and stopped["resumable"] is True


def test_a_plotter_is_reached_through_a_pyserial_url(
    tmp_path: Path, job: str, make_fake_grbl: Callable[..., FakeGrbl]
) -> None:
    fake = make_fake_grbl()
    bridge = SocketBridge(fake.port)
    try:
        config = plotter_config(tmp_path / "plotter.toml", bridge.url)
        app = create_app(tmp_path / "data", config_path=config)
        with TestClient(app, base_url=LOCAL) as client:
            assert client.get("/api/info").json()["plotter"]["port"] == bridge.url
            assert send(client, job, 1, PLOTTER).status_code == 200
            done = wait_plotter(client, {"done", "error", "stopped"})
            assert done["state"] == "done", done
            assert bridge.connections == 1 and len(fake.received) == done["lines"]
    finally:
        bridge.close()


def test_an_unreachable_plotter_is_an_error_on_the_page_not_a_hang(
    tmp_path: Path, job: str
) -> None:
    config = plotter_config(tmp_path / "plotter.toml", "/dev/chitrakar-no-such-port")
    with TestClient(create_app(tmp_path / "data", config_path=config), base_url=LOCAL) as client:
        assert send(client, job, 1, PLOTTER).status_code == 200
        failed = wait_plotter(client, {"error", "done", "stopped"})
        assert failed["state"] == "error"
        assert (
            "cannot open the plotter's serial port /dev/chitrakar-no-such-port" in failed["error"]
        )


def test_the_server_shutting_down_stops_the_plotter_with_the_pen_lifted(
    tmp_path: Path, job: str, slow_grbl: FakeGrbl
) -> None:
    config = plotter_config(tmp_path / "plotter.toml", slow_grbl.port)
    with TestClient(create_app(tmp_path / "data", config_path=config), base_url=LOCAL) as client:
        assert send(client, job, 1, PLOTTER).status_code == 200
        wait_until(lambda: len(slow_grbl.received) >= 10, 10, "10 lines at the plotter")
        # and the job it draws is not deleted under it
        busy = client.delete(f"/api/jobs/{job}")
        assert busy.status_code == 409 and "plotter is drawing variant 1" in busy.json()["detail"]
    assert "M3 S0" in slow_grbl.received[-2:] and not slow_grbl.pen_down
    assert len(slow_grbl.received) < 100  # stopped, not drawn to the end


# the booth's rules on the plotter: a session per variant, resumed where it stopped


def stop_midway(
    client: TestClient,
    job: str,
    variant: int = 1,
    line: int = 30,
    setup: dict[str, str] = PLOTTER,
) -> dict[str, Any]:
    """Send the variant to the plotter (planned for ``setup``), stop it once ``line`` lines
    are drawn: its status."""
    answer = send(client, job, variant, setup)
    assert answer.status_code == 200, answer.text
    wait_line(client, line)
    client.post("/api/robot/stop")
    stopped = wait_plotter(client, {"stopped", "done", "error"})
    assert stopped["state"] == "stopped", stopped
    return stopped


def plot_state(data: Path, job: str, variant: int = 1) -> Path:
    return data / "jobs" / job / f"variant-{variant:02d}" / "plot.session.json"


def test_a_stopped_plotter_drawing_is_resumed_every_segment_drawn_once(
    tmp_path: Path, plotting: TestClient, job: str, slow_grbl: FakeGrbl
) -> None:
    client, fake = plotting, slow_grbl
    gcode = client.get(f"/api/jobs/{job}/variants/1/download/gcode", params=PLOTTER).text
    stopped = stop_midway(client, job)
    # where it stopped, on every page: the line and the move, resumable
    assert 0 < stopped["line"] < stopped["lines"] == len(gcode_lines(gcode))
    assert 0 < stopped["move"] < stopped["moves"] and stopped["resumable"] is True
    assert 0 < stopped["left_s"] < stopped["planned_s"]
    [found] = stopped["unfinished"]
    assert (found["job"], found["variant"], found["device"]) == (job, 1, "plotter")
    assert found["vertex"] == stopped["line"] and found["resumable"]
    assert sheet_of(stopped) == {"job": job, "variant": 1, "state": "unfinished"}
    _, pushed = client.app.state.studio.robot.feed.latest()  # type: ignore[attr-defined]
    assert pushed["resumable"] is True and pushed["line"] == stopped["line"]
    # the plotter's own state file, in lines; never the robot's
    state = read_state(plot_state(tmp_path / "data", job), PLOT_FORMAT)
    assert state is not None and state.status == "stopped"
    assert state.acknowledged == stopped["line"]
    assert not (plot_state(tmp_path / "data", job).with_name("draw.session.json")).exists()
    # resumed: from the state, every segment of the file drawn once, no gap
    resumed = send(client, job, 1, PLOTTER, resume=True)
    assert resumed.status_code == 200, resumed.text
    assert resumed.json()["resumed"] is True and resumed.json()["line"] == stopped["line"]
    done = wait_plotter(client, {"done", "error", "stopped"})
    assert done["state"] == "done" and done["resumable"] is False, done
    assert done["line"] == done["lines"] and done["unfinished"] == []
    assert_drawn_once(fake.drawn(), pen_down_segments(gcode_lines(gcode)))
    assert not fake.pen_down and not fake.alarm
    assert done["drawn"][job]["variant"] == 1
    assert sheet_of(done) == {"job": job, "variant": 1, "state": "drawn"}
    # finished: no resume; drawn already: a fresh drawing needs a new sheet
    again = send(client, job, 1, PLOTTER, resume=True)
    assert again.status_code == 409 and "no drawing to resume (finished)" in again.json()["detail"]
    fresh = send(client, job, 1, PLOTTER)
    assert fresh.status_code == 409 and "was drawn already" in fresh.json()["detail"]


def test_a_fresh_plotter_drawing_over_an_unfinished_one_needs_a_new_sheet(
    tmp_path: Path, plotting: TestClient, job: str, slow_grbl: FakeGrbl
) -> None:
    client, fake = plotting, slow_grbl
    stopped = stop_midway(client, job)
    received = len(fake.received)
    fresh = send(client, job, 1, PLOTTER)
    assert fresh.status_code == 409, fresh.text
    detail = fresh.json()["detail"]
    assert f"stopped at line {stopped['line']:,} of {stopped['lines']:,} on the plotter" in detail
    assert "resume it, or draw it again from the start on a new sheet (new_sheet: true)" in detail
    # another variant over the plotter's used sheet: refused too
    assert client.post(f"/api/jobs/{job}/choose", json={"variant": 2}).status_code == 200
    other = send(client, job, 2, PLOTTER)
    assert other.status_code == 409, other.text
    assert "the sheet on the plotter has job" in other.json()["detail"]
    assert "new_sheet: true" in other.json()["detail"]
    assert len(fake.received) == received  # nothing sent
    # the operator's word: a new sheet is in; variant 1's old state stays (its own sheet)
    assert client.post(f"/api/jobs/{job}/choose", json={"variant": 1}).status_code == 200
    anew = send(client, job, 1, PLOTTER, new_sheet=True)
    assert anew.status_code == 200, anew.text
    assert anew.json()["resumed"] is False and anew.json()["line"] == 0
    done = wait_plotter(client, {"done", "error", "stopped"})
    assert done["state"] == "done", done
    # the old drawing is forgotten once the new one's first line went, not before
    assert done["unfinished"] == []
    assert sheet_of(done) == {"job": job, "variant": 1, "state": "drawn"}
    state = read_state(plot_state(tmp_path / "data", job), PLOT_FORMAT)
    assert state is not None and state.status == "done"


def test_a_new_sheet_the_plotter_never_begins_keeps_the_unfinished_drawing_and_its_set_up(
    tmp_path: Path, plotting: TestClient, job: str, slow_grbl: FakeGrbl
) -> None:
    # "New sheet" removed the unfinished drawing's state and plot.setup.json before the
    # plotter took anything: with the port gone, the drawing was lost, not resumable
    client, fake = plotting, slow_grbl
    stop_midway(client, job)
    folder = tmp_path / "data" / "jobs" / job / "variant-01"
    kept = {p.name: p.read_bytes() for p in folder.glob("plot.*.json")}
    assert len(kept) == 2, kept  # the session's state and its set-up
    fake.close()  # the plotter's port is gone
    anew = send(client, job, 1, PLOTTER, new_sheet=True)
    assert anew.status_code == 200, anew.text
    failed = wait_plotter(client, {"done", "error", "stopped"})
    assert failed["state"] == "error", failed
    assert {p.name: p.read_bytes() for p in folder.glob("plot.*.json")} == kept
    (unfinished,) = failed["unfinished"]
    assert unfinished["job"] == job and unfinished["resumable"] is True, unfinished
    assert unfinished["setup"] is not None


def _cut_off_before_the_first_answer(
    client: TestClient, fake: FakeGrbl, job: str, written: Callable[[], None] = lambda: None
) -> tuple[str, int, dict[str, Any]]:
    """Variant 1 sent to the plotter, its port lost once the first lines are written and
    before GRBL answers any (``written`` is called then), GRBL then running what it took:
    (the G-code, how many lines were written, the failed status)."""
    from chitrakar.devices.grbl import fitting

    gcode = client.get(f"/api/jobs/{job}/variants/1/download/gcode", params=PLOTTER).text
    first = fitting(gcode_lines(gcode), 0)  # the lines written before any answer
    fake.hold_parsing()
    assert send(client, job, 1, PLOTTER).status_code == 200
    wait_until(lambda: fake.waiting == first, 30, "the first lines written")
    written()
    fake.lose_port()
    failed = wait_plotter(client, {"error", "stopped", "done"})
    assert failed["state"] == "error", failed
    fake.release_parsing()  # GRBL runs what it took: the pen comes down
    wait_until(lambda: fake.settled, 30, "GRBL to run the lines it took")
    assert fake.drawn()
    return gcode, first, failed


def test_a_plotter_cut_off_before_its_first_answer_leaves_its_sheet_used(
    tmp_path: Path, plotting: TestClient, job: str, slow_grbl: FakeGrbl
) -> None:
    # GRBL runs the lines written to it before it answers one: the variant's state and the
    # plotter's sheet are marked before the first line goes, and kept when the port is lost
    client, fake = plotting, slow_grbl

    def marked_before_the_first_line() -> None:
        state = read_state(plot_state(tmp_path / "data", job), PLOT_FORMAT)
        assert state is not None and state.status == "running" and state.acknowledged == 0
        assert sheet_of(client.get("/api/robot").json()) == {
            "job": job,
            "variant": 1,
            "state": "drawing",
        }

    _, first, failed = _cut_off_before_the_first_answer(
        client, fake, job, marked_before_the_first_line
    )
    assert sheet_of(failed) == {"job": job, "variant": 1, "state": "unfinished"}
    assert [(u["job"], u["vertex"]) for u in failed["unfinished"]] == [(job, 0)]
    state = read_state(plot_state(tmp_path / "data", job), PLOT_FORMAT)
    assert state is not None and state.status == "failed" and state.sent >= first
    # a fresh drawing of it, or of another variant, over that sheet: refused
    fresh = send(client, job, 1, PLOTTER)
    assert fresh.status_code == 409 and "new sheet (new_sheet: true)" in fresh.json()["detail"]
    assert client.post(f"/api/jobs/{job}/choose", json={"variant": 2}).status_code == 200
    other = send(client, job, 2, PLOTTER)
    assert other.status_code == 409, other.text
    assert "the sheet on the plotter has job" in other.json()["detail"]
    assert len(fake.received) == first


def test_a_plotter_cut_off_before_its_first_answer_is_resumed_each_segment_once(
    tmp_path: Path, job: str, slow_grbl: FakeGrbl
) -> None:
    """Nothing acknowledged, but GRBL ran the lines it took: the resume goes on from where
    GRBL stands, and nothing it ran is drawn again (a resume at line 0 was refused, and the
    sheet put aside for a new one)."""
    fake, data = slow_grbl, tmp_path / "data"
    config = plotter_config(tmp_path / "plotter.toml", fake.port)
    with TestClient(create_app(data, config_path=config), base_url=LOCAL) as client:
        gcode, _, failed = _cut_off_before_the_first_answer(client, fake, job)
        (found,) = failed["unfinished"]
        assert found["vertex"] == 0 and found["resumable"] is True, found
    # plugged in again it is another port: the Studio started again, configured for it
    again = plotter_config(tmp_path / "again.toml", fake.port)
    with TestClient(create_app(data, config_path=again), base_url=LOCAL) as client:
        assert send(client, job, 1, PLOTTER, resume=True).status_code == 200
        done = wait_plotter(client, {"done", "error", "stopped"})
        assert done["state"] == "done", done.get("error")
    assert_drawn_once(fake.drawn(), pen_down_segments(gcode_lines(gcode)))
    assert not fake.pen_down


def test_a_plotter_alarm_leaves_a_drawing_to_resume_once_unlocked(
    plotting: TestClient, job: str, slow_grbl: FakeGrbl
) -> None:
    from chitrakar.devices.grbl import GrblPort

    client, fake = plotting, slow_grbl
    gcode = client.get(f"/api/jobs/{job}/variants/1/download/gcode", params=PLOTTER).text
    assert send(client, job, 1, PLOTTER).status_code == 200
    wait_line(client, 30)
    fake.raise_alarm(1)
    failed = wait_plotter(client, {"error", "stopped", "done"})
    assert failed["state"] == "error" and "ALARM:1" in failed["error"], failed
    assert 0 < failed["line"] < failed["lines"] and failed["resumable"] is True
    assert failed["unfinished"][0]["status"] == "failed"
    # a fresh drawing over it is refused; the operator unlocks the machine, then resumes
    assert send(client, job, 1, PLOTTER).status_code == 409
    port = GrblPort(fake.port, timeout=2.0)
    try:
        port.command("$X")
    finally:
        port.close()
    assert send(client, job, 1, PLOTTER, resume=True).status_code == 200
    done = wait_plotter(client, {"done", "error", "stopped"})
    assert done["state"] == "done", done
    assert_drawn_once(fake.drawn(), pen_down_segments(gcode_lines(gcode)))
    assert not fake.pen_down


def test_an_unfinished_plotter_drawing_is_offered_again_after_a_restart(
    tmp_path: Path, job: str, slow_grbl: FakeGrbl, make_fake_ur: Callable[..., FakeUR]
) -> None:
    fake = slow_grbl
    config = plotter_config(tmp_path / "plotter.toml", fake.port)
    data = tmp_path / "data"
    with TestClient(create_app(data, config_path=config), base_url=LOCAL) as client:
        gcode = client.get(f"/api/jobs/{job}/variants/1/download/gcode", params=PLOTTER).text
        assert send(client, job, 1, PLOTTER).status_code == 200
        wait_line(client, 30)
    # the server went away mid-drawing (it stops the plotter, the pen lifted): its state says
    # where; a new Studio on the same folder finds it and offers it
    state = read_state(plot_state(data, job), PLOT_FORMAT)
    assert state is not None and state.status == "stopped" and 0 < state.acknowledged
    # restarted with a robot too: the pages follow the plotter, whose drawing is the latest;
    # the robot's book does not hold the plotter's drawing (each device its own sheet)
    both = plotter_config(tmp_path / "both.toml", fake.port, make_fake_ur(run_polls=2))
    with TestClient(create_app(data, config_path=both), base_url=LOCAL) as client:
        robot = client.app.state.studio.robot.status()  # type: ignore[attr-defined]
        assert robot["unfinished"] == [] and robot["sheet"] is None
        shown = client.get("/api/robot").json()
        assert shown["kind"] == "plotter" and shown["state"] == "stopped", shown
        assert (shown["job"], shown["variant"]) == (job, 1) and shown["resumable"] is True
        assert shown["line"] == state.acknowledged and shown["restored"] is True
        assert [u["job"] for u in shown["unfinished"]] == [job]
        assert sheet_of(shown) == {"job": job, "variant": 1, "state": "unfinished"}
        fresh = send(client, job, 1, PLOTTER)
        assert fresh.status_code == 409 and "resume it" in fresh.json()["detail"]
        assert send(client, job, 1, PLOTTER, resume=True).status_code == 200
        done = wait_plotter(client, {"done", "error", "stopped"})
        assert done["state"] == "done", done
    assert_drawn_once(fake.drawn(), pen_down_segments(gcode_lines(gcode)))
    assert not fake.pen_down


def test_a_plotter_drawing_restored_after_a_restart_keeps_its_paper_and_size(
    tmp_path: Path, job: str, slow_grbl: FakeGrbl
) -> None:
    """The set-up a plotter's drawing was planned for (here A3 landscape at 60 mm, not the
    plotter's A4 at the job's size) is kept with its session: after a restart its status names
    that plan, and the vertex it stopped at in it once planned again; it is resumed with that
    set-up only, on that device only, and draws the rest, every segment once."""
    fake = slow_grbl
    data = tmp_path / "data"
    config = plotter_config(tmp_path / "plotter.toml", fake.port)
    setup = {"device": "grbl-servo", "paper": "a3", "orientation": "landscape", "size": "60mm"}
    with TestClient(create_app(data, config_path=config), base_url=LOCAL) as client:
        plan = plan_of(client, job, 1, setup)
        assert plan["digest"] != plan_of(client, job, 1, PLOTTER)["digest"]
        gcode = client.get(f"/api/jobs/{job}/variants/1/download/gcode", params=setup).text
        stopped = stop_midway(client, job, setup=setup)
        assert stopped["setup"] == setup and 0 < stopped["move"] < stopped["moves"]
    drawn = len(fake.received)
    # the Studio's plotter is another device now: the drawing cannot go on there, said so,
    # whichever device the resume names; nothing is sent
    z_axis = tmp_path / "z.toml"
    z_axis.write_text(config.read_text() + 'device = "grbl-z"\n')
    with TestClient(create_app(data, config_path=z_axis), base_url=LOCAL) as client:
        [found] = client.get("/api/robot").json()["unfinished"]
        assert found["resumable"] is False and "(grbl-servo)" in found["problem"], found
        for named in (setup, {**setup, "device": "grbl-z"}):
            refused = send(client, job, 1, named, resume=True)
            assert refused.status_code == 409, refused.text
            detail = refused.json()["detail"]
            assert "cannot resume variant 1" in detail and "on a3 landscape" in detail, detail
            assert "the Studio's plotter is the GRBL pen plotter, Z-axis" in detail, detail
        assert len(fake.received) == drawn
    with TestClient(create_app(data, config_path=config), base_url=LOCAL) as client:
        shown = client.get("/api/robot").json()
        assert shown["restored"] is True and shown["state"] == "stopped", shown
        assert shown["setup"] == setup and shown["plan"] == plan["digest"]
        assert shown["size_mm"] == plan["size_mm"] and shown["moves"] == stopped["moves"]
        assert shown["line"] == stopped["line"]
        [found] = shown["unfinished"]
        assert (found["setup"], found["plan"], found["resumable"]) == (setup, plan["digest"], True)
        # planned again with its own set-up: where the pen stopped in that plan, the time left
        seen: list[dict[str, Any]] = []
        wait_until(
            lambda: seen.append(client.get("/api/robot").json()) or seen[-1]["move"] is not None,
            30,
            "the restored drawing planned again",
        )
        assert seen[-1]["move"] == stopped["move"], seen[-1]
        assert seen[-1]["left_s"] == pytest.approx(stopped["left_s"])
        assert seen[-1]["unfinished"][0]["left_s"] == pytest.approx(stopped["left_s"])
        # the page's default set-up is another plan: refused, naming the one it was drawn with
        other = send(client, job, 1, PLOTTER, resume=True)
        assert other.status_code == 409, other.text
        detail = other.json()["detail"]
        assert "it was plotted at 60 x " in detail and "on a3 landscape" in detail, detail
        assert "resume it with that set-up" in detail and len(fake.received) == drawn
        resumed = send(client, job, 1, setup, resume=True)
        assert resumed.status_code == 200, resumed.text
        assert resumed.json()["setup"] == setup and resumed.json()["line"] == stopped["line"]
        done = wait_plotter(client, {"done", "error", "stopped"})
        assert done["state"] == "done" and done["plan"] == plan["digest"], done
    assert_drawn_once(fake.drawn(), pen_down_segments(gcode_lines(gcode)))
    assert not fake.pen_down and not fake.alarm


# hostile inputs: one device's plan on another (issue 28)


def test_the_device_a_send_names_is_the_device_that_draws(
    tmp_path: Path,
    job: str,
    make_fake_grbl: Callable[..., FakeGrbl],
    make_fake_ur: Callable[..., FakeUR],
) -> None:
    """The page showed the GRBL plotter and its plan: the robot must never draw the UR5's plan
    for it (it did: the request named no device and the server drew its robot's plan), nor
    the plotter a plan made for another device."""
    fake, robot = make_fake_grbl(line_time=0.03), make_fake_ur(run_polls=2)
    config = plotter_config(tmp_path / "both.toml", fake.port, robot)
    app = create_app(tmp_path / "data", config_path=config, robot_probe_interval=0.02)
    with TestClient(app, base_url=LOCAL) as client:
        ur5 = plan_of(client, job, 1, {})["digest"]
        grbl = plan_of(client, job, 1, PLOTTER)["digest"]
        assert ur5 != grbl
        body = {"job": job, "variant": 1, "confirm": True}
        # the plotter named, the robot's plan confirmed: refused, nothing drawn anywhere
        mixed = client.post("/api/robot/send", json={**body, **PLOTTER, "plan": ur5})
        assert mixed.status_code == 409 and "not the one shown" in mixed.json()["detail"]
        # the robot named (or no device: the configured one), the plotter's plan confirmed
        for named in ({"device": "ur5"}, {}):
            other = client.post("/api/robot/send", json={**body, **named, "plan": grbl})
            assert other.status_code == 409, other.text
        # a device the Studio does not draw on: its files are to download
        for device, why in (("grbl-z", "its plotter is the GRBL pen plotter, servo"),
                            ("axidraw-v3", "draws on no AxiDraw")):  # fmt: skip
            setup = {**PLOTTER, "device": device}
            refused = send(client, job, 1, setup)
            assert refused.status_code == 409 and why in refused.json()["detail"], refused.text
        assert fake.received == [] and robot.programs == []
        # the plotter's plan on the plotter; meanwhile the robot's probes do not take the
        # pages' status (one truth: the device drawing)
        assert send(client, job, 1, PLOTTER).status_code == 200
        probes = robot.commands.count("robotmode")
        wait_until(lambda: robot.commands.count("robotmode") >= probes + 3, 10, "3 probes")
        assert client.get("/api/robot").json()["kind"] == "plotter"
        feed = client.app.state.studio.robot.feed  # type: ignore[attr-defined]
        assert feed.latest()[1]["kind"] == "plotter"
        busy = send(client, job, 1, {"device": "ur5"})
        assert busy.status_code == 409 and "plotter is drawing" in busy.json()["detail"]
        client.post("/api/robot/stop")  # the plotter's: the device drawing
        assert wait_plotter(client, {"done", "error", "stopped"})["state"] == "stopped"
        assert robot.programs == [] and "M3 S0" in fake.received[-2:]
        # then the robot's plan on the robot: the pages follow the robot again
        assert send(client, job, 1, {"device": "ur5"}).status_code == 200
        assert client.get("/api/robot").json()["kind"] == "robot"
        wait_until(lambda: robot.programs, 10, "the robot's first program")
        client.post("/api/robot/stop")


def test_a_send_to_a_plotter_that_is_not_configured_says_so(tmp_path: Path, job: str) -> None:
    with TestClient(create_app(tmp_path / "data"), base_url=LOCAL) as client:
        answer = send(client, job, 1, PLOTTER)
        assert answer.status_code == 409 and "[plotter] port" in answer.json()["detail"]
        info = client.get("/api/info").json()
        assert info["plotter"]["configured"] is False and info["plotter"]["port"] is None
        assert client.get("/api/robot").json()["kind"] == "robot"  # nothing configured


def test_a_robot_never_draws_its_plan_for_the_plotter_the_page_showed(
    tmp_path: Path, job: str, make_fake_ur: Callable[..., FakeUR]
) -> None:
    """With "GRBL pen plotter" chosen, "Send" drew the UR5's plan on the robot: the request
    named no device, and the server sent the robot's plan whatever the page showed."""
    robot = make_fake_ur(run_polls=2)
    config = robot_config(tmp_path / "robot.toml", robot)
    with TestClient(create_app(tmp_path / "data", config_path=config), base_url=LOCAL) as client:
        ur5 = plan_of(client, job, 1, {})["digest"]
        body = {"job": job, "variant": 1, "plan": ur5, "confirm": True, **PLOTTER}
        answer = client.post("/api/robot/send", json=body)
        assert answer.status_code == 409, answer.text
        assert "draws on no GRBL pen plotter" in answer.json()["detail"]
        assert client.get("/api/robot").json()["state"] == "idle" and robot.programs == []
