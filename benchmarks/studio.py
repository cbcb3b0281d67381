"""Benchmark: the Studio's first job after ``chitrakar serve`` starts on an empty kernel cache.

Baseline in the same run: the warm jobs of the same server (the kernels cached). Each server
gets an empty ``NUMBA_CACHE_DIR`` and data directory (as after a plain ``pip install``), and
the job time is the server's own (``seconds`` in ``job.json``: from the job's start to its
last variant). Two first jobs are timed: one submitted the moment the server answers (it waits
for the background compile), and one submitted once that compile is done (someone choosing a
photo takes longer than it).

Usage: ``python benchmarks/studio.py [--points 10000] [--variants 2] [--repeat 3]``
"""

from __future__ import annotations

import argparse
import io
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request
import uuid
from pathlib import Path

import numpy as np
import skimage.data
from PIL import Image

BASE_ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _request(url: str, data: bytes | None = None, headers: dict[str, str] | None = None) -> dict:
    request = urllib.request.Request(url, data=data, headers=headers or {})
    with urllib.request.urlopen(request, timeout=30) as response:
        return dict(json.loads(response.read()))


def _photo() -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(np.asarray(skimage.data.astronaut())).save(buffer, format="PNG")
    return buffer.getvalue()


def _submit(base: str, photo: bytes, fields: dict[str, str]) -> str:
    boundary = uuid.uuid4().hex
    parts = [
        f'--{boundary}\r\nContent-Disposition: form-data; name="{k}"\r\n\r\n{v}\r\n'.encode()
        for k, v in fields.items()
    ]
    parts.append(
        f'--{boundary}\r\nContent-Disposition: form-data; name="photo"; filename="a.png"\r\n'
        "Content-Type: image/png\r\n\r\n".encode()
        + photo
        + b"\r\n"
    )
    body = b"".join(parts) + f"--{boundary}--\r\n".encode()
    headers = {"Content-Type": f"multipart/form-data; boundary={boundary}"}
    return str(_request(f"{base}/api/jobs", body, headers)["id"])


def _finish(base: str, job_id: str, timeout: float = 900.0) -> float:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = _request(f"{base}/api/jobs/{job_id}")
        if job["state"] == "done":
            return float(job["seconds"])
        if job["state"] == "error":
            raise SystemExit(f"job failed: {job['error']}")
        time.sleep(0.1)
    raise SystemExit("job did not finish in time")


def _server(tmp: Path, name: str) -> tuple[subprocess.Popen[bytes], str, Path, float]:
    cache = tmp / f"numba-{name}"
    env = dict(BASE_ENV, NUMBA_CACHE_DIR=str(cache))
    port = _free_port()
    cmd = [sys.executable, "-m", "chitrakar", "serve", "--port", str(port)]
    start = time.perf_counter()
    proc = subprocess.Popen(
        [*cmd, "--data", str(tmp / f"data-{name}")],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    base = f"http://127.0.0.1:{port}"
    while True:
        try:
            _request(f"{base}/api/info")
            break
        except OSError:
            if proc.poll() is not None:
                raise SystemExit("the server did not start") from None
            time.sleep(0.05)
    return proc, base, cache, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=10_000)
    parser.add_argument("--variants", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    fields = {"points": str(args.points), "variants": str(args.variants), "seed": "1"}
    photo = _photo()
    tmp = Path(tempfile.mkdtemp(prefix="chitrakar-studio-bench-"))
    rows: list[tuple[str, float, str]] = []

    # 1: a job the moment the server answers, then warm jobs on the same server
    proc, base, _, up = _server(tmp, "at-once")
    try:
        first = _finish(base, _submit(base, photo, fields))
        warm = [_finish(base, _submit(base, photo, fields)) for _ in range(args.repeat)]
    finally:
        proc.terminate()
        proc.wait(30)
    median = statistics.median(warm)
    rows.append(("warm job (baseline)", median, f"range {min(warm):.2f}-{max(warm):.2f}"))
    rows.append(("first job, sent at once", first, f"{first / median:.2f} x warm"))

    # 2: a job sent once the background compile is done (its stamps are written)
    proc, base, cache, up = _server(tmp, "after-warm-up")
    try:
        answered = time.perf_counter()
        while len(list((cache / "chitrakar-stamps").glob("*.json"))) < 3:
            if time.perf_counter() - answered > 900:
                raise SystemExit("the background compile did not finish")
            time.sleep(0.1)
        compiled = time.perf_counter() - answered
        after = _finish(base, _submit(base, photo, fields))
    finally:
        proc.terminate()
        proc.wait(30)
    rows.append(("first job, after the compile", after, f"{after / median:.2f} x warm"))

    print(
        f"# Studio jobs: astronaut, {args.points:,} points x {args.variants} variants, "
        f"empty kernel cache per server; warm = median of {args.repeat}"
    )
    print(f"# {time.strftime('%Y-%m-%d')}, {os.cpu_count()} cores, Python {sys.version.split()[0]}")
    print(f"# the second server answered after {up:.1f} s, and compiled {compiled:.1f} s later")
    print(f"| {'job':<30} | {'seconds':>8} | note |")
    print(f"|{'-' * 32}|{'-' * 10}|------|")
    for name, secs, note in rows:
        print(f"| {name:<30} | {secs:8.2f} | {note} |")


if __name__ == "__main__":
    from _report import section  # this script's section of docs/benchmarks.md

    with section("studio", __doc__):
        main()
