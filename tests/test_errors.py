"""errors.py: what each kind of failure exits with, as ``--help`` documents it."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from _harness import error_line

# hostile inputs (from the hostile passes)


def test_exit_statuses_are_documented_in_help(
    cli: Callable[[list[str]], tuple[int, str, str]],
) -> None:
    code, out, _ = cli(["--help"])
    assert code == 0 and "Exit status" in out
    for status in ("2  usage or input error", "3  robot, camera or network", "4  drawing"):
        assert status in out


@pytest.mark.slow
def test_robot_and_camera_failures_exit_3(
    scripts: dict[str, Path], cli: Callable[[list[str]], tuple[int, str, str]]
) -> None:
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        free = probe.getsockname()[1]
    args = ["send", str(scripts["dry"]), "-c", str(scripts["config"]), "--host", "127.0.0.1"]
    code, _, err = cli([*args, "--dashboard-port", str(free)])
    assert code == 3 and "refused the connection" in error_line(err)
    photo = scripts["dir"] / "photo.jpg"
    code, _, err = cli(["capture", f"http://127.0.0.1:{free}/snap.jpg", "-o", str(photo)])
    assert code == 3 and "refused" in error_line(err)
    assert not photo.exists()
    code, _, err = cli(["capture", "ftp://camera/", "-o", str(photo)])
    assert code == 2 and "unknown camera" in error_line(err)
