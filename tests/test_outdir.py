from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from _harness import (
    SMALL_PORTRAIT,
    alive,
    children,
    chitrakar_process,
    process_ended,
    run_cli,
    snapshot,
    usage_error_line,
    wait_until,
)

from chitrakar.errors import OutputError
from chitrakar.output import outdir


def fill(folder: Path, **files: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (folder / name.replace("_", ".")).write_text(text)
    return folder


def contents(folder: Path) -> dict[str, str]:
    return {p.name: p.read_text() for p in folder.iterdir() if p.is_file()}


@pytest.mark.parametrize("exchange", ["renameat2", "two renames"])
def test_the_new_files_replace_the_old_ones_whole(
    exchange: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    if exchange == "two renames":
        monkeypatch.setattr(outdir, "_RENAME_EXCHANGE", 1 << 30)  # EINVAL: the fallback runs
    target = fill(tmp_path / "me", curve_json="old", curve_png="old", notes_txt="mine")
    with outdir.staged_folder(target) as staging:
        fill(staging, curve_json="new")
        assert contents(target)["curve.json"] == "old"  # nothing changes before the end
    assert contents(target) == {"curve.json": "new", "notes.txt": "mine"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["me"]


def test_a_mount_point_is_written_in_place(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # a mount point (a USB stick, a container's volume) cannot be swapped ("Device or resource
    # busy"), and its parent may not be ours: the run is staged and locked inside it
    target = fill(tmp_path / "usb", curve_json="old", curve_png="old", notes_txt="mine")
    fill(target / "variant-01", curve_json="old")
    fill(target / "lost+found")
    monkeypatch.setattr(outdir, "in_place", lambda folder: Path(folder) == target)
    with outdir.staged_folder(target) as staging:
        assert staging.parent == target and outdir.lock_path(target).parent == target
        fill(staging, curve_json="new", tone_png="new")
        fill(staging / "variant-01", curve_json="new")
        photo = staging / "photo.jpg"
        assert outdir.settled_path(str(photo)) == str(target / "photo.jpg")
        assert contents(target)["curve.json"] == "old"  # nothing changes before the end
    assert contents(target) == {"curve.json": "new", "tone.png": "new", "notes.txt": "mine"}
    assert contents(target / "variant-01") == {"curve.json": "new"}
    assert sorted(p.name for p in target.iterdir() if p.is_dir()) == ["lost+found", "variant-01"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["usb"]  # nothing beside it
    with pytest.raises(KeyboardInterrupt), outdir.staged_folder(target) as staging:
        fill(staging, curve_json="newer")
        raise KeyboardInterrupt
    assert contents(target)["curve.json"] == "new" and not list(target.glob(".*"))


@pytest.mark.subprocess
def test_a_portrait_into_a_real_mount_point(tmp_path: Path) -> None:
    usb = tmp_path / "usb"
    usb.mkdir()
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=64m", "tmpfs", str(usb)], capture_output=True
    )
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.decode().strip()}")
    try:
        (usb / "notes.txt").write_text("mine")
        for _ in range(2):  # the second run replaces the first's files
            proc = chitrakar_process("portrait", *SMALL_PORTRAIT, "-o", str(usb))
            _, err = proc.communicate(timeout=300)
            assert proc.returncode == 0, err
        names = sorted(p.name for p in usb.iterdir())
        assert "curve.json" in names and "notes.txt" in names, names
        assert not [n for n in names if n.startswith(".")], names
        assert "seed" in json.loads((usb / "curve.json").read_text())
    finally:
        subprocess.run(["umount", str(usb)], check=False)


def test_a_failed_run_changes_nothing(tmp_path: Path) -> None:
    target = fill(tmp_path / "me", curve_json="old")
    with pytest.raises(KeyboardInterrupt), outdir.staged_folder(target) as staging:
        fill(staging, curve_json="new")
        raise KeyboardInterrupt
    assert contents(target) == {"curve.json": "old"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["me"]


def test_a_half_swapped_folder_is_put_back(tmp_path: Path) -> None:
    # what a crash between the fallback's two renames leaves: no folder, the old one aside
    fill(tmp_path / ".me.x1.old", curve_json="old")
    fill(tmp_path / ".me.x2.staging", curve_json="half")
    with outdir.staged_folder(tmp_path / "me") as staging:
        assert contents(tmp_path / "me") == {"curve.json": "old"}
        fill(staging, curve_json="new")
    assert contents(tmp_path / "me") == {"curve.json": "new"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["me"]


def test_a_linked_output_folder_is_written_where_it_points(tmp_path: Path) -> None:
    real = fill(tmp_path / "real", curve_json="old")
    (tmp_path / "link").symlink_to(real)
    with outdir.staged_folder(tmp_path / "link") as staging:
        fill(staging, curve_json="new")
    assert (tmp_path / "link").is_symlink() and contents(real) == {"curve.json": "new"}


def test_refused_folders(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("")
    with pytest.raises(OutputError, match="exists and is not a folder"):
        outdir.check_output_folder(tmp_path / "file")
    fill(tmp_path / "me" / "variant-01")
    fill(tmp_path / "me" / "photos")
    with pytest.raises(OutputError, match=r"did not make \(photos\)"):
        outdir.check_output_folder(tmp_path / "me")
    with pytest.raises(OutputError, match="part of that path is a file"):
        with outdir.staged_folder(tmp_path / "file" / "me"):
            pass


def test_the_lock_file_and_the_folders_made_for_a_failed_run_go(tmp_path: Path) -> None:
    target = tmp_path / "new" / "deep" / "me"
    with pytest.raises(RuntimeError):
        with outdir.staged_folder(target):
            raise RuntimeError("the photo would not load")
    assert not (tmp_path / "new").exists()  # nothing written: nothing left
    with outdir.staged_folder(target) as staging:
        (staging / "curve.json").write_text("{}")
    assert (target / "curve.json").exists()
    assert sorted(p.name for p in target.parent.iterdir()) == ["me"]  # no .me.lock


def test_a_lock_taken_on_a_file_just_removed_is_taken_again(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import fcntl
    import os

    path = tmp_path / ".me.lock"
    real = fcntl.flock
    calls = []

    def released_meanwhile(fd: int, how: int) -> None:
        calls.append(fd)
        if len(calls) == 1:
            os.unlink(path)  # the holder let go (release_lock) between our open and flock
        real(fd, how)

    monkeypatch.setattr(outdir.fcntl, "flock", released_meanwhile)
    fd = outdir.hold_lock(path, "busy{who}")
    assert len(calls) == 2 and os.fstat(fd).st_ino == os.stat(path).st_ino
    outdir.release_lock(path, fd)
    assert not path.exists()


def test_a_link_to_a_folder_shares_the_folders_lock(tmp_path: Path) -> None:
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    with outdir.folder_lock(tmp_path / "real"):  # a run into the folder itself
        with pytest.raises(OutputError, match="another chitrakar run"):
            with outdir.folder_lock(tmp_path / "link"):  # pick through the link
                pass


def test_no_folders_are_left_when_the_lock_cannot_be_made(tmp_path: Path) -> None:
    with pytest.raises(OutputError):
        with outdir.folder_lock(tmp_path / "new" / "deep" / ("a" * 300)):
            pass
    assert not (tmp_path / "new").exists()


def test_the_lock_names_its_holder(tmp_path: Path) -> None:
    with outdir.folder_lock(tmp_path / "me"):
        with pytest.raises(OutputError, match=r"another chitrakar run \(pid \d+\)"):
            with outdir.folder_lock(tmp_path / "me"):
                pass
    with outdir.folder_lock(tmp_path / "me"):  # released
        pass


# hostile inputs (from the hostile passes)


def consistent(folder: Path) -> int:
    """The seed of a single run's folder, after checking its files are of one curve."""
    doc = json.loads((folder / "curve.json").read_text())
    path = " ".join(f"{x:.4f},{y:.4f}" for x, y in doc["vertices"])
    assert f'd="M {path} Z"' in (folder / "curve.svg").read_text()  # the same line
    return int(doc["seed"])


def fresh_copy(first: tuple[Path, dict[str, bytes]], tmp_path: Path) -> Path:
    out = tmp_path / "me"
    out.mkdir()
    for name, data in first[1].items():
        (out / name).write_bytes(data)
    return out


#: ``python -c`` this, then chitrakar's arguments: chitrakar, stopping itself (SIGSTOP) as soon as
#: its pictures are written, before the folder is swapped in
STOP_AFTER_PICTURES = """
import os, runpy, signal, sys
import chitrakar.output.pictures as pictures
written = pictures.write_pictures
def stop_after(*args, **kwargs):
    files = written(*args, **kwargs)
    os.kill(os.getpid(), signal.SIGSTOP)
    return files
pictures.write_pictures = stop_after
sys.argv = ["chitrakar", *sys.argv[1:]]
runpy.run_module("chitrakar", run_name="__main__")
"""


def stopped(pid: int) -> bool:
    """The process is stopped (SIGSTOP: its state in /proc is T)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0] == "T"
    except (FileNotFoundError, ProcessLookupError):
        return False


def rerun_after_pictures(
    first: tuple[Path, dict[str, bytes]], tmp_path: Path
) -> tuple[Path, dict[str, bytes], subprocess.Popen[bytes]]:
    """A rerun (seed 2) into a copy of the first run's folder, stopped (SIGSTOP) by itself once
    its pictures are written and before its folder replaces the old one: the folder, its files,
    the run. (The run stops itself: a test that watched for curve.png and then sent SIGSTOP lost
    the race on a loaded machine, the pictures being written side by side and the swap next.)"""
    out = fresh_copy(first, tmp_path)
    before = snapshot(out)
    proc = subprocess.Popen(
        [sys.executable, "-c", STOP_AFTER_PICTURES, "portrait", *SMALL_PORTRAIT, "-o", str(out),
         "-s", "2"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )  # fmt: skip
    try:
        wait_until(lambda: stopped(proc.pid), 60, "the run to stop after its pictures",
                   unless=process_ended(proc))  # fmt: skip
    except BaseException:
        proc.kill()
        proc.communicate()
        raise
    return out, before, proc


@pytest.mark.subprocess
def test_sigkill_after_the_pictures_leaves_the_previous_run_whole(
    first_run: tuple[Path, dict[str, bytes]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, before, proc = rerun_after_pictures(first_run, tmp_path)
    proc.kill()
    proc.communicate()
    assert snapshot(out) == before  # not one file of the killed run
    # the next run clears what the killed one left and writes its own, whole
    code, _, err = run_cli(["portrait", *SMALL_PORTRAIT, "-o", str(out), "-s", "3"], capsys)
    assert code == 0, err
    assert consistent(out) == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["me"]


@pytest.mark.subprocess
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP], ids=["SIGTERM", "SIGHUP"])
def test_sigterm_or_sighup_cleans_up_like_ctrl_c(
    signum: int, first_run: tuple[Path, dict[str, bytes]], tmp_path: Path
) -> None:
    out, before, proc = rerun_after_pictures(first_run, tmp_path)
    try:
        helpers = children(proc.pid)
        proc.send_signal(signum)  # pending until the run continues
        os.kill(proc.pid, signal.SIGCONT)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 130 and err.decode().strip() == "chitrakar: aborted"  # as Ctrl-C
    assert snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["me"]  # nothing left
    assert not any(alive(p) for p in helpers)


@pytest.mark.subprocess
def test_a_full_disk_fails_cleanly_and_keeps_the_previous_run(
    first_run: tuple[Path, dict[str, bytes]], tmp_path: Path
) -> None:
    out = fresh_copy(first_run, tmp_path)
    before = snapshot(out)

    def small_files() -> None:  # in the child: files larger than 40 kB cannot be written
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (40_000, 40_000))

    proc = chitrakar_process(
        "portrait", *SMALL_PORTRAIT, "-o", str(out), "-s", "2", preexec_fn=small_files
    )
    _, err = proc.communicate(timeout=120)
    line = usage_error_line(proc.returncode, err.decode())
    assert "cannot write" in line and "File too large" in line
    assert snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["me"]


def test_a_second_run_into_a_busy_folder_is_refused_at_once(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from chitrakar.output.outdir import folder_lock

    out = tmp_path / "me"
    with folder_lock(out):
        code, _, err = run_cli(["portrait", *SMALL_PORTRAIT, "-o", str(out)], capsys)
    line = usage_error_line(code, err)
    assert f"another chitrakar run (pid {os.getpid()}) is writing into it" in line
    assert not out.exists()


@pytest.mark.subprocess
def test_two_runs_into_one_folder_never_mix(tmp_path: Path) -> None:
    out = tmp_path / "me"
    procs = [
        chitrakar_process("portrait", *SMALL_PORTRAIT, "-o", str(out), "-s", str(s)) for s in (5, 6)
    ]
    results = [(p.wait(timeout=120), p.communicate()[1].decode()) for p in procs]
    codes = sorted(code for code, _ in results)
    assert codes in ([0, 0], [0, 2]), results
    if codes == [0, 2]:
        assert any("another chitrakar run" in err for _, err in results)
    assert consistent(out) in (5, 6)


@pytest.mark.slow
def test_other_files_in_the_folder_are_kept_and_foreign_folders_refused(
    first_run: tuple[Path, dict[str, bytes]],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    out = fresh_copy(first_run, tmp_path)
    (out / "notes.txt").write_text("the sitter liked seed 1")
    code, _, err = run_cli(
        ["portrait", *SMALL_PORTRAIT, "-o", str(out), "-s", "4", "--no-stages"], capsys
    )
    assert code == 0, err
    assert (out / "notes.txt").read_text() == "the sitter liked seed 1"
    assert consistent(out) == 4 and not (out / "stages.png").exists()  # the old one is gone
    (out / "holiday").mkdir()
    code, _, err = run_cli(["portrait", *SMALL_PORTRAIT, "-o", str(out)], capsys)
    assert "holds folders chitrakar did not make (holiday)" in usage_error_line(code, err)
    monkeypatch.chdir(out)
    code, _, err = run_cli(["portrait", *SMALL_PORTRAIT, "-o", "."], capsys)
    assert "is the current folder" in usage_error_line(code, err)
    code, _, err = run_cli(["portrait", *SMALL_PORTRAIT, "-o", ""], capsys)
    assert "must not be empty" in usage_error_line(code, err)


def test_an_unwritable_output_folder_is_refused_before_the_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "a-file").write_text("")
    for out in (tmp_path / "a-file" / "o", Path("/proc/chitrakar-out")):
        # the photo does not exist either: the folder's error shows it was checked first
        args = ["portrait", str(tmp_path / "missing.png"), "-q", "-o", str(out)]
        code, _, err = run_cli(args, capsys)
        assert "cannot write into" in usage_error_line(code, err)
