"""The HTTP client of the camera (photo/_http.py) against the fake camera on 127.0.0.1:
snapshots and credentials (basic, digest, a Foscam CGI), MJPEG streams, failures and retries,
and no password in any message."""

from __future__ import annotations

import socket
import time
import traceback
from typing import Any

import pytest
from _harness import fails
from fake_camera import FRAMES, PASSWORD, SMALL, SNAP, THUMBED, USER, CameraServer

from chitrakar.photo import _http, camera

pytestmark = pytest.mark.usefixtures("quiet_camera_environment")


def closed_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


# --- snapshots and credentials ----------------------------------------------------------------


def test_snapshot_warmup_fetches_and_drops(server: CameraServer) -> None:
    assert camera.grab_frame(server.url("/snap.jpg"), warmup_frames=2) == SNAP
    assert server.hits["/snap.jpg"] == 3


def test_basic_auth(server: CameraServer, monkeypatch: pytest.MonkeyPatch) -> None:
    url = server.url("/basic.jpg")
    error = fails(url)
    assert "wants credentials (HTTP 401)" in str(error) and "CHITRAKAR_CAMERA_USER" in str(error)
    error = fails(url, user=USER, password="wrong-password")
    assert str(error) == (
        f"camera {url} refused the credentials (HTTP 401); set CHITRAKAR_CAMERA_USER/PASSWORD"
    )
    assert server.hits["/basic.jpg"] == 1 + 2  # no retries for refused credentials
    # right ones through the URL, the arguments, the environment
    assert camera.grab_frame(server.url("/basic.jpg", f"{USER}:{PASSWORD}@")) == SNAP
    assert camera.grab_frame(url, user=USER, password=PASSWORD) == SNAP
    # arguments win over the URL
    assert camera.grab_frame(server.url("/basic.jpg", "x:y@"), user=USER, password=PASSWORD) == SNAP
    monkeypatch.setenv(camera.USER_ENV, USER)
    monkeypatch.setenv(camera.PASSWORD_ENV, PASSWORD)
    assert camera.grab_frame(url) == SNAP
    # the URL wins over the environment
    assert "refused the credentials" in str(fails(server.url("/basic.jpg", "x:y@"), retries=0))


def test_percent_encoded_url_credentials(server: CameraServer) -> None:
    # the password is p@ss:w/rd?, whose reserved characters a URL must percent-encode
    assert camera.grab_frame(server.url("/reserved.jpg", f"{USER}:p%40ss%3Aw%2Frd%3F@")) == SNAP
    assert camera.grab_frame(server.url("/reserved.jpg"), user=USER, password="p@ss:w/rd?") == SNAP


def test_digest_auth(server: CameraServer) -> None:
    url = server.url("/digest.jpg")
    assert camera.grab_frame(url, user=USER, password=PASSWORD) == SNAP
    assert "refused the credentials (HTTP 401)" in str(fails(url, user=USER, password="nope"))
    assert "wants credentials" in str(fails(url))


def test_foscam_cgi(server: CameraServer, monkeypatch: pytest.MonkeyPatch) -> None:
    base = server.url("/cgi-bin/CGIProxy.fcgi")
    url = f"{base}?cmd=snapPicture2&usr={USER}&pwd={PASSWORD}"
    assert camera.grab_frame(url) == SNAP
    error = fails(f"{base}?cmd=snapPicture2&usr={USER}&pwd=wrong-one")
    assert "Foscam CGI result -2" in str(error) and "usr=***&pwd=***" in str(error)
    assert "wrong-one" not in str(error)
    assert "use cmd=snapPicture2" in str(fails(f"{base}?cmd=snapPicture&usr={USER}&pwd={PASSWORD}"))
    # no usr/pwd in the URL: the credentials are added to the query (Foscam has no HTTP auth)
    monkeypatch.setenv(camera.USER_ENV, USER)
    monkeypatch.setenv(camera.PASSWORD_ENV, PASSWORD)
    assert camera.grab_frame(f"{base}?cmd=snapPicture2") == SNAP
    assert server.foscam_query == {"cmd": "snapPicture2", "usr": USER, "pwd": PASSWORD}  # type: ignore[attr-defined]
    # ... but the URL's own usr/pwd are sent as written
    assert "result -2" in str(fails(f"{base}?cmd=snapPicture2&usr={USER}&pwd=x"))


# --- MJPEG ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "path",
    [
        "/video.mjpg",
        "/nolength.mjpg",
        "/dashes.mjpg",
        "/rfc.mjpg",
        "/wrongboundary.mjpg",
        "/noboundary.mjpg",
        "/thumbs.mjpg",
    ],
)
@pytest.mark.parametrize("warmup", [0, 3])
def test_mjpeg_frame_after_warmup(server: CameraServer, path: str, warmup: int) -> None:
    frame = camera.grab_frame(server.url(path), warmup_frames=warmup)
    frames = THUMBED if "thumbs" in path or "noboundary" in path else FRAMES
    assert frame == frames[warmup]
    assert server.hits[path] == 1


@pytest.mark.parametrize(("path", "frame"), [("/lastnolength.mjpg", 1), ("/eoi.mjpg", 0)])
def test_mjpeg_frame_at_the_end_of_the_stream(server: CameraServer, path: str, frame: int) -> None:
    expected = THUMBED[0] if path == "/eoi.mjpg" else FRAMES[frame]
    assert camera.grab_frame(server.url(path), warmup_frames=frame) == expected


def test_content_type_decides_not_the_name(server: CameraServer) -> None:
    assert camera.parse_camera(server.url("/still.mjpg")).kind == "mjpeg"
    assert camera.grab_frame(server.url("/still.mjpg")) == SNAP
    assert camera.parse_camera(server.url("/snapshot.cgi")).kind == "http"
    assert camera.grab_frame(server.url("/snapshot.cgi")) == FRAMES[0]
    photo = camera.capture_photo(server.url("/snapshot.cgi"), warmup_frames=1)
    assert photo.rgb.shape == (*SMALL.shape[:2], 3)


