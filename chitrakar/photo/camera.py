"""Taking the photo: one frame from the robot's camera (IP camera over HTTP, RTSP, or a webcam).

A camera is named by one string (see :func:`parse_camera`):

* ``http(s)://...`` -- an IP camera. What the answer *is* decides how it is read, not the URL's
  name: a single image (``image/jpeg``, ``image/png``: a snapshot such as Foscam's
  ``/cgi-bin/CGIProxy.fcgi?cmd=snapPicture2``) is read whole; a ``multipart/x-mixed-replace``
  answer is an MJPEG stream, read part by part up to the first complete frame after the
  warm-up frames (cameras adjust exposure in their first frames).
* ``rtsp://...`` -- an RTSP stream, and ``0``, ``1``, ... -- a local webcam by index; both
  through OpenCV (``cv2.VideoCapture``), imported only when needed.

Credentials come from the arguments, else the URL (``http://user:pass@host/...``), else the
environment (:data:`USER_ENV`, :data:`PASSWORD_ENV`), and are offered by HTTP basic or digest
authentication when the camera asks. Foscam's CGI takes no HTTP authentication, only ``usr=``
and ``pwd=`` query parameters: those are sent as written, and added from the credentials to a
Foscam CGI URL that lacks them. Every message and repr shows the URL through :func:`redact`,
so a password never reaches the terminal or ``curve.json``.

Every wait is bounded (``timeout`` per socket operation, and a whole attempt by ``timeout``
per frame it must read, plus one), and so is every read (:data:`MAX_FRAME_BYTES` per frame).
Failures that may pass (timeouts, lost or refused connections, HTTP 5xx) are retried with a
short backoff; wrong credentials, missing pages and answers that are not images are not.
"""

from __future__ import annotations

import errno
import io
import math
import os
import re
import socket
import ssl
import time
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass
from http.client import HTTPException, HTTPMessage, HTTPResponse
from pathlib import Path
from types import ModuleType
from typing import IO, Any, Literal

from PIL import Image

from .._version import __version__
from ..errors import (
    EXIT_USAGE,
    ChitrakarError,
    DeviceError,
    InputImageError,
    OutputError,
    ParameterError,
)
from . import capture

#: Environment variables holding the camera's credentials (the lowest-priority source).
USER_ENV = "CHITRAKAR_CAMERA_USER"
PASSWORD_ENV = "CHITRAKAR_CAMERA_PASSWORD"
#: The most bytes read for one frame (snapshot, or MJPEG part with what precedes it).
MAX_FRAME_BYTES = 20 * 2**20

CameraKind = Literal["http", "mjpeg", "rtsp", "device"]

OPENCV_MISSING = (
    "RTSP/webcam capture needs OpenCV: pip install 'chitrakar[camera]' (opencv-python-headless)"
)

_BACKOFF_S = 0.25  # first pause before a retry; doubled each time, at most _MAX_BACKOFF_S
_MAX_BACKOFF_S = 2.0
_CHUNK = 1 << 16
# An MJPEG stream's first delimiter comes at once (at most after a blank line or two); if it is
# not in this many bytes, the camera's parts do not use the boundary it declared.
_PREAMBLE_MAX = 1 << 12
# Query parameters whose values are secrets (Foscam: usr/pwd; older Foscam and others: user,
# pwd, pass, password); their values are replaced in every message.
_SECRET_PARAMS = ("usr", "user", "username", "pwd", "pass", "passwd", "password", "token", "auth")
_SECRET_RE = re.compile(rf"([?&;](?:{'|'.join(_SECRET_PARAMS)})=)[^&;#]*", re.IGNORECASE)
_FOSCAM_CGI = ("cgiproxy.fcgi", "cgistream.cgi")
# Names that usually mean MJPEG (Axis mjpg/video.mjpg, mjpg-streamer ?action=stream, Foscam
# GetMJStream and the old videostream.cgi): only a hint, the answer's Content-Type decides.
_MJPEG_HINTS = ("mjpg", "mjpeg", "getmjstream", "videostream.cgi", "action=stream")
_FOSCAM_RESULTS = {
    -1: "CGI request string format error",
    -2: "user name or password error",
    -3: "access denied",
    -4: "CGI execution failed",
    -5: "timeout",
    -7: "unknown error",
}
_SOI = b"\xff\xd8\xff"  # JPEG start of image (and the first byte of the next marker)
_PNG = b"\x89PNG\r\n\x1a\n"
_HEADER_END = re.compile(rb"\r?\n\r?\n")
_CONTENT_LENGTH = re.compile(rb"^content-length[ \t]*:[ \t]*(\d+)", re.IGNORECASE | re.MULTILINE)
_BOUNDARY = re.compile(r'boundary\s*=\s*"?([^";]+)"?', re.IGNORECASE)


