"""web/store.py: the Studio's job records (what the gallery is shown of them) and the job
processes it runs."""

from __future__ import annotations

import io
import json
import logging
import os
import sys
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _harness import (
    ago,
    alive,
    at_work,
    children,
    chitrakar_process,
    cpu_seconds,
    finished_job,
    job_doc,
    made,
    process_ended,
    wait_until,
    write_job,
)
from PIL import Image

from chitrakar.errors import OutputError


def test_gallery_flags_a_variant_with_a_scratch() -> None:
    from chitrakar.web import store

    def variant(index: int, scratches: int, run: float) -> dict[str, Any]:
        scratch = {"longest_background_px": run, "longest_background_share": run / 600}
        return {
            "index": index,
            "seed": index,
            "score": {"ssim": 0.8, "correlation": 0.9},
            "length_px": 1000.0,
            "points": 100,
            "scratch": {**scratch, "scratches": scratches},
        }

    record = store._Record(
        doc={"id": "x", "state": "done"},
        variants={"variants": [variant(1, 0, 0.0), variant(2, 1, 122.0)], "base_seed": 1},
    )
    shown = store._public(record)["variants"]
    assert [v["scratch"] for v in shown] == [False, True]
    assert shown[1]["background_px"] == 122.0
    # variants made before the scratch record existed show no flag
    record.variants["variants"][0].pop("scratch")  # type: ignore[index]
    assert store._public(record)["variants"][0]["scratch"] is False


def test_gallery_names_each_variants_style() -> None:
    from chitrakar.web import store

    def variant(index: int, style: str) -> dict[str, Any]:
        return {"index": index, "seed": index, "score": None, "length_px": 1.0, "points": 100,
                "style": style}  # fmt: skip

    listed = [variant(1, "open"), variant(2, "engraved")]
    record = store._Record(
        doc={"id": "x", "state": "done"}, variants={"variants": listed, "base_seed": 1}
    )
    assert [v["style"] for v in store._public(record)["variants"]] == ["open", "engraved"]
    listed[0].pop("style")  # variants made before the styles: none named
    assert store._public(record)["variants"][0]["style"] is None


def test_gallery_says_a_faceless_likeness_is_the_tone() -> None:
    from chitrakar.output import score
    from chitrakar.web import store

    # no face found (a blank photo, person detection off): the number is the tone's SSIM
    faceless = {"index": 1, "seed": 1, "likeness": None, "length_px": 9.0, "points": 4}
    faceless["score"] = {"ssim": 1.0, "correlation": None}
    record = store._Record(
        doc={"id": "x", "state": "done"}, variants={"variants": [faceless], "base_seed": 1}
    )
    shown = store._public(record)
    assert shown["variants"][0]["ranked_by"] == "tone"
    assert shown["likeness_meaning"] == score.RANKED_BY["tone"][1]
    assert "landmarks" not in shown["likeness_meaning"]


# hostile inputs (from the hostile passes)


@pytest.mark.subprocess
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_job_processes_die_with_a_killed_server(tmp_path: Path, astronaut_png: Path) -> None:
    import urllib.request

    server = chitrakar_process(
        "serve", "--port", "0", "--data", str(tmp_path / "data"), "--max-jobs", "1"
    )
    try:
        assert server.stdout is not None
        first = server.stdout.readline().decode()
        url = first.split(": ", 1)[1].strip()
        body = (
            b'--x\r\nContent-Disposition: form-data; name="points"\r\n\r\n35000\r\n'
            b'--x\r\nContent-Disposition: form-data; name="photo"; filename="a.png"\r\n'
            b"Content-Type: image/png\r\n\r\n" + astronaut_png.read_bytes() + b"\r\n--x--\r\n"
        )
        request = urllib.request.Request(
            f"{url}api/jobs", body, {"Content-Type": "multipart/form-data; boundary=x"}
        )
        with urllib.request.urlopen(request, timeout=30) as created:
            job = json.loads(created.read())["id"]

        def drawing() -> bool:  # a long stretch in which the job sends nothing
            with urllib.request.urlopen(f"{url}api/jobs/{job}", timeout=30) as answer:
                return bool(json.loads(answer.read())["stage"] == "variants")

        ended = process_ended(server)
        wait_until(drawing, 60, "the job to draw its variant", unless=ended)
        started = children(server.pid)  # the job's process, and multiprocessing's tracker
        job_process = max(started, key=cpu_seconds)
        wait_until(at_work({job_process}, 0.3), 30, "0.3 s into the variant", unless=ended)
    finally:
        server.kill()
    server.communicate()
    wait_until(lambda: not any(alive(p) for p in started), 30, f"job processes {started} to end")
    # ended at once, not after drawing on unattended (and then failing to report it)
    assert not list((tmp_path / "data" / "jobs" / job).glob("variant-*/curve.json"))


