"""web/server.py: the Studio's listening socket, its ports and its request timeouts; the kernels
compiled in the background when the cache is cold."""

from __future__ import annotations

import dataclasses
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from _harness import error_line, usage_error_line, wait_until

from chitrakar.errors import ChitrakarError, ParameterError
from chitrakar.web import StudioOptions, open_server


def test_open_server_binds_a_free_port_and_says_where(tmp_path: Path) -> None:
    bound = open_server(StudioOptions("127.0.0.1", 0, tmp_path / "data"))
    try:
        assert bound.port > 0 and bound.token is None
        assert bound.announcement()[0] == f"Chitrakar Studio: http://127.0.0.1:{bound.port}/"
        assert not any("token" in line for line in bound.announcement())
        assert (tmp_path / "data" / "jobs").stat().st_mode & 0o077 == 0  # owner only
        with pytest.raises(ChitrakarError, match=r"cannot listen on 127\.0\.0\.1"):
            open_server(StudioOptions("127.0.0.1", bound.port, tmp_path / "data"))  # in use
        remote = dataclasses.replace(bound, host="studio.example", token="abc")
        lines = remote.announcement()
        assert lines[0] == f"Chitrakar Studio: http://studio.example:{bound.port}/#token=abc"
        assert lines[1].startswith("access token: abc")
    finally:
        bound.sock.close()


