"""Camera capture against real HTTP servers on 127.0.0.1 (snapshots, MJPEG, auth, failures)."""

from __future__ import annotations

import base64
import hashlib
import io
import os
import socket
import sys
import threading
import time
import traceback
import types
from collections import Counter
from collections.abc import Callable, Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit
from urllib.request import parse_http_list, parse_keqv_list

import numpy as np
import pytest
import skimage.data
from PIL import Image

from chitrakar.errors import CameraError, InputImageError, ParameterError
from chitrakar.photo import _http, camera
from chitrakar.photo.camera import CameraSource

USER = "robot"
PASSWORD = "S3cret-Pa55"  # distinctive, so that finding it anywhere in a message is a leak
REALM = "camera"
NONCE = "5ccc069c403ebaf9f0171e9517f40e41"


def encode(array: np.ndarray, fmt: str = "JPEG") -> bytes:
    out = io.BytesIO()
    Image.fromarray(array).save(out, format=fmt, quality=90)
    return out.getvalue()


ASTRONAUT = np.asarray(skimage.data.astronaut())
SNAP = encode(ASTRONAUT)
SNAP_PNG = encode(ASTRONAUT[::4, ::4], "PNG")
# distinct MJPEG frames (frame k is brighter than frame k - 1), each larger than 4 KiB
SMALL = ASTRONAUT[::3, ::3].astype(np.int16)
FRAMES = [encode(np.clip(SMALL + 25 * k, 0, 255).astype(np.uint8)) for k in range(5)]
THUMB = encode(ASTRONAUT[::16, ::16])


def with_thumbnail(frame: bytes) -> bytes:
    """The frame with a whole JPEG (SOI..EOI) inside an APP5 segment, as EXIF thumbnails are."""
    return frame[:2] + b"\xff\xe5" + (len(THUMB) + 2).to_bytes(2, "big") + THUMB + frame[2:]


THUMBED = [with_thumbnail(f) for f in FRAMES]


def stream(frames: list[bytes], delimiter: str = "--frame", content_length: bool = True) -> bytes:
    out = b""
    for frame in frames:
        head = f"{delimiter}\r\nContent-Type: image/jpeg\r\n"
        if content_length:
            head += f"Content-Length: {len(frame)}\r\n"
        out += head.encode() + b"\r\n" + frame + b"\r\n"
    return out


class Handler(BaseHTTPRequestHandler):
    server: CameraServer

    def do_GET(self) -> None:
        path = urlsplit(self.path).path
        with self.server.lock:
            self.server.hits[path] += 1
        route = self.server.routes.get(path)
        if route is None:
            self.send_error(404, "Not Found")
            return
        route(self)

    def reply(self, body: bytes, content_type: str = "image/jpeg", status: int = 200) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def begin_stream(self, content_type: str) -> None:
        self.send_response(200)
        self.send_header("Content-Type", content_type)
        self.end_headers()

    def dribble(self, data: bytes, size: int = 1500) -> None:
        """Write in small pieces, so that the client sees parts arrive in bits."""
        for i in range(0, len(data), size):
            self.wfile.write(data[i : i + size])

    def log_message(self, format: str, *args: Any) -> None:
        pass


class CameraServer(ThreadingHTTPServer):
    daemon_threads = False  # server_close joins every handler: nothing outlives the test

    def __init__(self) -> None:
        super().__init__(("127.0.0.1", 0), Handler)
        self.routes: dict[str, Callable[[Handler], None]] = {}
        self.hits: Counter[str] = Counter()
        self.lock = threading.Lock()
        self.release = threading.Event()  # set at teardown: slow handlers stop waiting

    def url(self, path: str, userinfo: str = "") -> str:
        return f"http://{userinfo}127.0.0.1:{self.server_port}{path}"

    def handle_error(self, request: Any, client_address: Any) -> None:
        pass  # clients hanging up early (timeouts, a frame found) are what these tests do


def basic(password: str) -> Callable[[Handler], None]:
    expected = "Basic " + base64.b64encode(f"{USER}:{password}".encode()).decode()

    def route(h: Handler) -> None:
        if h.headers.get("Authorization") == expected:
            h.reply(SNAP)
            return
        h.send_response(401)
        h.send_header("WWW-Authenticate", f'Basic realm="{REALM}"')
        h.send_header("Content-Length", "0")
        h.end_headers()

    return route


