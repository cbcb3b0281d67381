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
per frame it must read, plus one), and so is every read
(:data:`chitrakar.photo._http.MAX_FRAME_BYTES` per frame; the HTTP client is
:mod:`chitrakar.photo._http`).
Failures that may pass (timeouts, lost or refused connections, HTTP 5xx) are retried with a
short backoff; wrong credentials, missing pages and answers that are not images are not.
"""

from __future__ import annotations

import io
import math
import os
import re
import urllib.error
import urllib.parse
import urllib.request
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, Literal

from PIL import Image

from .._fileio import atomic_write
from ..errors import (
    CameraError,
    CameraSpecError,
    ChitrakarError,
    InputImageError,
    OutputError,
    ParameterError,
)
from . import capture
from ._http import (
    PASSWORD_ENV,
    USER_ENV,
    CameraAccess,
    Retryable,
    http_frame,
    image_format,
    reencode,
    with_retries,
)

CameraKind = Literal["http", "mjpeg", "rtsp", "device"]

OPENCV_MISSING = (
    "RTSP/webcam capture needs OpenCV: pip install 'chitrakar[camera]' (opencv-python-headless)"
)

# Query parameters whose values are secrets (Foscam: usr/pwd; older Foscam and others: user,
# pwd, pass, password); their values are replaced in every message.
_SECRET_PARAMS = ("usr", "user", "username", "pwd", "pass", "passwd", "password", "token", "auth")
_SECRET_RE = re.compile(rf"([?&;](?:{'|'.join(_SECRET_PARAMS)})=)[^&;#]*", re.IGNORECASE)
# Names that usually mean MJPEG (Axis mjpg/video.mjpg, mjpg-streamer ?action=stream, Foscam
# GetMJStream and the old videostream.cgi): only a hint, the answer's Content-Type decides.
_MJPEG_HINTS = ("mjpg", "mjpeg", "getmjstream", "videostream.cgi", "action=stream")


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
    access = CameraAccess(timeout, retries, user, password, warmup_frames)
    try:
        if source.kind in ("http", "mjpeg"):
            return http_frame(source.url, source.label, access)
        return _opencv_frame(source, access)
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
    """Take one frame and bring it to working size, as :func:`~chitrakar.photo.capture.load_image`
    does.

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
        The frame is smaller than :data:`chitrakar.photo.capture.MIN_SIDE`.
    """
    if max_size < capture.MIN_SIDE:
        raise InputImageError(
            f"max size must be at least {capture.MIN_SIDE} px, got {max_size}", param="max_size"
        )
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
    """Decode an encoded image held in memory exactly as :func:`~chitrakar.photo.capture.load_image`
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
    if image_format(data) != wanted:
        try:
            data = reencode(data, wanted)
        except (OSError, ValueError, KeyError) as exc:
            raise ParameterError(f"{path}: cannot write the frame as {wanted} ({exc})") from None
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


# --- OpenCV: RTSP streams and local webcams --------------------------------------------------


def _import_cv2() -> ModuleType:
    try:
        import cv2
    except ModuleNotFoundError:
        raise CameraSpecError(OPENCV_MISSING) from None
    except ImportError as exc:  # installed but broken (e.g. the non-headless build without libGL)
        raise CameraSpecError(f"{OPENCV_MISSING}; importing it failed: {exc}") from None
    return cv2


def _opencv_frame(source: CameraSource, access: CameraAccess) -> bytes:
    cv2 = _import_cv2()
    label = source.label
    target: int | str
    if source.kind == "device":
        assert source.index is not None
        target = source.index
    else:
        target = _with_userinfo(source.url, access.user, access.password)
    return with_retries(
        lambda: _opencv_attempt(cv2, target, label, access.timeout, access.warmup_frames),
        access.retries,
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
        raise Retryable(f"OpenCV cannot open camera {label}") from None
    try:
        if not video.isOpened():
            raise Retryable(f"cannot open camera {label} (OpenCV gives no reason)")
        for _ in range(warmup):
            video.grab()  # grab without decoding: the warm-up frames are thrown away
        ok, frame = video.read()
        if not ok or frame is None or frame.size == 0:
            raise Retryable(f"camera {label} gave no frame within {timeout:g} s")
        ok, encoded = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 95])
        if not ok:
            raise CameraError(f"cannot encode the frame of camera {label} as JPEG")
        return bytes(encoded.tobytes())
    except failure:
        raise Retryable(f"OpenCV failed reading camera {label}") from None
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
