"""Benchmark: the booth's wait, from "Take photo" to the gallery, in Chromium on the real server.

``chitrakar serve`` with an HTTP snapshot camera (a server in this script answering the
astronaut), its kernels warmed by one job first; then, each time, Debian's Chromium (through
Playwright) clicks "Take photo" and "Generate" and waits for every variant's thumbnail in the
gallery. Also shown: the server's own time for the job (``seconds`` in ``job.json``, from the
job's start to its last variant), the rest being the photo, the upload and the page.

Usage: ``python benchmarks/booth.py [--points 10000] [--variants 6] [--repeat 3]``
"""

from __future__ import annotations

import argparse
import io
import json
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np
import skimage.data
from PIL import Image

CHROMIUM = "/usr/bin/chromium"


def _snapshot() -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(np.asarray(skimage.data.astronaut())).save(buffer, "JPEG", quality=90)
    return buffer.getvalue()


class _Camera(BaseHTTPRequestHandler):
    photo = _snapshot()

    def do_GET(self) -> None:
        self.send_response(200)
        self.send_header("Content-Type", "image/jpeg")
        self.send_header("Content-Length", str(len(self.photo)))
        self.end_headers()
        self.wfile.write(self.photo)

    def log_message(self, format: str, *args: object) -> None:
        pass


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _get(url: str) -> dict:
    with urllib.request.urlopen(url, timeout=30) as response:
        return dict(json.loads(response.read()))


def _serve(data: Path, camera: str) -> tuple[subprocess.Popen[bytes], str]:
    port = _free_port()
    serve = ["serve", "--port", str(port), "--data", str(data), "--camera", camera]
    proc = subprocess.Popen(
        [sys.executable, "-m", "chitrakar", *serve],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    base = f"http://127.0.0.1:{port}/"
    deadline = time.monotonic() + 120
    while True:
        try:
            _get(base + "api/info")
            return proc, base
        except OSError:
            if proc.poll() is not None or time.monotonic() > deadline:
                raise SystemExit("the server did not start") from None
            time.sleep(0.05)


def _one(page: object, base: str, points: int, variants: int) -> tuple[float, float]:
    """Seconds from the click on "Take photo" to the gallery, and the server's job time."""
    from playwright.sync_api import expect

    page.goto(base)  # type: ignore[attr-defined]
    page.select_option("#points", str(points))  # type: ignore[attr-defined]
    page.select_option("#variants", str(variants))  # type: ignore[attr-defined]
    started = time.perf_counter()
    page.click("#take-photo")  # type: ignore[attr-defined]
    expect(page.locator("#photo-preview")).to_be_visible()  # type: ignore[attr-defined]
    page.click("#generate")  # type: ignore[attr-defined]
    thumbnails = page.locator(".variant img")  # type: ignore[attr-defined]
    expect(thumbnails).to_have_count(variants, timeout=900_000)
    for k in range(variants):
        expect(thumbnails.nth(k)).to_have_js_property("complete", True)
    seconds = time.perf_counter() - started
    job = _get(base + "api/jobs/" + page.url.split("job=")[1])  # type: ignore[attr-defined]
    return seconds, float(job["seconds"])


def main() -> None:
    from playwright.sync_api import sync_playwright

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=10_000)
    parser.add_argument("--variants", type=int, default=6)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    camera = ThreadingHTTPServer(("127.0.0.1", 0), _Camera)
    threading.Thread(target=camera.serve_forever, daemon=True).start()
    proc, base = _serve(
        Path(tempfile.mkdtemp(prefix="chitrakar-booth-bench-")),
        f"http://127.0.0.1:{camera.server_port}/snapshot.jpg",
    )
    try:
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(
                executable_path=CHROMIUM, headless=True, args=["--no-sandbox", "--disable-gpu"]
            )
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            _one(page, base, 2_000, 1)  # the kernels compiled or loaded: not timed
            runs = [_one(page, base, args.points, args.variants) for _ in range(args.repeat)]
            browser.close()
    finally:
        proc.terminate()
        proc.wait(30)
        camera.shutdown()
    waits, jobs = [r[0] for r in runs], [r[1] for r in runs]
    print(
        f'# "Take photo" to the gallery in Chromium: the astronaut from an HTTP snapshot camera, '
        f"{args.points:,} points x {args.variants} variants, the server's default working size; "
        f"median of {args.repeat} after a warm-up job"
    )
    print("| measured | median s | range s |")
    print("|---|---:|---:|")
    for name, values in (("Take photo to the gallery", waits), ("the server's job", jobs)):
        print(f"| {name} | {statistics.median(values):.1f} | {min(values):.1f}-{max(values):.1f} |")


if __name__ == "__main__":
    from _report import section  # this script's section of docs/benchmarks.md

    with section("booth", __doc__):
        main()
