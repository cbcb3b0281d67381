from __future__ import annotations

from pathlib import Path

import pytest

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
