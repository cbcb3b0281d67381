"""Chitrakar Studio's API through FastAPI's TestClient: jobs and their progress, the choice,
files, bad input, restarts, cancelling and deleting, the token and the page. The robot's routes
are tested in test_web_robot.py, the camera's in test_web_camera.py."""

from __future__ import annotations

import datetime
import io
import json
import os
import re
import signal
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _harness import LOCAL, SMALL_JOB, ago, copy_of, follow, made, png, upload, wait_until
from fastapi.testclient import TestClient
from PIL import Image

from chitrakar.output import score
from chitrakar.web import access_token, create_app, is_local_host
from chitrakar.web.jobs import MAX_UPLOAD_BYTES
from chitrakar.web.routes.page import STATIC


@pytest.mark.slow
def test_progress_events_until_done(done_job: dict[str, Any]) -> None:
    events = done_job["events"]
    stages = [e["stage"] for e in events]
    assert events[-1]["state"] == "done" and events[-1]["message"] == "2 variants ready"
    assert {"preparing", "variants"} <= set(stages)
    assert [e["done"] for e in events] == sorted(e["done"] for e in events)
    assert any(e["message"] == "Drawing variant 2 of 2" for e in events)


@pytest.mark.slow
def test_jobs_list_answers_quickly_while_a_job_runs(done_job: dict[str, Any]) -> None:
    probes = [e["probe_s"] for e in done_job["events"] if "probe_s" in e]
    assert len(probes) >= 2  # measured at several stages of the running job
    assert max(probes) < 0.5, probes


@pytest.mark.slow
def test_variants_listed_with_scores(client: TestClient, done_job: dict[str, Any]) -> None:
    job = done_job["job"]
    assert [v["index"] for v in job["variants"]] == [1, 2]
    assert all(0 < v["likeness"] <= 1 and v["points"] == 1500 for v in job["variants"])
    # what the gallery flags: an edge's run over the background (none here)
    shares = [(v["seed"], v["background_share"]) for v in job["variants"]]
    assert all(0 <= share <= 0.02 for _, share in shares), shares
    assert not any(v["scratch"] for v in job["variants"])
    assert job["variants"][1]["seed"] == job["variants"][0]["seed"] + 1 == job["base_seed"] + 1
    # the gallery says what the numbers are, in the contact sheet's words
    ranked = {v["ranked_by"] for v in job["variants"]}
    assert len(ranked) == 1 and job["likeness_meaning"] == score.RANKED_BY[ranked.pop()][1]
    assert job["drawing"] == {"size_mm": 150.0, "pen_mm": 0.5}  # the server's [drawing] size
    assert job["params"] == {
        "points": 1500,
        "variants": 2,
        "max_size": 300,
        "seed": 2026,
        "segmenter": "mediapipe",
        "frame": "portrait",
        "person": None,
        # More options, untouched: the table's defaults, the size the server's (recorded)
        "stippler": "voronoi",
        "contrast": 1.3,
        "white_cutoff": 1.0,
        "importance": "face",
        "size_mm": 150.0,
        "pen_mm": 0.5,
        "style": "auto",  # the looks: the variants spread over them
        "draw_time_min": None,  # the points given, not a sitting time
    }
    listed = client.get("/api/jobs").json()["jobs"]
    assert done_job["id"] in [j["id"] for j in listed]
    svg = client.get(f"/api/jobs/{done_job['id']}/variants/1/curve.svg")
    assert svg.status_code == 200 and svg.headers["content-type"] == "image/svg+xml"
    assert svg.text.startswith("<?xml") and "<path" in svg.text
    photo = client.get(f"/api/jobs/{done_job['id']}/photo")
    assert photo.headers["content-type"] == "image/png" and photo.content.startswith(b"\x89PNG")
    framed = client.get(f"/api/jobs/{done_job['id']}/framed.jpg")
    curve = client.get(f"/api/jobs/{done_job['id']}/variants/1/download/json").json()
    with Image.open(io.BytesIO(framed.content)) as image:  # framed as the curves are
        assert image.format == "JPEG"
        assert image.width / image.height == pytest.approx(curve["width"] / curve["height"], 0.02)
    sheet = client.get(f"/api/jobs/{done_job['id']}/contact-sheet.png")
    assert sheet.status_code == 200 and sheet.content.startswith(b"\x89PNG")


@pytest.mark.slow
def test_choose_records_the_choice(client: TestClient, chosen_job: str, data_dir: Path) -> None:
    job = client.get(f"/api/jobs/{chosen_job}").json()
    assert job["chosen"] == 2
    folder = data_dir / "jobs" / chosen_job
    assert json.loads((folder / "variants.json").read_text())["chosen"] == 2
    assert (folder / "chosen" / "curve.json").read_bytes() == (
        folder / "variant-02" / "curve.json"
    ).read_bytes()
    assert client.post(f"/api/jobs/{chosen_job}/choose", json={"variant": 7}).status_code == 404


