"""Benchmark: peak memory of `chitrakar portrait` and of the Studio on huge photos (issue 13).

Rows, each a separate process:

* CLI: ``/usr/bin/time -f %M`` (the largest single process, what the issue's target names) and
  the sum of the command's and its helper's peaks (as :mod:`benchmarks.pipeline` counts them)
  for a 96 KB PNG declaring 101 Mpx (refused from its header), a 60 Mpx JPEG and a 60 Mpx PNG
  (the astronaut sample enlarged) and the Grace Hopper sample, at 10,000 points.
* Studio: ``chitrakar serve`` in a process of its own, 4 uploads of the same 60 Mpx photo at
  once (the web's default 6 variants of 10,000 points each), the summed resident memory of the
  server and its job processes sampled every 20 ms until every job has ended.

Baselines in the same run: the import floor (a bare interpreter importing numpy, scipy, Pillow)
and, with ``--baseline REV``, the same CLI rows with the code of git revision REV (exported to
a temporary folder and put first on ``PYTHONPATH``).

Usage: ``python benchmarks/memory.py [--baseline main] [--no-server]``
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
import uuid
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from pipeline import BASE_ENV, RUN_DIR, export_revision
from pipeline import run as run_summed

IMPORTS = "import numpy, scipy.ndimage, PIL.Image"


def make_photos(folder: Path) -> dict[str, Path]:
    """The bomb and the 60 Mpx photos (about 10 s the first time; kept in ``folder``)."""
    import numpy as np
    import skimage.data
    from PIL import Image

    photos = {
        "bomb 101 Mpx PNG": folder / "bomb.png",
        "60 Mpx JPEG": folder / "big60.jpg",
        "60 Mpx PNG": folder / "big60.png",
        "79 Mpx RGBA PNG (flat)": folder / "rgba79.png",
    }
    if not photos["79 Mpx RGBA PNG (flat)"].exists():  # the costliest decode under the limit
        Image.new("RGBA", (8900, 8900), (120, 80, 60, 200)).save(photos["79 Mpx RGBA PNG (flat)"])
    if not photos["bomb 101 Mpx PNG"].exists():
        Image.new("L", (10_000, 10_100), 0).save(photos["bomb 101 Mpx PNG"])
    if not photos["60 Mpx PNG"].exists():
        big = Image.fromarray(np.asarray(skimage.data.astronaut())).resize(
            (8960, 6720), Image.Resampling.BICUBIC
        )
        big.save(photos["60 Mpx JPEG"], quality=90)
        big.save(photos["60 Mpx PNG"], compress_level=9)
    return photos


def time_peak_mib(cmd: list[str], env: dict[str, str]) -> tuple[float, float, int, str]:
    """``/usr/bin/time -f %M``: wall seconds, peak MiB of the largest process, exit status
    and the command's error line (if any)."""
    start = time.perf_counter()
    done = subprocess.run(
        ["/usr/bin/time", "-f", "%M", *cmd], env=env, capture_output=True, check=False, cwd=RUN_DIR
    )
    elapsed = time.perf_counter() - start
    lines = done.stderr.decode().strip().splitlines()
    errors = [x.removeprefix("chitrakar: error: ") for x in lines[:-1] if "error" in x]
    return elapsed, int(lines[-1]) / 1024, done.returncode, (errors or [""])[-1]


def cli_rows(
    photos: dict[str, Path], tmp: Path, label: str, env: dict[str, str]
) -> list[tuple[str, ...]]:
    rows: list[tuple[str, ...]] = []
    exe = [sys.executable, "-m", "chitrakar", "portrait"]
    for name, photo in [*photos.items(), ("sample Grace Hopper", Path("sample:grace_hopper"))]:
        out = tmp / f"{label}-{name.replace(' ', '_')}"
        cmd = [*exe, str(photo), "-n", "10000", "--seed", "1", "-q", "-o", str(out)]
        seconds, peak, code, error = time_peak_mib(cmd, env)
        _, summed = run_summed(cmd, env=env) if code == 0 else (0.0, float("nan"))
        outcome = "curve" if code == 0 else f"exit {code}: {error[:60]}"
        rows.append((label, name, f"{seconds:.2f}", f"{peak:.0f}", f"{summed:.0f}", outcome))
    return rows


