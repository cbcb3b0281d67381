"""The compiled-kernel cache: where it lives, whether it is warm, and warming it once.

The curve stages (stipple, tour, uncross) run numba kernels. The first run on a machine
compiles them, about 10 s of CPU for the default stages and 20 s more for ``--solver lk``;
numba caches the machine code, and every later run loads it in a fraction of a second. So the
compiling is done where a user expects to wait: ``make install`` runs ``chitrakar warm``,
``chitrakar serve`` warms in the background at start, and ``chitrakar portrait`` says
"compiling kernels once (~N s)" when it is about to.

* **Where** (:func:`configure`, applied by :mod:`chitrakar._jit` before numba is imported):
  ``$XDG_CACHE_HOME/chitrakar/numba/<key>`` (``~/.cache/chitrakar/numba/<key>``, the key a
  digest of the kernels' sources and versions: :func:`chitrakar._cache.kernel_key`), so that a
  read-only install keeps its kernels and no kernel runs a stale callee from another file; a
  ``NUMBA_CACHE_DIR`` the user set is kept.
* **Whether** (:func:`cold_components`, without importing numba): a stamp file per stage
  choice, written after a warm-up, names the chitrakar, numba, llvmlite and Python versions and
  the kernels' source; an upgrade or edited kernels make the stamps stale, and numba (whose
  index records its version and each source's content hash) recompiles in place.
* **Warming** (:func:`warm`): the curve stages run once on a tiny input, which compiles (or
  loads) exactly the kernels a real run with the same choices calls. While one process
  compiles it holds a lock in the cache directory; a second one waits, then loads what the
  first compiled, instead of compiling the same kernels at once on the same cores (numba
  writes each file under a temporary name and renames it, so nothing is ever torn).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from ._cache import configure, dist_version, kernel_key
from ._fileio import load_json, read_input
from ._version import __version__
from .errors import ChitrakarError

#: Seconds of compiling per stage choice (the estimate shown before the first compile,
#: docs/decisions.md; later estimates use the times the stamps record).
DEFAULT_SECONDS = {
    "stipple-voronoi": 0.5,
    "tour-ils": 6.0,
    "tour-lk": 20.0,
    "uncross-exact": 3.0,
    "uncross-raster": 1.0,
}
#: Longest wait for another process's compile before compiling anyway.
LOCK_WAIT_S = 600.0
_STAMPS = "chitrakar-stamps"


@dataclass(frozen=True)
class Choices:
    """The stage choices that decide which kernels a run compiles."""

    stippler: str = "voronoi"
    solver: str = "ils"
    uncross: str = "exact"

    def components(self) -> tuple[str, ...]:
        """Stamp names of the kernel sets these choices use."""
        out = ["stipple-voronoi"] if self.stippler == "voronoi" else []
        # greedy-2opt calls a subset of ils's kernels (the same specialisations)
        out.append("tour-lk" if self.solver == "lk" else "tour-ils")
        out.append("uncross-exact")
        if self.uncross == "raster":
            out.append("uncross-raster")
        return tuple(out)

    def superset(self) -> Choices:
        """Choices whose warm-up compiles every kernel of these (ils for greedy-2opt)."""
        solver = "ils" if self.solver == "greedy-2opt" else self.solver
        return Choices(self.stippler, solver, self.uncross)


#: What ``chitrakar warm --all`` compiles: between them, every kernel of every choice.
ALL_CHOICES = (Choices(), Choices(solver="lk", uncross="raster"))


@dataclass(frozen=True)
class WarmReport:
    """What :func:`warm` did."""

    compiled: tuple[str, ...]
    seconds: float
    waited: float


def stamp_dir() -> Path | None:
    """Where the stamps live (inside numba's cache directory), or None without one."""
    cache = configure()
    return None if cache is None else cache / _STAMPS


@functools.cache
def _key() -> str:
    """Digest of everything that makes compiled kernels stale (:func:`~chitrakar._cache.kernel_key`
    and this package's version)."""
    return hashlib.sha256(f"{__version__}\0{kernel_key()}".encode()).hexdigest()[:16]


def _stamp(directory: Path, component: str) -> Path:
    return directory / f"{component}-{_key()}.json"


def cold_components(choices: Choices) -> tuple[str, ...] | None:
    """The kernel sets of ``choices`` that are not compiled yet (None: cannot tell)."""
    directory = stamp_dir()
    if directory is None:
        return None
    return tuple(c for c in choices.components() if not _stamp(directory, c).is_file())


def estimate_seconds(components: tuple[str, ...]) -> float:
    """Expected compile time: what the last stamp of each component recorded, else the default."""
    directory = stamp_dir()
    total = 0.0
    for component in components:
        recorded = []
        if directory is not None:
            for path in directory.glob(f"{component}-*.json"):
                with contextlib.suppress(OSError, ValueError, KeyError, TypeError, ChitrakarError):
                    doc = load_json(read_input(path, "state"), str(path), what="stamp")
                    recorded.append((path.stat().st_mtime, float(doc["seconds"])))
        total += max(recorded)[1] if recorded else DEFAULT_SECONDS.get(component, 5.0)
    return total


def announcement(components: tuple[str, ...]) -> str:
    """The line a command prints before compiling ``components``."""
    return (
        f"compiling kernels once (~{estimate_seconds(components):.0f} s); "
        "later runs load them from the cache"
    )


@contextlib.contextmanager
def _compile_lock(directory: Path, wait: float) -> Iterator[float]:
    """Hold the cache's compile lock (yields the seconds waited); a no-op where it cannot."""
    try:
        import fcntl
    except ImportError:  # Windows: no flock; numba's atomic writes still keep files whole
        yield 0.0
        return
    start = time.monotonic()
    try:
        directory.mkdir(parents=True, exist_ok=True)
        handle = open(directory / "compile.lock", "a+b")
    except OSError:
        yield 0.0
        return
    with handle:
        locked = False
        while True:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
                locked = True
                break
            except BlockingIOError:
                if time.monotonic() - start >= wait:
                    break  # the other process is stuck: compile anyway
                time.sleep(0.1)
            except OSError:
                break  # a file system without locks
        try:
            yield time.monotonic() - start
        finally:
            if locked:
                fcntl.flock(handle, fcntl.LOCK_UN)


def warm(
    choices: Choices | None = None,
    *,
    load: bool = True,
    on_stage: Callable[[str], None] | None = None,
    wait: float = LOCK_WAIT_S,
) -> WarmReport:
    """Compile (or load from the cache) the kernels a run with ``choices`` calls.

    Parameters
    ----------
    choices : Choices, optional
        The stage choices (default: the defaults).
    load : bool
        Run the stages even when the stamps say they are compiled, which loads the kernels
        into this process (a process about to draw). False: return at once then.
    on_stage : callable, optional
        Called with each stage name (``stipple``, ``tour``, ``uncross``, ``verify``) as the
        warm-up reaches it.
    wait : float
        Longest wait, in seconds, for another process that is compiling.

    Returns
    -------
    WarmReport
        The components that were compiled (empty when they were cached), the seconds the
        warm-up took and those spent waiting for another process.
    """
    choices = choices or Choices()
    directory = stamp_dir()
    missing = cold_components(choices)
    if missing == () and not load:
        return WarmReport((), 0.0, 0.0)
    lock = _compile_lock(directory, wait) if directory and missing else contextlib.nullcontext(0.0)
    with lock as waited:
        if missing:
            missing = cold_components(choices)  # another process may have compiled them
        start = time.perf_counter()
        # on a first run the crossing-removal kernels compile in a second process, on the
        # second core, while this one compiles the tour's (into the same cache)
        side = _SideCompile.start(choices) if directory is not None and missing else None
        try:
            timings = _run_tiny(choices.superset(), on_stage, side)
        finally:
            if side is not None:
                side.wait()
        seconds = time.perf_counter() - start
        if directory is not None and missing:
            _write_stamps(directory, missing, timings)
    return WarmReport(tuple(missing or ()), seconds, waited)


class _SideCompile:
    """A forked process that compiles the crossing-removal kernels into the cache."""

    def __init__(self, pid: int) -> None:
        self._pid = pid

    @classmethod
    def start(cls, choices: Choices) -> _SideCompile | None:
        if not hasattr(os, "fork") or (os.cpu_count() or 1) < 2:
            return None
        pid = os.fork()
        if pid == 0:  # the child: compile, then leave without running the parent's exit code
            code = 1
            try:
                _compile_uncross(choices.uncross)
                code = 0
            finally:
                os._exit(code)
        return cls(pid)

    def wait(self, timeout: float = LOCK_WAIT_S) -> None:
        """Until the child is done (its kernels are in the cache then); kill it after timeout."""
        if self._pid == 0:
            return
        deadline = time.monotonic() + timeout
        while True:
            pid, _ = os.waitpid(self._pid, os.WNOHANG)
            if pid != 0:
                break
            if time.monotonic() >= deadline:
                os.kill(self._pid, 9)
                os.waitpid(self._pid, 0)
                break
            time.sleep(0.02)
        self._pid = 0


def _compile_uncross(method: str) -> None:
    import numpy as np

    from .curve import geometry, uncross

    points = geometry.prepare_points(np.random.default_rng(0).random((200, 2)) * 50.0)
    order = np.arange(len(points))  # a random polygon: crossings everywhere
    uncross.uncross(points, order, rng=0, verify=False)
    if method == "raster":
        uncross.uncross_raster(points, order, rng=0)


def _run_tiny(
    choices: Choices, on_stage: Callable[[str], None] | None, side: _SideCompile | None = None
) -> dict[str, float]:
    """The curve stages on a tiny tone image, then a tour that needs repairing; stage times.

    With ``side``, the uncross stage waits for it, then loads what it compiled.
    """
    import numpy as np

    from .curve import draw_curve, uncross
    from .curve.records import CurveParams

    def stage(name: str) -> None:
        if name == "uncross" and side is not None:
            side.wait()
        if on_stage is not None:
            on_stage(name)

    tone = np.random.default_rng(0).random((48, 40))
    params = CurveParams(
        points=300,
        seed=1,
        stippler=choices.stippler,
        solver=choices.solver,
        uncross=choices.uncross,
    )
    # with a person mask: the scratch measure's kernel loads (the repair's search is left to
    # the rare run that needs it, as compiling it would make a first run wait for it)
    person = np.ones(tone.shape, bool)
    timings = dict(draw_curve(tone, 1.0 - tone, params, stage, person).timings_s)
    # the tiny tour may have no crossing, and a kernel is compiled only when first called
    start = time.perf_counter()
    bow_tie = np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]])
    uncross.uncross(bow_tie, np.arange(4), rng=0)
    timings["uncross"] = timings.get("uncross", 0.0) + time.perf_counter() - start
    return timings


def _write_stamps(directory: Path, components: tuple[str, ...], timings: dict[str, float]) -> None:
    from ._fileio import atomic_write

    for component in components:
        stage = component.split("-", 1)[0]
        doc = {
            "component": component,
            "seconds": round(timings.get(stage, 0.0), 2),
            "chitrakar": __version__,
            "numba": dist_version("numba"),
            "python": sys.version.split()[0],
            "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        text = json.dumps(doc, indent=1).encode()
        with contextlib.suppress(OSError):  # a stamp is only a hint; the cache itself is numba's
            atomic_write(_stamp(directory, component), functools.partial(_put, text))


def _put(data: bytes, handle: BinaryIO) -> None:
    handle.write(data)


def background(choices: Choices | None = None) -> None:
    """Target of the process ``chitrakar serve`` starts: compile what is not compiled yet."""
    warm(choices, load=False)