class CameraError(DeviceError):
    """The camera cannot be reached, refused us, or sent something that is not a photo."""


class CameraSpecError(CameraError):
    """The camera given is not one we can open: malformed, or its support is not installed."""

    exit_code = EXIT_USAGE


class _Retryable(CameraError):
    """A failure that may pass: a timeout, a lost or refused connection, an HTTP 5xx."""


@dataclass(frozen=True, repr=False)
class CameraSource:
    """Where a frame comes from, as :func:`parse_camera` read it.

    Attributes
    ----------
    kind : {"http", "mjpeg", "rtsp", "device"}
        ``"mjpeg"`` is an http(s) URL whose name suggests a stream; for both http kinds the
        answer's Content-Type decides at fetch time whether it is read as a snapshot or a stream.
    url : str
        The URL without ``user:password@`` (query parameters as written: Foscam's ``usr`` and
        ``pwd`` stay, and :attr:`label` hides them); empty for a device.
    index : int or None
        The device index for ``kind == "device"``.
    """

    kind: CameraKind
    url: str
    index: int | None = None

    @property
    def label(self) -> str:
        """The source for messages: the URL with its secrets redacted, or ``device N``."""
        return f"device {self.index}" if self.kind == "device" else redact(self.url)

    def __repr__(self) -> str:
        return f"CameraSource(kind={self.kind!r}, url={self.label!r}, index={self.index!r})"

    def __str__(self) -> str:
        return self.label


def parse_camera(spec: str) -> CameraSource:
    """Read a camera specification.

    Parameters
    ----------
    spec : str
        ``http(s)://[user:pass@]host[:port]/path?query`` (snapshot or MJPEG), ``rtsp://...``,
        or a device index (``"0"``, ``"1"``, ...).

    Returns
    -------
    CameraSource
        Without the URL's credentials (:func:`grab_frame` reads them from ``spec`` itself).

    Raises
    ------
    CameraError
        Empty, malformed, or of an unsupported kind.
    """
    return _parse(spec)[0]


def redact(url: str) -> str:
    """``url`` with its ``user:password@`` and secret query values (``usr``, ``pwd``) as ``***``."""
    scheme, sep, rest = url.partition("://")
    if not sep:
        scheme, rest = "", url
    # the authority ends at the first / ? or #; its userinfo, at the last @ in it (an unencoded
    # @ in a password is common)
    end = re.search(r"[/?#]", rest)
    authority, tail = (rest[: end.start()], rest[end.start() :]) if end else (rest, "")
    if "@" in authority:
        authority = "***@" + authority.rpartition("@")[2]
    return scheme + sep + authority + _SECRET_RE.sub(r"\1***", tail)


def grab_frame(
    spec: str,
    *,
    timeout: float = 5.0,
    retries: int = 2,
    user: str | None = None,
    password: str | None = None,
    warmup_frames: int = 0,
) -> bytes:
    """Take one frame from a camera.

    Parameters
    ----------
    spec : str
        The camera (:func:`parse_camera`).
    timeout : float
        Seconds allowed for the connection and for each wait on the camera; one attempt as a
        whole may take ``timeout * (warmup_frames + 2)``.
    retries : int
        Further attempts after a failure that may pass (timeout, refused or lost connection,
        HTTP 5xx), after 0.25 s, 0.5 s, 1 s, ... (at most 2 s).
    user, password : str, optional
        Credentials; they win over the URL's, which win over :data:`USER_ENV` and
        :data:`PASSWORD_ENV`.
    warmup_frames : int
        Frames to take and throw away first, while the camera settles its exposure: MJPEG parts
        or webcam frames skipped, or snapshots fetched and dropped.

    Returns
    -------
    bytes
        The frame as an encoded image: what the camera sent for HTTP (JPEG or PNG, checked to
        decode), a JPEG (quality 95) for RTSP and webcams.

    Raises
    ------
    CameraError
        One line saying what went wrong; it never contains a password.
    ParameterError
        ``timeout``, ``retries`` or ``warmup_frames`` out of range.
    """
    if not (timeout > 0 and math.isfinite(timeout)):
        raise ParameterError(f"camera timeout must be a positive number of seconds, got {timeout}")
    if retries < 0 or warmup_frames < 0:
        raise ParameterError(
            f"camera retries and warm-up frames must be >= 0, got {retries} and {warmup_frames}"
        )
    source, url_user, url_password = _parse(spec)
    user = _pick(user, url_user, USER_ENV)
    password = _pick(password, url_password, PASSWORD_ENV)
    query = urllib.parse.urlsplit(source.url).query
    in_query = [v for k, v in urllib.parse.parse_qsl(query, True) if k.lower() in _SECRET_PARAMS]
    secrets = [s for s in (password, url_password, *in_query) if s]
    try:
        if source.kind in ("http", "mjpeg"):
            return _http_frame(source, user, password, timeout, retries, warmup_frames)
        return _opencv_frame(source, user, password, timeout, retries, warmup_frames)
    except CameraError as exc:
        # messages are built from redacted URLs; this catches a secret echoed by the camera
        text = _scrub(str(exc), secrets)
        if text != str(exc):
            raise CameraError(text) from None
        raise