def test_serve_compiles_in_the_background_only_when_the_cache_is_cold(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from chitrakar import _cache, warm
    from chitrakar.web.server import start_warming

    monkeypatch.setenv(_cache.CACHE_ENV, str(tmp_path / "numba"))
    said: list[str] = []
    process = start_warming(said.append)
    assert process is not None and process.name == "chitrakar-warm"
    try:
        assert process.is_alive() or process.exitcode == 0
        assert said and said[0].startswith("compiling kernels once (~")
    finally:
        process.terminate()
        process.join(10)
    # with the stamps there (written by a finished warm-up), nothing starts and nothing is said
    stamps = tmp_path / "numba" / "chitrakar-stamps"
    for component in warm.Choices().components():
        warm._write_stamps(stamps, (component,), {})
    said.clear()
    assert start_warming(said.append) is None and said == []


# hostile inputs (from the hostile passes)


def test_serve_port_range_and_port_zero(
    tmp_path: Path, cli: Callable[[list[str]], tuple[int, str, str]]
) -> None:
    from chitrakar.web.server import StudioOptions, open_server

    code, _, err = cli(["serve", "--port", "70000", "--data", str(tmp_path)])
    assert code == 2 and "0<=x<=65535" in error_line(err)
    with pytest.raises(ParameterError, match="port must be from 0"):
        open_server(StudioOptions("127.0.0.1", 70000, tmp_path))
    # as documented: 0 means a free port
    bound = open_server(StudioOptions("127.0.0.1", 0, tmp_path))
    try:
        assert 1 <= bound.port <= 65535 and bound.sock.getsockname()[1] == bound.port
        assert bound.url == f"http://127.0.0.1:{bound.port}/"
    finally:
        bound.sock.close()


@pytest.fixture
def live_server(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[int]:
    from chitrakar.web import StudioOptions, guard, open_server, server

    monkeypatch.setattr(server, "HEADER_TIMEOUT_S", 0.5)
    monkeypatch.setattr(guard, "BODY_IDLE_TIMEOUT_S", 0.5)
    bound = open_server(StudioOptions("127.0.0.1", 0, tmp_path / "data"))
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


@pytest.mark.slow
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
    from chitrakar.web import StudioOptions, open_server

    with pytest.raises(ChitrakarError, match="must not be empty"):
        open_server(StudioOptions("", 0, tmp_path / "data"))
    for args in (["--host", ""], ["--max-jobs", "0"]):
        # a subprocess: a server that starts (as they did) must not hold up the tests
        done = subprocess.run(
            [sys.executable, "-m", "chitrakar", "serve", "--port", "0", *args],
            capture_output=True,
            timeout=30,
            env={**os.environ, "XDG_DATA_HOME": str(tmp_path)},
        )
        usage_error_line(done.returncode, done.stderr.decode())


def test_an_empty_token_is_refused_and_loopback_keeps_its_host_check(tmp_path: Path) -> None:
    from fastapi.testclient import TestClient

    from chitrakar.web import create_app

    # an empty token turned authentication off, and with it the loopback Host check
    for blank in ("", "  "):
        with pytest.raises(ParameterError, match="must not be empty or blank"):
            open_server(StudioOptions("127.0.0.1", 0, tmp_path / "data", token=blank))
        with pytest.raises(ParameterError, match="must not be empty or blank"):
            create_app(tmp_path / "app", token=blank)
    # bound to loopback with a token: a page of another name (DNS rebinding) is refused
    # even with the right token, and the loopback names are served
    bound = open_server(StudioOptions("127.0.0.1", 0, tmp_path / "data", token="tok"))
    try:
        app = bound.server.config.app
        good = {"Authorization": "Bearer tok"}
        with TestClient(app, base_url="http://rebound.example") as rebound:
            refused = rebound.post("/api/jobs", headers=good)
            assert refused.status_code == 403 and "127.0.0.1" in refused.json()["detail"]
            assert rebound.get("/api/info", headers=good).status_code == 403
        with TestClient(app, base_url=f"http://localhost:{bound.port}") as local:
            assert local.get("/api/info", headers=good).status_code == 200
            assert local.get("/api/info").status_code == 401  # and the token still counts
    finally:
        bound.sock.close()
    # not loopback: other names are served, with the token
    remote = create_app(tmp_path / "remote", token="tok", local_only=False)
    with TestClient(remote, base_url="http://studio.example") as client:
        assert client.get("/api/info", headers={"Authorization": "Bearer tok"}).status_code == 200


@pytest.mark.subprocess
def test_serve_refuses_an_empty_token(tmp_path: Path) -> None:
    for token in ("", " "):
        # a subprocess: a server that starts (as it did) must not hold up the tests
        try:
            done = subprocess.run(
                [sys.executable, "-m", "chitrakar", "serve", "--port", "0", "--token", token],
                capture_output=True,
                timeout=30,
                env={**os.environ, "XDG_DATA_HOME": str(tmp_path)},
            )
        except subprocess.TimeoutExpired:
            pytest.fail(f"serve --token {token!r} started a server")
        assert "--token" in usage_error_line(done.returncode, done.stderr.decode())


def test_serve_on_a_read_only_file_system_says_so(
    tmp_path: Path,
    cli: Callable[[list[str]], tuple[int, str, str]],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import errno

    parent = tmp_path / "read-only"
    parent.mkdir()
    parent.chmod(0o500)
    if os.access(parent, os.W_OK):
        # root: the mode does not stop it; the answer of a read-only file system, then
        make_folder = Path.mkdir

        def read_only(self: Path, *args: object, **kwargs: object) -> None:
            if self == parent or parent in self.parents:
                raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(self))
            make_folder(self, *args, **kwargs)  # type: ignore[arg-type]

        monkeypatch.setattr(Path, "mkdir", read_only)
    try:
        code, _, err = cli(["serve", "--port", "0", "--data", str(parent / "new")])
    finally:
        parent.chmod(0o700)
    line = usage_error_line(code, err)  # it was "internal error: OSError", exit 1
    assert f"cannot make the Studio's data folder {parent / 'new' / 'jobs'}" in line
    assert os.strerror(errno.EROFS) in line or os.strerror(errno.EACCES) in line


# the booth (issue 28): https for a tablet's camera, the camera's support, retention


def self_signed(folder: Path) -> tuple[Path, Path]:
    """A certificate for 127.0.0.1 and its key, made here: with the ``cryptography`` package if
    installed, else ``openssl req``; skips the test when neither is there."""
    cert, key = folder / "cert.pem", folder / "key.pem"
    try:
        import datetime
        import ipaddress

        from cryptography import x509
        from cryptography.hazmat.primitives import hashes, serialization
        from cryptography.hazmat.primitives.asymmetric import ec
        from cryptography.x509.oid import NameOID
    except ImportError:
        import shutil

        if shutil.which("openssl") is None:
            pytest.skip("needs the cryptography package or openssl to make a certificate")
        subprocess.run(
            [
                *("openssl", "req", "-x509", "-newkey", "ec"),
                *("-pkeyopt", "ec_paramgen_curve:P-256"),
                *("-nodes", "-keyout", str(key), "-out", str(cert), "-days", "1"),
                *("-subj", "/CN=127.0.0.1", "-addext", "subjectAltName=IP:127.0.0.1"),
            ],
            check=True,
            capture_output=True,
            timeout=60,
        )
        return cert, key
    private = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "127.0.0.1")])
    now = datetime.datetime.now(datetime.UTC)
    made = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(private.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=1))
        .add_extension(
            x509.SubjectAlternativeName([x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]),
            critical=False,
        )
        .sign(private, hashes.SHA256())
    )
    cert.write_bytes(made.public_bytes(serialization.Encoding.PEM))
    key.write_bytes(
        private.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        )
    )
    return cert, key


