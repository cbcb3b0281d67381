"""Running the Studio: bind the socket first (the address printed is one that works), then serve.

``chitrakar serve`` calls :func:`serve`. On a host other than loopback a token is required;
one is made with :func:`secrets.token_urlsafe` when none is given and printed with the
address (``http://HOST:PORT/#token=...``: the fragment never reaches a server or a log).
With a certificate and its key it serves https (a tablet's browser lets the page use its camera
only over https). What the options need is checked before anything is served: the
certificate and key load, the camera's support is installed; and with ``keep_days`` the jobs
older than that are deleted at start and every hour after
(:class:`~chitrakar.web.retention.Retention`).
"""

from __future__ import annotations

import asyncio
import importlib
import multiprocessing
import os
import secrets
import socket
import ssl
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.process import BaseProcess
from pathlib import Path

import uvicorn
from uvicorn.protocols.http.h11_impl import H11Protocol

from ..errors import CameraSpecError, ChitrakarError, ParameterError
from ..photo.camera import OPENCV_MISSING, parse_camera
from .app import create_app
from .feed import StatusFeed
from .guard import check_token, is_local_host
from .retention import Retention

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8000
# SSE streams stay open while their job runs: give them this long, then shut down anyway
GRACEFUL_SHUTDOWN_S = 2
#: A request's line and headers must have arrived this many seconds after the connection
#: opened (or after the previous response); else the connection is closed (slowloris).
HEADER_TIMEOUT_S = 10.0


class _HeaderDeadlineProtocol(H11Protocol):
    """uvicorn's h11 protocol, closing connections whose request headers do not arrive.

    uvicorn times out idle keep-alive connections, but not one that sent part of a request
    and then nothing: each would hold a connection (and a file descriptor) for ever. The
    body's own pace is watched by the app (:data:`chitrakar.web.guard.BODY_IDLE_TIMEOUT_S`).
    """

    _deadline: asyncio.TimerHandle | None = None

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._arm()

    def handle_events(self) -> None:
        super().handle_events()
        if self.cycle is not None and not self.cycle.response_complete:
            self._disarm()  # a request is being served: its headers are complete

    def on_response_complete(self) -> None:
        self._arm()  # for the next request on this connection (pipelined ones disarm it)
        super().on_response_complete()

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm()
        super().connection_lost(exc)

    def _arm(self) -> None:
        self._disarm()
        self._deadline = self.loop.call_later(HEADER_TIMEOUT_S, self._expire)

    def _disarm(self) -> None:
        if self._deadline is not None:
            self._deadline.cancel()
            self._deadline = None

    def _expire(self) -> None:
        self._deadline = None
        if not self.transport.is_closing():
            self.transport.close()


def default_data_dir() -> Path:
    """``$XDG_DATA_HOME/chitrakar``, by default ``~/.local/share/chitrakar``."""
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "chitrakar"


def access_token(host: str, token: str | None) -> str | None:
    """The token to require: the one given, else a fresh one unless ``host`` is loopback.

    Raises
    ------
    ParameterError
        An empty or blank ``token`` (it would let every request in).
    """
    if check_token(token) is None and not is_local_host(host):
        return secrets.token_urlsafe(24)
    return token


@dataclass
class BoundServer:
    """A Studio with its listening socket bound, ready to :meth:`run`."""

    server: uvicorn.Server
    sock: socket.socket
    host: str
    port: int
    token: str | None
    data_dir: Path
    https: bool = False
    retention: Retention | None = None
    #: What was done before serving (the start's deletion of old jobs), for the announcement.
    started: tuple[str, ...] = ()

    @property
    def url(self) -> str:
        """The page's address (with the token in its fragment when there is one)."""
        host = self.host.strip("[]")
        if host in ("0.0.0.0", "::", ""):
            host = socket.gethostname()  # listening everywhere: this machine's name
        if ":" in host:
            host = f"[{host}]"
        base = f"{'https' if self.https else 'http'}://{host}:{self.port}/"
        return f"{base}#token={self.token}" if self.token else base

    def announcement(self) -> list[str]:
        """What ``chitrakar serve`` prints: the address, and the token on a non-local host."""
        lines = [f"Chitrakar Studio: {self.url}"]
        if self.token is not None and not is_local_host(self.host):
            lines.append(f"access token: {self.token} (every /api request needs it)")
        lines.append(f"jobs in {self.data_dir / 'jobs'}; Ctrl-C stops the server and any drawing")
        if self.retention is not None:
            days = self.retention.keep_days
            lines.append(f"jobs are kept {days:g} day{'' if days == 1 else 's'}")
        lines.extend(self.started)
        return lines

    def run(self) -> None:
        """Serve until Ctrl-C (or ``server.should_exit``); then end jobs and any drawing."""
        if self.retention is not None:
            self.retention.start()
        try:
            self.server.run(sockets=[self.sock])
        finally:
            if self.retention is not None:
                self.retention.stop()
            self.sock.close()