def _descendants(pid: int) -> list[int]:
    """Every process below ``pid``, started from any of its threads (the Studio starts its
    job processes from worker threads, which /proc lists under each thread's own task)."""
    out = []
    for children in Path(f"/proc/{pid}/task").glob("*/children"):
        try:
            out += [int(k) for k in children.read_text().split()]
        except OSError:
            continue
    for child in list(out):
        out += _descendants(child)
    return out


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _rss_kib(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def _multipart(photo: bytes, name: str) -> tuple[bytes, str]:
    boundary = uuid.uuid4().hex
    head = (
        f'--{boundary}\r\nContent-Disposition: form-data; name="photo"; filename="{name}"\r\n'
        "Content-Type: application/octet-stream\r\n\r\n"
    ).encode()
    return head + photo + f"\r\n--{boundary}--\r\n".encode(), boundary


def server_row(photo: Path, uploads: int, tmp: Path) -> tuple[str, ...]:
    """Peak summed RSS of the server and its jobs while ``uploads`` uploads run at once."""
    port = _free_port()
    data_dir = tmp / f"studio-{photo.name}"
    server = subprocess.Popen(
        [sys.executable, "-m", "chitrakar", "serve", "--port", str(port), "--data", str(data_dir)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env=BASE_ENV,
        cwd=RUN_DIR,
    )
    base = f"http://127.0.0.1:{port}"
    peak = 0
    own: dict[int, int] = {}  # each process's largest resident set seen
    try:
        for _ in range(300):
            try:
                urllib.request.urlopen(f"{base}/api/jobs", timeout=1).read()
                break
            except OSError:
                time.sleep(0.1)
        body = photo.read_bytes()
        answers: list[int] = []
        done = threading.Event()

        def sample() -> None:
            nonlocal peak
            while not done.wait(0.02):
                pids = [server.pid, *_descendants(server.pid)]
                now = {p: _rss_kib(p) for p in pids}
                peak = max(peak, sum(now.values()))
                for p, kib in now.items():
                    own[p] = max(own.get(p, 0), kib)

        def send() -> None:
            content, boundary = _multipart(body, photo.name)
            request = urllib.request.Request(
                f"{base}/api/jobs",
                data=content,
                headers={"Content-Type": f"multipart/form-data; boundary={boundary}"},
            )
            try:
                with urllib.request.urlopen(request, timeout=600) as response:
                    answers.append(response.status)
            except urllib.error.HTTPError as exc:
                answers.append(exc.code)

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        start = time.perf_counter()
        senders = [threading.Thread(target=send) for _ in range(uploads)]
        for t in senders:
            t.start()
        for t in senders:
            t.join()
        while True:  # until every job has ended
            jobs = json.loads(urllib.request.urlopen(f"{base}/api/jobs", timeout=5).read())
            if all(j["state"] in ("done", "error") for j in jobs["jobs"]):
                break
            time.sleep(0.2)
        seconds = time.perf_counter() - start
        done.set()
        sampler.join()
        states = ", ".join(sorted(j["state"] for j in jobs["jobs"]))
    finally:
        server.terminate()
        server.wait(timeout=30)
        if server.stderr:
            server.stderr.close()
    return (
        "Studio",
        f"{uploads} x {photo.name} at once",
        f"{seconds:.1f}",
        "",
        f"{peak / 1024:.0f}",
        f"HTTP {sorted(answers)}; jobs {states}; server alone {own.get(server.pid, 0) / 1024:.0f}, "
        f"largest job {max([v for p, v in own.items() if p != server.pid] or [0]) / 1024:.0f} MiB",
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", metavar="REV", help="also run the CLI rows with REV")
    parser.add_argument("--no-server", action="store_true", help="skip the Studio rows")
    parser.add_argument("--no-cli", action="store_true", help="only the Studio rows")
    parser.add_argument("--uploads", type=int, default=4)
    parser.add_argument(
        "--photos", type=Path, default=Path(tempfile.gettempdir()) / "chitrakar-mem"
    )
    args = parser.parse_args()
    args.photos.mkdir(parents=True, exist_ok=True)
    photos = make_photos(args.photos)
    tmp = Path(tempfile.mkdtemp(prefix="chitrakar-mem-"))

    rows: list[tuple[str, ...]] = []
    floor_s, floor_mib, _, _ = time_peak_mib([sys.executable, "-c", IMPORTS], BASE_ENV)
    rows.append(("import floor", "-", f"{floor_s:.2f}", f"{floor_mib:.0f}", "", ""))
    if args.baseline and not args.no_cli:
        tree = tmp / "baseline"
        tree.mkdir()
        short = export_revision(args.baseline, tree)
        env = dict(BASE_ENV, PYTHONPATH=str(tree))
        warm = [sys.executable, "-m", "chitrakar", "portrait", "sample:camera", "-n", "500", "-q"]
        subprocess.run([*warm, "-o", str(tmp / "warm-base")], env=env, check=True, cwd=RUN_DIR)
        rows += cli_rows(photos, tmp, f"baseline {args.baseline} ({short})", env)
    warm = [sys.executable, "-m", "chitrakar", "portrait", "sample:camera", "-n", "500", "-q"]
    subprocess.run([*warm, "-o", str(tmp / "warm")], env=BASE_ENV, check=True, cwd=RUN_DIR)
    if not args.no_cli:
        rows += cli_rows(photos, tmp, "this tree", BASE_ENV)
    if not args.no_server:
        for name in ("60 Mpx JPEG", "60 Mpx PNG"):
            if photos[name].stat().st_size <= 25 * 2**20:  # the Studio's upload limit
                rows.append(server_row(photos[name], args.uploads, tmp))

    print(f"# peak memory, {time.strftime('%Y-%m-%d')}, {os.cpu_count()} cores")
    print("| code | input | seconds | peak MiB (time %M) | peak MiB (summed) | outcome |")
    print("|---|---|---:|---:|---:|---|")
    for row in rows:
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    from _report import section  # this script's section of docs/benchmarks.md

    with section("memory", __doc__):
        main()