def md5(text: str) -> str:
    return hashlib.md5(text.encode()).hexdigest()


def digest(h: Handler) -> None:
    header = h.headers.get("Authorization", "")
    if header.startswith("Digest "):
        f = parse_keqv_list(parse_http_list(header.removeprefix("Digest ")))
        ha1 = md5(f"{USER}:{REALM}:{PASSWORD}")
        ha2 = md5(f"GET:{f['uri']}")
        right = md5(f"{ha1}:{NONCE}:{f['nc']}:{f['cnonce']}:{f['qop']}:{ha2}")
        if f["username"] == USER and f["response"] == right:
            h.reply(SNAP)
            return
    h.send_response(401)
    h.send_header("WWW-Authenticate", f'Digest realm="{REALM}", qop="auth", nonce="{NONCE}"')
    h.send_header("Content-Length", "0")
    h.end_headers()


def foscam(h: Handler) -> None:
    query = {k: v[0] for k, v in parse_qs(urlsplit(h.path).query, True).items()}
    h.server.foscam_query = query  # type: ignore[attr-defined]
    if query.get("usr") != USER or query.get("pwd") != PASSWORD:
        h.reply(b"<CGI_Result>\n    <result>-2</result>\n</CGI_Result>\n", "text/plain")
    elif query.get("cmd") == "snapPicture2":
        h.reply(SNAP)
    elif query.get("cmd") == "snapPicture":
        h.reply(b'<html><body><img src="../snapPic/Snap_1.jpg"/></body></html>', "text/html")
    else:
        h.reply(b"<CGI_Result>\n    <result>-1</result>\n</CGI_Result>\n", "text/plain")


def multipart(body: bytes, boundary: str | None = "frame") -> Callable[[Handler], None]:
    content_type = "multipart/x-mixed-replace"
    if boundary is not None:
        content_type += f"; boundary={boundary}"

    def route(h: Handler) -> None:
        h.begin_stream(content_type)
        h.dribble(body)

    return route


def endless(h: Handler) -> None:
    h.begin_stream("multipart/x-mixed-replace; boundary=frame")
    h.wfile.write(b"--frame\r\nContent-Type: image/jpeg\r\n\r\n")
    while not h.server.release.is_set():  # until the client hangs up (BrokenPipeError)
        h.wfile.write(b"\x00" * 65536)


def trickle(h: Handler) -> None:
    h.begin_stream("multipart/x-mixed-replace; boundary=frame")
    data = stream(FRAMES[:1])
    for i in range(len(data)):
        if h.server.release.wait(0.02):
            return
        h.wfile.write(data[i : i + 1])


def slow(h: Handler) -> None:
    if not h.server.release.wait(1.0):
        h.reply(SNAP)


def flaky(h: Handler) -> None:
    if h.server.hits["/flaky.jpg"] == 1:
        h.reply(b"<h1>busy</h1>", "text/html", status=503)
    else:
        h.reply(SNAP)