def capture_photo(
    spec: str,
    *,
    max_size: int = capture.DEFAULT_MAX_SIZE,
    timeout: float = 5.0,
    retries: int = 2,
    user: str | None = None,
    password: str | None = None,
    warmup_frames: int = 0,
) -> capture.Photo:
    """Take one frame and bring it to working size, as :func:`chitrakar.capture.load_image` does.

    Parameters
    ----------
    spec : str
        The camera (:func:`parse_camera`).
    max_size : int
        Longest side of the working image in pixels.
    timeout, retries, user, password, warmup_frames
        As for :func:`grab_frame`.

    Returns
    -------
    Photo
        ``source`` is the camera's redacted URL, or ``device N``.

    Raises
    ------
    CameraError
        As for :func:`grab_frame`.
    InputImageError
        The frame is smaller than :data:`chitrakar.capture.MIN_SIDE`.
    """
    if max_size < capture.MIN_SIDE:
        raise InputImageError(f"--max-size must be at least {capture.MIN_SIDE} px, got {max_size}")
    data = grab_frame(
        spec,
        timeout=timeout,
        retries=retries,
        user=user,
        password=password,
        warmup_frames=warmup_frames,
    )
    return photo_from_bytes(data, parse_camera(spec).label, max_size=max_size)


def photo_from_bytes(
    data: bytes, label: str, *, max_size: int = capture.DEFAULT_MAX_SIZE
) -> capture.Photo:
    """Decode an encoded image held in memory exactly as :func:`~chitrakar.capture.load_image`
    decodes a file (EXIF orientation, modes, draft decoding of large JPEGs, shrinking).

    Parameters
    ----------
    data : bytes
        The encoded image.
    label : str
        Its name in messages and in ``Photo.source``.
    max_size : int
        Longest side of the working image in pixels.

    Raises
    ------
    InputImageError
        Not an image, truncated, or too small.
    """
    return capture.decode_image(io.BytesIO(data), label, max_size)


def save_frame(
    spec: str,
    path: str | os.PathLike[str],
    *,
    timeout: float = 5.0,
    retries: int = 2,
    user: str | None = None,
    password: str | None = None,
    warmup_frames: int = 0,
) -> Path:
    """Take one frame and write it to ``path`` atomically (temporary file, then rename).

    A frame already in the format the suffix names is written as it came; otherwise it is
    re-encoded with Pillow (JPEG at quality 95). A failure leaves no file and keeps any existing
    one.

    Parameters
    ----------
    spec : str
        The camera (:func:`parse_camera`).
    path : path
        Where to write; its suffix names the format (``.jpg``, ``.png``, ...).
    timeout, retries, user, password, warmup_frames
        As for :func:`grab_frame`.

    Returns
    -------
    Path

    Raises
    ------
    ParameterError
        The suffix names no image format Pillow can write (checked before the camera is asked).
    CameraError
        As for :func:`grab_frame`.
    ChitrakarError
        The file cannot be written.
    """
    path = Path(path)
    wanted = Image.registered_extensions().get(path.suffix.lower())
    if wanted is None or wanted not in Image.SAVE:
        raise ParameterError(f"{path}: unknown image suffix {path.suffix!r}; use .jpg or .png")
    data = grab_frame(
        spec,
        timeout=timeout,
        retries=retries,
        user=user,
        password=password,
        warmup_frames=warmup_frames,
    )
    if _image_format(data) != wanted:
        try:
            data = _reencode(data, wanted)
        except (OSError, ValueError, KeyError) as exc:
            raise ParameterError(f"{path}: cannot write the frame as {wanted} ({exc})") from None
    from .._fileio import atomic_write  # export pulls in the whole pipeline: only when saving

    try:
        atomic_write(path, lambda handle: handle.write(data))
    except OutputError as exc:
        raise OutputError(f"{path}: cannot write the frame ({exc.reason})") from None
    except OSError as exc:
        raise ChitrakarError(f"{path}: cannot write the frame ({exc.strerror or exc})") from None
    return path


