"""Issue 14, items 8-13: a hostile or careless user against data integrity, replayed.

Each test is a case the hostile-input pass found (interrupted, failed and concurrent runs,
helper processes left behind, damaged and tampered Studio files, slow requests, user
mistakes that were internal errors, misleading messages), and failed before its fix.
"""

from __future__ import annotations

import io
import json
import logging
import os
import resource
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _harness import process_ended, wait_until
from _harness import run_cli as run
from PIL import Image

from chitrakar.cli import main
from chitrakar.errors import ChitrakarError, OutputError

SMALL = ["sample:camera", "-n", "600", "--max-size", "200", "-q"]


def one_line_error(code: int, err: str) -> str:
    """The error line of a run that must fail with exit 2 and one line, no traceback."""
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("chitrakar: error: "), err
    return lines[0]


def chitrakar(*args: str, **kwargs: Any) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, "-m", "chitrakar", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        **kwargs,
    )


def snapshot(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


def consistent(folder: Path) -> int:
    """The seed of a single run's folder, after checking its files are of one curve."""
    doc = json.loads((folder / "curve.json").read_text())
    path = " ".join(f"{x:.4f},{y:.4f}" for x, y in doc["vertices"])
    assert f'd="M {path} Z"' in (folder / "curve.svg").read_text()  # the same line
    return int(doc["seed"])


def cpu_seconds(pid: int) -> float:
    """The CPU time process ``pid`` has used (user and system), or infinity once it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    except (FileNotFoundError, ProcessLookupError):
        return float("inf")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def at_work(pids: set[int], seconds: float) -> Callable[[], bool]:
    """True once each of ``pids`` has used ``seconds`` more CPU time than it had now."""
    spent = {pid: cpu_seconds(pid) for pid in pids}
    return lambda: all(cpu_seconds(pid) >= spent[pid] + seconds for pid in pids)


def newer_file(parent: Path, name: str, than: float) -> Callable[[], bool]:
    """True once a file ``name`` anywhere under ``parent`` (hidden folders too) is newer."""

    def check() -> bool:
        for path in parent.rglob(name):
            try:
                if path.stat().st_mtime_ns > than:
                    return True
            except FileNotFoundError:
                pass
        return False

    return check


# -- 8. a run's outputs appear together or not at all -----------------------------------------


@pytest.fixture(scope="module")
def first_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, bytes]]:
    """A finished single run (seed 1, with stages.png), and its files."""
    out = tmp_path_factory.mktemp("runs") / "me"
    main(["portrait", *SMALL, "-o", str(out), "-s", "1"])
    return out, snapshot(out)


def fresh_copy(first: tuple[Path, dict[str, bytes]], tmp_path: Path) -> Path:
    out = tmp_path / "me"
    out.mkdir()
    for name, data in first[1].items():
        (out / name).write_bytes(data)
    return out


def rerun_after_pictures(
    first: tuple[Path, dict[str, bytes]], tmp_path: Path
) -> tuple[Path, dict[str, bytes], subprocess.Popen[bytes]]:
    """A rerun (seed 2) into a copy of the first run's folder, stopped (SIGSTOP) as soon as its
    curve.png is written, while tone.png and stages.png are still to come: the folder, its
    files, the run. (Stopped, because on a loaded machine the few tens of milliseconds before
    the folder swap could pass before the test's signal arrives.)"""
    out = fresh_copy(first, tmp_path)
    before = snapshot(out)
    mark = time.time_ns()
    proc = chitrakar("portrait", *SMALL, "-o", str(out), "-s", "2")
    try:
        wait_until(
            newer_file(tmp_path, "curve.png", mark),
            60,
            "the new curve.png",
            unless=process_ended(proc),
        )
        os.kill(proc.pid, signal.SIGSTOP)
    except BaseException:
        proc.kill()
        proc.communicate()
        raise
    return out, before, proc


@pytest.mark.subprocess
def test_sigkill_after_the_pictures_leaves_the_previous_run_whole(
    first_run: tuple[Path, dict[str, bytes]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, before, proc = rerun_after_pictures(first_run, tmp_path)
    proc.kill()
    proc.communicate()
    assert snapshot(out) == before  # not one file of the killed run
    # the next run clears what the killed one left and writes its own, whole
    code, _, err = run(["portrait", *SMALL, "-o", str(out), "-s", "3"], capsys)
    assert code == 0, err
    assert consistent(out) == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["me"]


@pytest.mark.subprocess
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP], ids=["SIGTERM", "SIGHUP"])
def test_sigterm_or_sighup_cleans_up_like_ctrl_c(
    signum: int, first_run: tuple[Path, dict[str, bytes]], tmp_path: Path
) -> None:
    out, before, proc = rerun_after_pictures(first_run, tmp_path)
    try:
        helpers = children(proc.pid)
        proc.send_signal(signum)  # pending until the run continues
        os.kill(proc.pid, signal.SIGCONT)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 130 and err.decode().strip() == "chitrakar: aborted"  # as Ctrl-C
    assert snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["me"]  # nothing left
    assert not any(alive(p) for p in helpers)


@pytest.mark.subprocess
def test_a_full_disk_fails_cleanly_and_keeps_the_previous_run(
    first_run: tuple[Path, dict[str, bytes]], tmp_path: Path
) -> None:
    out = fresh_copy(first_run, tmp_path)
    before = snapshot(out)

    def small_files() -> None:  # in the child: files larger than 40 kB cannot be written
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (40_000, 40_000))

    proc = chitrakar("portrait", *SMALL, "-o", str(out), "-s", "2", preexec_fn=small_files)
    _, err = proc.communicate(timeout=120)
    line = one_line_error(proc.returncode, err.decode())
    assert "cannot write" in line and "File too large" in line
    assert snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["me"]


def test_a_second_run_into_a_busy_folder_is_refused_at_once(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from chitrakar.output.outdir import folder_lock

    out = tmp_path / "me"
    with folder_lock(out):
        code, _, err = run(["portrait", *SMALL, "-o", str(out)], capsys)
    line = one_line_error(code, err)
    assert f"another chitrakar run (pid {os.getpid()}) is writing into it" in line
    assert not out.exists()


@pytest.mark.subprocess
def test_two_runs_into_one_folder_never_mix(tmp_path: Path) -> None:
    out = tmp_path / "me"
    procs = [chitrakar("portrait", *SMALL, "-o", str(out), "-s", str(s)) for s in (5, 6)]
    results = [(p.wait(timeout=120), p.communicate()[1].decode()) for p in procs]
    codes = sorted(code for code, _ in results)
    assert codes in ([0, 0], [0, 2]), results
    if codes == [0, 2]:
        assert any("another chitrakar run" in err for _, err in results)
    assert consistent(out) in (5, 6)


@pytest.mark.subprocess
def test_an_interrupted_variants_rerun_keeps_variants_json_true(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "me"
    args = ["portrait", *SMALL, "-o", str(out), "--variants", "2", "--workers", "1"]
    code, _, err = run([*args, "-s", "10", "--no-stages"], capsys)
    assert code == 0, err
    mark = time.time_ns()
    proc = chitrakar(*args, "-s", "20")
    try:
        wait_until(
            newer_file(tmp_path, "curve.json", mark),
            60,
            "a new variant",
            unless=process_ended(proc),
        )
    finally:
        proc.kill()
        proc.communicate()
    doc = json.loads((out / "variants.json").read_text())
    for v in doc["variants"]:
        assert json.loads((out / v["dir"] / "curve.json").read_text())["seed"] == v["seed"]
    assert [v["seed"] for v in doc["variants"]] == [10, 11]
    code, _, err = run(["pick", str(out), "2"], capsys)
    assert code == 0, err
    assert json.loads((out / "chosen" / "curve.json").read_text())["seed"] == 11


@pytest.mark.slow
def test_other_files_in_the_folder_are_kept_and_foreign_folders_refused(
    first_run: tuple[Path, dict[str, bytes]],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    out = fresh_copy(first_run, tmp_path)
    (out / "notes.txt").write_text("the sitter liked seed 1")
    code, _, err = run(["portrait", *SMALL, "-o", str(out), "-s", "4", "--no-stages"], capsys)
    assert code == 0, err
    assert (out / "notes.txt").read_text() == "the sitter liked seed 1"
    assert consistent(out) == 4 and not (out / "stages.png").exists()  # the old one is gone
    (out / "holiday").mkdir()
    code, _, err = run(["portrait", *SMALL, "-o", str(out)], capsys)
    assert "holds folders chitrakar did not make (holiday)" in one_line_error(code, err)
    monkeypatch.chdir(out)
    code, _, err = run(["portrait", *SMALL, "-o", "."], capsys)
    assert "is the current folder" in one_line_error(code, err)
    code, _, err = run(["portrait", *SMALL, "-o", ""], capsys)
    assert "must not be empty" in one_line_error(code, err)


# -- 9. helper processes die with their parent ------------------------------------------------


def children(pid: int) -> set[int]:
    found: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            found |= {int(c) for c in (task / "children").read_text().split()}
        except (FileNotFoundError, ProcessLookupError):
            pass
    return found


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state not in ("Z", "X")


@pytest.mark.subprocess
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
@pytest.mark.parametrize(
    ("extra", "helpers"),
    [([], 1), (["--variants", "2", "--workers", "2"], 2)],
    ids=["curve helper", "variant workers"],
)
def test_helpers_die_with_a_killed_portrait(extra: list[str], helpers: int, tmp_path: Path) -> None:
    args = ["portrait", "sample:astronaut", "-n", "30000", "--max-size", "500", "-q"]
    proc = chitrakar(*args, *extra, "-o", str(tmp_path / "o"))
    try:
        ended = process_ended(proc)
        wait_until(lambda: len(children(proc.pid)) >= helpers, 60, "the helpers", unless=ended)
        started = children(proc.pid)
        wait_until(at_work(started, 0.3), 60, "0.3 s of the helpers' work", unless=ended)
    finally:
        proc.kill()
    proc.wait()
    wait_until(lambda: not any(alive(p) for p in started), 10, f"helpers {started} to end")
    # nobody holds the caller's pipes any more: they read to the end at once
    reader = threading.Thread(target=proc.communicate, daemon=True)
    reader.start()
    reader.join(10)
    assert not reader.is_alive()


@pytest.mark.subprocess
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_job_processes_die_with_a_killed_server(tmp_path: Path, astronaut_png: Path) -> None:
    import urllib.request

    server = chitrakar("serve", "--port", "0", "--data", str(tmp_path / "data"), "--max-jobs", "1")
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
        started = children(server.pid)
        wait_until(at_work(started, 0.3), 30, "0.3 s into the variant", unless=ended)
    finally:
        server.kill()
    server.communicate()
    wait_until(lambda: not any(alive(p) for p in started), 30, f"job processes {started} to end")
    # ended at once, not after drawing on unattended (and then failing to report it)
    assert not list((tmp_path / "data" / "jobs" / job).glob("variant-*/curve.json"))


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the helper is Linux's")
def test_a_helper_stopped_at_once_ends_on_sigterm(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # a mistake found after the helper was forked stops it at once; forked while the run
    # turns SIGTERM into Ctrl-C, it used to swallow the SIGTERM and wait for SIGKILL (5 s)
    from chitrakar import worker

    monkeypatch.delenv(worker.ENV_SWITCH, raising=False)
    codes: list[int | None] = []
    close = worker.CurveWorker.close

    def recorded(self: worker.CurveWorker) -> None:
        close(self)
        codes.append(self._process.exitcode)

    monkeypatch.setattr(worker.CurveWorker, "close", recorded)
    for _ in range(4):
        code, _, err = run(["portrait", "sample:camera", "-n", "2", "-o", str(tmp_path)], capsys)
        one_line_error(code, err)
    assert codes == [-signal.SIGTERM] * 4


# -- 10. the Studio: damaged and tampered files, one server per folder, slow requests ----------


def job_doc(job_id: str, **changes: Any) -> dict[str, Any]:
    doc = {
        "format": "chitrakar-job",
        "version": 1,
        "id": job_id,
        "created": "2026-01-01T00:00:00.000Z",
        "photo": "photo.png",
        "photo_name": "me.png",
        "photo_size": [64, 64],
        "params": {"points": 1000, "variants": 1},
        "state": "error",
        "stage": "variants",
        "done": 0,
        "total": 1,
        "error": "no person found",
        "error_type": "SegmentationError",
        "started": None,
        "finished": None,
        "seconds": None,
    }
    doc.update(changes)
    return doc


def write_job(data: Path, n: int, doc: Any = None, *, raw: str | None = None) -> str:
    job_id = f"{n:032x}"
    folder = data / "jobs" / job_id
    folder.mkdir(parents=True)
    Image.new("RGB", (64, 64), "white").save(folder / "photo.png")
    text = raw if raw is not None else json.dumps(job_doc(job_id) if doc is None else doc)
    (folder / "job.json").write_text(text)
    return job_id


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
    assert "not readable JSON" in logged and "is not a photo.<type> name" in logged
    assert "'seed' is missing" in logged


def test_linked_variant_files_are_not_served(tmp_path: Path) -> None:
    from fastapi.testclient import TestClient

    from chitrakar.web import create_app

    job = write_job(tmp_path, 1, job_doc(f"{1:032x}", state="done", error=None))
    folder = tmp_path / "jobs" / job
    make_variant_folder(folder, ["variant-01/curve.svg"])
    (folder / "variant-01" / "curve.svg").symlink_to("/etc/hostname")
    (folder / "variant-01" / "curve.json").unlink()
    (folder / "variant-01" / "curve.json").symlink_to("/etc/hostname")
    with TestClient(create_app(tmp_path), base_url="http://127.0.0.1") as client:
        assert client.get(f"/api/jobs/{job}").status_code == 200
        for route in ("curve.svg", "download/json", "plan"):
            response = client.get(f"/api/jobs/{job}/variants/1/{route}")
            assert response.status_code == 404, (route, response.text)


def make_variant_folder(out: Path, files: list[str]) -> None:
    (out / "variant-01").mkdir(parents=True)
    (out / "variant-01" / "curve.json").write_text("{}")
    doc = {
        "format": "chitrakar-variants",
        "chosen": None,
        "variants": [
            {
                "index": 1,
                "seed": 1,
                "length_px": 1.0,
                "points": 3,
                "score": None,
                "dir": "variant-01",
                "files": files,
            }
        ],
    }
    (out / "variants.json").write_text(json.dumps(doc))


@pytest.mark.parametrize(
    "files", [["variant-01/../../../../etc/hostname"], ["/etc/hostname"], ["variant-01/link"]]
)
def test_pick_copies_nothing_from_outside_the_folder(
    files: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "me"
    make_variant_folder(out, files)
    (out / "variant-01" / "link").symlink_to("/etc/hostname")
    code, _, err = run(["pick", str(out), "1"], capsys)
    one_line_error(code, err)
    assert not (out / "chosen").exists()


def test_pick_is_refused_during_a_run_into_the_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from chitrakar.output.outdir import folder_lock

    out = tmp_path / "me"
    make_variant_folder(out, ["variant-01/curve.json"])
    with folder_lock(out):  # a portrait run into the same folder
        code, _, err = run(["pick", str(out), "1"], capsys)
        assert "another chitrakar run" in one_line_error(code, err)
    assert not (out / "chosen").exists()
    code, _, err = run(["pick", str(out), "1"], capsys)
    assert code == 0, err
    assert (out / "chosen" / "curve.json").read_text() == "{}"
    assert json.loads((out / "variants.json").read_text())["chosen"] == 1


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("{not json", "cannot read"),
        ('{"format": "chitrakar-variants", "variants": [{"index": 1}]}', "'seed' is missing"),
        ('{"format": "chitrakar-variants", "variants": "x"}', "not a list of variants"),
        ("[]", "not a chitrakar variants file"),
    ],
)
def test_pick_with_a_bad_variants_json_is_one_line(
    text: str, says: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "variants.json").write_text(text)
    code, _, err = run(["pick", str(tmp_path), "1"], capsys)
    assert says in one_line_error(code, err)


def test_one_server_per_data_folder(tmp_path: Path) -> None:
    from chitrakar.web.store import JobStore

    running = write_job(tmp_path, 1, job_doc(f"{1:032x}", state="running", error=None))
    first = JobStore(tmp_path)
    doc_path = tmp_path / "jobs" / running / "job.json"
    first._update(running, state="running", error=None, error_type=None)  # it is still running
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


@pytest.fixture
def live_server(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[int]:
    from chitrakar.web import app as web_app
    from chitrakar.web import open_server, server

    monkeypatch.setattr(server, "HEADER_TIMEOUT_S", 0.5)
    monkeypatch.setattr(web_app, "BODY_IDLE_TIMEOUT_S", 0.5)
    bound = open_server("127.0.0.1", 0, tmp_path / "data")
    thread = threading.Thread(target=bound.run, daemon=True)
    thread.start()
    wait_until(lambda: bound.server.started, 10, "the server")
    yield bound.port
    bound.server.should_exit = True
    thread.join(10)


def talk(port: int, data: bytes, timeout: float = 5.0) -> tuple[bytes, float]:
    """Send ``data`` and read until the server closes: what it said, and how long it took."""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout) as sock:
        sock.sendall(data)
        start, answer = time.monotonic(), b""
        while chunk := sock.recv(4096):
            answer += chunk
        return answer, time.monotonic() - start


def test_half_sent_requests_are_timed_out(live_server: int) -> None:
    answer, took = talk(live_server, b"GET /api/info HTTP/1.1\r\nHost: 127.0.0.1\r\n")
    assert answer == b"" and took < 3
    head = (
        b"POST /api/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 5000\r\n"
        b"Content-Type: multipart/form-data; boundary=x\r\n\r\n--x\r\n"
    )
    answer, took = talk(live_server, head)
    assert answer.startswith(b"HTTP/1.1 408") and took < 3
    answer, _ = talk(live_server, b"GET /api/info HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
    assert answer.startswith(b"HTTP/1.1 200")  # a whole request is served as before


@pytest.mark.subprocess
def test_serve_refuses_an_empty_host_and_no_jobs(tmp_path: Path) -> None:
    from chitrakar.web import open_server

    with pytest.raises(ChitrakarError, match="must not be empty"):
        open_server("", 0, tmp_path / "data")
    for args in (["--host", ""], ["--max-jobs", "0"]):
        # a subprocess: a server that starts (as they did) must not hold up the tests
        done = subprocess.run(
            [sys.executable, "-m", "chitrakar", "serve", "--port", "0", *args],
            capture_output=True,
            timeout=30,
            env={**os.environ, "XDG_DATA_HOME": str(tmp_path)},
        )
        one_line_error(done.returncode, done.stderr.decode())


# -- 11, 12. user mistakes: one line, exit 2, before the work ---------------------------------


@pytest.mark.parametrize(
    ("option", "says"),
    [
        (["--gamma", "nan"], "--gamma must be a finite number"),
        (["--contrast", "inf"], "--contrast must be a finite number"),
        (["--enhance-weight", "inf"], "--enhance-weight must be a finite number"),
        (["--enhance-weight", "-1"], "--enhance-weight must not be negative"),
        (["--effort", "nan"], "--effort must be a finite number"),
        (["--effort", "inf"], "--effort must be a finite number"),
        (["--effort", "1e12"], "--effort must be between 0 and 100"),
        (["--variants", "2", "--workers", "-4"], "'--workers': -4 is not in the range"),
        (["-o", ""], "must not be empty"),
    ],
)
def test_numeric_options_are_checked(
    option: list[str], says: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["portrait", *SMALL, "-o", str(tmp_path / "o"), *option]
    code, _, err = run(args, capsys)
    assert says in one_line_error(code, err)
    assert not (tmp_path / "o").exists()


def test_an_unwritable_output_folder_is_refused_before_the_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "a-file").write_text("")
    for out in (tmp_path / "a-file" / "o", Path("/proc/chitrakar-out")):
        # the photo does not exist either: the folder's error shows it was checked first
        args = ["portrait", str(tmp_path / "missing.png"), "-q", "-o", str(out)]
        code, _, err = run(args, capsys)
        assert "cannot write into" in one_line_error(code, err)


@pytest.fixture(scope="module")
def curve_dir(first_run: tuple[Path, dict[str, bytes]]) -> Path:
    return first_run[0]


def curve_file(tmp_path: Path, curve_dir: Path, **changes: Any) -> Path:
    doc = json.loads((curve_dir / "curve.json").read_text())
    doc.update(changes)
    path = tmp_path / "curve.json"
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize(
    ("changes", "says"),
    [
        ({"vertices": "x"}, "not a list of [x, y] numbers"),
        ({"vertices": [[1, "a"], [2, 3], [4, 5]]}, "not a list of [x, y] numbers"),
        ({"vertices": [[1, 2], [3, 4]]}, "needs at least 3 vertices"),
        ({"vertices": [[1, 2], [3, float("nan")], [5, 1]]}, "vertex 1 of the curve is not finite"),
        ({"width": -5}, "'width' must be a whole number"),
        ({"height": None}, "'height' must be a whole number"),
        ({"width": 10}, "lies outside the curve's 10 x"),
        ({"width": 100_000, "height": 100_000}, "the line would be"),
    ],
)
def test_plan_refuses_a_malformed_curve_json(
    changes: dict[str, Any],
    says: str,
    curve_dir: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    path = curve_file(tmp_path, curve_dir, **changes)
    code, _, err = run(["plan", str(path), "-f", "svg", "-o", str(tmp_path / "d.svg")], capsys)
    assert says in one_line_error(code, err)
    assert not (tmp_path / "d.svg").exists()


def test_plan_sizes_and_files_are_checked(
    curve_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    curve = str(curve_dir / "curve.json")
    for size, says in (("1e-9mm", "drawing.size must be from"), ("5mm", "must be at least 10 mm")):
        tiny = ["plan", curve, "-f", "svg", "-s", size, "-o", str(tmp_path / "x.svg")]
        code, _, err = run(tiny, capsys)
        assert says in one_line_error(code, err)
    (tmp_path / "bad.toml").write_text("garbage [[[")
    for config, says in (("bad.toml", "not valid TOML"), ("none.toml", "no such file")):
        args = ["plan", curve, "-f", "gcode", "--gcode-config", str(tmp_path / config)]
        code, _, err = run([*args, "-o", str(tmp_path / "d.gcode")], capsys)
        assert says in one_line_error(code, err)
    (tmp_path / "a-file").write_text("")
    for target in (tmp_path / "a-file" / "draw.svg", Path("/proc/draw.svg"), tmp_path):
        code, _, err = run(["plan", curve, "-f", "svg", "-o", str(target)], capsys)
        one_line_error(code, err)
    assert not (tmp_path / "x.svg").exists()


def test_plan_dash_is_stdin_or_stdout_and_any_other_path_is_checked(
    curve_dir: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    curve = curve_dir / "curve.json"
    # '-' is standard input, read with the same checks of the curve as a file
    damaged = {**json.loads(curve.read_text()), "vertices": [[1, 2], [3, 4]]}
    monkeypatch.setattr("sys.stdin", io.StringIO(json.dumps(damaged)))
    code, out, err = run(["plan", "-", "-f", "svg", "-o", "-"], capsys)
    assert "standard input: a closed curve needs at least 3" in one_line_error(code, err)
    assert out == ""
    # '-o -' is standard output: no file, not even where nothing can be written (/proc),
    # while the default file there is refused before the work
    monkeypatch.chdir("/proc")
    monkeypatch.setattr("sys.stdin", io.StringIO(curve.read_text()))
    code, out, err = run(["plan", "-", "-f", "svg", "-o", "-"], capsys)
    assert code == 0, err
    assert out.startswith("<?xml") and "standard output" in err
    code, _, err = run(["plan", str(curve), "-f", "svg"], capsys)
    assert "cannot write into" in one_line_error(code, err)
    monkeypatch.chdir(tmp_path)
    # an empty path is not the current folder; any other path is checked
    for args in (["plan", "", "-f", "svg"], ["plan", str(curve), "-f", "svg", "-o", ""]):
        code, _, err = run(args, capsys)
        assert "must not be empty" in one_line_error(code, err)
    (tmp_path / "a-file").write_text("")
    monkeypatch.setattr("sys.stdin", io.StringIO(curve.read_text()))
    target = tmp_path / "a-file" / "d.svg"
    code, _, err = run(["plan", "-", "-f", "svg", "-o", str(target)], capsys)
    assert "cannot write into" in one_line_error(code, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]


def test_plan_checks_the_gcode_profile_before_the_work(
    curve_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from importlib import resources

    curve = str(curve_dir / "curve.json")
    target = tmp_path / "d.gcode"
    # a copy of a packaged profile (vpype-gcode's format, vertical_flip = true) is accepted
    packaged = resources.files("chitrakar.data").joinpath("plotters.toml").read_text()
    mine = tmp_path / "mine.toml"
    mine.write_text(packaged.replace("[gwrite.grbl_servo]", "[gwrite.mine]"))
    args = ["plan", curve, "-f", "gcode", "--gcode-config", str(mine), "--gcode-profile", "mine"]
    code, _, err = run([*args, "-o", str(target)], capsys)
    assert code == 0, err
    assert "M3 S90" in target.read_text()
    # plotted without the file that defines its profile: the error says which it names
    code, _, err = run(["plot", str(target), "--port", "/dev/chitrakar-none"], capsys)
    assert code == 2 and "names the G-code profile 'mine'" in err and "--gcode-config" in err
    target.unlink()
    # a profile writing what plot refuses ($H homing in its start) writes no file
    homing = tmp_path / "homing.toml"
    homing.write_text(
        packaged.replace("[gwrite.grbl_servo]", "[gwrite.homing]").replace(
            "G21\\nG90", "$H\\nG21\\nG90", 1
        )
    )
    assert "$H" in homing.read_text()
    code, _, err = run(
        ["plan", curve, "-f", "gcode", "--gcode-config", str(homing), "--gcode-profile", "homing",
         "-o", str(target)], capsys,
    )  # fmt: skip
    assert code == 2 and "writes what `chitrakar plot` refuses" in err and "$H" in err
    assert not target.exists()
    # a drawing too large for A4 fails only in the work: each error here shows it came first
    too_large = ["--size", "280mm", "--margin", "5mm", "-o", str(target)]
    cases = {
        "[gwrite.mine]\nsegment = 5\n": "must be a table of text templates",
        "[gwrite.mine]\nflip = [1]\n": "must be a table of text templates",
        '[gwrite.mine]\nunit = "in"\n': "only unit = 'mm'",
        '[gwrite.other]\nsegment = "G1"\n': "unknown G-code profile 'mine'",
    }
    for text, says in cases.items():
        mine.write_text(text)
        code, _, err = run([*args, *too_large], capsys)
        assert says in one_line_error(code, err), text
    code, _, err = run(
        ["plan", curve, "-f", "gcode", "--gcode-profile", "nope", *too_large], capsys
    )
    assert "unknown G-code profile 'nope'" in one_line_error(code, err)
    assert not target.exists()


def test_plot_refuses_a_fifo_and_an_empty_path(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    fifo = tmp_path / "draw.gcode"
    os.mkfifo(fifo)
    code, _, err = run(["plot", str(fifo), "--port", "/dev/chitrakar-none"], capsys)
    line = one_line_error(code, err)
    assert "not a regular file" in line
    code, _, err = run(["plot", "", "--port", "/dev/chitrakar-none"], capsys)
    assert "must not be empty" in one_line_error(code, err)


def test_score_refuses_an_unrelated_tone_image(
    curve_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "curve.json").write_bytes((curve_dir / "curve.json").read_bytes())
    Image.new("LA", (64, 48)).save(tmp_path / "tone.png")
    code, _, err = run(["score", str(tmp_path)], capsys)
    assert "not this curve's tone.png" in one_line_error(code, err)
    (tmp_path / "tone.png").write_text("not a picture")
    code, _, err = run(["score", str(tmp_path)], capsys)
    assert "not a readable tone image" in one_line_error(code, err)


@pytest.mark.parametrize("command", ["check", "send"])
def test_an_empty_script_is_an_error(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    script = tmp_path / "empty.script"
    for text in ("", "# nothing here\n"):
        script.write_text(text)
        host = ["--host", "127.0.0.1"] if command == "send" else []
        code, _, err = run([command, str(script), *host], capsys)
        # check lists its problems above the error line; send says it in one line
        assert code == 2 and "no program (def ... end)" in err and "Traceback" not in err


# -- 13. messages that mislead ---------------------------------------------------------------


def test_a_fifo_is_not_called_empty(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    fifo = tmp_path / "photo.png"
    os.mkfifo(fifo)
    for args in (["portrait", str(fifo), "-q", "-o", str(tmp_path / "o")], ["check", str(fifo)]):
        code, _, err = run(args, capsys)
        line = one_line_error(code, err)
        assert "not a regular file" in line and "empty" not in line


def test_a_missing_mask_rcnn_is_not_the_photos_fault(tmp_path: Path, astronaut_png: Path) -> None:
    import importlib.util
    import multiprocessing

    from chitrakar.web import jobs

    if importlib.util.find_spec("torch") is not None:
        pytest.skip("PyTorch is installed here: the missing-install message cannot be seen")
    folder = tmp_path / "job"
    folder.mkdir()
    (folder / "photo.png").write_bytes(astronaut_png.read_bytes())
    reader, writer = multiprocessing.Pipe(duplex=False)
    params = jobs.JobParams(points=500, variants=1, segmenter="maskrcnn").portrait_params()
    jobs.run_job(str(folder), "photo.png", params, 1, writer)
    messages = []
    while True:
        try:
            messages.append(reader.recv())
        except EOFError:  # run_job closed its end
            break
    kind, text = messages[-1][1], messages[-1][2]
    assert messages[-1][0] == "error" and kind == "MissingDependency"
    assert "pip install" in text
    assert "another photo" not in jobs.HINTS[kind] and "install" in jobs.HINTS[kind]


def test_a_closed_connection_is_not_blamed_on_the_arms_power() -> None:
    from fake_ur import FakeUR

    from chitrakar.devices.send import send_programs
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
                port=fake.secondary_port,
                dashboard_port=fake.dashboard_port,
                poll_interval=0.01,
                start_timeout=0.3,
            )
    finally:
        fake.close()
    message = str(error.value)
    assert "connection to 127.0.0.1" in message and "was closed" in message
    assert "powered on" not in message


@pytest.mark.parametrize(
    "argv",
    [
        ["capture", "http://127.0.0.1:9/snap.jpg", "--timeout", "nan"],
        ["send", "draw.script", "--host", "127.0.0.1", "--poll-interval", "nan"],
        ["plot", "draw.gcode", "--port", "/dev/null", "--timeout", "inf"],
        ["score", ".", "--sigma", "-1"],
    ],
)
def test_seconds_options_must_be_positive_and_finite(argv: list[str]) -> None:
    # click's float type lets NaN and infinity through: a NaN poll interval or timeout would
    # spin or wait forever, so these are usage errors before anything is read or connected
    from click.testing import CliRunner

    from chitrakar.cli import cli

    result = CliRunner().invoke(cli, argv)
    assert result.exit_code == 2
    assert "must be a positive finite number" in result.output