@pytest.mark.slow
def test_plan_and_downloads(client: TestClient, chosen_job: str) -> None:
    base = f"/api/jobs/{chosen_job}/variants/2"
    plan = client.get(f"{base}/plan").json()
    assert 0 < plan["planned_s"] < plan["stop_and_go_s"] and plan["path_length_m"] > 0
    assert max(plan["size_mm"]) == pytest.approx(150.0) and plan["robot_ok"] is True
    preview = plan["preview"]
    # a time per step: the vertices, and each the pen is held at again (touch-down, lift)
    assert len(preview["path_mm"]) + len(preview["held"]) == len(preview["t"]) > 1000
    assert len(preview["held"]) == 2 * plan["programs"]
    # the clock ends at the planned time, the touch-downs and lifts in it
    assert preview["t"][0] == 0 and preview["t"][-1] == pytest.approx(plan["planned_s"], abs=0.01)

    svg = client.get(f"{base}/download/svg")
    assert svg.text.startswith("<?xml") and 'width="500mm"' in svg.text
    assert svg.headers["content-disposition"].startswith("attachment;")
    script = client.get(f"{base}/download/urscript")
    assert script.text.startswith("def chitrakar_001():")
    assert script.text.count("\ndef chitrakar_") + 1 == plan["programs"]
    gcode = client.get(f"{base}/download/gcode")
    assert "G21" in gcode.text.splitlines()
    curve = client.get(f"{base}/download/json").json()
    assert curve["format"] == "chitrakar-curve" and curve["points"] == 1500


@pytest.mark.slow
def test_device_and_paper_choice(client: TestClient, chosen_job: str) -> None:
    import re

    info = client.get("/api/info").json()
    names = {d["name"] for d in info["devices"]}
    assert {"ur5", "axidraw-v3", "grbl-servo", "hp7475a"} <= names and "a4" in info["papers"]
    base = f"/api/jobs/{chosen_job}/variants/2"
    robot = client.get(f"{base}/plan").json()
    grbl = client.get(f"{base}/plan", params={"device": "grbl-servo", "paper": "a4"}).json()
    assert grbl["device"] == "grbl-servo" and grbl["paper"].startswith("a4 portrait")
    assert grbl["planned_s"] != robot["planned_s"] and grbl["sheet_mm"] == [210.0, 297.0]
    gcode = client.get(f"{base}/download/gcode", params={"device": "grbl-servo"}).text
    assert gcode.startswith("; chitrakar") and "GRBL pen plotter" in gcode
    assert len(set(re.findall(r"F(\d+)", gcode))) > 10  # the planned feed of each segment
    svg = client.get(f"{base}/download/svg", params={"device": "axidraw-v3", "paper": "a4"})
    assert 'width="210mm"' in svg.text and 'height="297mm"' in svg.text
    # files for two machines do not share a name
    assert svg.headers["content-disposition"].endswith('-02-axidraw-v3-a4.svg"')
    hpgl = client.get(f"{base}/download/hpgl", params={"device": "hp7475a"})
    assert hpgl.status_code == 200 and hpgl.text.startswith("IN;")
    assert hpgl.text.count("PD") == 1
    refused = client.get(f"{base}/download/urscript", params={"device": "axidraw-v3"})
    assert refused.status_code == 409 and "takes no URScript" in refused.json()["detail"]
    wrong = client.get(f"{base}/download/gcode", params={"device": "axidraw-v3"})
    assert wrong.status_code == 409 and "takes svg" in wrong.json()["detail"]
    unknown = client.get(f"{base}/plan", params={"device": "plotomatic"})
    assert unknown.status_code in (400, 422) and "no device" in unknown.json()["detail"]
    # the request's own mistakes are refused as such, never a server error (500)
    robot_hpgl = client.get(f"{base}/download/hpgl", params={"device": "ur5"})
    assert robot_hpgl.status_code == 409 and "not hpgl" in robot_hpgl.json()["detail"]
    for paper in ("10x10", "../../etc", "nanxnan"):
        bad = client.get(f"{base}/plan", params={"device": "axidraw-v3", "paper": paper})
        assert bad.status_code == 422, (paper, bad.text)
        assert bad.json()["detail"].count("\n") == 0
    odd = client.get(f"{base}/download/hpgl", params={"device": "hp7475a", "paper": "300x200mm"})
    assert odd.status_code == 409 and "takes the papers" in odd.json()["detail"]


@pytest.mark.slow
def test_size_margin_and_fit_choice(client: TestClient, chosen_job: str) -> None:
    # issue 30: the Studio plans at a size, a margin, or fitted to the paper, as `plan` does
    base = f"/api/jobs/{chosen_job}/variants/2"
    a4 = {"device": "axidraw-v3", "paper": "a4"}
    own = client.get(f"{base}/plan", params=a4).json()
    assert max(own["size_mm"]) == pytest.approx(150.0) and own["fit"] is False  # the job's
    small = client.get(f"{base}/plan", params={**a4, "size": "100mm"}).json()
    assert max(small["size_mm"]) == pytest.approx(100.0)
    fit = client.get(f"{base}/plan", params={**a4, "fit": "true", "margin": "15mm"}).json()
    width, height = fit["line_mm"]
    room = (210 - 30, 297 - 30)
    assert fit["fit"] is True and width <= room[0] + 0.1 and height <= room[1] + 0.1
    assert min(room[0] - width, room[1] - height) <= 0.1  # fills the margins to 0.1 mm
    svg = client.get(f"{base}/download/svg", params={**a4, "fit": "true", "margin": "15mm"})
    assert svg.status_code == 200 and 'stroke-width="0.5mm"' in svg.text  # the job's pen
    assert svg.headers["content-disposition"].endswith('-02-axidraw-v3-a4-15mm-fit.svg"')
    big = client.get(f"{base}/plan", params={**a4, "size": "400mm"})
    assert 400 <= big.status_code < 500 and "mm at most there" in big.json()["detail"]
    both = client.get(f"{base}/plan", params={**a4, "size": "100mm", "fit": "true"})
    assert 400 <= both.status_code < 500 and "not both" in both.json()["detail"]