@dataclass(frozen=True)
class StudioOptions:
    """What ``chitrakar serve`` is asked for: where to listen, where the jobs live, and the
    app's options (as for :func:`chitrakar.web.create_app`).

    Attributes
    ----------
    host, port : str, int
        Where to listen (default 127.0.0.1:8000; port 0: a free one). Any non-loopback host
        needs a token.
    data_dir : Path, optional
        Where jobs live (default :func:`default_data_dir`).
    config_path, camera, max_jobs
        As for :func:`chitrakar.web.create_app`; the camera's support (OpenCV, for a device
        index or RTSP) is checked at start (:func:`check_camera`).
    token : str, optional
        Access token; made up when the host is not loopback and none is given.
    keep_days : float, optional
        Delete the jobs (photo and curves) made more than this many days ago, at start and
        every hour (never one being drawn or held for the robot); default: keep every job.
    ssl_certfile, ssl_keyfile : Path, optional
        A certificate (PEM, its chain after it) and its private key: serve https. Both or
        neither; checked at start (:func:`check_certificate`).
    """

    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT
    data_dir: Path | None = None
    config_path: Path | None = None
    token: str | None = None
    camera: str | None = None
    max_jobs: int | None = None
    keep_days: float | None = None
    ssl_certfile: Path | None = None
    ssl_keyfile: Path | None = None


def check_certificate(certfile: Path | None, keyfile: Path | None) -> bool:
    """Whether to serve https: both files given, and they load as a certificate and its key.

    Raises
    ------
    ParameterError
        Only one of them given, a file missing or unreadable, not PEM, or a key that is not
        the certificate's (or needs a passphrase).
    """
    if certfile is None and keyfile is None:
        return False
    if certfile is None or keyfile is None:
        given, missing = "--ssl-certfile", "--ssl-keyfile"
        if certfile is None:
            given, missing = missing, given
        raise ParameterError(f"{given} needs {missing} too (https takes both, or neither)")
    for path, kind, marker in (
        (certfile, "a certificate", "-----BEGIN CERTIFICATE-----"),
        (keyfile, "a private key", "PRIVATE KEY-----"),
    ):
        try:
            text = Path(path).read_bytes()
        except OSError as exc:
            raise ParameterError(f"cannot read {path}: {exc.strerror or exc}") from None
        if marker.encode() not in text:
            raise ParameterError(f"{path} is not {kind} in PEM form ({marker} ...)")
    context = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    try:
        # no passphrase: a key that asks for one is refused here, not by a prompt at start
        context.load_cert_chain(certfile, keyfile, password=lambda: b"")
    except (ssl.SSLError, OSError) as exc:
        raise ParameterError(
            f"{keyfile} is not the private key of {certfile}, or they are damaged, or the key "
            f"needs a passphrase ({getattr(exc, 'reason', None) or exc})"
        ) from None
    return True


def check_camera(spec: str | None) -> None:
    """Check that what the camera ``spec`` needs is installed: OpenCV for a device index or
    RTSP (an http camera needs nothing more).

    Raises
    ------
    CameraSpecError
        Malformed, or OpenCV is missing or does not import.
    """
    if spec is None:
        return
    source = parse_camera(spec)
    if source.kind not in ("rtsp", "device"):
        return
    try:
        importlib.import_module("cv2")
    except ModuleNotFoundError:
        raise CameraSpecError(f"--camera {source.label}: {OPENCV_MISSING}") from None
    except ImportError as exc:  # installed but broken (the non-headless build without libGL)
        raise CameraSpecError(
            f"--camera {source.label}: {OPENCV_MISSING}; importing it failed: {exc}"
        ) from None