# --- specification and credentials -----------------------------------------------------------


def _parse(spec: str) -> tuple[CameraSource, str | None, str | None]:
    """The source, and the user name and password found in the URL (unquoted)."""
    text = spec.strip()
    if not text:
        raise CameraSpecError(
            "no camera given: use an http(s):// or rtsp:// URL, or a device number"
        )
    if text.isascii() and text.isdigit():
        return CameraSource("device", "", int(text)), None, None
    try:
        parts = urllib.parse.urlsplit(text)
        port = parts.port  # raises ValueError on a malformed port, or one above 65535
    except ValueError as exc:
        if "out of range" in str(exc):
            shown = "" if "@" in text else f" {redact(text)}"
            raise CameraSpecError(f"camera URL{shown} has a port outside 1..65535") from None
        if "@" in text:  # then the password may be what broke it: do not show any of it
            raise CameraSpecError(
                "camera URL is malformed (a user name or password holding / ? # @ must be "
                "percent-encoded)"
            ) from None
        raise CameraSpecError(f"camera URL {redact(text)} is malformed") from None
    scheme = parts.scheme.lower()
    if scheme not in ("http", "https", "rtsp", "rtsps"):
        raise CameraSpecError(
            f"unknown camera {redact(text)!r}: use an http(s):// or rtsp:// URL, "
            "or a device number such as 0"
        )
    if not parts.hostname:
        raise CameraSpecError(f"camera URL {redact(text)} has no host")
    if port == 0:
        raise CameraSpecError(f"camera URL {redact(text)} has port 0 (ports are 1..65535)")
    host = parts.netloc.rpartition("@")[2]
    url = urllib.parse.urlunsplit((scheme, host, parts.path, parts.query, ""))
    kind: CameraKind = "rtsp" if scheme.startswith("rtsp") else "http"
    if kind == "http" and any(h in f"{parts.path}?{parts.query}".lower() for h in _MJPEG_HINTS):
        kind = "mjpeg"
    user = urllib.parse.unquote(parts.username) if parts.username is not None else None
    password = urllib.parse.unquote(parts.password) if parts.password is not None else None
    return CameraSource(kind, url), user, password


def _pick(given: str | None, from_url: str | None, env: str) -> str | None:
    if given is not None:
        return given
    if from_url is not None:
        return from_url
    return os.environ.get(env)  # set but empty is a valid (Foscam's default) empty password


def _scrub(text: str, secrets: list[str]) -> str:
    for secret in secrets:
        if len(secret) >= 4:  # shorter ones would mangle ordinary words
            for form in {secret, urllib.parse.quote(secret, safe=""), urllib.parse.quote(secret)}:
                text = text.replace(form, "***")
    return text


def _with_retries(attempt: Callable[[], bytes], retries: int) -> bytes:
    for k in range(retries + 1):
        try:
            return attempt()
        except _Retryable as exc:
            if k == retries:
                tries = f" (after {retries + 1} attempts)" if retries else ""
                raise CameraError(f"{exc}{tries}") from None
            time.sleep(min(_BACKOFF_S * 2**k, _MAX_BACKOFF_S))
    raise AssertionError("unreachable")


# --- HTTP: snapshots and MJPEG streams -------------------------------------------------------


@dataclass(frozen=True)
class _Target:
    url: str  # what is requested; may hold Foscam's usr/pwd, so never put it in a message
    label: str
    host: str
    timeout: float
    has_credentials: bool


def _http_frame(
    source: CameraSource,
    user: str | None,
    password: str | None,
    timeout: float,
    retries: int,
    warmup_frames: int,
) -> bytes:
    url = source.url
    path = urllib.parse.urlsplit(url).path.lower()
    if user is not None and path.endswith(_FOSCAM_CGI):
        url = _add_foscam_credentials(url, user, password or "")
    # a camera sits on the local network: proxy settings (http_proxy) are ignored
    handlers: list[urllib.request.BaseHandler] = [urllib.request.ProxyHandler({})]
    if user is not None:
        # offered only when the camera asks (401 with a Basic or Digest challenge); the digest
        # handler runs first and passes Basic challenges on to the basic one
        manager = urllib.request.HTTPPasswordMgrWithDefaultRealm()
        manager.add_password(None, url, user, password or "")
        handlers += [_DigestAuth(manager), _BasicAuth(manager)]
    opener = urllib.request.build_opener(*handlers)
    target = _Target(
        url=url,
        label=source.label,
        host=urllib.parse.urlsplit(url).hostname or "",
        timeout=timeout,
        has_credentials=user is not None,
    )
    return _with_retries(lambda: _http_attempt(opener, target, warmup_frames), retries)


