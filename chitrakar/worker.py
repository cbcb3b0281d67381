"""A helper process that starts numba while the main process segments the photo.

Of a one-shot ``chitrakar portrait`` run, about 0.3 s goes into importing numba and starting
its compiler (loading its registries and the cached machine code of the stipple, tour and
uncross kernels), all before the first stipple is placed, and all in Python, so a thread
cannot overlap it with anything. The main process needs none of it until the tone image is
ready. So :class:`CurveWorker` forks a child once numpy and scipy are imported (the child gets
them for free); the child imports the curve stages and runs them once on a tiny input, on the
second core, while the parent loads, segments and tones the photo (on a first run, with an
empty kernel cache, that warm-up is where the kernels compile: :func:`chitrakar.warm.warm`,
which reports its stages to the parent). Then the parent sends
``(tone, density, params, person)``, the child runs :func:`chitrakar.curve.draw_curve` and sends the
:class:`~chitrakar.curve.Curve` back: the same function, same inputs and seed, so the curve is
identical to an in-process run.

Only on Linux (``fork`` is missing on Windows and unsafe after system frameworks have started
threads on macOS), and not with ``CHITRAKAR_WORKER=0``: elsewhere :func:`start` returns None
and the caller runs the stages itself.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import signal
import sys
import threading
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

    from .curve.records import Curve, CurveParams

#: Set to 0 to run every stage in the calling process (debugging, profiling).
ENV_SWITCH = "CHITRAKAR_WORKER"


class WorkerError(RuntimeError):
    """The helper process died or could not be reached."""


#: ``prctl`` option: the signal a process gets when the thread that made it exits (Linux).
_PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int) -> None:
    """Make this (child) process receive SIGKILL when its parent dies, however it dies.

    A helper must not outlive the run it helps: after a SIGKILL of the parent nothing else
    would end it, and it would keep its memory and the caller's pipes. On Linux this is
    ``prctl(PR_SET_PDEATHSIG, SIGKILL)``; a parent that died before the call (the child is
    already an orphan) ends the child at once. Elsewhere it does nothing.

    The signal follows the *thread* that started the child: start helpers from a thread
    that lives as long as they should (the main thread, or a pool's worker thread).
    """
    prctl = _prctl()
    if prctl is None:
        return
    prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    if os.getppid() != parent_pid:
        os._exit(1)  # the parent is already gone


_PRCTL: list[Callable[..., int] | None] = []


def prepare_die_with_parent() -> None:
    """Look up what :func:`die_with_parent` needs now, in the parent, before forking."""
    _prctl()


def _prctl() -> Callable[..., int] | None:
    """libc's ``prctl`` (None off Linux), looked up once: call it in the parent before a fork,
    so that a forked child never runs the dynamic loader (whose lock another thread of the
    parent may have held at the fork)."""
    if not _PRCTL:
        function = None
        if sys.platform.startswith("linux"):
            import ctypes

            try:
                function = ctypes.CDLL(None, use_errno=True).prctl
            except (OSError, AttributeError):  # no prctl: nothing to be done
                function = None
        _PRCTL.append(function)
    return _PRCTL[0]


def start(**warm: str) -> CurveWorker | None:
    """A started :class:`CurveWorker`, or None where one cannot (or should not) run.

    ``warm`` names the stage choices the run will use (``stippler=``, ``solver=``,
    ``uncross=``): the child loads the kernels of those.
    """
    if os.environ.get(ENV_SWITCH, "1") == "0" or not sys.platform.startswith("linux"):
        return None
    return CurveWorker(**warm)


class CurveWorker:
    """One forked child: warms the curve stages now, draws one curve when called.

    Calling it has the signature of :func:`chitrakar.curve.draw_curve`, so it can be passed
    as ``drawer=`` to :func:`chitrakar.pipeline.make_portrait`. Use it as a context manager
    (or call :meth:`close`): the child is stopped on exit, after an error or Ctrl-C too.
    """

    def __init__(self, **warm: str) -> None:
        #: Called with each stage name of the child's warm-up (which compiles the kernels on a
        #: first run), as the messages arrive while a call waits for the curve.
        self.on_warm: Callable[[str], None] | None = None
        prepare_die_with_parent()
        context = multiprocessing.get_context("fork")
        self._conn, child_conn = context.Pipe()
        self._process = context.Process(
            target=_serve,
            args=(child_conn, warm, os.getpid()),
            name="chitrakar-curve",
            daemon=True,
        )
        self._process.start()
        child_conn.close()

    def __call__(
        self,
        tone_image: np.ndarray,
        density: np.ndarray,
        params: CurveParams,
        on_stage: Callable[[str], None] | None = None,
        person: np.ndarray | None = None,
    ) -> Curve:
        # the request (megabytes) fills the pipe until the child reads it, after its warm-up:
        # sent from a thread, so that the warm-up's messages are read (and shown) meanwhile
        sender = threading.Thread(
            target=self._send, args=(("draw", tone_image, density, params, person),), daemon=True
        )
        sender.start()
        try:
            while True:
                kind, payload = self._conn.recv()
                if kind == "warm":
                    if self.on_warm is not None:
                        self.on_warm(payload)
                elif kind == "stage":
                    if on_stage is not None:
                        on_stage(payload)
                elif kind == "error":
                    raise payload
                else:
                    return payload
        except (EOFError, BrokenPipeError, ConnectionResetError):
            self._process.join(timeout=1.0)
            raise WorkerError(
                "the curve helper process stopped unexpectedly "
                f"(exit code {self._process.exitcode}); set {ENV_SWITCH}=0 to run without it"
            ) from None

    def _send(self, message: object) -> None:
        try:
            self._conn.send(message)
        except (OSError, ValueError, TypeError):
            # the child died (the receiving side reports it), or close() closed the pipe under
            # an interrupted call: before the send (ValueError) or in the middle of its writes
            # (TypeError: the connection's handle is None by then; a clean-clone run saw it)
            pass

    def close(self) -> None:
        """Stop the child (idle or interrupted: nothing of it needs saving)."""
        self._conn.close()
        if self._process.is_alive():
            self._process.terminate()
        self._process.join(timeout=5.0)
        if self._process.is_alive():
            self._process.kill()
            self._process.join()

    def __enter__(self) -> CurveWorker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _serve(conn: Connection, warm: dict[str, str], parent_pid: int) -> None:
    die_with_parent(parent_pid)
    # Ctrl-C reaches the whole process group: the parent handles it and stops this child
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from . import warm as kernels

    try:
        # the stages once on a tiny input: loads the kernels the real run calls (compiles
        # them into the cache on a first run, telling the parent which stage it is at)
        kernels.warm(kernels.Choices(**warm), on_stage=lambda name: conn.send(("warm", name)))
    except Exception:  # warming is only a head start: the real run reports any problem
        pass
    try:
        _, tone_image, density, params, person = conn.recv()
    except (EOFError, OSError):
        return  # the parent finished (or failed) before it needed a curve
    from .curve import draw_curve

    try:
        curve = draw_curve(
            tone_image, density, params, lambda name: conn.send(("stage", name)), person
        )
        conn.send(("done", curve))
    except Exception as exc:  # every failure goes back to the parent, which reports it
        conn.send(("error", _picklable(exc)))
    finally:
        conn.close()


def _picklable(exc: Exception) -> Exception:
    try:
        pickle.loads(pickle.dumps(exc))
    except Exception:  # some exceptions cannot cross a process boundary
        return RuntimeError(f"{type(exc).__name__}: {exc}")
    return exc