def test_damaged_job_files_are_skipped_and_logged(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    from fastapi.testclient import TestClient

    from chitrakar.web import create_app

    good = write_job(tmp_path, 1)
    write_job(tmp_path, 2, job_doc(f"{2:032x}", created=None))
    write_job(tmp_path, 3, job_doc(f"{3:032x}", done="x"))
    write_job(tmp_path, 4, raw='{"format": "chitrakar-job", ')
    write_job(tmp_path, 5, job_doc(f"{5:032x}", photo="../../../../etc/passwd"))
    # a finished job whose variants.json lost a variant's seed: listed, without its variants
    seedless = write_job(tmp_path, 6, job_doc(f"{6:032x}", state="done", error=None))
    variants = {
        "format": "chitrakar-variants",
        "chosen": None,
        "variants": [{"index": 1, "length_px": 1.0, "points": 3, "dir": "variant-01", "files": []}],
    }
    (tmp_path / "jobs" / seedless / "variants.json").write_text(json.dumps(variants))
    with caplog.at_level(logging.WARNING, "chitrakar.web"):
        with TestClient(create_app(tmp_path), base_url="http://127.0.0.1") as client:
            response = client.get("/api/jobs")
            assert response.status_code == 200
            jobs = response.json()["jobs"]
            assert sorted(j["id"] for j in jobs) == [good, seedless]
            assert next(j for j in jobs if j["id"] == seedless)["variants"] == []
            assert client.get(f"/api/jobs/{5:032x}/photo").status_code == 404
            assert client.get(f"/api/jobs/{good}/photo").status_code == 200
    logged = caplog.text
    assert "'created' is NoneType" in logged and "'done' is str" in logged
    assert "not a readable job record" in logged and "is not a photo.<type> name" in logged
    assert "'seed' is missing" in logged


def test_one_server_per_data_folder(tmp_path: Path) -> None:
    from chitrakar.web.store import JobStore

    running = write_job(tmp_path, 1, job_doc(f"{1:032x}", state="running", error=None))
    first = JobStore(tmp_path)
    doc_path = tmp_path / "jobs" / running / "job.json"
    first.update(running, state="running", error=None, error_type=None)  # it is still running
    with pytest.raises(
        OutputError, match=rf"in use by another Chitrakar Studio \(pid {os.getpid()}"
    ):
        JobStore(tmp_path)
    assert json.loads(doc_path.read_text())["state"] == "running"  # not marked interrupted
    first.close()
    second = JobStore(tmp_path)  # once the first has stopped
    second.close()


def test_the_job_queue_is_bounded(tmp_path: Path, astronaut: np.ndarray) -> None:
    from fastapi.testclient import TestClient

    from chitrakar.web import create_app

    buffer = io.BytesIO()
    Image.fromarray(astronaut).save(buffer, format="PNG")
    photo = buffer.getvalue()
    app = create_app(tmp_path, max_jobs=1)
    app.state.store.max_queued = 1
    with TestClient(app, base_url="http://127.0.0.1") as client:

        def post() -> Any:
            form = {"points": "30000", "variants": "1"}
            return client.post("/api/jobs", files={"photo": ("a.png", photo)}, data=form)

        first = post().json()
        started = lambda: client.get(f"/api/jobs/{first['id']}").json()["state"] != "queued"  # noqa: E731
        wait_until(started, 30, "the first job to start")
        assert post().status_code == 201  # waits for the worker
        refused = post()
        assert refused.status_code == 503 and "waiting already" in refused.json()["detail"]


def studio_client(data: Path) -> Any:
    from fastapi.testclient import TestClient

    from chitrakar.web import create_app

    return TestClient(create_app(data), base_url="http://127.0.0.1")


def test_a_late_framed_photo_does_not_make_a_deleted_job_again(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from chitrakar.web import framed

    job = finished_job(tmp_path, 1)
    folder = tmp_path / "jobs" / job
    reading, go = threading.Event(), threading.Event()
    load = framed.capture.load_image

    def slow_load(*args: Any, **kwargs: Any) -> Any:  # the photo read, the crop not written
        photo = load(*args, **kwargs)
        reading.set()
        go.wait(10)
        return photo

    monkeypatch.setattr(framed.capture, "load_image", slow_load)
    answers: list[Any] = []
    with studio_client(tmp_path) as client:
        shown = threading.Thread(
            target=lambda: answers.append(client.get(f"/api/jobs/{job}/framed.jpg"))
        )
        shown.start()
        wait_until(reading.is_set, 10, "the framed photo to be made")
        assert client.delete(f"/api/jobs/{job}").status_code == 200
        go.set()
        shown.join(10)
        assert answers[0].status_code == 404, answers[0].status_code
    # it wrote framed.jpg, the face crop, into a folder of the deleted job made again
    assert not folder.exists() and sorted(p.name for p in (tmp_path / "jobs").iterdir()) == []


def test_a_late_job_record_does_not_make_a_deleted_job_again(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from chitrakar.web import store as store_module
    from chitrakar.web.store import JobStore

    job = finished_job(tmp_path, 1)
    store = JobStore(tmp_path)
    writing, go = threading.Event(), threading.Event()
    write = store_module.atomic_write

    def slow_write(path: Path, *args: Any) -> Any:  # job.json read, not yet written
        if path.name == "job.json":
            writing.set()
            go.wait(10)
        return write(path, *args)

    monkeypatch.setattr(store_module, "atomic_write", slow_write)
    late = threading.Thread(target=lambda: store.update(job, stage="late"))
    late.start()
    wait_until(writing.is_set, 10, "the record to be written")
    deleting = threading.Thread(target=store.delete, args=(job,))
    deleting.start()
    deleted = getattr(store, "_deleted", set())  # its tombstone, when there is one
    wait_until(lambda: job in deleted or not deleting.is_alive(), 10, "the delete to begin")
    go.set()
    late.join(10)
    deleting.join(10)
    store.close()
    assert not (tmp_path / "jobs" / job).exists()
    assert [p.name for p in (tmp_path / "jobs").iterdir()] == []


class LateRunner:
    """A job runner that records a job's end a moment after it is ended, as the real one does
    (its process must exit first), as ``outcome``: ``"cancelled"`` or ``"done"``."""

    closing = False

    def __init__(self, book: Any, outcome: str = "cancelled") -> None:
        self.book, self.outcome = book, outcome

    def submit(self, job_id: str, params: Any, sizing: Any = None) -> None:
        pass

    def end(self, job_id: str) -> bool:
        from chitrakar.web.runner import now

        def record() -> None:
            if self.outcome == "done":
                self.book.update(job_id, state="done", stage="done", finished=now())
            else:
                self.book.fail(job_id, "cancelled", "cancelled", finished=now())

        threading.Timer(0.2, record).start()
        return True

    def running(self) -> int:
        return 0

    def close(self) -> None:
        pass


def running_job(tmp_path: Path, outcome: str = "cancelled") -> tuple[Any, str]:
    from chitrakar.web.jobs import JobParams
    from chitrakar.web.store import JobStore

    store = JobStore(tmp_path)
    store.runner.close()
    store.runner = LateRunner(store, outcome)  # type: ignore[assignment]
    job = store.create(b"\x89PNG", "png", "me.png", (64, 64), JobParams(variants=2))["id"]
    store.update(job, state="running", stage="variants", done=1)
    return store, job


def test_a_cancel_says_how_the_job_ended_and_a_delete_after_it_is_taken(
    tmp_path: Path,
) -> None:
    from chitrakar.web.jobs import Conflict

    store, job = running_job(tmp_path / "a")
    cancelled = store.cancel(job)  # it answered 200 while the job still ran
    assert cancelled["state"] == "error" and cancelled["error_type"] == "cancelled"
    store.delete(job)  # it said "cancel it first"
    assert not (tmp_path / "a" / "jobs" / job).exists()
    store.close()
    # finishing: the variants are all made; a cancel says so instead of answering 200
    store, job = running_job(tmp_path / "b")
    store.update(job, stage="finishing", done=2)
    with pytest.raises(Conflict, match="already finishing"):
        store.cancel(job)
    assert store.get(job)["state"] == "running"
    store.close()
    # the job finished as it was cancelled: not a cancel that answered 200 on a done job
    store, job = running_job(tmp_path / "c", outcome="done")
    with pytest.raises(Conflict, match="finished before it could be cancelled"):
        store.cancel(job)
    assert store.get(job)["state"] == "done"
    store.delete(job)
    store.close()


def test_a_job_json_that_is_a_folder_is_skipped_with_a_warning(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    from chitrakar.web.store import JobStore

    good = write_job(tmp_path, 1)
    folder = tmp_path / "jobs" / write_job(tmp_path, 2)
    (folder / "job.json").unlink()
    (folder / "job.json").mkdir()  # it was skipped without the warning the docs promise
    (tmp_path / "jobs" / write_job(tmp_path, 3) / "job.json").unlink()
    with caplog.at_level(logging.WARNING, "chitrakar.web"):
        store = JobStore(tmp_path)
    assert [j["id"] for j in store.list()] == [good]
    store.close()
    assert f"skipping job {2:032x}: {folder / 'job.json'} is not a regular file" in caplog.text
    assert f"skipping job {3:032x}: " in caplog.text and "job.json is missing" in caplog.text


def test_a_job_that_cannot_be_recorded_says_why_not_internal_error(tmp_path: Path) -> None:
    from chitrakar.params import PortraitParams
    from chitrakar.web.runner import JobRunner

    class FullDisk:  # the job records, on a disk that is full
        def __init__(self) -> None:
            self.failed: list[tuple[str, str]] = []

        def inputs(self, job_id: str) -> tuple[str, int]:
            return "photo.png", 1

        def update(self, job_id: str, **fields: Any) -> None:
            raise OutputError("cannot write job.json: No space left on device")

        def fail(self, job_id: str, error: str, kind: str, **fields: Any) -> None:
            self.failed.append((error, kind))

    book = FullDisk()
    runner = JobRunner(tmp_path, 1, book, threading.Lock())  # type: ignore[arg-type]
    runner.submit("0" * 32, PortraitParams())
    runner.close()
    # it was "internal error: OutputError: ..." with the hint "a bug in Chitrakar"
    assert book.failed == [("cannot write job.json: No space left on device", "OutputError")]


# the next sitter (issue 28): a job's name or ticket, the list a page at a time, retention


def test_a_job_keeps_a_name_or_ticket_given_then_or_later(tmp_path: Path) -> None:
    from chitrakar.errors import ParameterError
    from chitrakar.web.jobs import JobParams
    from chitrakar.web.store import NAME_MAX, JobStore

    store, job = running_job(tmp_path)

    def create(name: str, sitter: str | None = None) -> dict[str, Any]:
        return store.create(b"\x89PNG", "png", name, (64, 64), JobParams(), sitter=sitter)

    named = create("me.png", "  Asha\tKapoor\u200b ")  # blanks and invisible characters tidied
    assert named["name"] == "Asha Kapoor" and named["photo_name"] == "me.png"
    assert json.loads((tmp_path / "jobs" / named["id"] / "job.json").read_text())["name"] == (
        "Asha Kapoor"
    )
    # every visitor's camera photo was "camera.jpg": a camera's photo names its job by when
    taken = create("camera-2026-12-24-140509.jpg")
    assert taken["name"] == "camera 2026-12-24 14:05:09"
    assert create("camera-2026-12-24-140509.jpg", "Ticket 7")["name"] == "Ticket 7"
    assert create("me.png", " ")["name"] is None and store.get(job)["name"] is None
    devanagari = "\u0915\u094d\u200d\u0937 \u0936\u094d\u200c\u0930"  # joiners kept
    assert create("me.png", f"\u202e{devanagari}\n")["name"] == devanagari
    with pytest.raises(ParameterError, match=f"at most {NAME_MAX} characters"):
        create("me.png", "x" * (NAME_MAX + 1))
    # named afterwards (running or not), kept across a restart, and taken away again
    assert store.rename(job, "Ticket 42")["name"] == "Ticket 42"
    store.close()
    again = JobStore(tmp_path)
    assert again.get(job)["name"] == "Ticket 42"
    assert again.rename(named["id"], None)["name"] is None
    with pytest.raises(ParameterError):
        again.rename(job, "x" * (NAME_MAX + 1))
    assert again.get(job)["name"] == "Ticket 42"
    again.close()


def test_a_job_json_with_a_name_of_the_wrong_type_is_skipped(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    from chitrakar.web.store import JobStore

    old = write_job(tmp_path, 1)  # written before names: none
    write_job(tmp_path, 2, job_doc(f"{2:032x}", name=["not", "a", "name"]))
    with caplog.at_level(logging.WARNING, "chitrakar.web"):
        store = JobStore(tmp_path)
    assert [(j["id"], j["name"]) for j in store.list()] == [(old, None)]
    assert "'name' is list, not str or NoneType" in caplog.text
    store.close()


def test_the_list_comes_a_page_at_a_time_newest_first(tmp_path: Path) -> None:
    from chitrakar.web.store import JobStore

    jobs = [made(tmp_path, n, ago(10 - n)) for n in range(1, 6)]  # the last one newest
    store = JobStore(tmp_path)
    newest = jobs[::-1]
    page = store.page(1, 2)
    assert [j["id"] for j in page["jobs"]] == newest[1:3]
    assert (page["total"], page["offset"], page["limit"]) == (5, 1, 2)
    assert [j["id"] for j in store.page(4, 10)["jobs"]] == newest[4:]
    assert store.page(5, 10)["jobs"] == [] and store.page(5, 10)["total"] == 5
    assert [j["id"] for j in store.list()] == newest
    store.close()


def test_old_jobs_are_deleted_but_never_one_drawn_held_or_being_made(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from chitrakar.web import create_app
    from chitrakar.web.retention import Retention

    old = made(tmp_path, 1, ago(40), "Asha")
    drawn = made(tmp_path, 2, ago(40))
    held = made(tmp_path, 3, ago(31))
    recent = made(tmp_path, 4, ago(29))
    making = made(tmp_path, 5, ago(40))
    app = create_app(tmp_path)
    studio = app.state.studio
    studio.store.update(making, state="running", stage="variants")  # its portrait under way
    # the robot draws one of them; the robot's queue holds another (what it fills in)
    monkeypatch.setattr(studio.robot, "drawing", lambda job_id: 1 if job_id == drawn else None)
    studio.store.held = lambda job_id: "it waits for the robot" if job_id == held else None
    said: list[str] = []
    retention = Retention(studio, 30, report=said.append)
    report = retention.sweep()
    assert [j["id"] for j in report["deleted"]] == [old]
    assert report["deleted"][0]["name"] == "Asha"
    kept = {j["id"]: j["reason"] for j in report["kept"]}
    assert kept.keys() == {drawn, held, making} and kept[held] == "it waits for the robot"
    assert "the robot is drawing variant 1" in kept[drawn]
    assert "still running" in kept[making]
    assert said == [
        "deleted 1 job older than 30 days (Asha); kept 3 for now (me.png, me.png, me.png: "
        f"{report['kept'][0]['reason']})"
    ]
    assert not (tmp_path / "jobs" / old).exists()
    assert {j["id"] for j in studio.store.list()} == {drawn, held, recent, making}
    # a person's delete asks the same: a held job stays
    from chitrakar.web.jobs import Conflict

    with pytest.raises(Conflict, match="waits for the robot"):
        studio.store.delete(held)
    # once they are free, the next sweep takes them; nothing to say when nothing was done
    studio.store.held = lambda job_id: None
    monkeypatch.setattr(studio.robot, "drawing", lambda job_id: None)
    studio.store.update(making, state="error", error="cancelled", error_type="cancelled")
    assert {j["id"] for j in retention.sweep()["deleted"]} == {drawn, held, making}
    said.clear()
    assert retention.sweep() == {"deleted": [], "kept": []} and said == []
    assert [j["id"] for j in studio.store.list()] == [recent]
    studio.close()