def open_server(
    options: StudioOptions,
    *,
    log_level: str = "warning",
    echo: Callable[[str], object] = print,
) -> BoundServer:
    """Build the app and bind ``options.host:options.port``; nothing is served yet (the jobs
    older than ``options.keep_days`` are deleted, :attr:`BoundServer.started` says so, and later
    sweeps are told to ``echo``).

    Raises
    ------
    ChitrakarError
        The address cannot be bound (in use, not this machine's).
    ParameterError
        ``port`` outside 0..65535, or an empty or blank token.
        Also: an https option without the other, or files that are not a certificate and
        its key (:func:`check_certificate`), ``keep_days`` not above 0.
    ConfigError, CameraError
        As for :func:`chitrakar.web.create_app`; :func:`check_camera`.
    """
    host, port = options.host, options.port
    if not host.strip("[] "):
        # getaddrinfo would take it for "every interface"; that must be asked for by name
        raise ChitrakarError("the host must not be empty (0.0.0.0 listens on every interface)")
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        # a larger number would wrap around (70000 listens on 4464)
        raise ParameterError(f"port must be from 0 (a free one) to 65535, got {port!r}")
    token = access_token(host, options.token)
    if options.keep_days is not None and not options.keep_days > 0:
        raise ParameterError(f"keep days must be above 0, got {options.keep_days}")
    https = check_certificate(options.ssl_certfile, options.ssl_keyfile)
    check_camera(options.camera)
    data_dir = (
        Path(options.data_dir).expanduser() if options.data_dir is not None else default_data_dir()
    )
    sock = _bind(host, port)
    try:
        app = create_app(
            data_dir,
            config_path=options.config_path,
            token=token,
            camera=options.camera,
            max_jobs=options.max_jobs,
            # bound to loopback: only loopback names, token or not (DNS rebinding)
            local_only=is_local_host(host),
        )
        retention: Retention | None = None
        started: tuple[str, ...] = ()
        if options.keep_days is not None:
            said: list[str] = []
            retention = Retention(app.state.studio, options.keep_days, report=said.append)
            retention.sweep()  # before anything is served: an old photo is never shown again
            started = tuple(said)
            retention.report = echo
    except BaseException:
        sock.close()
        raise
    config = uvicorn.Config(
        app,
        log_level=log_level,
        access_log=False,
        timeout_graceful_shutdown=GRACEFUL_SHUTDOWN_S,
        http=_HeaderDeadlineProtocol,
        ssl_certfile=options.ssl_certfile if https else None,
        ssl_keyfile=options.ssl_keyfile if https else None,
    )
    bound_port = int(sock.getsockname()[1])
    return BoundServer(
        _StudioServer(config, app.state.studio.robot.feed),
        sock,
        host,
        bound_port,
        token,
        data_dir,
        https=https,
        retention=retention,
        started=started,
    )


class _StudioServer(uvicorn.Server):
    """uvicorn's server, which ends the pages' event streams as it starts to shut down.

    uvicorn waits for open responses before the app's shutdown (which stops any drawing), and
    an event stream never ends by itself: without this, every open page would hold the robot's
    stop back by the whole grace period, and then be cut off mid-stream.
    """

    def __init__(self, config: uvicorn.Config, feed: StatusFeed) -> None:
        super().__init__(config)
        self.feed = feed

    async def shutdown(self, sockets: list[socket.socket] | None = None) -> None:
        self.feed.close()
        await super().shutdown(sockets)


def serve(options: StudioOptions, *, echo: Callable[[str], object] = print) -> None:
    """Run Chitrakar Studio as ``options`` say until Ctrl-C; ``echo`` prints where it is."""
    bound = open_server(options, echo=echo)
    for line in bound.announcement():
        echo(line)
    warming = start_warming(echo)
    try:
        bound.run()
    finally:
        if warming is not None and warming.is_alive():
            warming.terminate()  # numba renames each file into place: nothing is left torn
            warming.join(timeout=5.0)


def start_warming(echo: Callable[[str], object] = print) -> BaseProcess | None:
    """Compile the default stages' kernels in a background process unless they are cached.

    A job that starts while it runs waits for it (:func:`chitrakar.warm.warm` holds the
    cache's compile lock) and then loads the kernels, rather than compiling them too.
    Returns the process, or None when there was nothing to compile.
    """
    from .. import warm

    cold = warm.cold_components(warm.Choices())
    if not cold:  # compiled (or no cache directory to tell by: jobs compile as they run)
        return None
    echo(f"{warm.announcement(cold)} (in the background; a job started before waits for it)")
    # spawn: this process is about to start threads, and a fork of a threaded one can hang
    process = multiprocessing.get_context("spawn").Process(
        target=warm.background, name="chitrakar-warm", daemon=True
    )
    process.start()
    return process


def _bind(host: str, port: int) -> socket.socket:
    try:
        infos = socket.getaddrinfo(
            host.strip("[]") or None, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE
        )
        family, kind, proto, _, address = infos[0]
        sock = socket.socket(family, kind, proto)
    except OSError as exc:
        raise ChitrakarError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(address)
        sock.listen(128)
    except OSError as exc:
        sock.close()
        raise ChitrakarError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
    return sock