def test_mjpeg_stream_that_ends_too_soon(server: CameraServer) -> None:
    error = fails(server.url("/cut.mjpg"), retries=1)
    assert "ended before a complete frame (after 2 attempts)" in str(error)
    assert server.hits["/cut.mjpg"] == 2  # a stream broken off is a lost connection: retried
    error = fails(server.url("/cutnolength.mjpg"), retries=0)
    assert "ended before a complete frame" in str(error)
    error = fails(server.url("/short.mjpg"), retries=0, warmup_frames=3)
    assert "ended before a complete frame (2 of 4 frames)" in str(error)


def test_mjpeg_reads_are_capped(server: CameraServer, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(_http, "MAX_FRAME_BYTES", 1 << 18)
    error = fails(server.url("/endless.mjpg"))
    assert f"sent {1 << 18} bytes without a complete frame" in str(error)
    assert server.hits["/endless.mjpg"] == 1


@pytest.mark.slow
def test_mjpeg_time_is_capped(server: CameraServer) -> None:
    start = time.monotonic()
    error = fails(server.url("/trickle.mjpg"), timeout=0.3, retries=0)
    assert "sent no complete frame within 0.6 s" in str(error)
    assert time.monotonic() - start < 1.5


# --- failures ---------------------------------------------------------------------------------


def test_404_is_not_retried(server: CameraServer) -> None:
    url = server.url("/nothing.jpg")
    assert str(fails(url)) == f"camera {url} has no such page (HTTP 404); check the path"
    assert server.hits["/nothing.jpg"] == 1


@pytest.mark.slow
def test_timeout_is_retried(server: CameraServer) -> None:
    start = time.monotonic()
    error = fails(server.url("/slow.jpg"), timeout=0.3, retries=2)
    assert str(error) == (
        f"no answer from camera {server.url('/slow.jpg')} within 0.3 s (after 3 attempts)"
    )
    assert server.hits["/slow.jpg"] == 3
    assert time.monotonic() - start < 2.0


def test_5xx_is_retried(server: CameraServer) -> None:
    assert camera.grab_frame(server.url("/flaky.jpg")) == SNAP
    assert server.hits["/flaky.jpg"] == 2
    error = fails(server.url("/broken.jpg"), retries=2)
    assert "failed (HTTP 500 Internal Server Error) (after 3 attempts)" in str(error)
    assert server.hits["/broken.jpg"] == 3


def test_broken_off_answer_is_retried(server: CameraServer) -> None:
    error = fails(server.url("/brokenoff.jpg"), retries=1)
    assert f"broke off after {len(SNAP) // 2} of {len(SNAP)} bytes" in str(error)
    assert server.hits["/brokenoff.jpg"] == 2


@pytest.mark.parametrize(
    ("path", "words"),
    [
        ("/garbage.jpg", "3001 bytes that are not a JPEG or PNG image (Content-Type image/jpeg"),
        ("/corrupt.jpg", "sent a broken JPEG image"),
        ("/login.html", "sent an HTML page, not an image (a login or error page?"),
        ("/empty.jpg", "sent an empty answer (0 bytes)"),
    ],
)
def test_bad_content_is_not_retried(server: CameraServer, path: str, words: str) -> None:
    assert words in str(fails(server.url(path), retries=2))
    assert server.hits[path] == 1


def test_connection_refused() -> None:
    url = f"http://127.0.0.1:{closed_port()}/snap.jpg"
    error = fails(url, retries=1)
    assert str(error) == (
        f"camera {url} refused the connection (is it switched on, and is the port right?)"
        " (after 2 attempts)"
    )


def test_https_to_a_plain_http_port(server: CameraServer) -> None:
    error = fails(server.url("/snap.jpg").replace("http://", "https://"), retries=2)
    assert "TLS failed" in str(error) and "attempts" not in str(error)


def test_unknown_host() -> None:
    # .invalid never resolves (RFC 6761)
    error = fails("http://no-such-camera.invalid/snap.jpg", retries=0)
    assert "camera host 'no-such-camera.invalid'" in str(error)


@pytest.mark.parametrize(
    "path",
    [
        "/basic.jpg",
        "/cgi-bin/CGIProxy.fcgi",
        "/nothing.jpg",
        "/broken.jpg",
        "/slow.jpg",
        "/garbage.jpg",
        "/login.html",
        "/empty.jpg",
        "/cut.mjpg",
        "closed",
    ],
)
@pytest.mark.parametrize("via", ["url", "query", "arguments", "environment"])
def test_credentials_never_shown(
    server: CameraServer, monkeypatch: pytest.MonkeyPatch, path: str, via: str
) -> None:
    secret = PASSWORD + "-x"  # wrong, so that /basic.jpg and the Foscam CGI refuse it too
    base = server.url(path) if path != "closed" else f"http://127.0.0.1:{closed_port()}/a"
    kw: dict[str, Any] = {"timeout": 0.1, "retries": 1}
    if via == "url":
        spec = base.replace("://", f"://{USER}:{secret}@")
    elif via == "query":
        spec = f"{base}?cmd=snapPicture2&usr={USER}&pwd={secret}"
    else:
        spec = base
        if via == "arguments":
            kw.update(user=USER, password=secret)
        else:
            monkeypatch.setenv(camera.USER_ENV, USER)
            monkeypatch.setenv(camera.PASSWORD_ENV, secret)
    error = fails(spec, **kw)
    shown = "".join(traceback.format_exception(error)) + repr(error)
    assert secret not in shown and "S3cret" not in shown
