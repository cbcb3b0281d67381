"""cli/_common.py: the option types every command shares."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import pytest

# hostile inputs (from the hostile passes)


@pytest.mark.parametrize(
    "argv",
    [
        ["capture", "http://127.0.0.1:9/snap.jpg", "--timeout", "nan"],
        ["send", "draw.script", "--host", "127.0.0.1", "--poll-interval", "nan"],
        ["plot", "draw.gcode", "--port", "/dev/null", "--timeout", "inf"],
        ["score", ".", "--sigma", "-1"],
    ],
)
def test_seconds_options_must_be_positive_and_finite(argv: list[str]) -> None:
    # click's float type lets NaN and infinity through: a NaN poll interval or timeout would
    # spin or wait forever, so these are usage errors before anything is read or connected
    from click.testing import CliRunner

    from chitrakar.cli import cli

    result = CliRunner().invoke(cli, argv)
    assert result.exit_code == 2
    assert "must be a positive finite number" in result.output


# every command that writes refuses, before its work, a target it would destroy: a device, a
# named pipe or a symbolic link would be replaced by the rename that writes a file (as root,
# `plan -o /dev/null` replaced /dev/null); tests never write to a real /dev node: the device
# here is a symbolic link to /dev/null, which must stay a link


def _writer_args(command: str, target: Path, scripts: dict[str, Path], free_port: int) -> list[str]:
    """``command``'s arguments writing ``target`` (a file, or for portrait and timing-study a
    folder); each would do its work (models, a camera, a robot, a study) before writing."""
    from _harness import SMALL_PORTRAIT

    robot = ["--host", "127.0.0.1", "--port", str(free_port), "--dashboard-port", str(free_port)]
    return {
        "plan": ["plan", str(scripts["curve"]), "-f", "svg", "-o", str(target)],
        "people": ["people", "sample:camera", "-q", "-o", str(target)],
        "capture": ["capture", f"http://127.0.0.1:{free_port}/snap.jpg", "-o", str(target)],
        "send": [
            "send",
            str(scripts["dry"]),
            "-c",
            str(scripts["config"]),
            *robot,
            "--state",
            str(target),
        ],
        "portrait": ["portrait", *SMALL_PORTRAIT, "-o", str(target)],
        "timing-study": ["timing-study", "-q", "-o", str(target)],
    }[command]


@pytest.fixture
def free_port() -> int:
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


WRITERS = ["plan", "people", "capture", "send", "portrait", "timing-study"]


@pytest.mark.parametrize("target", ["fifo", "link-to-dev-null"])
@pytest.mark.parametrize("command", WRITERS)
def test_every_writer_refuses_a_device_pipe_or_link_before_the_work(
    command: str,
    target: str,
    tmp_path: Path,
    scripts: dict[str, Path],
    free_port: int,
    cli: Callable[[list[str]], tuple[int, str, str]],
) -> None:
    from _harness import usage_error_line

    path = tmp_path / target
    if target == "fifo":
        os.mkfifo(path)
    else:
        path.symlink_to("/dev/null")
    code, _, err = cli(_writer_args(command, path, scripts, free_port))
    line = usage_error_line(code, err)
    folder = command in ("portrait", "timing-study")  # a link to a folder is one, followed
    says = {
        ("fifo", False): "it is a named pipe (FIFO), not a regular file",
        ("fifo", True): "it is a named pipe (FIFO), not a folder",
        ("link-to-dev-null", False): "it is a symbolic link (to /dev/null)",
        ("link-to-dev-null", True): "it is a device, not a folder",
    }[target, folder]
    assert str(path) in line and says in line, line
    # untouched, and nothing left beside it
    assert path.is_fifo() if target == "fifo" else os.readlink(path) == "/dev/null"
    assert [p.name for p in tmp_path.iterdir()] == [target]


# where a command reads a file, a named pipe waited for a writer for ever and a device was read
# to its end (/dev/zero: until the OOM killer, 23.5 GB): regular files only, within a size;
# each runs in a process of its own with a timeout and a memory limit, so that the code before
# the fix fails the test instead of hanging or filling the machine


def _reader_args(case: str, bad: Path, folder: Path, scripts: dict[str, Path]) -> list[str]:
    """The arguments of reader ``case`` that read ``bad`` (directly, or as a file of
    ``folder``, which then holds a link named as that file to it)."""
    curve, config, script = str(scripts["curve"]), str(scripts["config"]), str(scripts["real"])
    return {
        "plan curve": ["plan", str(bad), "-o", str(folder / "d.script")],
        "plan --config": ["plan", curve, "-c", str(bad), "-o", str(folder / "d.script")],
        "plan --gcode-config": ["plan", curve, "-f", "gcode", "--gcode-config", str(bad)],
        "check script": ["check", str(bad)],
        "score curve.json": ["score", str(folder)],
        "score tone.png": ["score", str(folder)],
        "pick variants.json": ["pick", str(folder), "1"],
        "send --state": [
            "send",
            script,
            "-c",
            config,
            "--host",
            "127.0.0.1",
            "--resume",
            "--state",
            str(bad),
        ],
        "portrait photo": ["portrait", str(bad), "-o", str(folder / "out")],
        # the state beside the script, as send finds it without --state
        "send's own state": [
            "send",
            str(folder / "d.script"),
            "-c",
            config,
            "--host",
            "127.0.0.1",
            "--resume",
        ],
    }[case]


#: the file of the folder a case reads in it
_IN_FOLDER = {"score curve.json": "curve.json", "score tone.png": "tone.png",
              "pick variants.json": "variants.json",
              "send's own state": "d.script.session.json"}  # fmt: skip


@pytest.mark.subprocess
@pytest.mark.parametrize("bad", ["fifo", "/dev/zero"])
@pytest.mark.parametrize(
    "case",
    ["plan curve", "plan --config", "plan --gcode-config", "check script", "score curve.json",
     "score tone.png", "pick variants.json", "send --state", "portrait photo",
     "send's own state"],
)  # fmt: skip
def test_every_reader_refuses_a_pipe_or_device_at_once(
    case: str, bad: str, tmp_path: Path, scripts: dict[str, Path], curve_dir: Path
) -> None:
    import resource
    import shutil
    import subprocess
    import sys

    if bad == "fifo":
        path = tmp_path / "fifo"
        os.mkfifo(path)
    else:
        path = Path(bad)  # only ever read, through a link where the file is one of a folder
    folder = tmp_path / "run"
    folder.mkdir()
    if case in _IN_FOLDER:
        if case == "score tone.png":
            shutil.copy(curve_dir / "curve.json", folder / "curve.json")
        if case == "send's own state":
            shutil.copy(scripts["real"], folder / "d.script")
        (folder / _IN_FOLDER[case]).symlink_to(path)
        path = folder / _IN_FOLDER[case]

    def limit_memory() -> None:  # the code before the fix read /dev/zero until this
        resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))

    done = subprocess.run(
        [sys.executable, "-m", "chitrakar", *_reader_args(case, path, folder, scripts)],
        capture_output=True,
        text=True,
        timeout=120,  # a pipe's reader waited for ever: a timeout fails the test
        preexec_fn=limit_memory,
        check=False,
    )
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1, done.stderr
    what = "a named pipe (FIFO)" if bad == "fifo" else "a device"
    assert str(path) in lines[0] and f"is {what}, not a regular file" in lines[0], lines[0]
