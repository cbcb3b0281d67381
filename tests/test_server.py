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