class _DigestAuth(urllib.request.HTTPDigestAuthHandler):
    def http_error_401(
        self, req: urllib.request.Request, fp: IO[bytes], code: int, msg: str, headers: HTTPMessage
    ) -> Any:
        # urllib retries with credentials but leaves the 401 answer open, its socket to the GC
        fp.close()
        return super().http_error_401(req, fp, code, msg, headers)


class _BasicAuth(urllib.request.HTTPBasicAuthHandler):
    def http_error_401(
        self, req: urllib.request.Request, fp: IO[bytes], code: int, msg: str, headers: HTTPMessage
    ) -> Any:
        fp.close()  # as in _DigestAuth
        return super().http_error_401(req, fp, code, msg, headers)


def _add_foscam_credentials(url: str, user: str, password: str) -> str:
    """Foscam's CGI authenticates only by ``usr``/``pwd`` in the query: add them if missing."""
    parts = urllib.parse.urlsplit(url)
    names = {name.lower() for name, _ in urllib.parse.parse_qsl(parts.query, True)}
    if "usr" in names or "pwd" in names:
        return url  # as the user wrote it
    extra = urllib.parse.urlencode({"usr": user, "pwd": password}, quote_via=urllib.parse.quote)
    query = f"{parts.query}&{extra}" if parts.query else extra
    return urllib.parse.urlunsplit(parts._replace(query=query))


def _http_attempt(opener: urllib.request.OpenerDirector, target: _Target, warmup: int) -> bytes:
    budget = target.timeout * (warmup + 2)
    deadline = time.monotonic() + budget
    for taken in range(warmup + 1):
        with _open(opener, target) as response:
            content_type = response.headers.get("Content-Type", "")
            if content_type.lower().lstrip().startswith("multipart/"):
                frame = _read_stream(
                    response, content_type, target, warmup - taken, deadline, budget
                )
                _check_image(frame, "image/jpeg", target)
                return frame
            data = _read_body(response, target, deadline, budget)
        _check_image(data, content_type, target)  # warm-up snapshots too: fail on the first
    return data


def _open(opener: urllib.request.OpenerDirector, target: _Target) -> HTTPResponse:
    request = urllib.request.Request(target.url, headers={"User-Agent": f"chitrakar/{__version__}"})
    try:
        response = opener.open(request, timeout=target.timeout)
    except urllib.error.HTTPError as exc:
        exc.close()
        raise _status_error(exc.code, str(exc.reason), target) from None
    except urllib.error.URLError as exc:
        reason = exc.reason
        if isinstance(reason, OSError):
            raise _network_error(reason, target) from None
        raise CameraError(f"cannot reach camera {target.label}: {reason}") from None
    except (OSError, HTTPException) as exc:  # raised while waiting for the status line
        raise _network_error(exc, target) from None
    except ValueError as exc:  # urllib's auth handlers meeting a scheme they do not speak
        raise CameraError(
            f"camera {target.label} asks for unsupported authentication ({exc})"
        ) from None
    assert isinstance(response, HTTPResponse)
    return response


def _status_error(code: int, reason: str, target: _Target) -> CameraError:
    reason = " ".join(reason.split())  # one line, whatever the camera sent
    if code in (401, 403):
        if target.has_credentials:
            return CameraError(
                f"camera {target.label} refused the credentials (HTTP {code}); "
                f"set {USER_ENV}/PASSWORD"
            )
        return CameraError(
            f"camera {target.label} wants credentials (HTTP {code}); "
            f"set {USER_ENV}/PASSWORD or put them in the URL"
        )
    if code == 404:
        return CameraError(f"camera {target.label} has no such page (HTTP 404); check the path")
    if code >= 500:
        return _Retryable(f"camera {target.label} failed (HTTP {code} {reason})")
    return CameraError(f"camera {target.label} answered HTTP {code} {reason}")


