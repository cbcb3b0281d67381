"""A fake IP camera: an HTTP server on 127.0.0.1 (:class:`CameraServer`) whose routes answer as
cameras do (snapshots, MJPEG streams, basic and digest auth, a Foscam CGI, failures of every
kind), and the frames it sends. ``conftest.py``'s ``server`` fixture starts one with every route;
``test_camera.py`` and ``test_http.py`` use it."""

from __future__ import annotations

import base64
import hashlib
import io
import threading
from collections import Counter
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any
from urllib.parse import parse_qs, urlsplit
from urllib.request import parse_http_list, parse_keqv_list

import numpy as np
import skimage.data
from PIL import Image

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
