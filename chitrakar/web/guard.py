"""The Studio's guard, in front of every route (pure ASGI): Host, token, origin and body checks,
and the security headers.

A server bound to loopback (and any app without a token) answers only requests addressed to a
loopback name (127.0.0.1, localhost, ::1), which defeats DNS rebinding, token or not; with a
token (never an empty one) every ``/api`` request must carry it
(``Authorization: Bearer`` or ``?token=`` for EventSource and links); requests that change
something must come from the page's own origin when a browser sends them; bodies are limited
(photos to 25 MiB, refused with 413 before they are read when the length is announced, and as
soon as they pass it when not) and must keep coming (408).
"""

from __future__ import annotations

import asyncio
import ipaddress
import secrets
import urllib.parse
from collections.abc import Awaitable, Callable

from fastapi import HTTPException
from fastapi.responses import JSONResponse
from starlette.datastructures import Headers, MutableHeaders
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from ..errors import ParameterError
from .jobs import MAX_UPLOAD_BYTES

#: Bodies other than photo uploads (JSON commands) are small.
MAX_BODY_BYTES = 64 * 2**10
#: Room for the multipart envelope and the form fields around the photo.
UPLOAD_SLACK = 256 * 2**10
# What the page may load and run: only its own files; images also from blob: (the chosen file
# shown before it is uploaded) and data:
CSP = (
    "default-src 'self'; img-src 'self' blob: data:; style-src 'self'; script-src 'self'; "
    "connect-src 'self'; object-src 'none'; base-uri 'none'; form-action 'self'; "
    "frame-ancestors 'none'"
)
#: A request body must keep coming: no gap longer than this (s), and all of it within
#: :data:`BODY_TIMEOUT_S`; else 408 (a half-sent upload would hold a worker thread for ever).
BODY_IDLE_TIMEOUT_S = 30.0
BODY_TIMEOUT_S = 600.0


def is_local_host(host: str) -> bool:
    """True for loopback addresses and ``localhost`` (no token needed there)."""
    return _is_loopback(host.strip().strip("[]").lower())


def _loopback_name(host_header: str) -> bool:
    """True if a Host header names this machine's loopback (127.0.0.0/8, ::1, localhost)."""
    host = host_header.strip().lower()
    if host.startswith("["):
        host = host[1:].partition("]")[0]
    elif host.count(":") == 1:
        host = host.partition(":")[0]  # the port
    return _is_loopback(host)


def _is_loopback(name: str) -> bool:
    if name == "localhost":
        return True
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False


def check_token(token: str | None) -> str | None:
    """``token``, unless it is empty or blank (which would let every request in).

    Raises
    ------
    ParameterError
        An empty or blank token.
    """
    if token is not None and not token.strip():
        raise ParameterError(
            "the access token must not be empty or blank (it would let every request in)"
        )
    return token


def too_large(limit: int | None = None) -> HTTPException:
    """413 for a body over ``limit`` bytes: the photo upload's limit (None), or another's."""
    if limit is None or limit > MAX_BODY_BYTES:
        detail = f"the photo is larger than {MAX_UPLOAD_BYTES // 2**20} MB; use a smaller one"
    else:
        detail = f"the request is larger than the {limit // 1024} KB this address takes"
    return HTTPException(status_code=413, detail=detail)