def _network_error(exc: BaseException, target: _Target) -> CameraError:
    label = target.label
    if isinstance(exc, TimeoutError):
        return _Retryable(f"no answer from camera {label} within {target.timeout:g} s")
    if isinstance(exc, socket.gaierror):
        if exc.errno == socket.EAI_AGAIN:
            return _Retryable(f"cannot look up camera host {target.host!r} (DNS is not answering)")
        return CameraError(f"cannot find camera host {target.host!r} (DNS lookup failed)")
    if isinstance(exc, ConnectionRefusedError):
        return _Retryable(
            f"camera {label} refused the connection (is it switched on, and is the port right?)"
        )
    if isinstance(exc, ssl.SSLCertVerificationError):
        return CameraError(f"camera {label}: TLS certificate not trusted ({exc.verify_message})")
    if isinstance(exc, ssl.SSLError):  # e.g. https:// to a port that speaks plain HTTP
        return CameraError(f"camera {label}: TLS failed ({exc.reason or exc.strerror})")
    if isinstance(exc, ConnectionError):  # reset, aborted, RemoteDisconnected
        return _Retryable(f"camera {label} closed the connection without answering")
    if isinstance(exc, OSError):
        why = exc.strerror or errno.errorcode.get(exc.errno or 0) or type(exc).__name__
        return _Retryable(f"cannot reach camera {label}: {why}")
    return CameraError(f"camera {label} did not answer in HTTP ({type(exc).__name__})")


def _read_some(response: HTTPResponse, target: _Target, deadline: float, budget: float) -> bytes:
    if time.monotonic() > deadline:
        raise _Retryable(f"camera {target.label} sent no complete frame within {budget:g} s")
    try:
        # read1: whatever has arrived (a stream never ends, so read(n) could wait for n bytes)
        return response.read1(_CHUNK)
    except TimeoutError:
        raise _Retryable(
            f"no answer from camera {target.label} within {target.timeout:g} s"
        ) from None
    except (OSError, HTTPException) as exc:
        raise _Retryable(
            f"lost the connection to camera {target.label} ({type(exc).__name__})"
        ) from None


def _read_body(response: HTTPResponse, target: _Target, deadline: float, budget: float) -> bytes:
    declared = response.headers.get("Content-Length", "")
    expected = int(declared) if declared.strip().isdigit() else None
    if expected is not None and expected > MAX_FRAME_BYTES:
        raise CameraError(f"camera {target.label} offers {expected} bytes; that is no snapshot")
    body = bytearray()
    while chunk := _read_some(response, target, deadline, budget):
        body += chunk
        if len(body) > MAX_FRAME_BYTES:
            raise CameraError(
                f"camera {target.label} sent more than {MAX_FRAME_BYTES} bytes; that is no snapshot"
            )
    if expected is not None and len(body) < expected:
        raise _Retryable(f"camera {target.label} broke off after {len(body)} of {expected} bytes")
    return bytes(body)


def _read_stream(
    response: HTTPResponse,
    content_type: str,
    target: _Target,
    skip: int,
    deadline: float,
    budget: float,
) -> bytes:
    """The ``skip + 1``-th complete frame of an MJPEG (multipart/x-mixed-replace) answer."""
    match = _BOUNDARY.search(content_type)
    # Cameras disagree on dashes: the header may say "--myboundary" and the parts start with
    # "--myboundary" (not "----myboundary" as RFC 2046 has it). "--" + the name without its
    # leading dashes is in every delimiter either way.
    name = match.group(1).strip().lstrip("-") if match else ""
    delimiter = b"--" + name.encode("latin-1") if name else None
    buffer = bytearray()
    eof = False
    frames = 0
    while True:
        found = None
        if delimiter is not None:
            found = _next_part(buffer, delimiter, eof)
            if found is None and len(buffer) > _PREAMBLE_MAX:
                if not 0 <= buffer.find(delimiter) <= _PREAMBLE_MAX:
                    delimiter = None  # the parts do not use the declared boundary: find JPEGs
        if delimiter is None:
            found = _next_jpeg(buffer)
        if found is not None:
            start, end, consumed = found
            if frames == skip:
                return bytes(buffer[start:end])
            frames += 1
            del buffer[:consumed]
            continue
        if eof:
            got = f" ({frames} of {skip + 1} frames)" if skip else ""
            raise _Retryable(
                f"MJPEG stream of camera {target.label} ended before a complete frame{got}"
            )
        if len(buffer) > MAX_FRAME_BYTES:
            raise CameraError(
                f"MJPEG stream of camera {target.label} sent {MAX_FRAME_BYTES} bytes "
                "without a complete frame"
            )
        chunk = _read_some(response, target, deadline, budget)
        buffer += chunk
        eof = not chunk


