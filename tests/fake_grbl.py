"""A fake GRBL 1.1 controller on a pseudo-terminal, for the serial streaming tests.

It plays GRBL's side of the serial protocol on the master end of a pty; the code under test
opens the slave end (``fake.port``) with pyserial like a real ``/dev/ttyUSB0``. Real-time
bytes (``?``, ``!``, ``~``, ``0x18``) are picked out of the stream at once, as GRBL does;
lines go into a 128-byte receive buffer (overflowing it is recorded as a protocol failure)
and are "executed" one every ``line_time`` seconds, each answered ``ok`` (or ``error:N`` for
a line in ``errors``). A feed hold stops executing (and so answering) until ``~``.

What it saw, for tests to wait on (``_harness.wait_until``): ``received`` (the lines executed),
``status_queries`` (``?`` answered), ``holds`` / ``resumes`` / ``resets``, and the event
``hold_at_rest`` (a status report said ``Hold:0``: the hold has brought the machine to rest;
cleared by the resume).
"""

from __future__ import annotations

import os
import threading
import time
import tty


class FakeGrbl:
    def __init__(
        self,
        *,
        line_time: float = 0.002,
        errors: dict[str, int] | None = None,
        hold_delay: float = 0.05,
    ) -> None:
        self.master, slave = os.openpty()
        tty.setraw(slave)  # no echo, no line discipline: bytes as they are
        self.port = os.ttyname(slave)
        self._slave = slave
        self.line_time = line_time
        self.errors = errors or {}
        self.hold_delay = hold_delay
        self.state = "Idle"
        self.hold_since: float | None = None
        self.received: list[str] = []  # every line, in order, as executed
        self.pen_down_at_end: bool | None = None
        self.pen_down = False
        self.overflow = False
        self.resets = 0
        self.holds = 0
        self.resumes = 0
        self.max_buffer = 0
        self.alarm = False
        self.status_queries = 0
        self.hold_at_rest = threading.Event()
        self._rx = bytearray()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    # ----------------------------------------------------------------------------------------
    def _send(self, text: str) -> None:
        os.write(self.master, text.encode("ascii") + b"\r\n")

    def _status(self) -> str:
        sub = ""
        if self.state == "Hold":
            done = (
                self.hold_since is not None and time.monotonic() - self.hold_since > self.hold_delay
            )
            sub = ":0" if done else ":1"
            if done:
                self.hold_at_rest.set()
        return f"<{self.state}{sub}|MPos:0.000,0.000,0.000|Bf:15,{128 - len(self._rx)}|FS:0,0>"

    def _pen(self, line: str) -> None:
        if line in ("M3 S90", "G1 Z0 F300"):
            self.pen_down = True
        elif line in ("M3 S0", "G0 Z5", "M5"):
            self.pen_down = False

    def _run(self) -> None:
        import select

        next_exec = time.monotonic()
        while not self._stop.is_set():
            ready, _, _ = select.select([self.master], [], [], 0.001)
            if ready:
                try:
                    data = os.read(self.master, 1024)
                except OSError:
                    return
                for byte in data:
                    char = bytes([byte])
                    if char == b"?":
                        self._send(self._status())
                        self.status_queries += 1
                    elif char == b"!":
                        if self.state in ("Run", "Idle"):
                            self.state, self.hold_since = "Hold", time.monotonic()
                            self.holds += 1
                    elif char == b"~":
                        if self.state == "Hold":
                            self.state, self.hold_since = "Run", None
                            self.hold_at_rest.clear()
                            self.resumes += 1
                    elif char == b"\x18":
                        self.resets += 1
                        self._rx.clear()
                        # a reset while moving loses the position: GRBL then raises an alarm
                        moving = self.state == "Run" or (
                            self.state == "Hold" and self._status().startswith("<Hold:1")
                        )
                        self.alarm = moving
                        self.state = "Alarm" if moving else "Idle"
                        self._send("")
                        self._send("Grbl 1.1h ['$' for help]")
                        if moving:
                            self._send("ALARM:3")
                    else:
                        self._rx += char
                        self.max_buffer = max(self.max_buffer, len(self._rx))
                        if len(self._rx) > 128:
                            self.overflow = True
            now = time.monotonic()
            if b"\n" in self._rx and self.state != "Hold" and now >= next_exec:
                raw, _, rest = bytes(self._rx).partition(b"\n")
                self._rx = bytearray(rest)
                line = raw.decode("ascii").strip()
                next_exec = now + self.line_time
                if self.state == "Alarm":
                    if line == "$X":
                        self.state = "Idle"
                        self._send("[MSG:Caution: Unlocked]")
                        self._send("ok")
                    else:
                        self._send("error:9")
                    continue
                self.received.append(line)
                if line in self.errors:
                    self._send(f"error:{self.errors[line]}")
                    continue
                self._pen(line)
                self.state = "Run"
                self._send("ok")
            elif self.state == "Run" and not self._rx and now >= next_exec:
                self.state = "Idle"  # the planner ran dry: the motion has ended

    def close(self) -> None:
        if self._stop.is_set():
            return  # closed already (by the test, then by the fixture)
        self._stop.set()
        self._thread.join(timeout=2)
        os.close(self.master)
        os.close(self._slave)