class Guard:
    """Host, token, origin and body-size checks, and security headers (pure ASGI).

    ``local_only`` (default: when there is no token) answers only requests addressed to a
    loopback name, whatever the token; an empty or blank ``token`` is refused
    (:func:`check_token`).
    """

    def __init__(self, app: ASGIApp, *, token: str | None, local_only: bool | None = None) -> None:
        self.app = app
        self.token = check_token(token)
        self.local_only = token is None if local_only is None else local_only

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        send = _with_security_headers(send, scope["path"])
        headers = Headers(scope=scope)
        problem = self._check(scope, headers)
        if problem is not None:
            status, detail = problem
            extra = {"WWW-Authenticate": "Bearer"} if status == 401 else None
            response = JSONResponse({"detail": detail}, status_code=status, headers=extra)
            await response(scope, receive, send)
            return
        if scope["path"].startswith("/api/"):
            receive = _limited(receive, self._body_limit(scope))
        await self.app(scope, receive, send)

    @staticmethod
    def _body_limit(scope: Scope) -> int:
        if scope["method"] == "POST" and scope["path"] == "/api/jobs":
            return MAX_UPLOAD_BYTES + UPLOAD_SLACK
        return MAX_BODY_BYTES

    def _check(self, scope: Scope, headers: Headers) -> tuple[int, str] | None:
        if self.local_only and not _loopback_name(headers.get("host", "")):
            return 403, (
                "this server answers only on 127.0.0.1 / localhost; to use it from other "
                "machines, start it with --host and use the address with the token it prints"
            )
        if not scope["path"].startswith("/api/"):
            return None
        if self.token is not None and not self._authorized(scope, headers):
            return 401, "missing or wrong access token: open the address chitrakar serve printed"
        if scope["method"] not in ("GET", "HEAD", "OPTIONS"):
            origin = headers.get("origin")
            # browsers send Origin with every POST; a page of another site must not drive this
            if origin is not None and (
                urllib.parse.urlsplit(origin).netloc.lower() != headers.get("host", "").lower()
            ):
                return 403, "cross-site request refused"
        length = headers.get("content-length")
        if length is not None:
            if not length.isdigit():
                return 400, "malformed Content-Length"
            limit = self._body_limit(scope)
            if int(length) > limit:
                return 413, str(too_large(limit).detail)
        return None

    def _authorized(self, scope: Scope, headers: Headers) -> bool:
        assert self.token is not None
        given = ""
        scheme, _, value = headers.get("authorization", "").partition(" ")
        if scheme.lower() == "bearer":
            given = value.strip()
        else:
            query = urllib.parse.parse_qs(scope.get("query_string", b"").decode("latin-1"))
            given = (query.get("token") or [""])[0]
        return secrets.compare_digest(given.encode(), self.token.encode())


def _limited(receive: Receive, limit: int) -> Receive:
    """``receive`` that refuses a body growing past ``limit`` bytes (413, chunked uploads)
    or arriving too slowly (408: :data:`BODY_IDLE_TIMEOUT_S`, :data:`BODY_TIMEOUT_S`)."""
    total = 0
    complete = False
    loop = asyncio.get_running_loop()
    deadline = loop.time() + BODY_TIMEOUT_S

    async def receive_limited() -> Message:
        nonlocal total, complete
        if complete:
            return await receive()  # after the body: waiting for a disconnect is no request
        wait = min(BODY_IDLE_TIMEOUT_S, max(0.0, deadline - loop.time()))
        try:
            message = await asyncio.wait_for(receive(), wait)
        except TimeoutError:
            raise HTTPException(
                status_code=408, detail="the request body stopped arriving; send it again"
            ) from None
        if message["type"] == "http.request":
            total += len(message.get("body", b""))
            if total > limit:
                raise too_large(limit)
            complete = not message.get("more_body", False)
        else:
            complete = True
        return message

    return receive_limited


def _with_security_headers(send: Send, path: str) -> Callable[[Message], Awaitable[None]]:
    async def send_with_headers(message: Message) -> None:
        if message["type"] == "http.response.start":
            headers = MutableHeaders(scope=message)
            headers.setdefault("X-Content-Type-Options", "nosniff")
            headers.setdefault("Referrer-Policy", "no-referrer")  # tokens ride in some URLs
            headers.setdefault("X-Frame-Options", "DENY")
            headers.setdefault("Content-Security-Policy", CSP)
            if not path.startswith("/api/"):
                headers.setdefault("Cache-Control", "no-cache")  # the page follows upgrades
        await send(message)

    return send_with_headers
