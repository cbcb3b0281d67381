"""The Studio's robot (routes/robot.py, web/robot.py) through FastAPI's TestClient: a chosen
variant sent to a loopback fake UR controller, paused, played, stopped and resumed, and stopped
when the server shuts down."""

from __future__ import annotations

import contextlib
import itertools
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from _harness import (
    LOCAL,
    booth_config,
    copy_of,
    finished_job,
    robot_config,
    send_to_robot,
    sheet_of,
    spans,
    wait_until,
)
from fake_ur import FakeUR
from fastapi.testclient import TestClient

from chitrakar.web import create_app
from chitrakar.web.queue import read_state


def wait_robot(client: TestClient, states: set[str], timeout: float = 10.0) -> dict[str, Any]:
    seen: list[dict[str, Any]] = []

    def reached() -> bool:
        seen.append(client.get("/api/robot").json())
        return seen[-1]["state"] in states

    wait_until(reached, timeout, f"the robot's state to be one of {sorted(states)}")
    return dict(seen[-1])


def wait_first_program(fake: FakeUR, timeout: float = 5.0) -> None:
    wait_until(fake.program_arrived.is_set, timeout, "the first program at the robot")


def send(client: TestClient, job: str, variant: int, **extra: Any) -> Any:
    """``POST /api/robot/send`` as the page sends it: the variant shown and its plan's digest."""
    digest = client.get(f"/api/jobs/{job}/variants/{variant}/plan").json().get("digest")
    body = {"job": job, "variant": variant, "plan": digest, "confirm": True, **extra}
    return client.post("/api/robot/send", json=body)


@pytest.mark.slow
def test_pause_play_and_resume_on_the_robot(
    data_dir: Path, chosen_job: str, tmp_path: Path, make_fake_ur: Any
) -> None:
    import json

    fake = make_fake_ur(run_polls=3, program_polls={1: 10**9})  # the second runs until stopped
    try:
        config = robot_config(tmp_path / "robot.toml", fake)
        data = copy_of(data_dir, tmp_path)
        app = create_app(data, config_path=config, robot_poll_interval=0.01)
        with TestClient(app, base_url=LOCAL) as robot:
            assert robot.post("/api/robot/pause").status_code == 409  # nothing drawn yet
            send(robot, chosen_job, 2)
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
            send(robot, chosen_job, 2, resume=True)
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
        config = robot_config(tmp_path / "robot.toml", fake)
        app = create_app(copy_of(data_dir, tmp_path), config_path=config, robot_poll_interval=0.01)
        with TestClient(app, base_url=LOCAL) as robot:
            info = robot.get("/api/info").json()
            assert info["robot"] == {"configured": True, "host": "127.0.0.1"}
            refused = send(robot, chosen_job, 2, confirm=False)
            assert refused.status_code == 422 and "confirm" in refused.json()["detail"]
            status = send(robot, chosen_job, 2)
            assert status.status_code == 200, status.text
            assert status.json()["variant"] == 2
            done = wait_robot(robot, {"done", "error", "stopped"})
            assert done["state"] == "done", done
            # the plan drawn, named for the pages (the display draws its path): the configured
            plan = robot.get(f"/api/jobs/{chosen_job}/variants/2/plan").json()
            assert done["setup"] == {} and done["plan"] == plan["digest"]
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
        config = robot_config(tmp_path / "robot.toml", fake)
        app = create_app(copy_of(data_dir, tmp_path), config_path=config, robot_poll_interval=0.01)
        with TestClient(app, base_url=LOCAL) as robot:
            send(robot, chosen_job, 2)
            wait_first_program(fake)
            busy = send(robot, chosen_job, 2)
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
        config = robot_config(tmp_path / "robot.toml", fake)
        app = create_app(copy_of(data_dir, tmp_path), config_path=config, robot_poll_interval=0.01)
        with TestClient(app, base_url=LOCAL) as robot:
            send(robot, chosen_job, 2)
            wait_first_program(fake)
        assert "stop" in fake.commands  # the server went away: the robot must not draw on
    finally:
        fake.close()


class EventReader:
    """A page's ``/api/robot/events`` stream, read in a thread: the statuses it got, in order."""

    def __init__(self, port: int) -> None:
        import http.client
        import json
        import threading

        self.statuses: list[dict[str, Any]] = []
        self.ids: list[int] = []  # each status's version (the event's id)
        self.ended_cleanly = threading.Event()
        self._conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
        self._conn.request("GET", "/api/robot/events")
        response = self._conn.getresponse()
        assert response.status == 200, response.status
        assert response.getheader("content-type", "").startswith("text/event-stream")

        def read() -> None:
            data: list[str] = []
            try:
                while line := response.readline():
                    text = line.decode().rstrip("\n")
                    if text.startswith("id: "):
                        self.ids.append(int(text[4:]))
                    elif text.startswith("data: "):
                        data.append(text[6:])
                    elif not text and data:
                        self.statuses.append(json.loads("".join(data)))
                        data = []
                response.read()  # raises IncompleteRead if the stream was cut, not ended
                self.ended_cleanly.set()
            except Exception:  # cut off: ended_cleanly stays unset
                pass

        self._thread = threading.Thread(target=read, daemon=True)
        self._thread.start()

    def states(self) -> list[str]:
        return [s["state"] for s in self.statuses]

    def close(self) -> None:
        self._conn.close()


