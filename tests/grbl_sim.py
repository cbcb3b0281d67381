"""GRBL 1.1's own firmware, compiled with its simulator (grbl-sim), on a pseudo-terminal.

Not vendored (GRBL and grbl-sim are GPLv3; CI has no GitHub): the tests that use it build it
from a source tree named by ``CHITRAKAR_GRBL_SOURCE``, a checkout of gnea/grbl with grbl/grbl-sim
cloned into its ``grbl/`` folder (``git clone https://github.com/gnea/grbl; git clone
https://github.com/grbl/grbl-sim grbl/grbl/grbl-sim``), and are skipped with that reason when it
is not set. The tree is copied, so it is never changed; the build (about 10 s) is cached under
the system's temporary folder by the tree's path and modification times.

Two changes to the simulator, made to the copy, neither to GRBL itself:

* ``-fcommon`` in the Makefile's COMPILE line (GCC 10 made ``-fno-common`` the default, and
  grbl-sim defines its globals in headers).
* Its serial input (``platform_poll_stdin`` in ``platform_LINUX.c``): it called ``getchar()``
  when ``select()`` said stdin was readable, so a burst of bytes went into stdio's buffer, where
  ``select()`` no longer sees them: each byte came one input late (the symptom: a plot stalled
  with "no answer", GRBL answering only when the next status query arrived). It also set the
  terminal's modes twice per poll, and it polls at each simulated character time of 115,200
  baud (about 240,000 times a simulated second): three system calls each made the simulator run
  several times slower than real time on a loaded machine. The replacement reads what is there
  with one non-blocking ``read()``, hands it out a byte at a time, and after an empty read
  skips the next 256 polls (about 1 ms of simulated time: 11 characters at 115,200 baud, well
  within GRBL's 128-byte receive buffer, so nothing is lost).

:class:`GrblSim` runs the simulator with a pty for its stdin and stdout (line-buffered: a pipe
would hold its answers in stdio's buffer) and relays that pty to a second one, whose slave is
:attr:`GrblSim.port` for pyserial, as a USB serial port would be. ``-n`` drops the ``#`` it
writes before each answer; the executed blocks go to :attr:`GrblSim.blocks_file`.
"""

from __future__ import annotations

import hashlib
import os
import re
import select
import shutil
import subprocess
import tempfile
import threading
import time
import tty
from pathlib import Path

ENV = "CHITRAKAR_GRBL_SOURCE"
#: Hz: the simulated processor's clock. The simulator steps every cycle of it in software, so
#: at the ATmega328p's 16 MHz it falls behind real time on a shared machine; GRBL computes its
#: timers and baud rate from F_CPU, so at 2 MHz it keeps the same motions (step rates to 250
#: kHz, 8 cycles a step at the least) with 8 times less to simulate.
CLOCK = 2_000_000

_POLL = re.compile(r"uint8_t platform_poll_stdin\(\) \{.*?\n\}", re.S)
_POLL_BY_READ = """uint8_t platform_poll_stdin() {
  /* chitrakar's test: one non-blocking read() of what is there (stdin is O_NONBLOCK), not
     getchar() under select() (a byte late) nor termios calls at every poll (slow) */
  static uint8_t buf[256];
  static int len = 0, pos = 0, idle = 0;
  if (pos < len) { return buf[pos++]; }
  if (idle > 0) { idle--; return 0; }
  int n = read(STDIN_FILENO, buf, sizeof buf);
  if (n <= 0) { idle = 256; return 0; }
  len = n; pos = 1;
  return buf[0];
}"""


def source() -> Path | None:
    """The GRBL source tree named by ``CHITRAKAR_GRBL_SOURCE``, if it holds grbl-sim."""
    value = os.environ.get(ENV, "")
    if not value:
        return None
    tree = Path(value)
    return tree if (tree / "grbl" / "grbl-sim" / "Makefile").is_file() else None


def skip_reason() -> str:
    value = os.environ.get(ENV, "")
    if not value:
        return (
            f"GRBL's simulator is not built here: set {ENV} to a checkout of gnea/grbl with "
            "grbl/grbl-sim cloned into grbl/grbl/grbl-sim (not vendored: GPLv3, and CI has no "
            "GitHub)"
        )
    return f"{ENV}={value} does not hold grbl/grbl-sim/Makefile"


def build(tree: Path, clock: int = CLOCK) -> Path:
    """The simulator's executable, built from a patched copy of ``tree`` for a ``clock`` Hz
    processor (cached)."""
    stamp = hashlib.sha256(str(clock).encode())
    for path in sorted((tree / "grbl").rglob("*")):
        if path.is_file() and path.suffix in (".c", ".h", "") and ".git" not in path.parts:
            stamp.update(f"{path.relative_to(tree)}:{path.stat().st_mtime_ns}".encode())
    stamp.update(_POLL_BY_READ.encode())
    where = Path(tempfile.gettempdir()) / f"chitrakar-grbl-sim-{stamp.hexdigest()[:16]}"
    exe = where / "grbl" / "grbl-sim" / "grbl_sim.exe"
    if exe.is_file():
        return exe
    work = Path(tempfile.mkdtemp(prefix="chitrakar-grbl-sim-build-"))
    shutil.copytree(tree / "grbl", work / "grbl", ignore=shutil.ignore_patterns(".git", "*.o"))
    sim = work / "grbl" / "grbl-sim"
    platform = sim / "platform_LINUX.c"
    text, count = _POLL.subn(_POLL_BY_READ, platform.read_text())
    if count != 1:
        raise RuntimeError(f"{platform}: platform_poll_stdin not found to patch")
    platform.write_text(
        text.replace("#include <stdio.h>", "#include <stdio.h>\n#include <unistd.h>", 1)
    )
    compile_line = (
        "COMPILE=$(CC) -Wall $(FLAGS) -fcommon -DF_CPU=$(CLOCK) -include config.h -I. "
        "-DPLAT_$(PLATFORM)"
    )
    done = subprocess.run(
        ["make", "-s", "main", compile_line, f"CLOCK={clock}"],
        cwd=sim,
        capture_output=True,
        text=True,
        timeout=300,
    )
    if done.returncode != 0 or not (sim / "grbl_sim.exe").is_file():
        raise RuntimeError(f"grbl-sim did not build: {done.stderr[-2000:]}")
    try:
        work.rename(where)
    except OSError:  # another test built it meanwhile
        shutil.rmtree(work, ignore_errors=True)
    return exe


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
