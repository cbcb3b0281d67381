"""GRBL 1.1's own firmware, compiled with its simulator (grbl-sim), on a pseudo-terminal.

Not vendored and not built here (GRBL and grbl-sim are GPLv3 and their code is not ours to
commit): the tests that use it run the simulator's executable named by ``CHITRAKAR_GRBL_SIM``
(``grbl_sim.exe``, built by whoever runs the tests from gnea/grbl and grbl/grbl-sim), and are
skipped with that reason when it is not set.

What running it here found (issue 30; the plot that stalled with "no answer from PORT within
5 s" after 17-27 blocks): the fault was the simulator's, not the sender's. grbl-sim's serial
input (``platform_poll_stdin``) called ``getchar()`` when ``select()`` said stdin was readable,
so a burst of bytes went into stdio's buffer, where ``select()`` no longer sees them: each byte
came one input late, and GRBL answered a line only when the next status query arrived. An
executable whose input is read with a plain non-blocking ``read()`` plots to the end. It also
polls its input at every simulated character time (about 240,000 times a simulated second), so
one built for a slower simulated clock (GRBL computes its timers and baud rate from ``F_CPU``)
keeps up with real time on a shared machine; the tests allow for one that runs slower.

:class:`GrblSim` runs the simulator with a pty for its stdin and stdout (line-buffered: a pipe
would hold its answers in stdio's buffer) and relays that pty to a second one, whose slave is
:attr:`GrblSim.port` for pyserial, as a USB serial port would be. ``-n`` drops the ``#`` it
writes before each answer; the executed blocks go to :attr:`GrblSim.blocks_file`.
"""

from __future__ import annotations

import os
import select
import subprocess
import threading
import time
import tty
from pathlib import Path

ENV = "CHITRAKAR_GRBL_SIM"


def executable() -> Path | None:
    """The simulator's executable named by ``CHITRAKAR_GRBL_SIM``, if it is one."""
    value = os.environ.get(ENV, "")
    if not value:
        return None
    exe = Path(value)
    return exe if exe.is_file() and os.access(exe, os.X_OK) else None


def skip_reason() -> str:
    value = os.environ.get(ENV, "")
    if not value:
        return (
            f"GRBL's simulator is not here: set {ENV} to a grbl_sim.exe built from gnea/grbl "
            "and grbl/grbl-sim (GPLv3: neither vendored nor built by the tests)"
        )
    return f"{ENV}={value} is not an executable file"


class GrblSim:
    """The simulator running, reached at :attr:`port` (a pty's slave, like /dev/ttyUSB0)."""

    def __init__(self, exe: Path, workdir: Path) -> None:
        self.workdir = workdir
        self.blocks_file = workdir / "blocks.out"
        # the simulator's side: its stdin (non-blocking, opened on its own) and stdout
        self._sim_master, sim_slave = os.openpty()
        tty.setraw(sim_slave)
        stdin = os.open(os.ttyname(sim_slave), os.O_RDWR | os.O_NONBLOCK | os.O_NOCTTY)
        # the sender's side
        self._master, slave = os.openpty()
        tty.setraw(slave)
        self._slave = slave
        self.port = os.ttyname(slave)
        self.process = subprocess.Popen(
            [str(exe), "-n", "-b", str(self.blocks_file), "-s", os.devnull],
            stdin=stdin,
            stdout=sim_slave,
            stderr=subprocess.DEVNULL,
            cwd=workdir,
            start_new_session=True,
        )
        os.close(stdin)
        os.close(sim_slave)
        self.holds_sent = 0  # feed holds '!' the sender wrote (a hold GRBL reports, explained)
        #: what went each way, timed (``>`` to GRBL), to see what happened when a test fails
        self.transcript_file = workdir / "serial.log"
        self._transcript = open(self.transcript_file, "w", buffering=1)
        self._stop = threading.Event()
        self._relay = threading.Thread(target=self._run, daemon=True)
        self._relay.start()

    def _run(self) -> None:
        ends = {self._master: self._sim_master, self._sim_master: self._master}
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select(list(ends), [], [], 0.05)
            except (OSError, ValueError):
                return
            for fd in ready:
                try:
                    data = os.read(fd, 4096)
                    if data:
                        os.write(ends[fd], data)
                        way = ">" if fd == self._master else "<"
                        self._transcript.write(f"{time.monotonic():.3f} {way} {data!r}\n")
                        if fd == self._master:
                            self.holds_sent += data.count(b"!")
                except OSError:
                    if fd == self._sim_master:
                        return  # the simulator has ended
                    # the sender's port closed: the machine runs on

    def kill(self) -> None:
        """The controller is switched off (SIGKILL): the port stays, nothing answers."""
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait(timeout=10)

    def close(self) -> None:
        self.kill()
        self._stop.set()
        self._relay.join(timeout=2)
        self._transcript.close()
        for fd in (self._master, self._slave, self._sim_master):
            try:
                os.close(fd)
            except OSError:
                pass
