"""The robot's status, pushed to every open page: one truth for every tab and the display.

The sender's thread publishes each new status (:meth:`StatusFeed.publish`); each page holds a
server-sent-events stream (``GET /api/robot/events``) that gets it at once, so a second tab, the
audience display and the page that pressed "Send" all show the same state and progress. A
status carries a version number, so a page that reconnects gets the latest one and nothing is
shown out of order.
"""

from __future__ import annotations

import asyncio
import json
import threading
from collections.abc import AsyncIterator, Callable
from typing import Any

#: Seconds between keep-alive comments on an idle stream (proxies close silent connections).
KEEPALIVE_S = 15.0


class StatusFeed:
    """The latest status, versioned, and the streams waiting for the next one.

    Thread-safe: :meth:`publish` is called from the sender's thread, the streams run on the
    server's event loop (each waits on an :class:`asyncio.Event` set from the publishing thread
    with ``call_soon_threadsafe``: no thread is held per open page).
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._version = 0
        self._status: dict[str, Any] = {}
        self._waiting: set[tuple[asyncio.AbstractEventLoop, asyncio.Event]] = set()
        self._closed = False

    def publish(self, status: dict[str, Any]) -> None:
        """Make ``status`` the latest (only if it differs from it) and wake every stream."""
        with self._lock:
            if status == self._status:
                return
            self._version += 1
            self._status = dict(status)
            waiting = list(self._waiting)
        for loop, event in waiting:
            try:
                loop.call_soon_threadsafe(event.set)
            except RuntimeError:  # that stream's loop has closed
                pass

    def latest(self) -> tuple[int, dict[str, Any]]:
        """The latest status and its version."""
        with self._lock:
            return self._version, dict(self._status)

    def close(self) -> None:
        """End every stream (the server is shutting down: open pages must not hold it)."""
        with self._lock:
            self._closed = True
            waiting = list(self._waiting)
        for loop, event in waiting:
            try:
                loop.call_soon_threadsafe(event.set)
            except RuntimeError:
                pass

    async def stream(
        self, disconnected: Callable[[], Any], *, keepalive: float = KEEPALIVE_S
    ) -> AsyncIterator[str]:
        """Server-sent events: the latest status at once, then each new one as it comes.

        Parameters
        ----------
        disconnected : async callable
            True once the page has gone (Starlette's ``request.is_disconnected``).
        keepalive : float
            Seconds between comments on a stream with nothing new.
        """
        loop = asyncio.get_running_loop()
        event = asyncio.Event()
        entry = (loop, event)
        with self._lock:
            self._waiting.add(entry)
        try:
            sent = -1
            while True:
                version, status = self.latest()
                if self._closed:
                    return
                if version != sent:
                    sent = version
                    yield f"id: {version}\nevent: robot\ndata: {json.dumps(status)}\n\n"
                    continue
                try:
                    await asyncio.wait_for(event.wait(), keepalive)
                except TimeoutError:
                    if await disconnected():
                        return
                    yield ": keep-alive\n\n"
                event.clear()
        finally:
            with self._lock:
                self._waiting.discard(entry)