def _next_part(buffer: bytearray, delimiter: bytes, eof: bool) -> tuple[int, int, int] | None:
    """``(start, end, consumed)`` of the first multipart body in ``buffer``, or None if it has not
    all arrived. The body is Content-Length bytes if the part says so, else up to the next
    delimiter (or, at the end of the stream, to the end if that ends a JPEG)."""
    at = buffer.find(delimiter)
    if at < 0:
        return None
    header_end = _HEADER_END.search(buffer, at)
    if header_end is None:
        return None
    body = header_end.end()
    length = _CONTENT_LENGTH.search(buffer, at, header_end.start())
    if length is not None:
        end = body + int(length.group(1))
        return (body, end, end) if len(buffer) >= end else None
    following = buffer.find(delimiter, body)
    if following < 0 and not eof:
        return None
    last = following < 0
    if last:
        following = len(buffer)
    end = following
    while end > body and buffer[end - 1] == 0x2D:  # "--" of a delimiter written as RFC 2046 has it
        end -= 1
    while end > body and buffer[end - 1] in b"\r\n":
        end -= 1
    if last and not buffer[body:end].endswith(b"\xff\xd9"):
        return None  # the stream ended inside this part
    return body, end, following


def _next_jpeg(buffer: bytearray) -> tuple[int, int, int] | None:
    """``(start, end, end)`` of the first complete JPEG in ``buffer`` (SOI to EOI), or None."""
    start = buffer.find(_SOI)
    while start >= 0:
        try:
            end = _jpeg_end(buffer, start)
        except ValueError:  # not a JPEG after all (or a broken one): look further on
            start = buffer.find(_SOI, start + 2)
            continue
        return None if end is None else (start, end, end)
    return None


def _jpeg_end(buffer: bytearray, start: int) -> int | None:
    """Just past the EOI of the JPEG whose SOI is at ``start``; None if not all there yet.

    The header segments are stepped over by their lengths, so an EXIF thumbnail (a whole JPEG,
    EOI included, inside APP1) does not end the frame; in the entropy-coded data after the
    first start of scan, 0xFF is always followed by 0x00 or a marker, so the first FFD9 is EOI.
    """
    at = start + 2
    while True:
        if at + 2 > len(buffer):
            return None
        if buffer[at] != 0xFF:
            raise ValueError("not a JPEG marker")
        marker = buffer[at + 1]
        if marker == 0xFF:  # fill byte before a marker
            at += 1
            continue
        if marker == 0xD9:
            return at + 2
        if marker == 0x01 or 0xD0 <= marker <= 0xD7:  # markers without a length
            at += 2
            continue
        if marker in (0x00, 0xD8):
            raise ValueError("not a JPEG marker")
        if at + 4 > len(buffer):
            return None
        length = int.from_bytes(buffer[at + 2 : at + 4], "big")
        if length < 2:
            raise ValueError("bad JPEG segment length")
        at += 2 + length
        if marker == 0xDA:
            eoi = buffer.find(b"\xff\xd9", at)
            return None if eoi < 0 else eoi + 2


def _image_format(data: bytes) -> str | None:
    if data.startswith(_SOI):
        return "JPEG"
    if data.startswith(_PNG):
        return "PNG"
    return None


def _check_image(data: bytes, content_type: str, target: _Target) -> None:
    """Raise unless ``data`` is a JPEG or PNG that decodes, saying what it is instead."""
    label = target.label
    if not data:
        raise CameraError(f"camera {label} sent an empty answer (0 bytes), not an image")
    kind = _image_format(data)
    if kind is None:
        head = data[:4096]
        foscam = re.search(rb"<CGI_Result>\s*<result>\s*(-?\d+)\s*</result>", head)
        if foscam:
            code = int(foscam.group(1))
            if code == -2:
                raise CameraError(
                    f"camera {label} refused the credentials (Foscam CGI result -2: "
                    f"user name or password error); set {USER_ENV}/PASSWORD"
                )
            meaning = _FOSCAM_RESULTS.get(code, "success, but no image" if code == 0 else "?")
            raise CameraError(
                f"camera {label} answered Foscam CGI result {code} ({meaning}), not an image"
            )
        lowered = head.lstrip().lower()
        if "html" in content_type.lower() or lowered.startswith((b"<!doctype html", b"<html")):
            hint = "a login or error page? check the URL and the credentials"
            if "cmd=snappicture" in target.url.lower() and "snappicture2" not in target.url.lower():
                hint = "Foscam's snapPicture answers a page; use cmd=snapPicture2"
            raise CameraError(f"camera {label} sent an HTML page, not an image ({hint})")
        shown = content_type.split(";")[0].strip() or "none"
        raise CameraError(
            f"camera {label} sent {len(data)} bytes that are not a JPEG or PNG image "
            f"(Content-Type {shown}, starting {data[:4].hex(' ')})"
        )
    try:
        with Image.open(io.BytesIO(data)) as image:
            # the pipeline's own per-call limit, from the header, before decoding a pixel
            if image.size[0] * image.size[1] > capture.MAX_PIXELS:
                raise Image.DecompressionBombError(f"{image.size}")
            image.load()
    except (Image.DecompressionBombError, Image.DecompressionBombWarning):
        raise CameraError(f"camera {label} sent an image too large to decode safely") from None
    except (OSError, SyntaxError, ValueError) as exc:  # truncated or corrupt
        raise CameraError(f"camera {label} sent a broken {kind} image ({exc})") from None