def test_bad_photos_are_refused_with_the_reason(client: TestClient) -> None:
    before = len(client.get("/api/jobs").json()["jobs"])
    response = upload(client, b"this is not a photo at all", "notes.txt")
    assert response.status_code == 400
    assert response.json()["detail"] == "notes.txt: not an image (format not recognised)"
    # the name does not decide the type
    response = upload(client, b"GIF89a but no more", "photo.jpg")
    assert response.status_code == 400 and "photo.jpg" in response.json()["detail"]
    response = upload(client, png(np.zeros((20, 40, 3), np.uint8)), "tiny.png")
    assert response.status_code == 400 and "at least 32 px" in response.json()["detail"]
    response = upload(client, b"", "empty.png")
    assert response.status_code == 400 and "empty" in response.json()["detail"]
    response = upload(client, b"x", "../../etc/passwd")
    assert response.status_code == 400 and response.json()["detail"].startswith("passwd:")
    assert len(client.get("/api/jobs").json()["jobs"]) == before


@pytest.mark.slow
def test_two_uploads_of_the_same_bomb_at_once_are_both_refused(client: TestClient) -> None:
    out = io.BytesIO()
    Image.new("L", (10_000, 10_100), 0).save(out, format="PNG")  # 96 KB declaring 101 Mpx
    bomb = out.getvalue()
    before = len(client.get("/api/jobs").json()["jobs"])
    answers: list[Any] = []
    start = threading.Barrier(2)

    def send() -> None:
        start.wait()
        answers.append(upload(client, bomb, "bomb.png"))

    threads = [threading.Thread(target=send) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    # the limit is per call (not a process-wide switch two threads could race on)
    assert [a.status_code for a in answers] == [400, 400]
    for a in answers:
        assert a.json()["detail"] == (
            "bomb.png: image is 101.0 Mpx (10000 x 10100 px), more than the 80 Mpx this "
            "reads; shrink it first"
        ) or a.json()["detail"].startswith("bomb.png: image is 101.0 Mpx, more than the 80 Mpx")
    assert len(client.get("/api/jobs").json()["jobs"]) == before


def test_uploads_wait_for_a_decoding_slot_then_say_busy(
    client: TestClient, astronaut_bytes: bytes, monkeypatch: pytest.MonkeyPatch
) -> None:
    from chitrakar.web import jobs

    slots = threading.BoundedSemaphore(1)
    monkeypatch.setattr(jobs, "_DECODES", slots)
    monkeypatch.setattr(jobs, "DECODE_WAIT_S", 0.2)
    assert slots.acquire()  # another upload is being decoded
    try:
        response = upload(client, astronaut_bytes)
    finally:
        slots.release()
    assert response.status_code == 503 and "busy" in response.json()["detail"]
    assert jobs.default_max_jobs() >= 1
    room = jobs.SERVER_MB + jobs.DECODE_SLOTS * jobs.DECODE_MB
    assert room + jobs.default_max_jobs() * jobs.JOB_MB <= jobs.MEMORY_BOUND_MB


def test_bad_parameters_are_refused(client: TestClient, astronaut_bytes: bytes) -> None:
    cases = {
        # each named by the page's label (the table's), never by a command-line flag
        "points": ("2", "Points must be between 3"),
        "variants": ("0", "Variants must be between 1"),
        "max_size": ("10", "Working size (px) must be between 32"),
        "segmenter": ("sam", "Segmenter must be one of mediapipe, maskrcnn, none, got 'sam'"),
        "frame": ("square", "Framing must be one of portrait, shoulders, full, got 'square'"),
        "person": ("0", "Person counts from 1"),
    }
    for field, (value, message) in cases.items():
        response = upload(client, astronaut_bytes, **{field: value})
        assert response.status_code == 422 and message in response.json()["detail"], field
    response = upload(client, astronaut_bytes, points="many")
    # pydantic's own refusals name the field by its label too, not by its form name
    assert response.status_code == 422 and response.json()["detail"].startswith("Points:")
    response = upload(client, astronaut_bytes, max_size="big")
    assert response.json()["detail"].startswith("Working size (px):"), response.json()


def test_too_large_uploads_are_refused_early(client: TestClient) -> None:
    big = b"\x89PNG\r\n\x1a\n" + bytes(MAX_UPLOAD_BYTES)
    response = upload(client, big, "big.png")  # Content-Length says it all: refused unread
    assert response.status_code == 413 and "larger than 25 MB" in response.json()["detail"]

    def chunks() -> Iterator[bytes]:  # no Content-Length: counted while it arrives
        yield b'--b\r\nContent-Disposition: form-data; name="photo"; filename="a.png"\r\n\r\n'
        for _ in range(26):
            yield bytes(2**20)
        yield b"\r\n--b--\r\n"

    response = client.post(
        "/api/jobs", content=chunks(), headers={"Content-Type": "multipart/form-data; boundary=b"}
    )
    assert response.status_code == 413
    response = client.post("/api/robot/stop", content=b"x" * 2**20)
    assert response.status_code == 413  # commands are small too
    assert "photo" not in response.json()["detail"]  # and the refusal says what was too large
    assert "64 KB" in response.json()["detail"]

    def command() -> Iterator[bytes]:  # the same, counted while it arrives
        yield b"x" * 2**20

    response = client.post(f"/api/jobs/{'0' * 32}/choose", content=command())
    assert response.status_code == 413 and "64 KB" in response.json()["detail"]


def test_malformed_json_is_said_so(client: TestClient) -> None:
    response = client.post(
        f"/api/jobs/{'0' * 32}/choose",
        content=b"{bad",
        headers={"Content-Type": "application/json"},
    )
    assert response.status_code == 422
    assert response.json()["detail"].startswith("Request: not valid JSON (")


@pytest.mark.slow
def test_bad_ids_are_not_found(client: TestClient, done_job: dict[str, Any]) -> None:
    job_id = done_job["id"]
    for path in (
        "/api/jobs/nothing",
        "/api/jobs/" + "a" * 32,
        "/api/jobs/" + job_id.upper(),
        "/api/jobs/..%2f..%2fjob.json",
        "/api/jobs/%2e%2e/photo",
        f"/api/jobs/{job_id}x/photo",
        "/api/jobs/nothing/events",
        f"/api/jobs/{job_id}/variants/3/curve.svg",
        f"/api/jobs/{job_id}/variants/0/plan",
        f"/api/jobs/{job_id}/variants/-1/download/svg",
        f"/api/jobs/{job_id}/variants/1/download/exe",
    ):
        response = client.get(path)
        assert response.status_code == 404, path
        assert isinstance(response.json()["detail"], str)
    assert client.get(f"/api/jobs/{job_id}/variants/one/plan").status_code == 422


@pytest.mark.slow
def test_photo_without_a_person_ends_in_an_error(client: TestClient, rocket_png: Path) -> None:
    response = upload(client, rocket_png.read_bytes(), "rocket.png")
    assert response.status_code == 201
    events = follow(client, response.json()["id"])
    job = events[-1]
    assert job["state"] == "error" and job["error_type"] == "SegmentationError"
    assert job["error"].startswith("no person found in the photo")
    # in plain words on the page: no command-line options
    assert job["message"].startswith("No person found in the photo (largest region covers")
    assert "--" not in job["message"] and job["message"].endswith(").")
    assert "another photo" in job["hint"]
    assert job["variants"] == []


@pytest.mark.slow
def test_a_photo_without_a_face_is_refused_at_the_booth(client: TestClient, tmp_path: Path) -> None:
    import skimage.data

    from chitrakar.web.jobs import HINTS

    # scikit-image's coffee cup: its spoon's reflection fools the face detector alone
    response = upload(client, png(skimage.data.coffee()), "coffee.png")
    assert response.status_code == 201
    job = follow(client, response.json()["id"])[-1]
    assert job["state"] == "error" and job["error_type"] == "NoFaceError", job
    # named as the person named it (it said the job's copy, photo.png)
    assert job["message"].startswith("No face found on coffee.png"), job["message"]
    assert "--" not in job["message"]  # no command-line advice on the page
    assert job["hint"] == HINTS["NoFaceError"] and "again" in job["hint"]
    assert job["variants"] == []


@pytest.mark.slow
def test_restart_keeps_jobs_and_choices(
    data_dir: Path, chosen_job: str, client: TestClient, tmp_path: Path
) -> None:
    before = {j["id"]: j for j in client.get("/api/jobs").json()["jobs"]}
    with TestClient(create_app(copy_of(data_dir, tmp_path)), base_url=LOCAL) as again:
        after = {j["id"]: j for j in again.get("/api/jobs").json()["jobs"]}
        assert after.keys() == before.keys()
        assert after[chosen_job]["chosen"] == 2 and after[chosen_job]["state"] == "done"
        assert again.get(f"/api/jobs/{chosen_job}/variants/2/download/urscript").is_success


@pytest.mark.slow
def test_a_job_cut_short_by_a_restart_says_so(tmp_path: Path, astronaut_bytes: bytes) -> None:
    with TestClient(create_app(tmp_path, max_jobs=1), base_url=LOCAL) as client:
        job = upload(client, astronaut_bytes).json()
        follow(client, job["id"])
    path = tmp_path / "jobs" / job["id"] / "job.json"
    doc = json.loads(path.read_text())
    (tmp_path / "jobs" / job["id"] / "variants.json").unlink()
    path.write_text(json.dumps({**doc, "state": "running", "stage": "variants"}))
    (tmp_path / "jobs" / "not-a-job").mkdir()  # ignored: not a job id
    with TestClient(create_app(tmp_path), base_url=LOCAL) as client:
        jobs = client.get("/api/jobs").json()["jobs"]
    assert [j["id"] for j in jobs] == [job["id"]]
    assert jobs[0]["state"] == "error" and jobs[0]["error"].startswith("interrupted")
    assert json.loads(path.read_text())["state"] == "error"


@pytest.mark.slow
def test_a_job_can_be_cancelled_queued_or_running(
    tmp_path: Path, astronaut_bytes: bytes, capfd: pytest.CaptureFixture[str]
) -> None:
    app = create_app(tmp_path, max_jobs=1)
    with TestClient(app, base_url=LOCAL) as client:
        running = upload(client, astronaut_bytes, points="20000", max_size="600").json()
        queued = upload(client, astronaut_bytes).json()  # waits: one worker
        with client.stream("GET", f"/api/jobs/{running['id']}/events") as response:
            for line in response.iter_lines():
                if line.startswith("data: ") and '"stage": "preparing"' in line:
                    break
        assert client.get(f"/api/jobs/{queued['id']}").json()["state"] == "queued"
        gone = client.post(f"/api/jobs/{queued['id']}/cancel", json={}).json()
        assert gone["state"] == "error" and gone["error_type"] == "cancelled"
        also = upload(client, astronaut_bytes).json()  # cancelled, then deleted, while queued
        client.post(f"/api/jobs/{also['id']}/cancel", json={})
        assert client.delete(f"/api/jobs/{also['id']}").status_code == 200
        stopped = client.post(f"/api/jobs/{running['id']}/cancel", json={})
        assert stopped.status_code == 200
        final = follow(client, running["id"])[-1]
        assert final["state"] == "error" and final["error_type"] == "cancelled"
        assert final["message"] == "Cancelled." and final["hint"]
        assert app.state.store.running() == 0  # its process ended, the worker is free
        assert client.post(f"/api/jobs/{running['id']}/cancel", json={}).status_code == 409
        assert client.post(f"/api/jobs/{'0' * 32}/cancel", json={}).status_code == 404
        # the cancelled queued job never starts on the freed worker: one queued after it
        # starts (one worker, in order), and by then the worker has passed it by
        later = upload(client, astronaut_bytes).json()
        wait_until(
            lambda: client.get(f"/api/jobs/{later['id']}").json()["state"] != "queued",
            60,
            "the job queued after it to start",
        )
        assert client.get(f"/api/jobs/{queued['id']}").json()["error_type"] == "cancelled"
        client.post(f"/api/jobs/{later['id']}/cancel", json={})
        assert follow(client, later["id"])[-1]["error_type"] == "cancelled"
        assert app.state.store.running() == 0
        # the photo it was made from is kept (nothing the user made is lost); the half-made
        # variants and .tmp files its process left are not
        left = sorted(p.name for p in (tmp_path / "jobs" / running["id"]).iterdir())
        assert left == ["job.json", "photo.png"], left
    assert "Traceback" not in capfd.readouterr().err  # the deleted queued job was skipped


@pytest.mark.slow
def test_a_crashed_job_process_fails_only_its_job(tmp_path: Path, astronaut_bytes: bytes) -> None:
    app = create_app(tmp_path)
    with TestClient(app, base_url=LOCAL) as client:
        job = upload(client, astronaut_bytes, points="20000", max_size="600").json()
        with client.stream("GET", f"/api/jobs/{job['id']}/events") as response:
            for line in response.iter_lines():
                if line.startswith("data: ") and '"stage": "preparing"' in line:
                    break
        process = app.state.store.runner.process(job["id"])
        assert process is not None
        os.kill(process.pid, signal.SIGKILL)  # what the OOM killer or a segfault does
        final = follow(client, job["id"])[-1]
        assert final["state"] == "error" and final["error_type"] == "killed"
        assert final["error"] == "the job's process was ended by signal SIGKILL (exit code -9)"
        assert "bug" not in final["hint"] and "out of memory" in final["hint"]
        assert client.get("/api/jobs").status_code == 200  # the server carries on


def test_token_required_for_a_non_local_app(tmp_path: Path) -> None:
    app = create_app(tmp_path, token="s3cret-token")
    with TestClient(app, base_url="http://studio.example:8000") as client:
        assert client.get("/").status_code == 200  # the page, which then asks for the token
        for bad in ({}, {"Authorization": "Bearer wrong"}, {"Authorization": "s3cret-token"}):
            response = client.get("/api/jobs", headers=bad)
            assert response.status_code == 401 and "token" in response.json()["detail"]
        assert client.get("/api/jobs?token=nope").status_code == 401
        good = {"Authorization": "Bearer s3cret-token"}
        assert client.get("/api/jobs", headers=good).json()["jobs"] == []
        assert client.get("/api/jobs?token=s3cret-token").status_code == 200
        assert client.get("/api/robot").status_code == 401
    assert access_token("0.0.0.0", None) and access_token("192.168.1.20", None)
    assert access_token("127.0.0.1", None) is None and access_token("::1", None) is None
    assert access_token("localhost", "given") == "given"
    assert is_local_host("127.0.0.5") and not is_local_host("10.0.0.1")


def test_local_app_refuses_other_names_and_sites(client: TestClient, tmp_path: Path) -> None:
    with TestClient(create_app(tmp_path), base_url="http://rebound.example") as other:
        assert other.get("/api/jobs").status_code == 403
        assert other.get("/").status_code == 403
    evil = {"Origin": "http://evil.example"}
    response = client.post("/api/robot/stop", headers=evil)
    assert response.status_code == 403 and "cross-site" in response.json()["detail"]
    same = {"Origin": LOCAL}
    assert client.post("/api/robot/stop", headers=same).status_code == 200
    page = client.get("/")
    assert page.status_code == 200 and "Chitrakar Studio" in page.text
    assert "script-src 'self'" in page.headers["content-security-policy"]
    assert page.headers["x-content-type-options"] == "nosniff"
    assert client.get("/static/style.css").status_code == 200
    assert '<script type="module" src="/static/main.js">' in page.text
    display = client.get("/display")  # the audience's screen: the other entry
    assert display.status_code == 200
    assert '<script type="module" src="/static/display.js">' in display.text
    # the pages' ES modules: each one served as JavaScript (a module served otherwise is
    # refused under nosniff), and every one of static/ imported from an entry
    wanted, served = ["main.js", "display.js"], set()
    while wanted:
        name = wanted.pop()
        if name in served:
            continue
        served.add(name)
        module = client.get(f"/static/{name}")
        assert module.status_code == 200, name
        assert module.headers["content-type"] == "text/javascript; charset=utf-8", name
        wanted += re.findall(r'^import .* from "\./([\w-]+\.js)";$', module.text, re.M)
    assert served == {p.name for p in STATIC.glob("*.js")}


def test_info_without_camera_or_robot(client: TestClient) -> None:
    info = client.get("/api/info").json()
    assert info["camera"] is None and info["robot"] == {"configured": False, "host": None}
    assert info["defaults"]["points"] == 10_000 and info["defaults"]["variants"] == 6
    assert 10_000 in info["choices"]["points"]
    assert client.post("/api/camera/capture").status_code == 404
    body = {"job": "0" * 32, "variant": 1, "plan": "0" * 16, "confirm": True}
    response = client.post("/api/robot/send", json=body)
    assert response.status_code == 409 and "no robot is configured" in response.json()["detail"]


@pytest.mark.slow
def test_the_pictures_are_drawn_at_the_size_the_server_plans(
    tmp_path: Path, astronaut_bytes: bytes
) -> None:
    config = tmp_path / "small.toml"
    config.write_text('[drawing]\nsize = "100mm"\n')
    with TestClient(create_app(tmp_path / "data", config_path=config), base_url=LOCAL) as small:
        job = upload(small, astronaut_bytes, variants="1").json()
        assert follow(small, job["id"])[-1]["state"] == "done"
        shown = small.get(f"/api/jobs/{job['id']}").json()
        assert shown["drawing"] == {"size_mm": 100.0, "pen_mm": 0.5}
        curve = small.get(f"/api/jobs/{job['id']}/variants/1/download/json").json()
        plan = small.get(f"/api/jobs/{job['id']}/variants/1/plan").json()
    # the pen drawn to the same scale as the plan's drawing: 0.5 mm of the 100 mm long side
    assert curve["drawing"]["size_mm"] == 100.0 and max(plan["size_mm"]) == pytest.approx(100.0)
    assert curve["drawing"]["pen_px"] == pytest.approx(
        0.5 / 100 * max(curve["width"], curve["height"])
    )


@pytest.mark.slow
def test_a_job_and_its_photo_can_be_deleted(tmp_path: Path, astronaut_bytes: bytes) -> None:
    app = create_app(tmp_path, max_jobs=1)
    with TestClient(app, base_url=LOCAL) as client:
        done = upload(client, astronaut_bytes, seed="3").json()
        assert follow(client, done["id"])[-1]["state"] == "done"
        assert client.get(f"/api/jobs/{done['id']}/variants/1/plan").is_success  # planned
        running = upload(client, astronaut_bytes, points="20000", max_size="600").json()
        refused = client.delete(f"/api/jobs/{running['id']}")
        assert refused.status_code == 409 and "cancel it first" in refused.json()["detail"]
        assert client.delete(f"/api/jobs/{done['id']}").json() == {"deleted": done["id"]}
        assert not (tmp_path / "jobs" / done["id"]).exists()  # the photo and every file
        assert client.get(f"/api/jobs/{done['id']}").status_code == 404
        assert client.get(f"/api/jobs/{done['id']}/photo").status_code == 404
        assert client.get(f"/api/jobs/{done['id']}/variants/1/plan").status_code == 404
        assert done["id"] not in [j["id"] for j in client.get("/api/jobs").json()["jobs"]]
        assert client.delete(f"/api/jobs/{done['id']}").status_code == 404
        client.post(f"/api/jobs/{running['id']}/cancel", json={})
        assert follow(client, running["id"])[-1]["error_type"] == "cancelled"
        assert client.delete(f"/api/jobs/{running['id']}").status_code == 200
    # a removal cut short (the server stopped mid-way) is finished at the next start
    left = tmp_path / "jobs" / f"{'a' * 32}.deleted"
    (left / "variant-01").mkdir(parents=True)
    with TestClient(create_app(tmp_path), base_url=LOCAL) as client:
        assert client.get("/api/jobs").json()["jobs"] == []
    assert not left.exists()


# the next sitter (issue 28): names, the list's pages, the day's photos deleted


def test_a_job_is_named_at_upload_and_renamed_later(tmp_path: Path, astronaut_bytes: bytes) -> None:
    def post(name: str) -> Any:
        photo = {"photo": ("me.png", astronaut_bytes, "image/png")}
        return client.post("/api/jobs", files=photo, data={**SMALL_JOB, "name": name})

    with TestClient(create_app(tmp_path, max_jobs=1), base_url=LOCAL) as client:
        refused = post("x" * 61)  # refused before the photo is read or anything written
        assert refused.status_code == 422 and "at most 60 characters" in refused.json()["detail"]
        assert client.get("/api/jobs").json()["total"] == 0
        job = post("  Asha ").json()
        assert job["name"] == "Asha" and job["photo_name"] == "me.png"
        client.post(f"/api/jobs/{job['id']}/cancel", json={})
        renamed = client.patch(f"/api/jobs/{job['id']}", json={"name": "Ticket 42"})
        assert renamed.status_code == 200 and renamed.json()["name"] == "Ticket 42"
        assert client.get("/api/jobs").json()["jobs"][0]["name"] == "Ticket 42"
        for bad in ({"name": 42}, {"nom": "x"}, {}, {"name": "y" * 61}):
            assert client.patch(f"/api/jobs/{job['id']}", json=bad).status_code == 422, bad
        assert client.patch(f"/api/jobs/{'0' * 32}", json={"name": "x"}).status_code == 404
        assert client.patch(f"/api/jobs/{job['id']}", json={"name": None}).json()["name"] is None
        assert json.loads((tmp_path / "jobs" / job["id"] / "job.json").read_text())["name"] is None


def test_jobs_are_listed_a_page_at_a_time(tmp_path: Path) -> None:
    jobs = [made(tmp_path, n, ago(30 - n), f"sitter {n}") for n in range(1, 26)]
    with TestClient(create_app(tmp_path), base_url=LOCAL) as client:
        first = client.get("/api/jobs").json()  # every visitor's photo, unpaged
        assert (first["total"], first["offset"], first["limit"], len(first["jobs"])) == (
            25,
            0,
            20,
            20,
        )
        assert first["jobs"][0]["id"] == jobs[-1] and first["jobs"][0]["name"] == "sitter 25"
        rest = client.get("/api/jobs?offset=20&limit=10").json()
        assert [j["id"] for j in rest["jobs"]] == jobs[4::-1] and rest["total"] == 25
        for bad in ("limit=0", "limit=101", "offset=-1", "limit=x"):
            assert client.get(f"/api/jobs?{bad}").status_code == 422, bad


def test_the_days_photos_are_deleted_except_those_drawn_or_held(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    today = [made(tmp_path, n, ago(0.0001 * n), f"sitter {n}") for n in range(1, 5)]
    yesterday = made(tmp_path, 9, ago(1))
    with TestClient(create_app(tmp_path), base_url=LOCAL) as client:
        studio = client.app.state.studio  # type: ignore[attr-defined]
        drawn, held = today[0], today[1]
        monkeypatch.setattr(studio.robot, "drawing", lambda job_id: 2 if job_id == drawn else None)
        studio.store.held = lambda job_id: "waiting for the robot" if job_id == held else None
        for body in ({}, {"confirm": False}, {"confirm": "yes"}, {"confirm": True, "day": "x"}):
            refused = client.post("/api/jobs/delete-day", json=body)
            assert refused.status_code == 422, body
        assert client.get("/api/jobs").json()["total"] == 5  # nothing deleted
        done = client.post("/api/jobs/delete-day", json={"confirm": True}).json()
        assert done["day"] == datetime.date.today().isoformat()
        assert sorted(j["id"] for j in done["deleted"]) == sorted(today[2:])
        assert {j["name"] for j in done["deleted"]} == {"sitter 3", "sitter 4"}
        kept = {j["id"]: j["reason"] for j in done["kept"]}
        assert kept[held] == "waiting for the robot" and "drawing variant 2" in kept[drawn]
        for job in today[2:]:
            assert not (tmp_path / "jobs" / job).exists()  # photo and curves
        listed = {j["id"] for j in client.get("/api/jobs").json()["jobs"]}
        assert listed == {drawn, held, yesterday}
        # another day, by its date: yesterday's
        day = datetime.date.today() - datetime.timedelta(days=1)
        other = client.post("/api/jobs/delete-day", json={"confirm": True, "day": day.isoformat()})
        assert [j["id"] for j in other.json()["deleted"]] == [yesterday]


# hostile inputs (from the hostile passes)


@pytest.mark.parametrize("full", ["folder", "photo.png", "job.json"])
def test_a_refused_upload_leaves_nothing_behind(
    full: str, tmp_path: Path, astronaut_bytes: bytes, monkeypatch: pytest.MonkeyPatch
) -> None:
    import errno

    from chitrakar.errors import OutputError
    from chitrakar.web import store

    jobs = tmp_path / "jobs"
    no_space = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    write, make_folder = store.atomic_write, Path.mkdir

    def full_disk_write(path: Path, *args: Any) -> None:
        if path.name == full:
            raise OutputError(f"cannot write {path}: {no_space.strerror}")
        write(path, *args)

    def full_disk_folder(self: Path, *args: Any, **kwargs: Any) -> None:
        if full == "folder" and self.parent == jobs:
            raise no_space
        make_folder(self, *args, **kwargs)

    with TestClient(create_app(tmp_path), base_url=LOCAL) as client:
        monkeypatch.setattr(store, "atomic_write", full_disk_write)
        monkeypatch.setattr(Path, "mkdir", full_disk_folder)
        response = upload(client, astronaut_bytes)
        monkeypatch.undo()
        assert response.status_code == 507, response.text
        assert no_space.strerror in response.json()["detail"]
        # no empty job folder, no job left queued for ever (or failed as "internal error")
        assert client.get("/api/jobs").json()["jobs"] == []
        assert list(jobs.iterdir()) == []


def test_a_photo_whose_decode_would_not_fit_is_refused_from_its_header(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from chitrakar.web import jobs

    out = io.BytesIO()  # 4 KB of WebP declaring 40 Mpx: 650 MB to decode (three took 2.48 GB)
    Image.new("RGB", (6400, 6250), "white").save(out, format="WEBP", lossless=True)
    webp = out.getvalue()
    assert len(webp) < 10_000

    def decoded(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("the photo was decoded")

    monkeypatch.setattr(jobs, "photo_from_bytes", decoded)
    with TestClient(create_app(tmp_path), base_url=LOCAL) as client:
        for _ in range(3):
            refused = upload(client, webp, "huge.webp")
            assert refused.status_code == 413, refused.text
            detail = refused.json()["detail"]
            assert detail.startswith("huge.webp: this 6400 x 6250 px WEBP photo (40.0 Mpx)")
            assert f"more than the {jobs.DECODE_MB} MB" in detail and "\n" not in detail
        assert client.get("/api/jobs").json()["jobs"] == []
    # what the check counts is what the decode takes: under the bound for the largest photo
    # the decoder takes in any other format
    pixels = jobs.capture.MAX_PIXELS
    assert jobs.decode_megabytes(pixels, 1, "PNG") <= jobs.DECODE_MB
    assert jobs.decode_megabytes(pixels // 2, 1, "WEBP") > jobs.DECODE_MB


@pytest.mark.slow
def test_a_job_records_the_artists_options_and_its_drawing_is_planned_at_its_size(
    tmp_path: Path, astronaut_bytes: bytes
) -> None:
    chosen = {"contrast": "1.5", "pen_mm": "0.3", "size_mm": "120", "white_cutoff": "0.95"}
    chosen |= {"stippler": "voronoi", "importance": "face"}
    with TestClient(create_app(tmp_path / "data"), base_url=LOCAL) as studio:
        job = upload(studio, astronaut_bytes, variants="1", **chosen).json()
        assert follow(studio, job["id"])[-1]["state"] == "done"
        shown = studio.get(f"/api/jobs/{job['id']}").json()
        curve = studio.get(f"/api/jobs/{job['id']}/variants/1/download/json").json()
        plan = studio.get(f"/api/jobs/{job['id']}/variants/1/plan").json()
    record = json.loads((tmp_path / "data" / "jobs" / job["id"] / "job.json").read_text())
    for params in (shown["params"], record["params"], curve["params"]):
        assert params["contrast"] == 1.5 and params["white_cutoff"] == 0.95
        assert params["size_mm"] == 120.0 and params["pen_mm"] == 0.3
    assert shown["drawing"] == {"size_mm": 120.0, "pen_mm": 0.3}
    assert curve["drawing"]["pen_px"] == pytest.approx(
        0.3 / 120 * max(curve["width"], curve["height"])
    )
    # the plan is the job's size, not the server's 150 mm
    assert max(plan["size_mm"]) == pytest.approx(120.0)


def test_the_artists_options_are_refused_by_the_tables_rules(
    client: TestClient, astronaut_bytes: bytes
) -> None:
    cases = {
        "contrast": ("0", "Contrast must be positive"),
        "white_cutoff": ("1.5", "White cut-off must be in (0, 1]"),
        "size_mm": ("5", "Size (mm) must be between 10 mm and 5 m"),
        "pen_mm": ("0.01", "Pen (mm) must be between 0.05 mm"),
        "stippler": ("ink", "Stippler must be one of voronoi, probabilistic, got 'ink'"),
        "importance": ("hair", "Importance must be one of face, none"),
        "points": ("100001", "Points must be between 3 and 100,000"),
    }
    before = len(client.get("/api/jobs").json()["jobs"])
    for field, (value, message) in cases.items():
        response = upload(client, astronaut_bytes, **{field: value})
        assert response.status_code == 422, (field, response.text)
        assert message in response.json()["detail"], field
    response = upload(client, astronaut_bytes, size_mm="100", pen_mm="12")  # a tenth at most
    assert response.status_code == 422 and "Pen (mm)" in response.json()["detail"]
    response = upload(client, astronaut_bytes, contrast="strong")
    assert response.status_code == 422 and response.json()["detail"].startswith("Contrast:")
    assert len(client.get("/api/jobs").json()["jobs"]) == before  # nothing made
