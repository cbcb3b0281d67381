"""Requests to a running drawing (pause, resume, stop) from another thread or a signal handler.

The loop that drives the device takes them when it can act on them; no lock is needed (a
deque's append and popleft are atomic).
"""

from __future__ import annotations

from collections import deque


class Requests:
    """A queue of requests to a running drawing, and whether it is paused.

    ``paused`` is set by the loop that acts on the requests, once the device has paused.
    """

    #: The request that undoes ``"pause"``, in the device's own word.
    RESUME = "resume"

    def __init__(self) -> None:
        self._requests: deque[str] = deque()
        self.paused = False

    def pause(self) -> None:
        self._requests.append("pause")

    def toggle(self) -> None:
        """Pause if running, resume if paused (Ctrl-Z on the command line)."""
        self._requests.append(self.RESUME if self.paused else "pause")

    def take(self) -> list[str]:
        """The requests made since the last call, oldest first."""
        out = []
        while self._requests:
            out.append(self._requests.popleft())
        return out
