"""What the tests share that is not a fixture: running the CLI in-process (:func:`run_cli`;
``conftest.py``'s ``cli`` fixture is it with ``capsys`` bound), waiting on what happened, never
on the clock (:func:`wait_until`), a camera that must fail in one line (:func:`fails`), the Studio
through FastAPI's TestClient (:func:`upload`, :func:`follow`, :func:`copy_of`), and the helpers
of the hostile-input cases (one-line errors, small curves and scripts, ``chitrakar`` processes
and their helpers, Studio job folders).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest
from fake_ur import FakeUR
from PIL import Image

from chitrakar.cli import main
from chitrakar.errors import CameraError
from chitrakar.photo import camera

if TYPE_CHECKING:
    from fastapi.testclient import TestClient

#: how often :func:`wait_until` looks again: short against any timeout given, long against a
#: thread switch
POLL_SECONDS = 0.005


def names_something(dotted: str) -> bool:
    """``dotted`` (``chitrakar.output.export.read_curve``) names a module or an attribute of one:
    the longest prefix that imports, then attributes down to the last part (the docs' and the
    docstrings' links are checked with it)."""
    import importlib

    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj: object = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        for attr in parts[cut:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


def run_cli(args: Sequence[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """Run ``chitrakar *args`` in this process: its exit status, stdout and stderr."""
    with pytest.raises(SystemExit) as exit_info:
        main(list(args))
        raise SystemExit(0)
    out, err = capsys.readouterr()
    return int(exit_info.value.code or 0), out, err


def wait_until(
    predicate: Callable[[], object],
    timeout: float,
    what: str,
    *,
    unless: Callable[[], str | None] | None = None,
) -> None:
    """Return as soon as ``predicate()`` is true; fail naming ``what`` after ``timeout`` s.

    Parameters
    ----------
    predicate : callable
        What happened, e.g. ``lambda: fake.programs`` (a fake records what it saw).
    timeout : float
        Seconds allowed: generous (a loaded 2-core machine), since a pass returns at once.
    what : str
        What is waited for, as the failure says it: ``"timed out after 10 s waiting for
        {what}"``.
    unless : callable, optional
        Returns a reason to stop waiting (e.g. a process that ended first, with its stderr),
        or None; the test then fails with that reason.
    """
    deadline = time.monotonic() + timeout
    while not predicate():
        if unless is not None and (reason := unless()) is not None:
            pytest.fail(f"{reason} before {what}")
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(POLL_SECONDS)  # the poll of the one waiting helper, not a wait of its own


@contextlib.contextmanager
def held_by_another_thread(
    take: Callable[[], contextlib.AbstractContextManager[Any]],
) -> Iterator[None]:
    """``take()`` (a lock) held by another thread for the block: another sender, such as
    the Studio of this process drawing (a lock is its own thread's to take again)."""
    taken, done = threading.Event(), threading.Event()

    def another_sender() -> None:
        with take():
            taken.set()
            done.wait(30)

    holder = threading.Thread(target=another_sender, daemon=True)
    holder.start()
    try:
        assert taken.wait(10), "the other thread did not take the lock"
        yield
    finally:
        done.set()
        holder.join(10)


def process_ended(proc: subprocess.Popen[Any]) -> Callable[[], str | None]:
    """For ``unless``: the reason a subprocess gives by having ended (its status and stderr)."""

    def ended() -> str | None:
        if proc.poll() is None:
            return None
        _, err = proc.communicate()
        text = err.decode() if isinstance(err, bytes) else str(err)
        return f"the process ended (exit status {proc.returncode}: {text.strip()[-2000:]})"

    return ended


# -- what the hostile-input cases share (test_urscript, test_send, test_outdir, ...) --


#: a portrait small enough for a test that runs it many times (600 points, 200 px)
SMALL_PORTRAIT = ["sample:camera", "-n", "600", "--max-size", "200", "-q"]


def error_line(err: str) -> str:
    """The one error line of a failed run (any exit status), after checking there is only it."""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("chitrakar: error: "), err
    assert "Traceback" not in err
    return lines[0]


def usage_error_line(code: int, err: str) -> str:
    """The error line of a run that must fail with exit 2 and one line, no traceback."""
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("chitrakar: error: "), err
    return lines[0]


def chitrakar_process(*args: str, **kwargs: Any) -> subprocess.Popen[bytes]:
    """``chitrakar *args`` as a process of its own, its stdout and stderr piped."""
    return subprocess.Popen(
        [sys.executable, "-m", "chitrakar", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        **kwargs,
    )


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


def send_args(script: Path, fake: FakeUR, cfg: Path, *extra: str) -> list[str]:
    """``chitrakar send`` of ``script`` to ``fake``; each on a fresh sheet (``--new-sheet``: the
    tests share the scripts, and one's stopped session must not refuse the next)."""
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
        "--new-sheet",
        *extra,
    ]


def edited(scripts: dict[str, Path], name: str, text: str) -> Path:
    path = scripts["dir"] / name
    path.write_text(text)
    return path


def refused_by_check_and_send(
    script: Path,
    scripts: dict[str, Path],
    make_fake_ur: Any,
    capsys: pytest.CaptureFixture[str],
    message: str,
) -> None:
    """``check`` exits 2 naming ``message``; ``send`` exits 2 and the robot receives nothing."""
    code, _, err = run_cli(["check", str(script), "-c", str(scripts["config"])], capsys)
    assert code == 2 and re.search(message, err), err
    fake = make_fake_ur()
    code, _, err = run_cli(send_args(script, fake, scripts["config"]), capsys)
    assert code == 2 and "fails its check" in error_line(err)
    assert fake.programs == [] and fake.commands == []


def snapshot(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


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


def finished_job(data: Path, n: int, *, variants: int = 2, chosen: int | None = None) -> str:
    """A finished Studio job made without the pipeline (its id): the 64 px photo of
    :func:`write_job`, ``variants`` small curves (wobbly rings, each with its own vertex count,
    so each plans differently), their ``variants.json``, and ``chosen/`` if ``chosen``."""
    from chitrakar.output.variants_file import pick_variant

    doc = job_doc(f"{n:032x}", state="done", stage="done", error=None, error_type=None)
    job_id = write_job(data, n, {**doc, "done": variants, "total": variants})
    folder = data / "jobs" / job_id
    records = []
    for k in range(1, variants + 1):
        name = f"variant-{k:02d}"
        (folder / name).mkdir()
        ring = wobbly_ring(300 + 20 * k, 64)
        curve = {"format": "chitrakar-curve", "version": 1, "width": 64, "height": 64}
        curve |= {"seed": k, "source_box": [0, 0, 64, 64], "vertices": ring.tolist()}
        (folder / name / "curve.json").write_text(json.dumps(curve))
        (folder / name / "curve.svg").write_text('<svg xmlns="http://www.w3.org/2000/svg"/>')
        files = [f"{name}/curve.json", f"{name}/curve.svg"]
        records.append(
            {"index": k, "seed": k, "length_px": 1.0, "points": len(ring), "score": None}
            | {"dir": name, "files": files}
        )
    variants_doc = {"format": "chitrakar-variants", "chosen": None, "variants": records}
    (folder / "variants.json").write_text(json.dumps(variants_doc))
    if chosen is not None:
        pick_variant(folder, chosen)
    return job_id


# -- Studio jobs of another day (the next sitter: the list's pages, retention) --


def ago(days: float) -> str:
    """A job record's time, ``days`` before now."""
    from datetime import UTC, datetime, timedelta

    when = datetime.now(UTC) - timedelta(days=days)
    return when.isoformat(timespec="milliseconds").replace("+00:00", "Z")


def made(data: Path, n: int, created: str, name: str | None = None) -> str:
    """A finished job (no pipeline) made at ``created``."""
    job = finished_job(data, n)
    path = data / "jobs" / job / "job.json"
    path.write_text(json.dumps({**json.loads(path.read_text()), "created": created, "name": name}))
    return job


def fails(spec: str, **kw: Any) -> CameraError:
    with pytest.raises(CameraError) as info:
        camera.grab_frame(spec, **kw)
    message = str(info.value)
    assert "\n" not in message
    return info.value


# -- the Studio through FastAPI's TestClient --

LOCAL = "http://127.0.0.1"
# small portraits keep the suite fast: 2 variants of 1,500 points on a 300 px working image
SMALL_JOB = {"points": "1500", "variants": "2", "max_size": "300"}


def png(array: np.ndarray) -> bytes:
    out = io.BytesIO()
    Image.fromarray(array).save(out, format="PNG")
    return out.getvalue()


def upload(client: TestClient, photo: bytes, name: str = "me.png", **fields: str) -> Any:
    return client.post(
        "/api/jobs", files={"photo": (name, photo, "image/png")}, data={**SMALL_JOB, **fields}
    )


def follow(client: TestClient, job_id: str, *, probe: bool = False) -> list[dict[str, Any]]:
    """Every job event until the stream ends; with ``probe``, time /api/jobs meanwhile."""
    events: list[dict[str, Any]] = []
    with client.stream("GET", f"/api/jobs/{job_id}/events") as response:
        assert response.status_code == 200
        assert response.headers["content-type"].startswith("text/event-stream")
        for line in response.iter_lines():
            if line.startswith("data: "):
                event = json.loads(line.removeprefix("data: "))
                if probe and event["state"] == "running":
                    start = time.perf_counter()
                    listed = client.get("/api/jobs")
                    event["probe_s"] = time.perf_counter() - start
                    assert listed.status_code == 200
                events.append(event)
    return events


def copy_of(data_dir: Path, tmp_path: Path) -> Path:
    """The module's data folder for a second server (the first one holds it: one per folder)."""
    copy = tmp_path / "data-copy"
    shutil.copytree(data_dir, copy, ignore=shutil.ignore_patterns("studio.lock"))
    return copy


def http_call(port: int, method: str, path: str, body: Any = None) -> tuple[int, Any]:
    """One request to a real server on 127.0.0.1:``port`` (JSON in and out): status, answer."""
    import http.client
    import json

    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    try:
        headers = {"Content-Type": "application/json"} if body is not None else {}
        conn.request(method, path, None if body is None else json.dumps(body), headers)
        response = conn.getresponse()
        data = response.read()
        try:
            return response.status, json.loads(data) if data else None
        except ValueError:
            return response.status, data.decode(errors="replace")
    finally:
        conn.close()


def spans(programs: list[bytes]) -> list[tuple[int, int]]:
    """The vertices each drawing program states it draws (a lift states none)."""
    import re

    found = []
    for program in programs:
        match = re.search(rb"vertices (\d+)\.\.(\d+) of", program)
        if match:
            found.append((int(match[1]), int(match[2])))
    return found


def send_to_robot(port: int, job: str, variant: int, **extra: Any) -> int:
    """``POST /api/robot/send`` to a real Studio as its page sends it (the variant shown and its
    plan's digest); the status."""
    status, plan = http_call(port, "GET", f"/api/jobs/{job}/variants/{variant}/plan")
    assert status == 200, plan
    body = {"job": job, "variant": variant, "plan": plan["digest"], "confirm": True, **extra}
    return http_call(port, "POST", "/api/robot/send", body)[0]


def robot_toml(fake: Any) -> str:
    """The ``[robot]`` section of a drawing configuration for the fake UR ``fake``."""
    return (
        f'[robot]\nhost = "127.0.0.1"\nport = {fake.secondary_port}\n'
        f"dashboard_port = {fake.dashboard_port}\n"
    )


def robot_config(path: Path, fake: Any, *, max_moves: int | None = None) -> Path:
    """A drawing configuration at ``path`` whose ``[robot]`` is the fake UR controller ``fake``
    on 127.0.0.1 (and, with ``max_moves``, programs of at most that many moves)."""
    text = robot_toml(fake)
    if max_moves is not None:
        text += f"max_moves = {max_moves}\n"
    path.write_text(text)
    return path


def booth_config(path: Path, fake: Any, max_moves: int = 100) -> Path:
    """:func:`robot_config` with short programs (a ring of :func:`finished_job` is drawn in
    three): the booth tests' robot."""
    return robot_config(path, fake, max_moves=max_moves)


# -- a plotter drawing, drawn once (a stop and its resume) --


def pen_down_segments(lines: list[str]) -> list[tuple[tuple[float, ...], tuple[float, ...]]]:
    """The (x, y) segments a servo-pen file draws, in order."""
    from chitrakar.devices import grbl

    out = []
    before: tuple[float, ...] | None = None
    down = False
    for line, state in zip(lines, grbl.trace_gcode(lines), strict=True):
        if line.startswith("M3 S"):
            down = line != "M3 S0"
        here = state.position[:2]
        if down and state.moved and before is not None and here != before:
            out.append((before, here))
        if None not in here:
            before = here  # type: ignore[assignment]
    return out


def assert_drawn_once(
    drawn: list[tuple[tuple[float, ...], tuple[float, ...]]],
    expected: list[tuple[tuple[float, ...], tuple[float, ...]]],
    tol: float = 2e-3,
) -> None:
    """The motions drawn cover the file's drawn segments in order, each piece starting where
    the one before ended (no gap) and going forward along its segment (nothing twice)."""
    j, cursor = 0, np.asarray(expected[0][0])
    for a, b in drawn:
        a, b = np.asarray(a), np.asarray(b)
        assert j < len(expected), f"drawn beyond the end: {a} -> {b}"
        start, end = (np.asarray(p) for p in expected[j])
        assert np.linalg.norm(a - cursor) <= tol, (
            f"a gap or a repeat at segment {j}: {cursor} -> {a}"
        )
        along = end - start
        t = float(np.dot(b - start, along) / np.dot(along, along))
        off = np.linalg.norm(start + t * along - b)
        t0 = float(np.dot(cursor - start, along) / np.dot(along, along))
        assert off <= tol and t0 - 1e-6 <= t <= 1 + 1e-6, f"off segment {j}: {a} -> {b}"
        if np.linalg.norm(b - end) <= tol:
            j += 1
            cursor = np.asarray(expected[j][0]) if j < len(expected) else end
        else:
            cursor = b
    assert j == len(expected), f"drawn {j} of {len(expected)} segments"
    length = sum(float(np.linalg.norm(np.subtract(b, a))) for a, b in drawn)
    planned = sum(float(np.linalg.norm(np.subtract(b, a))) for a, b in expected)
    assert abs(length - planned) <= 5 * tol, (length, planned)


def sheet_of(status: dict[str, Any]) -> dict[str, Any] | None:
    """What a status says is on its device's sheet, without the sheet's number (``n``: it
    counts the drawings begun)."""
    sheet = status["sheet"]
    return None if sheet is None else {k: v for k, v in sheet.items() if k != "n"}
