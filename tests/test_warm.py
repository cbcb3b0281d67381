from __future__ import annotations

import json
import multiprocessing
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from _harness import run_cli as run

from chitrakar import _cache, warm


@pytest.fixture(scope="module")
def kernels_loaded() -> None:
    """The default stages' kernels in this process (from the usual cache): later warm-ups
    into an empty cache directory then need not compile them again."""
    warm.warm(warm.Choices())


@pytest.fixture
def cache(kernels_loaded: None, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An empty kernel cache directory of this test's own (stamps and all)."""
    path = tmp_path / "numba"
    monkeypatch.setenv(_cache.CACHE_ENV, str(path))
    return path


def test_the_cache_goes_to_the_user_cache_dir(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(_cache.CACHE_ENV, "")  # unset for configure, restored after the test
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    ours = tmp_path / "xdg" / "chitrakar" / "numba" / _cache.kernel_key()
    assert _cache.configure() == ours
    assert os.environ[_cache.CACHE_ENV] == str(ours)
    assert _cache.configure() == ours  # the variable it set is still its own, not the user's
    # the user's own choice is kept
    monkeypatch.setenv(_cache.CACHE_ENV, str(tmp_path / "mine"))
    assert _cache.configure() == tmp_path / "mine"


def test_the_kernel_folder_changes_with_any_kernel_source(tmp_path: Path) -> None:
    # numba keys a function's machine code by its own file only: a kernel that calls one of
    # another file must not keep the old callee, so any kernel source changes the folder
    package = tmp_path / "chitrakar"
    (package / _cache.KERNEL_PACKAGE).mkdir(parents=True)
    (package / "_jit.py").write_text("njit = None\n")
    caller = package / _cache.KERNEL_PACKAGE / "caller.py"
    callee = package / _cache.KERNEL_PACKAGE / "callee.py"
    caller.write_text("from .callee import f\n")
    callee.write_text("def f(): return 1\n")
    first = _cache.package_key(package)
    assert _cache.package_key(package) == first
    callee.write_text("def f(): return 2\n")  # only the callee's file changes
    second = _cache.package_key(package)
    assert second != first
    (package / _cache.KERNEL_PACKAGE / "new.py").write_text("")
    assert _cache.package_key(package) not in (first, second)
    assert len(first) == 16 and _cache.kernel_key() == _cache.package_key(
        Path(_cache.__file__).parent
    )


def test_the_same_kernels_elsewhere_are_another_folder(tmp_path: Path) -> None:
    # numba files a kernel's machine code under its source's folder path: a second clone (or
    # virtual environment) with the same sources compiles again, and its stamps must say so
    # (one folder for both said "already compiled", and the first portrait compiled silently)
    for clone in ("one", "two"):
        package = tmp_path / clone / "chitrakar"
        (package / _cache.KERNEL_PACKAGE).mkdir(parents=True)
        (package / "_jit.py").write_text("njit = None\n")
        (package / _cache.KERNEL_PACKAGE / "kernel.py").write_text("def f(): return 1\n")
    one, two = (_cache.package_key(tmp_path / c / "chitrakar") for c in ("one", "two"))
    assert one != two


def test_old_kernel_folders_are_removed_after_a_month(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    base = tmp_path / "xdg" / "chitrakar" / "numba"
    old, recent = base / "0123456789abcdef", base / "fedcba9876543210"
    before_keys = base / "tour_0123"  # numba's per-module folder of the layout before keys
    for folder in (old, recent, before_keys):
        folder.mkdir(parents=True)
    month = time.time() - 31 * 86400
    os.utime(old, (month, month))
    os.utime(before_keys, (month, month))
    monkeypatch.setenv(_cache.CACHE_ENV, "")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert _cache.configure() == base / _cache.kernel_key()
    assert not old.exists() and not before_keys.exists() and recent.exists()


def test_no_writable_cache_dir_leaves_numba_its_fallbacks(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    monkeypatch.setenv(_cache.CACHE_ENV, "")  # unset for configure, restored after the test
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))
    assert _cache.configure() is None
    assert os.environ[_cache.CACHE_ENV] == ""
    assert warm.cold_components(warm.Choices()) is None  # cannot tell: no announcement


def test_stamps_say_what_is_compiled(cache: Path) -> None:
    everything = warm.Choices(solver="lk", uncross="raster")
    assert warm.cold_components(warm.Choices()) == (
        "stipple-voronoi",
        "tour-ils",
        "uncross-exact",
    )
    assert warm.estimate_seconds(("tour-ils",)) == warm.DEFAULT_SECONDS["tour-ils"]
    assert "compiling kernels once (~" in warm.announcement(warm.Choices().components())
    report = warm.warm(warm.Choices())
    assert report.compiled == ("stipple-voronoi", "tour-ils", "uncross-exact")
    assert warm.cold_components(warm.Choices()) == ()
    # greedy-2opt calls a subset of ils's kernels; probabilistic stippling calls none
    assert warm.cold_components(warm.Choices("probabilistic", "greedy-2opt")) == ()
    assert warm.cold_components(everything) == ("tour-lk", "uncross-raster")
    # a warm second call compiles nothing, and load=False does not even run the stages
    assert warm.warm(warm.Choices()).compiled == ()
    assert warm.warm(warm.Choices(), load=False).seconds == 0.0
    # the next estimate is what this machine took, as the stamp recorded it
    (stamp,) = (cache / "chitrakar-stamps").glob("tour-ils-*.json")
    assert warm.estimate_seconds(("tour-ils",)) == json.loads(stamp.read_text())["seconds"]


def test_stamps_are_stale_after_an_upgrade(cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    warm.warm(warm.Choices())
    assert warm.cold_components(warm.Choices()) == ()
    monkeypatch.setattr(warm, "__version__", "99.0")
    warm._key.cache_clear()
    try:
        assert warm.cold_components(warm.Choices()) == warm.Choices().components()
    finally:
        monkeypatch.undo()
        warm._key.cache_clear()


def _hold_lock(directory: Path, ready: object, seconds: float) -> None:
    with warm._compile_lock(directory, 10.0):
        ready.set()  # type: ignore[attr-defined]
        time.sleep(seconds)  # the behaviour under test: a compiler that holds the lock a while


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork and flock")
def test_a_second_compiler_waits_for_the_first(tmp_path: Path) -> None:
    context = multiprocessing.get_context("fork")
    ready = context.Event()
    holder = context.Process(target=_hold_lock, args=(tmp_path, ready, 1.5))
    holder.start()
    try:
        assert ready.wait(30)
        with warm._compile_lock(tmp_path, 0.2) as waited:  # gives up after 0.2 s: compiles anyway
            assert 0.2 <= waited < 1.0
        with warm._compile_lock(tmp_path, 30.0) as waited:  # waits until the holder is done
            assert waited >= 0.5
    finally:
        holder.join(10)
    assert holder.exitcode == 0


@pytest.mark.subprocess
def test_warm_up_loads_every_kernel_a_real_run_calls(tmp_path: Path) -> None:
    """After :func:`warm.warm`, a portrait compiles (or loads) no kernel of its own."""
    script = textwrap.dedent(
        """
        from numba.core.registry import CPUDispatcher
        from chitrakar import warm
        from chitrakar.curve import _arraytour, _kopt, _repair, _search, _voronoi
        from chitrakar.curve import geometry, tour, uncross
        from chitrakar.params import PortraitParams
        from chitrakar.pipeline import make_portrait

        # the scratch repair's search compiles on the rare run that needs it (by design), with
        # its own specialisation of run_px (the measure's, curve_runs, is checked)
        RARE = {"best_move", "star_runs", "third_run", "run_px"}

        def kernels():
            return {
                (module.__name__, name, str(sig))
                for module in (
                    _arraytour, _search, _voronoi, _kopt, _repair, geometry, tour, uncross
                )
                for name, obj in vars(module).items()
                if isinstance(obj, CPUDispatcher) and name not in RARE
                for sig in obj.overloads
            }

        for method in ("exact", "raster"):
            warm.warm(warm.Choices(uncross=method))
            before = kernels()
            params = PortraitParams(points=2000, seed=3, max_size=300, uncross=method)
            make_portrait("sample:grace_hopper", params, score=False)
            assert kernels() == before, sorted(kernels() - before)
            print(method, "ok", len(before))
        """
    )
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr
    assert "exact ok" in done.stdout and "raster ok" in done.stdout


def test_warm_command_compiles_once_and_says_so(
    cache: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, err = run(["warm"], capsys)
    assert code == 0, err
    assert "compiling kernels once" in err and "kernels compiled in" in out and str(cache) in out
    code, out, _ = run(["warm"], capsys)
    assert code == 0 and "kernels already compiled" in out
    code, out, err = run(["warm", "--quiet"], capsys)
    assert code == 0 and out == "" and err == ""


@pytest.mark.slow
def test_portrait_announces_a_first_compile(
    cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["portrait", "sample:astronaut", "-n", "500", "--seed", "2", "--max-size", "200"]
    code, out, err = run([*args, "-o", str(tmp_path / "a"), "--no-stages"], capsys)
    assert code == 0, err
    assert "compiling kernels once (~" in err and "500 vertices" in out
    code, out, err = run([*args, "-o", str(tmp_path / "b"), "--no-stages"], capsys)
    assert code == 0 and "compiling" not in err
