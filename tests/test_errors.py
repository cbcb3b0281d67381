"""errors.py: what each kind of failure exits with, as ``--help`` documents it."""

from __future__ import annotations

from pathlib import Path

import pytest
from _harness import error_line, run_cli

# hostile inputs (from the hostile passes)


def test_exit_statuses_are_documented_in_help(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run_cli(["--help"], capsys)
    assert code == 0 and "Exit status" in out
    for status in ("2  usage or input error", "3  robot, camera or network", "4  drawing"):
        assert status in out


def test_robot_and_camera_failures_exit_3(
    scripts: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        free = probe.getsockname()[1]
    args = ["send", str(scripts["dry"]), "-c", str(scripts["config"]), "--host", "127.0.0.1"]
    code, _, err = run_cli([*args, "--dashboard-port", str(free)], capsys)
    assert code == 3 and "refused the connection" in error_line(err)
    photo = scripts["dir"] / "photo.jpg"
    code, _, err = run_cli(
        ["capture", f"http://127.0.0.1:{free}/snap.jpg", "-o", str(photo)], capsys
    )
    assert code == 3 and "refused" in error_line(err)
    assert not photo.exists()
    code, _, err = run_cli(["capture", "ftp://camera/", "-o", str(photo)], capsys)
    assert code == 2 and "unknown camera" in error_line(err)
