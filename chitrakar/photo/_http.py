"""The HTTP client of :mod:`chitrakar.photo.camera`: snapshots and MJPEG streams.

What the answer *is* decides how it is read, not the URL's name: a single image (``image/jpeg``,
``image/png``) is read whole; a ``multipart/x-mixed-replace`` answer is an MJPEG stream, read
part by part up to the first complete frame after the warm-up frames. Credentials are offered by
HTTP basic or digest authentication when the camera asks, and added as ``usr=``/``pwd=`` to a
Foscam CGI URL that lacks them. Also here, as both clients of ``camera`` use them: the names of
the credentials' environment variables, and the retry of a failure that may pass
(:class:`Retryable`, :func:`with_retries`).
"""

from __future__ import annotations

import errno
import io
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
from typing import IO, Any

from PIL import Image

from .._version import __version__
from ..errors import CameraError
from . import capture

#: Environment variables holding the camera's credentials (the lowest-priority source).
USER_ENV = "CHITRAKAR_CAMERA_USER"
PASSWORD_ENV = "CHITRAKAR_CAMERA_PASSWORD"
#: The most bytes read for one frame (snapshot, or MJPEG part with what precedes it).
MAX_FRAME_BYTES = 20 * 2**20

_BACKOFF_S = 0.25  # first pause before a retry; doubled each time, at most _MAX_BACKOFF_S
_MAX_BACKOFF_S = 2.0
_CHUNK = 1 << 16
# An MJPEG stream's first delimiter comes at once (at most after a blank line or two); if it is
# not in this many bytes, the camera's parts do not use the boundary it declared.
_PREAMBLE_MAX = 1 << 12
_FOSCAM_CGI = ("cgiproxy.fcgi", "cgistream.cgi")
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


class Retryable(CameraError):
    """A failure that may pass: a timeout, a lost or refused connection, an HTTP 5xx."""


def with_retries(attempt: Callable[[], bytes], retries: int) -> bytes:
    for k in range(retries + 1):
        try:
            return attempt()
        except Retryable as exc:
            if k == retries:
                tries = f" (after {retries + 1} attempts)" if retries else ""
                raise CameraError(f"{exc}{tries}") from None
            time.sleep(min(_BACKOFF_S * 2**k, _MAX_BACKOFF_S))
    raise AssertionError("unreachable")


@dataclass(frozen=True)
class _Target:
    url: str  # what is requested; may hold Foscam's usr/pwd, so never put it in a message
    label: str
    host: str
    timeout: float
    has_credentials: bool


@dataclass(frozen=True)
class CameraAccess:
    """How a camera is asked for a frame (checked by :func:`chitrakar.photo.camera.grab_frame`)."""

    timeout: float
    retries: int
    user: str | None
    password: str | None
    warmup_frames: int


def http_frame(url: str, label: str, access: CameraAccess) -> bytes:
    """One frame from the camera at ``url`` (``label``: its redacted name for messages), with
    ``access.retries`` further attempts after a failure that may pass."""
    user, password = access.user, access.password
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
        label=label,
        host=urllib.parse.urlsplit(url).hostname or "",
        timeout=access.timeout,
        has_credentials=user is not None,
    )
    return with_retries(lambda: _http_attempt(opener, target, access.warmup_frames), access.retries)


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
        return Retryable(f"camera {target.label} failed (HTTP {code} {reason})")
    return CameraError(f"camera {target.label} answered HTTP {code} {reason}")


def _network_error(exc: BaseException, target: _Target) -> CameraError:
    label = target.label
    if isinstance(exc, TimeoutError):
        return Retryable(f"no answer from camera {label} within {target.timeout:g} s")
    if isinstance(exc, socket.gaierror):
        if exc.errno == socket.EAI_AGAIN:
            return Retryable(f"cannot look up camera host {target.host!r} (DNS is not answering)")
        return CameraError(f"cannot find camera host {target.host!r} (DNS lookup failed)")
    if isinstance(exc, ConnectionRefusedError):
        return Retryable(
            f"camera {label} refused the connection (is it switched on, and is the port right?)"
        )
    if isinstance(exc, ssl.SSLCertVerificationError):
        return CameraError(f"camera {label}: TLS certificate not trusted ({exc.verify_message})")
    if isinstance(exc, ssl.SSLError):  # e.g. https:// to a port that speaks plain HTTP
        return CameraError(f"camera {label}: TLS failed ({exc.reason or exc.strerror})")
    if isinstance(exc, ConnectionError):  # reset, aborted, RemoteDisconnected
        return Retryable(f"camera {label} closed the connection without answering")
    if isinstance(exc, OSError):
        why = exc.strerror or errno.errorcode.get(exc.errno or 0) or type(exc).__name__
        return Retryable(f"cannot reach camera {label}: {why}")
    return CameraError(f"camera {label} did not answer in HTTP ({type(exc).__name__})")


def _read_some(response: HTTPResponse, target: _Target, deadline: float, budget: float) -> bytes:
    if time.monotonic() > deadline:
        raise Retryable(f"camera {target.label} sent no complete frame within {budget:g} s")
    try:
        # read1: whatever has arrived (a stream never ends, so read(n) could wait for n bytes)
        return response.read1(_CHUNK)
    except TimeoutError:
        raise Retryable(
            f"no answer from camera {target.label} within {target.timeout:g} s"
        ) from None
    except (OSError, HTTPException) as exc:
        raise Retryable(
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
        raise Retryable(f"camera {target.label} broke off after {len(body)} of {expected} bytes")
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
            raise Retryable(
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


def image_format(data: bytes) -> str | None:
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
    kind = image_format(data)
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


def reencode(data: bytes, fmt: str) -> bytes:
    with Image.open(io.BytesIO(data)) as image:
        out = io.BytesIO()
        if fmt == "JPEG":
            image.convert("RGB").save(out, format=fmt, quality=95)
        elif image.mode in ("RGB", "RGBA", "L", "LA"):
            image.save(out, format=fmt)
        else:  # CMYK or YCbCr JPEGs, 16-bit PNGs: not every format takes them
            image.convert("RGB").save(out, format=fmt)
    return out.getvalue()