@pytest.mark.slow
def test_serve_https_with_a_certificate_and_its_key(
    tmp_path: Path, cli: Callable[[list[str]], tuple[int, str, str]]
) -> None:
    import ssl
    import urllib.request

    cert, key = self_signed(tmp_path)
    options = StudioOptions("127.0.0.1", 0, tmp_path / "data", ssl_certfile=cert, ssl_keyfile=key)
    bound = open_server(options)
    thread = threading.Thread(target=bound.run, daemon=True)
    thread.start()
    try:
        wait_until(lambda: bound.server.started, 10, "the server")
        assert bound.url == f"https://127.0.0.1:{bound.port}/"
        trusted = ssl.create_default_context(cafile=str(cert))
        with urllib.request.urlopen(f"{bound.url}api/info", context=trusted, timeout=10) as got:
            assert got.status == 200 and b"Chitrakar Studio" in got.read()
    finally:
        bound.server.should_exit = True
        thread.join(10)
    # both or neither, and files that load, checked at start: one line, exit 2, nothing served
    (tmp_path / "other").mkdir()
    _, other_key = self_signed(tmp_path / "other")
    data = ["--port", "0", "--data", str(tmp_path / "data")]
    for args, said in (
        (["--ssl-certfile", str(cert)], "--ssl-certfile needs --ssl-keyfile too"),
        (["--ssl-keyfile", str(key)], "--ssl-keyfile needs --ssl-certfile too"),
        (["--ssl-certfile", str(key), "--ssl-keyfile", str(key)], "is not a certificate"),
        (["--ssl-certfile", str(cert), "--ssl-keyfile", str(cert)], "is not a private key"),
        (["--ssl-certfile", str(cert), "--ssl-keyfile", str(other_key)], "not the private key"),
        (["--ssl-certfile", str(tmp_path / "no.pem"), "--ssl-keyfile", str(key)], "no.pem: No"),
    ):
        code, _, err = cli(["serve", *args, *data])
        assert said in usage_error_line(code, err), (args, err)


@pytest.mark.subprocess
def test_serve_says_at_start_that_a_webcam_needs_opencv(tmp_path: Path) -> None:
    # OpenCV made missing (sys.modules: None), whether or not this machine has it
    program = (
        "import sys; sys.modules['cv2'] = None; from chitrakar.cli import main; main(sys.argv[1:])"
    )
    for camera in ("0", "rtsp://127.0.0.1:9/stream"):
        try:  # a subprocess: a server that starts (as it did) must not hold up the tests
            done = subprocess.run(
                [sys.executable, "-c", program, "serve", "--port", "0", "--camera", camera],
                capture_output=True,
                timeout=30,
                env={**os.environ, "XDG_DATA_HOME": str(tmp_path)},
            )
        except subprocess.TimeoutExpired:
            pytest.fail(f"serve --camera {camera} started without OpenCV")
        line = usage_error_line(done.returncode, done.stderr.decode())
        assert "needs OpenCV" in line and "chitrakar[camera]" in line, line
    assert not (tmp_path / "chitrakar").exists()  # refused before the data folder was made
    # a snapshot camera needs nothing more
    bound = open_server(
        StudioOptions("127.0.0.1", 0, tmp_path / "data", camera="http://127.0.0.1:9/snap.jpg")
    )
    bound.sock.close()


def test_serve_keep_days_deletes_old_jobs_at_start_and_every_hour(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from _harness import ago, made

    from chitrakar.web import retention

    data = tmp_path / "data"
    old = made(data, 1, ago(8), "Asha")
    recent = made(data, 2, ago(6))
    monkeypatch.setattr(retention, "SWEEP_INTERVAL_S", 0.05)
    said: list[str] = []
    bound = open_server(StudioOptions("127.0.0.1", 0, data, keep_days=7), echo=said.append)
    lines = bound.announcement()
    assert "jobs are kept 7 days" in lines
    assert "deleted 1 job older than 7 days (Asha)" in lines
    assert not (data / "jobs" / old).exists() and (data / "jobs" / recent).exists()
    store = bound.server.config.app.state.store
    thread = threading.Thread(target=bound.run, daemon=True)
    thread.start()
    try:
        wait_until(lambda: bound.server.started, 10, "the server")
        store.update(recent, created=ago(7.5))  # a day later, as it were
        wait_until(lambda: not (data / "jobs" / recent).exists(), 10, "the next sweep")
        wait_until(lambda: said, 10, "the sweep's report")
        assert said == ["deleted 1 job older than 7 days (me.png)"]
    finally:
        bound.server.should_exit = True
        thread.join(10)
    # without it every job is kept
    kept = made(tmp_path / "kept", 1, ago(4000))
    bound = open_server(StudioOptions("127.0.0.1", 0, tmp_path / "kept"))
    assert not any(line.startswith(("deleted", "jobs are kept")) for line in bound.announcement())
    bound.sock.close()
    assert (tmp_path / "kept" / "jobs" / kept).exists()
