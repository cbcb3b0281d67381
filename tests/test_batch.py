"""chitrakar.batch and ``chitrakar batch``: one portrait folder per photo, locally or on Dask."""

from __future__ import annotations

import contextlib
import csv
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _harness import children, usage_error_line, wait_until
from PIL import Image

from chitrakar import batch
from chitrakar.params import PortraitParams

#: small portraits (a test makes dozens): the options every batch and portrait here share
SMALL = ["-n", "1200", "--max-size", "260", "--no-stages", "-q"]
SEED = "7"


@pytest.fixture(scope="module")
def photos(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three different photos of a sitter (the astronaut, mirrored, cropped) and a rocket."""
    import skimage.data

    folder = tmp_path_factory.mktemp("batch-photos")
    sitter = np.asarray(skimage.data.astronaut())
    Image.fromarray(sitter).save(folder / "astronaut.png")
    Image.fromarray(sitter[:, ::-1]).save(folder / "mirrored.jpg", quality=92)
    Image.fromarray(sitter[20:, 30:480]).save(folder / "cropped.png")
    return folder


def _vertices(folder: Path) -> list[Any]:
    return list(json.loads((folder / "curve.json").read_text())["vertices"])


def _rows(out: Path) -> list[dict[str, str]]:
    with open(out / "summary.csv", newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.fixture(scope="module")
def reference(photos: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[Any]]:
    """Each photo's curve as ``chitrakar portrait PHOTO --seed 7`` makes it, by folder name."""
    from chitrakar.cli import main

    out = tmp_path_factory.mktemp("portraits")
    curves = {}
    for photo in sorted(photos.iterdir()):
        main(["portrait", str(photo), "-o", str(out / photo.stem), "--seed", SEED, *SMALL])
        curves[photo.stem] = _vertices(out / photo.stem)
    return curves


def test_each_batch_curve_is_the_portrait_curve_of_the_same_seed(
    cli: Any, photos: Path, reference: dict[str, list[Any]], tmp_path: Path
) -> None:
    out = tmp_path / "out"
    code, _, err = cli(["batch", str(photos), "-o", str(out), "--seed", SEED, *SMALL])
    assert code == 0, err
    for name, vertices in reference.items():
        assert _vertices(out / name) == vertices, name
        assert sorted(p.name for p in (out / name).iterdir()) == [
            "curve.json", "curve.png", "curve.svg", "tone.png",
        ]  # fmt: skip
        doc = json.loads((out / name / "curve.json").read_text())
        # the recorded command makes that curve again into the same folder
        assert doc["command"][:5] == ["chitrakar", "portrait", doc["source_path"], "-o",
                                      str((out / name).absolute())]  # fmt: skip
    rows = _rows(out)
    assert [r["photo"] for r in rows] == [str(p) for p in sorted(photos.iterdir())]
    assert {r["status"] for r in rows} == {"done"}
    assert all(int(r["points"]) > 1000 and 0 < float(r["likeness"]) <= 1 for r in rows)
    # the likeness each curve.json records (the one `score` finds again), and what it follows
    for row in rows:
        drawn = json.loads((out / Path(row["photo"]).stem / "curve.json").read_text())["likeness"]
        assert float(row["likeness"]) == drawn["value"], row
        assert row["likeness_by"] == drawn["ranked_by"] == "identity", row
    summary = json.loads((out / "summary.json").read_text())
    assert summary["format"] == "chitrakar-batch" and summary["seed"] == int(SEED)
    assert summary["counts"] == {"done": 3, "skipped": 0, "failed": 0}
    assert [p["folder"] for p in summary["photos"]] == ["astronaut", "cropped", "mirrored"]


def test_a_failed_photo_is_listed_and_the_batch_goes_on(
    cli: Any, photos: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    rocket_png = tmp_path / "broken.png"
    rocket_png.write_bytes(b"\x89PNG not really")
    code, _, err = cli(
        ["batch", str(rocket_png), str(photos / "astronaut.png"), "-o", str(out), *SMALL]
    )
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 2 and "Traceback" not in err, err
    assert lines[0].startswith(f"chitrakar: {rocket_png}: failed: ")
    assert (
        lines[1]
        == f"chitrakar: error: 1 of 2 photos failed (listed above and in {out}/summary.csv)"
    )
    rows = {r["photo"]: r for r in _rows(out)}
    assert rows[str(rocket_png)]["status"] == "failed" and rows[str(rocket_png)]["error"]
    assert rows[str(rocket_png)]["points"] == ""
    assert rows[str(photos / "astronaut.png")]["status"] == "done"
    assert (out / "astronaut" / "curve.json").is_file() and not (out / "broken").exists()


def test_a_rerun_skips_finished_folders_and_redoes_changed_ones(
    cli: Any, photos: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    one, two = str(photos / "astronaut.png"), str(photos / "cropped.png")
    assert cli(["batch", one, two, "-o", str(out), "--seed", SEED, *SMALL])[0] == 0
    made = {n: (out / n / "curve.json").stat().st_ino for n in ("astronaut", "cropped")}
    (out / "cropped" / "curve.png").unlink()  # an unfinished folder is made again
    code, stdout, err = cli(["batch", one, two, "-o", str(out), "--seed", SEED, *SMALL[:-1]])
    assert code == 0, err
    assert "2 photos: 1 done, 1 skipped, 0 failed" in stdout
    assert (out / "astronaut" / "curve.json").stat().st_ino == made["astronaut"]
    assert (out / "cropped" / "curve.png").is_file()
    assert [r["status"] for r in _rows(out)] == ["skipped", "done"]
    skipped = _rows(out)[0]
    assert int(skipped["points"]) > 1000 and float(skipped["likeness"]) > 0
    assert skipped["likeness_by"] == "identity"  # read back from its curve.json
    # another seed, or other options: nothing is finished
    code, stdout, _ = cli(["batch", one, "-o", str(out), "--seed", "8", *SMALL[:-1]])
    assert "1 done, 0 skipped" in stdout
    # no seed given: a folder made with any seed (and the same options) is finished
    code, stdout, _ = cli(["batch", one, "-o", str(out), *SMALL[:-1]])
    assert "0 done, 1 skipped" in stdout
    code, stdout, _ = cli(["batch", one, "-o", str(out), "--pen", "0.4mm", *SMALL[:-1]])
    assert "1 done, 0 skipped" in stdout


def test_variants_of_each_photo(
    cli: Any, photos: Path, reference: dict[str, list[Any]], tmp_path: Path
) -> None:
    out = tmp_path / "out"
    code, _, err = cli(
        ["batch", str(photos / "mirrored.jpg"), "-o", str(out), "--variants", "2", "--seed",
         SEED, *SMALL]
    )  # fmt: skip
    assert code == 0, err
    folder = out / "mirrored"
    assert {p.name for p in folder.iterdir()} >= {"variants.json", "contact-sheet.png",
                                                  "variant-01", "variant-02"}  # fmt: skip
    # variant 1 has the seed itself: portrait's curve; variant 2 has seed + 1
    assert _vertices(folder / "variant-01") == reference["mirrored"]
    assert _vertices(folder / "variant-02") != reference["mirrored"]
    code, stdout, _ = cli(
        ["batch", str(photos / "mirrored.jpg"), "-o", str(out), "--variants", "2", "--seed",
         SEED, *SMALL[:-1]]
    )  # fmt: skip
    assert "0 done, 1 skipped" in stdout


def test_the_photos_of_a_folder_and_the_refusals(cli: Any, photos: Path, tmp_path: Path) -> None:
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "notes.txt").write_text("not a photo")
    (tmp_path / "a" / ".hidden.png").write_bytes(b"")
    Image.new("RGB", (40, 40)).save(tmp_path / "a" / "x.JPG")
    assert batch.find_photos([str(tmp_path / "a"), "sample:camera"]) == [
        str(tmp_path / "a" / "x.JPG"), "sample:camera",
    ]  # fmt: skip
    code, _, err = cli(["batch", str(tmp_path / "nothing"), "-o", str(tmp_path / "o"), "-q"])
    assert "no such file or folder" in usage_error_line(code, err)
    (tmp_path / "b").mkdir()
    Image.new("RGB", (40, 40)).save(tmp_path / "b" / "x.png")
    code, _, err = cli(
        ["batch", str(tmp_path / "a"), str(tmp_path / "b"), "-o", str(tmp_path / "o"), "-q"]
    )
    assert "would both be written to" in usage_error_line(code, err)
    code, _, err = cli(["batch", str(tmp_path / "b"), "-o", str(tmp_path / "o"), "--variants",
                        "0", "-q"])  # fmt: skip
    assert "--variants must be between 1 and" in usage_error_line(code, err)
    assert not (tmp_path / "o").exists()  # nothing was made before the refusal


def test_a_given_seed_is_every_photos_seed_and_none_draws_one_each(tmp_path: Path) -> None:
    photos = ["sample:camera", "sample:astronaut"]
    given = batch.plan_jobs(photos, PortraitParams(seed=3), tmp_path)
    assert [j.params.seed for j in given] == [3, 3]
    drawn = batch.plan_jobs(photos, PortraitParams(), tmp_path)
    assert all(j.params.seed is not None for j in drawn)
    assert drawn[0].folder == str(tmp_path.absolute() / "camera")


# --- on a Dask cluster -----------------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@pytest.fixture
def dask_cluster(tmp_path: Path) -> Iterator[tuple[str, dict[str, subprocess.Popen[bytes]]]]:
    """A real ``dask scheduler`` and two ``dask worker`` processes (one thread each, no
    nanny: a killed worker stays dead) on 127.0.0.1; its address and the workers by name."""
    pytest.importorskip("distributed", reason="the cluster extra (distributed) is not installed")
    from distributed import Client

    dask = [sys.executable, "-m", "dask"]
    info = tmp_path / "scheduler.json"
    procs: list[subprocess.Popen[bytes]] = []
    logs = []

    def start(name: str, *args: str) -> subprocess.Popen[bytes]:
        logs.append(open(tmp_path / f"{name}.log", "wb"))
        procs.append(subprocess.Popen([*dask, *args], stdout=logs[-1], stderr=logs[-1]))
        return procs[-1]

    def ended(proc: subprocess.Popen[bytes], name: str) -> Any:
        def reason() -> str | None:
            if proc.poll() is None:
                return None
            log = (tmp_path / f"{name}.log").read_text(errors="replace")
            return f"dask {name} ended (exit status {proc.returncode}: {log[-2000:]})"

        return reason

    workers: dict[str, subprocess.Popen[bytes]] = {}
    try:
        scheduler = start(
            "scheduler", "scheduler", "--host", "127.0.0.1", "--port", str(_free_port()),
            "--no-dashboard", "--scheduler-file", str(info),
        )  # fmt: skip
        wait_until(info.exists, 120, "the scheduler's file", unless=ended(scheduler, "scheduler"))
        for name in ("w1", "w2"):
            workers[name] = start(
                name, "worker", "--scheduler-file", str(info), "--nthreads", "1", "--no-nanny",
                "--no-dashboard", "--name", name, "--host", "127.0.0.1",
                "--local-directory", str(tmp_path / name),
            )  # fmt: skip
        address = json.loads(info.read_text())["address"]
        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=180)
        yield address, workers
    finally:
        for proc in reversed(procs):  # the workers first, while their scheduler answers
            if proc.poll() is None:
                proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        for log in logs:
            log.close()


@pytest.mark.subprocess
@pytest.mark.slow
def test_on_a_dask_cluster_a_killed_worker_loses_nothing(
    photos: Path,
    reference: dict[str, list[Any]],
    tmp_path: Path,
    dask_cluster: tuple[str, dict[str, subprocess.Popen[bytes]]],
) -> None:
    from distributed import Client

    address, workers = dask_cluster
    # six photos: the three, and each again under another name (the same curve expected)
    folder = tmp_path / "in"
    folder.mkdir()
    for photo in photos.iterdir():
        for copy in ("", "-again"):
            (folder / f"{photo.stem}{copy}{photo.suffix}").write_bytes(photo.read_bytes())
    params = PortraitParams(points=1200, max_size=260, seed=int(SEED))
    jobs = batch.plan_jobs(batch.find_photos([str(folder)]), params, tmp_path / "out",
                           stages=False)  # fmt: skip
    killed: list[str] = []

    def kill_a_busy_worker(outcome: batch.PhotoOutcome) -> None:
        if killed:
            return
        with Client(address, timeout=30) as client:
            names = {a: w["name"] for a, w in client.scheduler_info()["workers"].items()}
            busy = [names[a] for a, keys in client.processing().items() if keys]
        assert busy, "no worker had a photo when the first one was done"
        workers[busy[0]].send_signal(signal.SIGKILL)
        workers[busy[0]].wait()
        killed.append(busy[0])

    report = batch.run_batch(
        jobs, tmp_path / "out", seed_given=True, scheduler=address, on_done=kill_a_busy_worker
    )
    assert killed and workers[killed[0]].returncode == -signal.SIGKILL
    assert [o.status for o in report.outcomes] == ["done"] * 6, report.outcomes
    for job in jobs:
        name = Path(job.folder).name
        assert _vertices(Path(job.folder)) == reference[name.removesuffix("-again")], name
        doc = json.loads((Path(job.folder) / "curve.json").read_text())
        assert doc["source_path"] == job.path  # the client's photo, not the worker's copy
    assert [r["status"] for r in _rows(tmp_path / "out")] == ["done"] * 6


def test_an_unreachable_scheduler_is_one_line_and_exit_3_at_once(
    cli: Any, photos: Path, tmp_path: Path
) -> None:
    # a refused connection took Dask's whole 30 s wait (it retries until its timeout)
    pytest.importorskip("distributed", reason="the cluster extra (distributed) is not installed")
    address = f"tcp://127.0.0.1:{_free_port()}"
    start = time.monotonic()
    code, _, err = cli(
        ["batch", str(photos / "astronaut.png"), "-o", str(tmp_path / "o"), "--scheduler",
         address, *SMALL]
    )  # fmt: skip
    assert time.monotonic() - start < batch.PROBE_TIMEOUT_S
    assert code == 3, err
    lines = err.strip().splitlines()
    assert lines == [
        f"chitrakar: error: cannot reach the Dask scheduler at {address}: connection refused "
        f"(no scheduler listens on {address.removeprefix('tcp://')})"
    ], err


@contextlib.contextmanager
def slow_door(target: str, delay: float) -> Iterator[str]:
    """A TCP proxy to the scheduler at ``target`` that holds each connection ``delay`` s
    before it passes anything on (a slow but live scheduler); its own address."""
    host, port = target.removeprefix("tcp://").rsplit(":", 1)
    listener = socket.create_server(("127.0.0.1", 0))
    sockets: list[socket.socket] = [listener]

    def pump(a: socket.socket, b: socket.socket) -> None:
        with contextlib.suppress(OSError):
            while data := a.recv(65536):
                b.sendall(data)
        with contextlib.suppress(OSError):
            b.shutdown(socket.SHUT_WR)

    def hold(conn: socket.socket) -> None:
        time.sleep(delay)
        with contextlib.suppress(OSError):
            upstream = socket.create_connection((host, int(port)))
            sockets.append(upstream)
            threading.Thread(target=pump, args=(upstream, conn), daemon=True).start()
            pump(conn, upstream)

    def serve() -> None:
        with contextlib.suppress(OSError):
            while True:
                conn, _ = listener.accept()
                sockets.append(conn)
                threading.Thread(target=hold, args=(conn,), daemon=True).start()

    threading.Thread(target=serve, daemon=True).start()
    try:
        yield f"tcp://127.0.0.1:{listener.getsockname()[1]}"
    finally:
        for sock in sockets:
            sock.close()


def test_a_slow_but_live_scheduler_is_waited_for(monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("distributed", reason="the cluster extra (distributed) is not installed")
    from distributed import Client, LocalCluster

    monkeypatch.setattr(batch, "PROBE_TIMEOUT_S", 0.5)  # a shorter test, the same rule

    with LocalCluster(
        n_workers=0, processes=False, protocol="tcp", host="127.0.0.1", dashboard_address=None
    ) as cluster:
        # each connection held longer than the first check of the port would wait
        with slow_door(cluster.scheduler_address, batch.PROBE_TIMEOUT_S + 0.5) as door:
            start = time.monotonic()
            client = batch.connect_scheduler(door, Client)
            try:
                assert time.monotonic() - start > batch.PROBE_TIMEOUT_S
                assert client.scheduler_info()["address"] == cluster.scheduler_address
            finally:
                client.close()


# --- hostile -----------------------------------------------------------------------------


def test_a_local_worker_killed_mid_batch_loses_nothing(
    photos: Path, reference: dict[str, list[Any]], tmp_path: Path
) -> None:
    params = PortraitParams(points=1200, max_size=260, seed=int(SEED))
    jobs = batch.plan_jobs(batch.find_photos([str(photos)]), params, tmp_path / "out",
                           stages=False)  # fmt: skip
    killed: list[int] = []
    me = os.getpid()
    # this process's children from before (multiprocessing's resource tracker, started by
    # another test in this worker) are not the batch's: killing one broke a later test
    before = children(me)

    def kill_a_worker(outcome: batch.PhotoOutcome) -> None:
        if not killed:
            pid = sorted(children(me) - before)[0]
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    report = batch.run_batch(
        jobs, tmp_path / "out", seed_given=True, jobs_at_once=2, on_done=kill_a_worker
    )
    assert killed
    assert [o.status for o in report.outcomes] == ["done"] * 3, report.outcomes
    for job in jobs:
        assert _vertices(Path(job.folder)) == reference[Path(job.folder).name]


def test_a_folder_that_cannot_be_written_fails_that_photo_only(
    cli: Any, photos: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "cropped").write_text("a file where the folder goes")
    (out / "astronaut").mkdir()
    (out / "astronaut" / "mine").mkdir()  # a folder chitrakar did not make
    code, _, err = cli(["batch", str(photos), "-o", str(out), *SMALL])
    assert code == 2
    rows = {Path(r["photo"]).stem: r for r in _rows(out)}
    assert rows["cropped"]["status"] == "failed" and "not a folder" in rows["cropped"]["error"]
    assert rows["astronaut"]["status"] == "failed" and "did not make" in rows["astronaut"]["error"]
    assert rows["mirrored"]["status"] == "done"
    assert (out / "cropped").read_text() == "a file where the folder goes"
    assert "2 of 3 photos failed" in err


def test_the_summary_is_written_as_each_photo_ends(photos: Path, tmp_path: Path) -> None:
    params = PortraitParams(points=1200, max_size=260, seed=1)
    jobs = batch.plan_jobs([str(photos / "astronaut.png"), str(photos / "cropped.png")], params,
                           tmp_path, stages=False)  # fmt: skip
    seen: list[list[str]] = []
    lock = threading.Lock()

    def look(outcome: batch.PhotoOutcome) -> None:
        with lock:
            seen.append(sorted(r["status"] for r in _rows(tmp_path)))

    batch.run_batch(jobs, tmp_path, seed_given=True, jobs_at_once=1, on_done=look)
    assert seen == [["done", "pending"], ["done", "done"]]
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