def _reencode(data: bytes, fmt: str) -> bytes:
    with Image.open(io.BytesIO(data)) as image:
        out = io.BytesIO()
        if fmt == "JPEG":
            image.convert("RGB").save(out, format=fmt, quality=95)
        elif image.mode in ("RGB", "RGBA", "L", "LA"):
            image.save(out, format=fmt)
        else:  # CMYK or YCbCr JPEGs, 16-bit PNGs: not every format takes them
            image.convert("RGB").save(out, format=fmt)
    return out.getvalue()


# --- OpenCV: RTSP streams and local webcams --------------------------------------------------


def _import_cv2() -> ModuleType:
    try:
        import cv2
    except ModuleNotFoundError:
        raise CameraSpecError(OPENCV_MISSING) from None
    except ImportError as exc:  # installed but broken (e.g. the non-headless build without libGL)
        raise CameraSpecError(f"{OPENCV_MISSING}; importing it failed: {exc}") from None
    return cv2


def _opencv_frame(
    source: CameraSource,
    user: str | None,
    password: str | None,
    timeout: float,
    retries: int,
    warmup_frames: int,
) -> bytes:
    cv2 = _import_cv2()
    label = source.label
    target: int | str
    if source.kind == "device":
        assert source.index is not None
        target = source.index
    else:
        target = _with_userinfo(source.url, user, password)
    return _with_retries(
        lambda: _opencv_attempt(cv2, target, label, timeout, warmup_frames), retries
    )


def _with_userinfo(url: str, user: str | None, password: str | None) -> str:
    """RTSP has its credentials in the URL; OpenCV (FFmpeg) takes them only from there."""
    if user is None:
        return url
    parts = urllib.parse.urlsplit(url)
    userinfo = urllib.parse.quote(user, safe="")
    if password is not None:
        userinfo += ":" + urllib.parse.quote(password, safe="")
    return urllib.parse.urlunsplit(parts._replace(netloc=f"{userinfo}@{parts.netloc}"))


def _opencv_attempt(
    cv2: ModuleType, target: int | str, label: str, timeout: float, warmup: int
) -> bytes:
    failure: type[BaseException] = getattr(cv2, "error", RuntimeError)
    try:
        video = _open_capture(cv2, target, timeout)
    except failure:
        raise _Retryable(f"OpenCV cannot open camera {label}") from None
    try:
        if not video.isOpened():
            raise _Retryable(f"cannot open camera {label} (OpenCV gives no reason)")
        for _ in range(warmup):
            video.grab()  # grab without decoding: the warm-up frames are thrown away
        ok, frame = video.read()
        if not ok or frame is None or frame.size == 0:
            raise _Retryable(f"camera {label} gave no frame within {timeout:g} s")
        ok, encoded = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 95])
        if not ok:
            raise CameraError(f"cannot encode the frame of camera {label} as JPEG")
        return bytes(encoded.tobytes())
    except failure:
        raise _Retryable(f"OpenCV failed reading camera {label}") from None
    finally:
        video.release()


def _open_capture(cv2: ModuleType, target: int | str, timeout: float) -> Any:
    if isinstance(target, int):
        # no timeout parameters here: a backend that does not use one (V4L2) refuses to open
        return cv2.VideoCapture(target)
    ms = int(timeout * 1000)
    params: list[int] = []
    for name in ("CAP_PROP_OPEN_TIMEOUT_MSEC", "CAP_PROP_READ_TIMEOUT_MSEC"):  # OpenCV >= 4.6
        if hasattr(cv2, name):
            params += [getattr(cv2, name), ms]
    try:
        return cv2.VideoCapture(target, cv2.CAP_FFMPEG, params)
    except TypeError:  # an OpenCV without the params overload
        return cv2.VideoCapture(target, cv2.CAP_FFMPEG)