def broken_off(h: Handler) -> None:
    h.send_response(200)
    h.send_header("Content-Type", "image/jpeg")
    h.send_header("Content-Length", str(len(SNAP)))
    h.end_headers()
    h.wfile.write(SNAP[: len(SNAP) // 2])


def cut(h: Handler) -> None:
    h.begin_stream("multipart/x-mixed-replace; boundary=frame")
    data = stream(FRAMES[:1])
    h.dribble(data[: len(data) // 2])


GARBAGE = b"\x00" + np.random.default_rng(0).bytes(3000)
LOGIN = b"<!DOCTYPE html>\n<html><head><title>Login</title></head><body>user</body></html>"


@pytest.fixture
def server() -> Iterator[CameraServer]:
    srv = CameraServer()
    srv.routes.update(
        {
            "/snap.jpg": lambda h: h.reply(SNAP),
            "/snap.png": lambda h: h.reply(SNAP_PNG, "image/png"),
            "/tiny.jpg": lambda h: h.reply(encode(ASTRONAUT[::32, ::32])),
            "/basic.jpg": basic(PASSWORD),
            "/reserved.jpg": basic("p@ss:w/rd?"),
            "/digest.jpg": digest,
            "/cgi-bin/CGIProxy.fcgi": foscam,
            "/video.mjpg": multipart(stream(FRAMES)),
            "/nolength.mjpg": multipart(stream(FRAMES, content_length=False)),
            # the header's boundary has dashes, and the parts use it as the whole delimiter
            "/dashes.mjpg": multipart(stream(FRAMES, "--myboundary"), "--myboundary"),
            # RFC 2046: delimiter = "--" + boundary, here "----myboundary"
            "/rfc.mjpg": multipart(stream(FRAMES, "----myboundary", False), '"--myboundary"'),
            "/wrongboundary.mjpg": multipart(stream(FRAMES), "notused"),
            "/noboundary.mjpg": multipart(stream(THUMBED, content_length=False), None),
            "/thumbs.mjpg": multipart(stream(THUMBED, content_length=False)),
            "/snapshot.cgi": multipart(stream(FRAMES)),  # named like a snapshot, is a stream
            "/still.mjpg": lambda h: h.reply(SNAP),  # named like a stream, is a snapshot
            "/short.mjpg": multipart(stream(FRAMES[:2])),
            "/cut.mjpg": cut,
            "/cutnolength.mjpg": multipart(stream(FRAMES[:1], content_length=False)[:-3000]),
            "/lastnolength.mjpg": multipart(stream(FRAMES[:2], content_length=False)[:-2]),
            "/eoi.mjpg": multipart(THUMBED[0], None),  # ends exactly with the frame's EOI
            "/endless.mjpg": endless,
            "/trickle.mjpg": trickle,
            "/slow.jpg": slow,
            "/flaky.jpg": flaky,
            "/broken.jpg": lambda h: h.reply(b"<h1>oops</h1>", "text/html", status=500),
            "/brokenoff.jpg": broken_off,
            "/garbage.jpg": lambda h: h.reply(GARBAGE),
            "/corrupt.jpg": lambda h: h.reply(SNAP[: len(SNAP) // 2]),
            "/login.html": lambda h: h.reply(LOGIN, "text/html; charset=utf-8"),
            "/empty.jpg": lambda h: h.reply(b""),
        }
    )
    thread = threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.01})
    thread.start()
    yield srv
    srv.release.set()
    srv.shutdown()
    srv.server_close()
    thread.join()


@pytest.fixture(autouse=True)
def _quiet_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(camera.USER_ENV, raising=False)
    monkeypatch.delenv(camera.PASSWORD_ENV, raising=False)
    monkeypatch.setattr(_http, "_BACKOFF_S", 0.01)


def closed_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def fails(spec: str, **kw: Any) -> CameraError:
    with pytest.raises(CameraError) as info:
        camera.grab_frame(spec, **kw)
    message = str(info.value)
    assert "\n" not in message
    return info.value


# --- parsing ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("spec", "kind", "url", "index"),
    [
        (
            "http://192.168.1.20:88/cgi-bin/CGIProxy.fcgi?cmd=snapPicture2",
            "http",
            "http://192.168.1.20:88/cgi-bin/CGIProxy.fcgi?cmd=snapPicture2",
            None,
        ),
        ("https://admin:x@cam.local/video.mjpg", "mjpeg", "https://cam.local/video.mjpg", None),
        ("HTTP://cam/axis-cgi/mjpg/video.cgi", "mjpeg", "http://cam/axis-cgi/mjpg/video.cgi", None),
        ("rtsp://u:p@10.0.0.5:554/videoMain", "rtsp", "rtsp://10.0.0.5:554/videoMain", None),
        ("0", "device", "", 0),
        (" 1 ", "device", "", 1),
    ],
)
def test_parse_camera(spec: str, kind: str, url: str, index: int | None) -> None:
    assert camera.parse_camera(spec) == CameraSource(kind, url, index)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("spec", "words"),
    [
        ("", "no camera given"),
        ("ftp://cam/snap.jpg", "unknown camera"),
        ("camera.jpg", "unknown camera"),
        ("http://", "has no host"),
        ("http://cam:port/", "malformed"),
        (f"http://admin:{PASSWORD[:4]}/{PASSWORD[4:]}@cam/", "percent-encoded"),
    ],
)
def test_parse_camera_rejects(spec: str, words: str) -> None:
    with pytest.raises(CameraError, match=words) as info:
        camera.parse_camera(spec)
    assert PASSWORD[4:] not in str(info.value)


@pytest.mark.parametrize(
    ("url", "shown"),
    [
        ("http://u:pw@cam:88/a?cmd=x&usr=admin&pwd=secret", "http://***@cam:88/a?cmd=x&usr=***&pwd=***"),
        ("http://admin:p@ss@cam/", "http://***@cam/"),
        ("http://cam/cgi-bin/CGIProxy.fcgi&usr=admin&pwd=1&cmd=X", "http://cam/cgi-bin/CGIProxy.fcgi&usr=***&pwd=***&cmd=X"),
        ("http://cam/videostream.cgi?user=a&PWD=b", "http://cam/videostream.cgi?user=***&PWD=***"),
        ("rtsp://cam:554/live?pwd=", "rtsp://cam:554/live?pwd=***"),
        ("http://cam/snap.jpg", "http://cam/snap.jpg"),
    ],
)  # fmt: skip
def test_redact(url: str, shown: str) -> None:
    assert camera.redact(url) == shown


def test_source_repr_hides_query_secrets() -> None:
    source = camera.parse_camera(f"http://{USER}:{PASSWORD}@cam/x?usr={USER}&pwd={PASSWORD}")
    assert PASSWORD in source.url  # Foscam's query is kept as written: it is needed to fetch
    for text in (repr(source), str(source), source.label):
        assert PASSWORD not in text and "usr=***" in text


# --- snapshots and credentials ----------------------------------------------------------------


def test_snapshot_and_photo(server: CameraServer) -> None:
    assert camera.grab_frame(server.url("/snap.jpg")) == SNAP
    photo = camera.capture_photo(server.url("/snap.jpg"))
    assert photo.rgb.shape == (512, 512, 3) and photo.rgb.dtype == np.float64
    assert np.abs(photo.rgb - ASTRONAUT / 255.0).mean() < 0.03
    assert photo.source == server.url("/snap.jpg")
    assert photo.source_size == (512, 512)
    assert camera.capture_photo(server.url("/snap.jpg"), max_size=200).rgb.shape == (200, 200, 3)
    assert camera.grab_frame(server.url("/snap.png")) == SNAP_PNG


def test_snapshot_warmup_fetches_and_drops(server: CameraServer) -> None:
    assert camera.grab_frame(server.url("/snap.jpg"), warmup_frames=2) == SNAP
    assert server.hits["/snap.jpg"] == 3


def test_tiny_frame_is_an_input_error(server: CameraServer) -> None:
    with pytest.raises(InputImageError, match="at least 32 px"):
        camera.capture_photo(server.url("/tiny.jpg"))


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


def test_bad_arguments() -> None:
    with pytest.raises(ParameterError, match="timeout"):
        camera.grab_frame("http://cam/snap.jpg", timeout=0)
    with pytest.raises(ParameterError, match="retries"):
        camera.grab_frame("http://cam/snap.jpg", retries=-1)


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


# --- saving -----------------------------------------------------------------------------------


def test_save_frame(server: CameraServer, tmp_path: Path) -> None:
    out = camera.save_frame(server.url("/snap.jpg"), tmp_path / "frame.jpg")
    assert out == tmp_path / "frame.jpg" and out.read_bytes() == SNAP  # as it came
    png = camera.save_frame(server.url("/snap.jpg"), tmp_path / "sub" / "frame.PNG")
    assert png.read_bytes().startswith(b"\x89PNG")
    with Image.open(png) as image:
        assert image.size == (512, 512)
    jpg = camera.save_frame(server.url("/snap.png"), tmp_path / "from-png.jpeg")
    assert jpg.read_bytes().startswith(b"\xff\xd8\xff")
    with pytest.raises(ParameterError, match=r"unknown image suffix '\.txt'"):
        camera.save_frame(server.url("/snap.jpg"), tmp_path / "frame.txt")
    with pytest.raises(ParameterError, match="unknown image suffix ''"):
        camera.save_frame(server.url("/snap.jpg"), tmp_path / "frame")
    assert server.hits["/snap.jpg"] == 2  # a bad suffix is refused before the camera is asked


def test_save_frame_failure_keeps_the_old_file(
    server: CameraServer, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "frame.jpg"
    path.write_bytes(b"old frame")
    with pytest.raises(CameraError, match="broken JPEG"):
        camera.save_frame(server.url("/corrupt.jpg"), path)
    assert path.read_bytes() == b"old frame" and os.listdir(tmp_path) == ["frame.jpg"]

    def refuse(src: str, dst: str) -> None:
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(os, "replace", refuse)
    with pytest.raises(camera.ChitrakarError, match="cannot write the frame"):
        camera.save_frame(server.url("/snap.jpg"), path)
    assert path.read_bytes() == b"old frame" and os.listdir(tmp_path) == ["frame.jpg"]


# --- OpenCV: RTSP and webcams -----------------------------------------------------------------


@pytest.mark.parametrize("spec", ["rtsp://cam.local:554/videoMain", "0"])
def test_opencv_missing(monkeypatch: pytest.MonkeyPatch, spec: str) -> None:
    monkeypatch.setitem(sys.modules, "cv2", None)  # import cv2 now raises ImportError
    with pytest.raises(CameraError) as info:
        camera.grab_frame(spec)
    assert str(info.value) == (
        "RTSP/webcam capture needs OpenCV: pip install 'chitrakar[camera]' (opencv-python-headless)"
    )


class FakeVideoCapture:
    """Stands in for cv2.VideoCapture (OpenCV is not a test dependency)."""

    opened = True
    made: list[FakeVideoCapture] = []  # noqa: RUF012

    def __init__(self, *args: Any) -> None:
        self.args = args
        self.grabs = 0
        self.released = False
        FakeVideoCapture.made.append(self)

    def isOpened(self) -> bool:  # OpenCV's name
        return self.opened

    def grab(self) -> bool:
        self.grabs += 1
        return True

    def read(self) -> tuple[bool, np.ndarray]:
        return True, np.ascontiguousarray(SMALL.astype(np.uint8)[..., ::-1])  # BGR

    def release(self) -> None:
        self.released = True


@pytest.fixture
def fake_cv2(monkeypatch: pytest.MonkeyPatch) -> type[FakeVideoCapture]:
    module = types.ModuleType("cv2")
    module.VideoCapture = FakeVideoCapture  # type: ignore[attr-defined]
    module.CAP_FFMPEG = 1900  # type: ignore[attr-defined]
    module.CAP_PROP_OPEN_TIMEOUT_MSEC = 53  # type: ignore[attr-defined]
    module.CAP_PROP_READ_TIMEOUT_MSEC = 54  # type: ignore[attr-defined]
    module.IMWRITE_JPEG_QUALITY = 1  # type: ignore[attr-defined]
    module.error = type("error", (Exception,), {})  # type: ignore[attr-defined]
    module.imencode = lambda ext, bgr, params: (  # type: ignore[attr-defined]
        True,
        np.frombuffer(encode(bgr[..., ::-1]), np.uint8),
    )
    monkeypatch.setitem(sys.modules, "cv2", module)
    FakeVideoCapture.made = []
    monkeypatch.setattr(FakeVideoCapture, "opened", True)
    return FakeVideoCapture


def test_rtsp_through_opencv(
    fake_cv2: type[FakeVideoCapture], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(camera.USER_ENV, USER)
    monkeypatch.setenv(camera.PASSWORD_ENV, "p@ss word")
    frame = camera.grab_frame("rtsp://cam.local:554/videoMain", timeout=0.5, warmup_frames=3)
    (video,) = fake_cv2.made
    assert video.args == (
        "rtsp://robot:p%40ss%20word@cam.local:554/videoMain",
        1900,
        [53, 500, 54, 500],
    )
    assert video.grabs == 3 and video.released
    with Image.open(io.BytesIO(frame)) as image:
        assert image.format == "JPEG" and image.size == SMALL.shape[1::-1]

    photo = camera.capture_photo("0")
    assert fake_cv2.made[-1].args == (0,)  # no timeout parameters for a local device
    assert photo.source == "device 0" and photo.rgb.shape == (*SMALL.shape[:2], 3)


def test_opencv_cannot_open(
    fake_cv2: type[FakeVideoCapture], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(fake_cv2, "opened", False)
    error = fails(f"rtsp://{USER}:{PASSWORD}@cam.local/live", retries=1)
    assert str(error) == (
        "cannot open camera rtsp://cam.local/live (OpenCV gives no reason) (after 2 attempts)"
    )
    assert len(fake_cv2.made) == 2 and all(v.released for v in fake_cv2.made)


# hostile inputs (from the hostile passes)


def test_camera_url_port_out_of_range() -> None:
    from chitrakar.errors import CameraError
    from chitrakar.photo.camera import grab_frame

    for url in ("http://127.0.0.1:70000/snap.jpg", "http://127.0.0.1:0/snap.jpg"):
        with pytest.raises(CameraError, match="port") as info:
            grab_frame(url)
        assert info.value.exit_code == 2
