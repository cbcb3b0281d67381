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
executable whose input is read with a plain non-blocking ``read()`` gets past that (but see
below: not to the end reliably). It also
polls its input at every simulated character time (about 240,000 times a simulated second), so
one built for a slower simulated clock (GRBL computes its timers and baud rate from ``F_CPU``)
keeps up with real time on a shared machine; the tests allow for one that runs slower.

What an executable must be like, and why (a plot that stalled with "GRBL made no progress
for 60 s ... it reports Run", GRBL reporting Run at a fixed position, its status reports then
answered one in several, some garbled): grbl-sim runs GRBL's main loop in one thread and its
"interrupts" (the timers driving the stepper, the serial port) in another, as threads do: at
the same time. ``cli()`` and ``sei()`` only clear and set a flag in an emulated status
register that the interrupt thread reads before each tick, and GRBL's own interrupt handlers
run on that thread through the same save, ``cli()``, restore sequence (a ``?`` arriving, the
stepper's end of cycle) as the main loop. Two of them interleaved restore the register with
interrupts off for good: the stepper's timer never fires again, and the machine stands in Run.
The same lack of exclusion loses real-time flags (a ``?`` set by the serial thread while the
main loop clears its cycle start, over and over while the planner is full: an unanswered
status query), and GRBL's transmit ring is written with its index before its byte (the
compiler is free to: neither is volatile, one core never notices), so the serial thread sends
a stale byte now and then. None of this happens on the processor, where an interrupt runs
between instructions of one core. An executable that plots here reliably is built with these
changes, made to a copy of the sources (GRBL's and grbl-sim's; none is vendored or built here):

* GRBL's handlers of its real-time flags (``system_set_exec_state_flag`` and the seven like
  it in ``system.c``) make each update one atomic read-modify-write (GCC's ``__atomic``
  built-ins) instead of saving, clearing and restoring the status register, so neither thread
  can leave interrupts off or undo the other's flag.
* A compiler barrier before each ring index store that the other thread reads: the transmit
  and receive heads in ``serial.c`` and the step segment buffer's head in ``stepper.c`` (x86
  keeps stores in order; the compiler must too).
* grbl-sim's transmit loop (``simulate_write_interrupt``) sends while the ring holds bytes,
  not while the "data register empty" interrupt is enabled, whose bit both threads change
  without exclusion (a byte was left in the ring until the next answer pushed it out, or the
  ring's stale bytes went out after it).
* As before: ``-fcommon`` (GCC 10 made ``-fno-common`` the default, and grbl-sim defines its
  globals in headers), a 2 MHz simulated clock (``-DF_CPU=2000000``: GRBL computes its timers
  and baud rate from ``F_CPU``, so the motions are the same, with 8 times less to simulate, and
  the simulator keeps up with real time on a shared machine), and its serial input
  (``platform_poll_stdin``) reading what is there with one non-blocking ``read()``, a byte at a
  time, skipping the next 256 polls after an empty read (about 1 ms of simulated time, well
  within GRBL's 128-byte receive buffer), not ``getchar()`` under ``select()`` (a byte late).

Its status reports show every input pin triggered (``Pn:PXYZRHS``): the simulated pins read 0
and no pin-change interrupt is ever simulated, so with hard limits off (``$21=0``, the default)
and no safety door input compiled in, the pins are never acted on.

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