@pytest.mark.slow
def test_every_page_sees_the_same_robot_state_pushed(
    data_dir: Path,
    chosen_job: str,
    tmp_path: Path,
    make_fake_ur: Any,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import threading

    from chitrakar.web import StudioOptions, open_server, server

    monkeypatch.setattr(server, "GRACEFUL_SHUTDOWN_S", 3600)

    fake = make_fake_ur(run_polls=3)
    config = robot_config(tmp_path / "robot.toml", fake)
    bound = open_server(StudioOptions("127.0.0.1", 0, copy_of(data_dir, tmp_path), config))
    thread = threading.Thread(target=bound.run, daemon=True)
    thread.start()
    readers: list[EventReader] = []
    try:
        wait_until(lambda: bound.server.started, 10, "the server")
        readers = [EventReader(bound.port) for _ in range(2)]  # two tabs
        for reader in readers:  # each gets the latest status at once: nothing drawn yet
            wait_until(lambda r=reader: r.statuses, 10, "the first status on the stream")
            assert reader.statuses[0]["state"] == "idle"
        assert send_to_robot(bound.port, chosen_job, 2) == 200
        for reader in readers:  # pushed, not polled: no page asked for the status again
            wait_until(lambda r=reader: "done" in r.states(), 30, "'done' on every page's stream")
        # one truth: a version is the same status on every tab; each tab gets them in order
        # (the latest when several came at once: a page shows the state, not a log)
        seen = [dict(zip(r.ids, r.statuses, strict=True)) for r in readers]
        assert all(r.ids == sorted(set(r.ids)) for r in readers)
        assert all(seen[0][v] == seen[1][v] for v in seen[0].keys() & seen[1].keys())
        assert readers[0].ids[-1] == readers[1].ids[-1]  # both end on the latest
        first = readers[0].statuses
        assert "sending" in [s["state"] for s in first]
        assert first[-1]["state"] == "done" and first[-1]["move"] == first[-1]["moves"] > 0
        moves = [s["move"] for s in first if s["state"] == "sending"]
        assert moves == sorted(moves) and len(set(moves)) >= 2  # progress, as the arm went
        # a shutdown with pages open ends their streams at once: uvicorn would wait its whole
        # grace period for them (an hour here) before the app's shutdown stops the robot
        bound.server.should_exit = True
        thread.join(20)
        assert not thread.is_alive(), "the open event streams held the shutdown"
        for reader in readers:
            wait_until(reader.ended_cleanly.is_set, 10, "the stream ended by the server")
    finally:
        bound.server.should_exit = True
        for reader in readers:
            reader.close()
        thread.join(30)
        fake.close()


def test_the_robot_is_probed_and_unreachable_is_said(tmp_path: Path, make_fake_ur: Any) -> None:
    fake = make_fake_ur()
    config = robot_config(tmp_path / "robot.toml", fake)
    app = create_app(tmp_path / "data", config_path=config, robot_probe_interval=0.05)
    with TestClient(app, base_url=LOCAL) as studio:
        wait_until(lambda: studio.get("/api/robot").json()["reachable"] is True, 10, "a probe")
        status = studio.get("/api/robot").json()
        assert status["state"] == "idle" and status["robot_mode"] == "RUNNING"
        assert status["safety"] == "NORMAL" and status["probe_error"] is None
        assert {"robotmode", "safetystatus"} <= set(fake.commands)
        fake.close()  # the controller goes away: the probes say so, and why

        def refused() -> bool:
            status = studio.get("/api/robot").json()
            return status["reachable"] is False and "refused" in status["probe_error"]

        # (a probe caught mid-close says the connection was closed; the next, refused)
        wait_until(refused, 10, "a probe refused")
        status = studio.get("/api/robot").json()
        assert status["state"] == "idle" and status["robot_mode"] is None
        assert f"127.0.0.1:{fake.dashboard_port}" in status["probe_error"]


def test_a_robot_that_takes_nothing_now_is_said_so_not_ready(
    tmp_path: Path, make_fake_ur: Any
) -> None:
    # after a restart with a program left running (the Studio killed mid-drawing), and in a
    # protective stop, every page said "ready" and offered what the robot then refused
    fake = make_fake_ur(initial_state="PLAYING", run_polls=10**9)
    config = robot_config(tmp_path / "robot.toml", fake)
    app = create_app(tmp_path / "data", config_path=config, robot_probe_interval=0.05)
    with TestClient(app, base_url=LOCAL) as studio:

        def hold() -> Any:
            return studio.get("/api/robot").json()["hold"]

        wait_until(lambda: hold() is not None, 10, "a probe")
        status = studio.get("/api/robot").json()
        assert status["program_state"] == "PLAYING" and status["hold"]["what"] == (
            "running a program"
        )
        assert "stop it on the teach pendant, or wait for it to end" in status["hold"]["why"]
        fake.state = "STOPPED"  # stopped on the pendant: ready
        wait_until(lambda: hold() is None, 10, "the hold to end")
        fake.safety = "PROTECTIVE_STOP"
        wait_until(lambda: hold() is not None, 10, "a probe of the stop")
        assert hold()["what"] == "in a protective stop", hold()
        assert studio.get("/api/robot").json()["safety"] == "PROTECTIVE_STOP"


def test_the_preview_clock_ends_at_the_planned_time(tmp_path: Path, make_fake_ur: Any) -> None:
    # the Drawing panel's preview holds the pen still where each program touches down and
    # lifts, as the time-lapse does: its clock ends at the planned time, not at the motion's
    # end (it said 0:03 of the 5 s planned for a program)
    fake = make_fake_ur()
    config = booth_config(tmp_path / "robot.toml", fake)  # a ring of finished_job in 3 programs
    data = tmp_path / "data"
    job = finished_job(data, 1, chosen=1)
    with TestClient(create_app(data, config_path=config), base_url=LOCAL) as client:
        plan = client.get(f"/api/jobs/{job}/variants/1/plan").json()
        script = client.get(f"/api/jobs/{job}/variants/1/download/urscript").text
    preview = plan["preview"]
    t, held, path = preview["t"], preview["held"], preview["path_mm"]
    drawn = spans([p.encode() for p in script.split("\ndef chitrakar_")])
    assert len(drawn) == plan["programs"] == 3
    # the pen held at each program's ends: before its first move, after its last
    assert held == [v for first, last in drawn for v in (first - 1, last)]
    # a point per vertex (the display follows the drawing by them), a time per step
    assert len(path) == drawn[-1][1] + 1 and len(t) == len(path) + len(held)
    assert t[0] == 0 and all(a <= b for a, b in itertools.pairwise(t))
    assert t[-1] == pytest.approx(plan["planned_s"], abs=1e-3)
    assert plan["planned_s"] > plan["drawing_s"] + 3  # six touch-downs and lifts
    # each held step: the time of a touch-down or lift, in the clock
    steps = [t[v + k + 1] - t[v + k] for k, v in enumerate(held)]
    assert sum(steps) == pytest.approx(plan["planned_s"] - plan["drawing_s"], abs=0.01)
    assert max(steps) - min(steps) < 0.01


# hostile inputs (from the hostile passes)


@pytest.fixture
def drawn(tmp_path: Path, make_fake_ur: Any) -> Iterator[tuple[TestClient, FakeUR, str, Path]]:
    """A Studio with a fake robot whose first program runs until stopped, and a finished job
    (two variants, the first chosen) made without the pipeline."""
    fake = make_fake_ur(run_polls=2, program_polls={0: 10**9})
    config = robot_config(tmp_path / "robot.toml", fake)
    data = tmp_path / "data"
    job = finished_job(data, 1, chosen=1)
    app = create_app(data, config_path=config, robot_poll_interval=0.01)
    with TestClient(app, base_url=LOCAL) as client:
        yield client, fake, job, data / "jobs" / job
        client.post("/api/robot/stop")
        wait_robot(client, {"idle", "stopped", "error", "done"})


def test_send_draws_the_variant_the_confirmation_named(
    drawn: tuple[TestClient, FakeUR, str, Path],
) -> None:
    client, fake, job, _ = drawn
    # tab A shows variant 1, chosen, and its plan; tab B chooses variant 2 meanwhile
    shown = client.get(f"/api/jobs/{job}/variants/1/plan").json()["digest"]
    other = client.get(f"/api/jobs/{job}/variants/2/plan").json()["digest"]
    assert shown != other
    assert client.post(f"/api/jobs/{job}/choose", json={"variant": 2}).status_code == 200
    body = {"job": job, "variant": 1, "plan": shown, "confirm": True}
    refused = client.post("/api/robot/send", json=body)
    assert refused.status_code == 409, refused.text
    assert "variant 1 is no longer the chosen one (variant 2 is" in refused.json()["detail"]
    # the chosen variant, but not the plan that was shown
    refused = client.post("/api/robot/send", json={**body, "variant": 2})
    assert refused.status_code == 409 and "plan" in refused.json()["detail"]
    # a page that names nothing is refused too
    missing = client.post("/api/robot/send", json={"job": job, "confirm": True})
    assert missing.status_code == 422
    assert fake.programs == [] and client.get("/api/robot").json()["state"] == "idle"
    started = client.post("/api/robot/send", json={**body, "variant": 2, "plan": other})
    assert started.status_code == 200 and started.json()["variant"] == 2
    wait_first_program(fake)
    sent = client.get(f"/api/jobs/{job}/variants/2/download/urscript").text
    assert fake.programs[0].decode() in sent  # variant 2's first program


def test_only_json_true_confirms_a_drawing(drawn: tuple[TestClient, FakeUR, str, Path]) -> None:
    client, fake, job, _ = drawn
    digest = client.get(f"/api/jobs/{job}/variants/1/plan").json()["digest"]
    body = {"job": job, "variant": 1, "plan": digest}
    for confirm in ("yes", 1, "true", "1", None, [True]):
        refused = client.post("/api/robot/send", json={**body, "confirm": confirm})
        assert refused.status_code == 422, (confirm, refused.text)
    assert client.post("/api/robot/send", json={**body, "variant": "1", "confirm": True}).is_error
    assert client.post(f"/api/jobs/{job}/choose", json={"variant": "2"}).status_code == 422
    assert fake.programs == [] and client.get("/api/robot").json()["state"] == "idle"
    assert client.post("/api/robot/send", json={**body, "confirm": True}).status_code == 200


def test_a_job_being_drawn_is_not_deleted(drawn: tuple[TestClient, FakeUR, str, Path]) -> None:
    client, fake, job, folder = drawn
    assert send(client, job, 1).status_code == 200
    wait_first_program(fake)
    refused = client.delete(f"/api/jobs/{job}")
    assert refused.status_code == 409
    assert f"the robot is drawing variant 1 of job {job[:8]}" in refused.json()["detail"]
    assert (folder / "photo.png").is_file()
    client.post("/api/robot/stop")
    assert wait_robot(client, {"stopped", "error", "done"})["state"] == "stopped"
    assert client.delete(f"/api/jobs/{job}").status_code == 200
    assert not folder.exists()


def test_a_delete_while_a_send_plans_wins(
    drawn: tuple[TestClient, FakeUR, str, Path],
) -> None:
    client, fake, job, folder = drawn
    digest = client.get(f"/api/jobs/{job}/variants/1/plan").json().get("digest")
    studio = client.app.state.studio  # type: ignore[attr-defined]
    planning, go = threading.Event(), threading.Event()
    plan = studio.planned

    def slow_plan(*args: Any, **kwargs: Any) -> Any:  # the send is planning when it comes
        planning.set()
        go.wait(10)
        return plan(*args, **kwargs)

    studio.planned = slow_plan
    answers: list[Any] = []
    body = {"job": job, "variant": 1, "plan": digest, "confirm": True}
    sender = threading.Thread(
        target=lambda: answers.append(client.post("/api/robot/send", json=body))
    )
    sender.start()
    wait_until(planning.is_set, 10, "the send to plan")
    deleted = client.delete(f"/api/jobs/{job}")
    go.set()
    sender.join(10)
    # deleted while the send planned (it drew the deleted job): the delete is taken, and the
    # send then finds no job; nothing is drawn, and nothing makes the folder again
    assert deleted.status_code == 200
    assert answers[0].status_code == 404, answers[0].text
    assert client.get("/api/robot").json()["state"] == "idle" and fake.programs == []
    assert not folder.exists()


def test_a_delete_as_a_drawing_starts_waits_for_it(
    drawn: tuple[TestClient, FakeUR, str, Path],
) -> None:
    client, fake, job, folder = drawn
    studio = client.app.state.studio  # type: ignore[attr-defined]
    starting, go = threading.Event(), threading.Event()
    start = studio.robot.start

    def slow_start(*args: Any, **kwargs: Any) -> Any:  # planned and checked, not yet started
        starting.set()
        go.wait(10)
        return start(*args, **kwargs)

    studio.robot.start = slow_start
    lock, asked = getattr(studio, "_drawing_lock", threading.Lock()), threading.Event()

    class Watched:  # the Studio's lock, saying when it is asked for while held (the delete)
        def __enter__(self) -> None:
            if lock.locked():
                asked.set()
            lock.acquire()

        def __exit__(self, *exc: object) -> None:
            lock.release()

    studio._drawing_lock = Watched()
    answers: dict[str, Any] = {}
    sender = threading.Thread(target=lambda: answers.update(sent=send(client, job, 1)))
    deleter = threading.Thread(
        target=lambda: answers.update(deleted=client.delete(f"/api/jobs/{job}"))
    )
    sender.start()
    wait_until(starting.is_set, 10, "the send to start the drawing")
    deleter.start()
    wait_until(lambda: asked.is_set() or not deleter.is_alive(), 10, "the delete to be asked")
    go.set()
    sender.join(10)
    deleter.join(10)
    # the delete came while the drawing started (it answered 200, and the robot drew the
    # deleted job): it waits for the start, and is refused naming what is drawn
    assert answers["sent"].status_code == 200
    assert answers["deleted"].status_code == 409, answers["deleted"].text
    assert "drawing variant 1" in answers["deleted"].json()["detail"]
    assert (folder / "variants.json").is_file()
    wait_first_program(fake)  # of the job that is still there


# issue 28: a day at the booth (every sitter drawn once, in order; nothing drawn over a
# half-finished sheet)


@contextlib.contextmanager
def booth(data: Path, config: Path) -> Iterator[TestClient]:
    """A Studio on ``data`` with the robot of ``config`` (a server start and, at the end of the
    block, its shutdown)."""
    app = create_app(data, config_path=config, robot_poll_interval=0.01)
    with TestClient(app, base_url=LOCAL) as client:
        yield client


def planned_spans(client: TestClient, job: str, variant: int = 1) -> list[tuple[int, int]]:
    """The vertices of each program of the job's variant (1), as planned."""
    script = client.get(f"/api/jobs/{job}/variants/{variant}/download/urscript").text
    return spans([p.encode() for p in script.split("end\n") if p.strip()])


def stop_in_second_program(client: TestClient, fake: FakeUR, job: str) -> dict[str, Any]:
    """Send the job's variant 1, stop it once its first program has run (vertex 100 drawn)."""
    assert send(client, job, 1).status_code == 200
    wait_until(lambda: len(fake.programs) >= 2, 10, "the second program at the robot")
    client.post("/api/robot/stop")
    stopped = wait_robot(client, {"stopped", "error", "done"})
    assert stopped["state"] == "stopped", stopped
    return stopped


def test_a_fresh_send_over_an_unfinished_drawing_is_refused_naming_where_it_stopped(
    tmp_path: Path, make_fake_ur: Any
) -> None:
    fake = make_fake_ur(run_polls=2, program_polls={1: 10**9})  # the second runs until stopped
    config = booth_config(tmp_path / "robot.toml", fake)
    job = finished_job(tmp_path / "data", 1, chosen=1)
    state_file = tmp_path / "data" / "jobs" / job / "variant-01" / "draw.session.json"
    with booth(tmp_path / "data", config) as client:
        stopped = stop_in_second_program(client, fake, job)
        # the bar and the time left say what is left, not 100 %
        planned = planned_spans(client, job)
        total = planned[-1][1]
        assert len(planned) == 3 and planned[0] == (1, 100)
        assert stopped["move"] == 100 and stopped["moves"] == total, stopped
        assert 0 < stopped["left_s"] < stopped["planned_s"], stopped
        assert stopped["completed"] == 1 and stopped["programs"] == 3
        (unfinished,) = stopped["unfinished"]
        assert unfinished["job"] == job and unfinished["variant"] == 1
        assert unfinished["vertex"] == 100 and unfinished["vertices"] == total
        assert unfinished["resumable"] is True and unfinished["left_s"] == stopped["left_s"]
        assert stopped["jobs"][job] == {"state": "stopped", "vertex": 100, "vertices": total}
        assert sheet_of(stopped) == {"job": job, "variant": 1, "state": "unfinished"}
        saved, sent = state_file.read_bytes(), len(fake.programs)
        refused = send(client, job, 1)
        assert refused.status_code == 409, refused.text
        detail = refused.json()["detail"]
        assert f"stopped at vertex 100 of {total}" in detail and "new_sheet" in detail
        assert "resume it" in detail
        assert len(fake.programs) == sent and state_file.read_bytes() == saved
        # the operator has put in a new sheet: drawn again from its first vertex
        assert send(client, job, 1, new_sheet=True).status_code == 200
        done = wait_robot(client, {"done", "error", "stopped"})
        assert done["state"] == "done", done
        assert spans(fake.programs[sent:]) == planned
        assert done["unfinished"] == [] and done["jobs"][job] == {"state": "drawn"}


def test_a_drawing_is_resumed_after_a_server_restart_each_vertex_once(
    tmp_path: Path, make_fake_ur: Any
) -> None:
    fake = make_fake_ur(run_polls=2, program_polls={1: 10**9})
    config = booth_config(tmp_path / "robot.toml", fake)
    data = tmp_path / "data"
    job = finished_job(data, 1, chosen=1)
    with booth(data, config) as client:
        first = stop_in_second_program(client, fake, job)
    # a new server: the state file says where the drawing stopped
    fake.program_polls = {4: 10**9}  # the resumed drawing's second program runs until told
    with booth(data, config) as client:
        status = client.get("/api/robot").json()
        assert status["state"] == "idle"
        planned = planned_spans(client, job)
        (unfinished,) = status["unfinished"]
        assert (unfinished["job"], unfinished["vertex"]) == (job, 100)
        assert unfinished["vertices"] == planned[-1][1]
        assert status["jobs"][job]["state"] == "stopped"
        assert sheet_of(status) == {"job": job, "variant": 1, "state": "unfinished"}
        wait_until(
            lambda: client.get("/api/robot").json()["unfinished"][0]["left_s"],
            20,
            "the time left of the unfinished drawing, planned",
        )
        assert send(client, job, 1).status_code == 409  # a fresh send still refused
        sent = len(fake.programs)
        assert send(client, job, 1, resume=True).status_code == 200
        wait_until(lambda: len(fake.programs) >= sent + 2, 10, "the resumed drawing's second")
        # the programs are numbered in the whole drawing: the third of three is under way
        wait_until(lambda: client.get("/api/robot").json()["program"] == 3, 10, "program 3 of 3")
        status = client.get("/api/robot").json()
        assert status["programs"] == 3 and status["completed"] == 2, status
        # the planned time is the whole drawing's, as it was when first sent (it said the
        # remainder, where the plotter's status says the whole); what is left is left_s
        assert status["planned_s"] == first["planned_s"], (status, first)
        assert 0 < status["left_s"] < status["planned_s"], status
        fake.program_polls = {}
        done = wait_robot(client, {"done", "error", "stopped"})
        assert done["state"] == "done" and done["completed"] == done["programs"] == 3, done
        assert f"resume at vertex {unfinished['vertex']}".encode() in fake.programs[sent]
    # every vertex drawn once: the programs that ran to their end, and the resumed ones
    ran = spans([fake.programs[0], *fake.programs[sent:]])
    assert ran == planned, ran
    with booth(data, config) as client:  # drawn, and so it stays
        status = client.get("/api/robot").json()
        assert status["jobs"][job] == {"state": "drawn"} and status["unfinished"] == []
        assert status["drawn"][job]["variant"] == 1


def test_a_drawing_stopped_at_vertex_0_is_resumed_each_vertex_once(
    tmp_path: Path, make_fake_ur: Any
) -> None:
    """Stopped in its first program before any report of it, the arm may have begun on the
    sheet: the resume goes on from where the arm stands, as ``send --resume`` does (it was
    refused, and the sheet put aside for a new one)."""
    fake = make_fake_ur(run_polls=2, program_polls={0: 10**9}, stream_state=True, stream_poses=True)
    config = booth_config(tmp_path / "robot.toml", fake)
    job = finished_job(tmp_path / "data", 1, chosen=1)
    with booth(tmp_path / "data", config) as client:
        planned = planned_spans(client, job)
        assert send(client, job, 1).status_code == 200
        wait_first_program(fake)
        client.post("/api/robot/stop")
        stopped = wait_robot(client, {"stopped", "error", "done"})
        assert stopped["move"] == 0 and stopped["unfinished"][0]["resumable"] is True
        refused = send(client, job, 1)  # ink may be on the sheet: not drawn afresh over it
        assert refused.status_code == 409 and "stopped at vertex 0 of" in refused.json()["detail"]
        assert "resume it" in refused.json()["detail"]
        sent = len(fake.programs)
        assert sent == 2 and fake.moves_done(0) == 0  # the first (its pen not down), the lift
        fake.program_polls = {}
        assert send(client, job, 1, resume=True).status_code == 200
        done = wait_robot(client, {"done", "error", "stopped"})
        assert done["state"] == "done" and done["unfinished"] == [], done
        resumed = fake.programs[sent:]
        assert b"resume at vertex 0, program 1 of" in resumed[0]
        # every vertex once, each by one program after the stop
        assert spans(resumed) == planned
        moves = [fake.moves_done(k) for k in range(sent, sent + len(planned))]
        assert moves == [b - a + 1 for a, b in planned]


def test_a_robot_cut_off_before_its_first_report_leaves_its_sheet_used(
    tmp_path: Path, make_fake_ur: Any
) -> None:
    # the controller runs the program it took before the sender's first report of it: the
    # variant's state and the robot's sheet are marked before the program goes, and kept when
    # the connection is lost then (they used to be marked at the first report: a connection
    # lost before it left no state, the sheet blank in the book)
    fake = make_fake_ur(run_polls=2)
    config = booth_config(tmp_path / "robot.toml", fake)
    data = tmp_path / "data"
    job = finished_job(data, 1, chosen=1)
    state_file = data / "jobs" / job / "variant-01" / "draw.session.json"
    fake.hold_progress()
    with booth(data, config) as client:
        assert send(client, job, 1).status_code == 200
        wait_until(fake.progress_held.is_set, 30, "the first program, its report held")
        state = read_state(state_file)
        assert state is not None and state.status == "running" and state.acknowledged == 0
        status = client.get("/api/robot").json()
        assert status["state"] == "sending" and len(fake.programs) == 1
        assert sheet_of(status) == {"job": job, "variant": 1, "state": "drawing"}
        fake.release_progress(answer=False)  # the dashboard's answer never comes
        failed = wait_robot(client, {"error", "stopped", "done"})
        assert failed["state"] == "error" and failed["error_kind"] == "robot", failed
        assert "the robot was stopped" in failed["error"]
        assert sheet_of(failed) == {"job": job, "variant": 1, "state": "unfinished"}
        # resumable from where the arm stands (test_a_drawing_stopped_at_vertex_0_...)
        assert [(u["job"], u["vertex"], u["resumable"]) for u in failed["unfinished"]] == [
            (job, 0, True)
        ]
        state = read_state(state_file)
        assert state is not None and state.status == "failed" and state.acknowledged == 0
    with booth(data, config) as client:  # and so it stays after a restart
        status = client.get("/api/robot").json()
        assert sheet_of(status) == {"job": job, "variant": 1, "state": "unfinished"}
        assert [(u["job"], u["vertex"]) for u in status["unfinished"]] == [(job, 0)]
        # a fresh drawing of it, another variant: refused
        fresh = send(client, job, 1)
        assert fresh.status_code == 409 and "stopped at vertex 0 of" in fresh.json()["detail"]
        assert "new sheet (new_sheet: true)" in fresh.json()["detail"]
        assert "resume it" in fresh.json()["detail"]
        assert client.post(f"/api/jobs/{job}/choose", json={"variant": 2}).status_code == 200
        other = send(client, job, 2)
        assert other.status_code == 409, other.text
        assert "the sheet on the robot has job" in other.json()["detail"]
        assert len(fake.programs) == 1 and fake.moves_done(0) == 0
        # the operator's new sheet: drawn from its first vertex, once
        assert send(client, job, 2, new_sheet=True).status_code == 200
        done = wait_robot(client, {"done", "error", "stopped"})
        assert done["state"] == "done", done
        assert spans(fake.programs[1:]) == planned_spans(client, job, 2)


def test_the_studio_resumes_where_the_arm_stands_each_vertex_once(
    tmp_path: Path, make_fake_ur: Any
) -> None:
    """The dashboard's connection lost in the middle of the second program (its answer never
    comes): the sender stops the robot (no rest is read after a failure), its state at the
    last vertex it saw passed. The Studio's resume reads where the arm stands once nothing
    runs and goes on exactly there, part-way along the move, each vertex drawn once; its
    status says where the arm was found. It used to go on from that vertex, drawing the part
    of the move up to the stop twice."""
    fake = make_fake_ur(run_polls=2, program_polls={1: 400}, stream_state=True, stream_poses=True)
    config = booth_config(tmp_path / "robot.toml", fake)
    data = tmp_path / "data"
    job = finished_job(data, 1, chosen=1)
    state_file = data / "jobs" / job / "variant-01" / "draw.session.json"
    fake.hold_progress(program=1, polls=150)
    with booth(data, config) as client:
        planned = planned_spans(client, job)
        assert len(planned) == 3 and planned[1] == (101, 200)
        assert send(client, job, 1).status_code == 200
        wait_until(fake.progress_held.is_set, 30, "the second program, its report held")
        fake.release_progress(answer=False)  # the dashboard's answer never comes
        failed = wait_robot(client, {"error", "stopped", "done"})
        assert failed["state"] == "error" and "the robot was stopped" in failed["error"], failed
        reached = 100 + fake.moves_done(1)  # the last vertex the arm passed before the stop
        state = read_state(state_file)
        assert state is not None and state.status == "failed" and state.sent == 2
        assert 100 <= state.acknowledged <= reached < 200
        stood = fake.position
        assert stood is not None
        assert send(client, job, 1, resume=True).status_code == 200
        done = wait_robot(client, {"done", "error", "stopped"})
        assert done["state"] == "done" and done["completed"] == done["programs"] == 3, done
        assert done["resumed"] is True  # the page shows the note beside it
        assert done["resume_note"].startswith("the arm stands on the line 0."), done["resume_note"]
        assert f"of the way from vertex {reached} to {reached + 1}" in done["resume_note"]
    resumed = fake.programs[2:]
    assert f"resume at vertex {reached},".encode() in resumed[0]
    line = next(ln for ln in resumed[0].decode().splitlines() if ln.endswith("# touch down"))
    down = [float(v) for v in line.split("p[")[1].split(",")[:3]]
    assert max(abs(a - b) for a, b in zip(down, stood, strict=True)) < 2e-6
    # every vertex once: the first program, the second as far as the arm went, the resumed
    drawn = [(1, 100), (101, reached), *spans(resumed)]
    assert [v for a, b in drawn for v in range(a, b + 1)] == list(range(1, planned[-1][1] + 1))
    assert [fake.moves_done(k) for k in (2, 3)] == [b - a + 1 for a, b in spans(resumed)]


def test_the_queue_keeps_its_order_across_a_restart_and_its_jobs(
    tmp_path: Path, make_fake_ur: Any
) -> None:
    import json

    fake = make_fake_ur(run_polls=2)
    config = booth_config(tmp_path / "robot.toml", fake)
    data = tmp_path / "data"
    jobs = [finished_job(data, n, chosen=1) for n in (1, 2, 3)]
    with booth(data, config) as client:
        for job in (jobs[2], jobs[0], jobs[1]):
            digest = client.get(f"/api/jobs/{job}/variants/1/plan").json()["digest"]
            body = {"job": job, "variant": 1, "plan": digest}
            queued = client.post("/api/robot/queue", json=body)
            assert queued.status_code == 200, queued.text
        again = client.post("/api/robot/queue", json={"job": jobs[0], "variant": 1, "plan": digest})
        assert again.status_code == 409 and "already (number 2)" in again.json()["detail"]
        status = client.get("/api/robot").json()
        assert [q["job"] for q in status["queue"]] == [jobs[2], jobs[0], jobs[1]]
        assert status["next"]["job"] == jobs[2] and status["jobs"][jobs[1]] == {
            "state": "waiting",
            "position": 3,
        }
        # a queued job is neither deleted nor chosen again
        refused = client.delete(f"/api/jobs/{jobs[1]}")
        assert refused.status_code == 409 and "drawing queue (number 3)" in refused.text
        refused = client.post(f"/api/jobs/{jobs[1]}/choose", json={"variant": 2})
        assert refused.status_code == 409 and "take it out of the queue" in refused.text
        # only the next one is drawn from its start
        refused = send(client, jobs[1], 1)
        assert refused.status_code == 409 and "before this one" in refused.json()["detail"]
    book = json.loads((data / "queue.json").read_text())
    assert [q["job"] for q in book["queue"]] == [jobs[2], jobs[0], jobs[1]]
    with booth(data, config) as client:
        status = client.get("/api/robot").json()
        assert [q["job"] for q in status["queue"]] == [jobs[2], jobs[0], jobs[1]]
        assert [q["position"] for q in status["queue"]] == [1, 2, 3]
        left = client.delete(f"/api/robot/queue/{jobs[0]}")
        assert left.status_code == 200
        assert [q["job"] for q in left.json()["queue"]] == [jobs[2], jobs[1]]
        assert client.delete(f"/api/robot/queue/{jobs[0]}").status_code == 404
        assert client.delete(f"/api/jobs/{jobs[0]}").status_code == 200  # out of the queue
        assert fake.programs == []  # nothing drawn: nobody said "Sheet ready"


def test_the_next_in_the_queue_waits_for_sheet_ready(tmp_path: Path, make_fake_ur: Any) -> None:
    fake = make_fake_ur(run_polls=2)
    config = booth_config(tmp_path / "robot.toml", fake, max_moves=1000)  # one program each
    data = tmp_path / "data"
    first, second, third = (finished_job(data, n, chosen=1) for n in (1, 2, 3))
    with booth(data, config) as client:
        for job in (first, second):
            digest = client.get(f"/api/jobs/{job}/variants/1/plan").json()["digest"]
            body = {"job": job, "variant": 1, "plan": digest}
            assert client.post("/api/robot/queue", json=body).status_code == 200
        assert fake.programs == [] and client.get("/api/robot").json()["state"] == "idle"
        ready = {"job": second, "variant": 1, "confirm": True}
        refused = client.post("/api/robot/ready", json=ready)
        assert refused.status_code == 409 and "the next in the queue is" in refused.text
        assert client.post("/api/robot/ready", json={**ready, "confirm": "yes"}).status_code == 422
        assert client.post("/api/robot/ready", json={**ready, "job": first}).status_code == 200
        done = wait_robot(client, {"done", "error", "stopped"})
        assert done["state"] == "done" and done["job"] == first, done
        assert len(fake.programs) == 1
        # the first is drawn; the second waits for the operator's new sheet
        assert done["jobs"][first] == {"state": "drawn"} and done["next"]["job"] == second
        assert [q["job"] for q in done["queue"]] == [second]
        assert client.get("/api/robot").json()["state"] == "done" and len(fake.programs) == 1
        assert client.post("/api/robot/ready", json=ready).status_code == 200
        done = wait_robot(client, {"done", "error", "stopped"})
        assert done["job"] == second and done["queue"] == [] and done["next"] is None
        assert len(fake.programs) == 2
        # a send of another job over the second one's finished sheet needs a new sheet
        refused = send(client, third, 1)
        assert refused.status_code == 409, refused.text
        assert "the sheet on the robot has" in refused.json()["detail"]
        assert "(finished)" in refused.json()["detail"]
        # and a job drawn already is drawn again only on a new sheet
        refused = send(client, first, 1, new_sheet=False)
        assert refused.status_code == 409 and "drawn already" in refused.json()["detail"]
        body = {"job": first, "variant": 1, "plan": digest}
        refused = client.post("/api/robot/queue", json={**body, "plan": "x"})
        assert refused.status_code == 409
        assert send(client, third, 1, new_sheet=True).status_code == 200
        assert wait_robot(client, {"done", "error", "stopped"})["state"] == "done"


def test_a_robot_that_takes_nothing_leaves_the_queue_and_an_unfinished_drawing_as_they_were(
    tmp_path: Path, make_fake_ur: Any
) -> None:
    # "Sheet ready" took the job out of the queue, and "New sheet" forgot its unfinished
    # drawing (its state file removed), as the start was asked for, before the robot took
    # anything: a robot in a protective stop took nothing, and the sitter was lost
    fake = make_fake_ur(run_polls=2, program_polls={1: 10**9})
    config = booth_config(tmp_path / "robot.toml", fake)
    data = tmp_path / "data"
    stopped_job, first, second = (finished_job(data, n, chosen=1) for n in (1, 2, 3))
    state_file = data / "jobs" / stopped_job / "variant-01" / "draw.session.json"
    with booth(data, config) as client:
        stop_in_second_program(client, fake, stopped_job)
        saved, sent = state_file.read_bytes(), len(fake.programs)
        fake.safety = "PROTECTIVE_STOP"
        assert send(client, stopped_job, 1, new_sheet=True).status_code == 200
        failed = wait_robot(client, {"error", "done", "stopped"})
        assert failed["error_kind"] == "refused", failed
        assert len(fake.programs) == sent and state_file.read_bytes() == saved
        (unfinished,) = failed["unfinished"]
        assert (unfinished["job"], unfinished["vertex"]) == (stopped_job, 100), failed
        assert unfinished["resumable"] is True
        for job in (first, second):
            digest = client.get(f"/api/jobs/{job}/variants/1/plan").json()["digest"]
            body = {"job": job, "variant": 1, "plan": digest}
            assert client.post("/api/robot/queue", json=body).status_code == 200
        ready = {"job": first, "variant": 1, "confirm": True}
        assert client.post("/api/robot/ready", json=ready).status_code == 200
        failed = wait_robot(client, {"error", "done", "stopped"})
        assert failed["error_kind"] == "refused", failed
        assert [q["job"] for q in failed["queue"]] == [first, second], failed
        assert failed["next"]["job"] == first and len(fake.programs) == sent
        # the stop cleared on the pendant: the drawing resumes, the queue goes on in order
        fake.safety = "NORMAL"
        assert send(client, stopped_job, 1, resume=True).status_code == 200
        assert wait_robot(client, {"error", "done", "stopped"})["state"] == "done"
        assert client.post("/api/robot/ready", json=ready).status_code == 200
        done = wait_robot(client, {"error", "done", "stopped"})
        assert done["state"] == "done" and done["job"] == first, done
        assert [q["job"] for q in done["queue"]] == [second]


def test_a_new_sheet_confirmed_for_a_sheet_drawn_on_since_is_refused(
    tmp_path: Path, make_fake_ur: Any
) -> None:
    # a tab's "Draw it on a new sheet?" opened over one sheet, confirmed after another tab
    # had drawn on the new one: the drawing went over that fresh drawing
    fake = make_fake_ur(run_polls=2)
    config = booth_config(tmp_path / "robot.toml", fake, max_moves=1000)
    data = tmp_path / "data"
    first, second, third = (finished_job(data, n, chosen=1) for n in (1, 2, 3))
    with booth(data, config) as client:
        assert send(client, first, 1).status_code == 200
        done = wait_robot(client, {"done", "error", "stopped"})
        seen = done["sheet"]["n"]  # what both tabs' dialogs were about: the first's sheet
        assert send(client, second, 1, new_sheet=True, sheet=seen).status_code == 200
        done = wait_robot(client, {"done", "error", "stopped"})
        assert done["state"] == "done" and done["sheet"]["n"] != seen, done
        sent = len(fake.programs)
        for refused in (
            send(client, third, 1, new_sheet=True, sheet=seen),
            send(client, third, 1, new_sheet=True, sheet=0),  # a fresh one, it said
        ):
            assert refused.status_code == 409, refused.text
            detail = refused.json()["detail"]
            assert "the sheet on the robot changed since this was confirmed" in detail
        assert len(fake.programs) == sent
        digest = client.get(f"/api/jobs/{third}/variants/1/plan").json()["digest"]
        body = {"job": third, "variant": 1, "plan": digest, "new_sheet": True}
        assert client.post("/api/robot/queue", json=body).status_code == 200
        ready = {"job": third, "variant": 1, "confirm": True, "sheet": seen}
        refused = client.post("/api/robot/ready", json=ready)
        assert refused.status_code == 409 and "changed since" in refused.text
        ready["sheet"] = done["sheet"]["n"]  # the sheet it shows now
        assert client.post("/api/robot/ready", json=ready).status_code == 200
        assert wait_robot(client, {"done", "error", "stopped"})["job"] == third


def test_which_side_failed_is_said(tmp_path: Path, make_fake_ur: Any) -> None:
    data = tmp_path / "data"
    job = finished_job(data, 1, chosen=1)
    gone = make_fake_ur()
    config = booth_config(tmp_path / "gone.toml", gone)
    gone.close()  # nothing listens there
    with booth(data, config) as client:
        assert send(client, job, 1).status_code == 200
        failed = wait_robot(client, {"error", "done", "stopped"})
        assert failed["state"] == "error" and failed["error_kind"] == "unreachable", failed
        assert failed["reachable"] is False and failed["unfinished"] == []
        assert failed["sheet"] is None  # nothing drawn: the sheet is as it was
    unsafe = make_fake_ur(safety="PROTECTIVE_STOP")
    with booth(data, booth_config(tmp_path / "unsafe.toml", unsafe)) as client:
        assert send(client, job, 1).status_code == 200
        failed = wait_robot(client, {"error", "done", "stopped"})
        assert failed["error_kind"] == "refused" and unsafe.programs == [], failed
    stops = make_fake_ur(run_polls=5, protective_stop=(0, 2))
    with booth(data, booth_config(tmp_path / "stops.toml", stops)) as client:
        assert send(client, job, 1).status_code == 200
        failed = wait_robot(client, {"error", "done", "stopped"})
        assert failed["error_kind"] == "robot" and "protective" in failed["error"].lower()
        assert failed["unfinished"][0]["status"] == "failed", failed


def test_a_pause_holds_the_time_left_and_says_who_paused(tmp_path: Path, make_fake_ur: Any) -> None:
    fake = make_fake_ur(run_polls=2, program_polls={0: 10**9})
    config = booth_config(tmp_path / "robot.toml", fake, max_moves=1000)
    job = finished_job(tmp_path / "data", 1, chosen=1)
    with booth(tmp_path / "data", config) as client:
        assert send(client, job, 1).status_code == 200
        wait_first_program(fake)
        wait_until(lambda: client.get("/api/robot").json()["program"] == 1, 10, "program 1")
        client.post("/api/robot/pause")
        paused = wait_robot_until(client, lambda s: s["paused"], "the Studio's pause")
        assert paused["paused_by"] == "studio"
        # (the poll that paused it counts the time until then as drawing)
        paused = wait_robot_until(
            client, lambda s: s["elapsed_s"] > paused["elapsed_s"] + 0.1, "a poll while paused"
        )
        held = wait_robot_until(
            client,
            lambda s: s["elapsed_s"] > paused["elapsed_s"] + 0.3,
            "time to pass while paused",
        )
        assert held["left_s"] == paused["left_s"] and held["paused"] is True
        client.post("/api/robot/play")
        wait_robot_until(client, lambda s: not s["paused"], "play")
        fake.answer("pause")  # the teach pendant's pause: the Studio did not ask for it
        paused = wait_robot_until(client, lambda s: s["paused"], "the robot's own pause")
        assert paused["paused_by"] == "robot" and paused["state"] == "sending"
        fake.answer("play")
        wait_robot_until(client, lambda s: not s["paused"], "the robot playing again")


def wait_robot_until(client: TestClient, ok: Any, what: str) -> dict[str, Any]:
    seen: list[dict[str, Any]] = []

    def reached() -> bool:
        seen.append(client.get("/api/robot").json())
        return bool(ok(seen[-1]))

    wait_until(reached, 10, what)
    return seen[-1]


def test_a_damaged_or_stale_queue_file_is_said_and_skipped(
    tmp_path: Path, make_fake_ur: Any, caplog: pytest.LogCaptureFixture
) -> None:
    import json

    fake = make_fake_ur()
    config = booth_config(tmp_path / "robot.toml", fake)
    data = tmp_path / "data"
    job = finished_job(data, 1, chosen=1)
    book = data / "queue.json"
    book.write_text("{not json")
    with booth(data, config) as client:
        assert client.get("/api/robot").json()["queue"] == []
    assert "is not readable" in caplog.text
    # a job that is gone, and one chosen otherwise since it was queued, leave the queue
    entry = {"variant": 1, "plan": "0" * 16, "name": "me.png", "queued": "2026-01-01T00:00:00Z"}
    doc = {"format": "chitrakar-robot-queue", "version": 1, "drawn": {}, "sheet": None}
    doc["queue"] = [{**entry, "job": "f" * 32}, {**entry, "job": job, "variant": 2}]
    book.write_text(json.dumps(doc))
    with booth(data, config) as client:
        assert client.get("/api/robot").json()["queue"] == []
    assert json.loads(book.read_text())["queue"] == []
    assert f"job {'f' * 32} left the drawing queue" in caplog.text
