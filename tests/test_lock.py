from __future__ import annotations

import os
import stat
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import pytest

from chitrakar.devices.lock import LockError, LockHeld, acquire, lock_folder


@pytest.fixture(autouse=True)
def runtime_dir(tmp_path: Path, monkeypatch: Any) -> Path:
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    return tmp_path


def test_the_folder_is_private_and_the_file_names_its_holder(runtime_dir: Path) -> None:
    with acquire("ur-10.0.0.2-29999", "the robot at 10.0.0.2:29999"):
        folder = lock_folder()
        assert folder == runtime_dir / "chitrakar"
        assert stat.S_IMODE(folder.stat().st_mode) == 0o700
        (lock,) = folder.iterdir()
        assert lock.name.startswith("ur-10.0.0.2-29999-") and lock.suffix == ".lock"
        assert stat.S_IMODE(lock.stat().st_mode) == 0o600
        assert lock.read_text().startswith(f"{os.getpid()}\t")
    with acquire("ur-10.0.0.2-29999", "the robot"):  # let go: free again
        pass


def test_without_a_runtime_dir_a_folder_of_this_user_in_the_temporary_one(monkeypatch: Any) -> None:
    monkeypatch.delenv("XDG_RUNTIME_DIR")
    assert lock_folder().name == f"chitrakar-{os.getuid()}"


def test_reentrant_for_the_thread_that_holds_it_refused_to_others() -> None:
    refusals: list[LockHeld] = []

    def other_thread() -> None:
        try:
            acquire("x", "the thing").release()
        except LockHeld as exc:
            refusals.append(exc)

    with acquire("x", "the thing"):
        with acquire("x", "the thing"):  # a session sending under its own lock
            pass
        thread = threading.Thread(target=other_thread)  # still held by the outer hold
        thread.start()
        thread.join()
    assert len(refusals) == 1
    assert str(refusals[0]).startswith(f"the thing is in use by pid {os.getpid()} (another thread")
    thread = threading.Thread(target=other_thread)
    thread.start()
    thread.join()
    assert len(refusals) == 1  # released: the other thread took it


def test_a_symlinked_folder_is_not_followed(runtime_dir: Path, tmp_path_factory: Any) -> None:
    elsewhere = tmp_path_factory.mktemp("elsewhere")
    (runtime_dir / "chitrakar").symlink_to(elsewhere)
    with pytest.raises(LockError, match=r"chitrakar is not a folder \(a symlink"):
        acquire("x", "the thing")
    assert list(elsewhere.iterdir()) == []


def test_a_symlinked_lock_file_is_not_followed(runtime_dir: Path) -> None:
    with acquire("x", "the thing"):
        (lock,) = lock_folder().iterdir()
    target = runtime_dir / "target"
    target.write_text("precious\n")
    lock.unlink()
    lock.symlink_to(target)
    with pytest.raises(LockError, match="cannot open the lock file"):
        acquire("x", "the thing")
    assert target.read_text() == "precious\n"


def test_a_folder_open_to_others_is_made_private(runtime_dir: Path) -> None:
    folder = runtime_dir / "chitrakar"
    folder.mkdir(mode=0o777)
    folder.chmod(0o777)
    acquire("x", "the thing").release()
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700


@pytest.mark.skipif(os.geteuid() != 0, reason="giving a folder to another user needs root")
def test_another_users_folder_is_refused(runtime_dir: Path) -> None:
    folder = runtime_dir / "chitrakar"
    folder.mkdir(mode=0o700)
    os.chown(folder, 54321, 54321)
    with pytest.raises(LockError, match=r"belongs to another user \(uid 54321\)"):
        acquire("x", "the thing")


@pytest.mark.subprocess
def test_a_forked_child_does_not_keep_the_lock() -> None:
    # the parent takes the lock, forks a child that outlives it, and is killed: the lock must
    # end with the parent, not with the child that inherited its descriptors
    script = (
        "import os, sys, time\n"
        "from chitrakar.devices.lock import acquire\n"
        "held = acquire('x', 'the thing')\n"
        "ready, forked = os.pipe()\n"
        "if os.fork() == 0:\n"
        "    os.write(forked, b'.')  # after the fork's hooks have run in the child\n"
        "    time.sleep(30)\n"
        "    os._exit(0)\n"
        "os.read(ready, 1)\n"
        "print('held', flush=True)\n"
        "sys.stdin.read()\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", script],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        assert proc.stdout is not None and proc.stdout.readline() == "held\n"
        with pytest.raises(LockHeld, match=rf"in use by pid {proc.pid} \("):
            acquire("x", "the thing")
        proc.kill()  # the parent only; its child sleeps on
        proc.wait(10)
        acquire("x", "the thing").release()
    finally:
        try:
            os.killpg(proc.pid, 9)  # the child too, in the session the parent started
        except ProcessLookupError:
            pass
        proc.communicate()
