"""cli/plan.py: the plan and check commands, for the robot and the plotters, and their checks
before the work."""

from __future__ import annotations

import io
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from _harness import run_cli as run
from _harness import usage_error_line


@pytest.mark.slow
def test_plan_urscript_and_check(
    curve_json: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    script = tmp_path / "draw.script"
    code, out, err = run(["plan", str(curve_json), "-o", str(script)], capsys)
    assert code == 0, err
    assert "planned" in out and "stop-and-go" in out and "IK: shoulder" in out
    text = script.read_text()
    assert text.startswith("def chitrakar_001():") and text.count("movep(") > 2500
    code, out, _ = run(["check", str(script)], capsys)
    assert code == 0 and "ok (3 programs)" in out
    broken = tmp_path / "broken.script"
    broken.write_text(text.replace("end\n", "", 1))
    code, _, err = run(["check", str(broken)], capsys)
    assert code == 2 and "problem" in err


@pytest.mark.parametrize("fmt", ["svg", "gcode", "hpgl"])
def test_plan_plotter_formats(
    curve_json: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], fmt: str
) -> None:
    target = tmp_path / f"draw.{fmt}"
    code, out, err = run(["plan", str(curve_json), "-f", fmt, "-o", str(target)], capsys)
    assert code == 0, err
    assert target.stat().st_size > 10_000
    # drawn by that format's plotter on A4 portrait, with its own time
    device = {"svg": "AxiDraw V3", "gcode": "GRBL pen plotter", "hpgl": "HP 7475A"}[fmt]
    assert out.startswith(device) and "a4 portrait (210 x 297 mm)" in out and "planned" in out


def test_plan_gcode_time_is_the_plotters(
    curve_json: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import re

    target = tmp_path / "draw.gcode"
    code, out, err = run(["plan", str(curve_json), "-f", "gcode", "-o", str(target)], capsys)
    assert code == 0, err
    text = target.read_text()
    printed = re.search(r"planned ([0-9.]+) (min|s)", out)
    header = re.search(r"^; planned ([0-9.]+) s", text, re.MULTILINE)
    assert printed and header
    seconds = float(printed.group(1)) * (60 if printed.group(2) == "min" else 1)
    assert seconds == pytest.approx(float(header.group(1)), abs=3.1)  # printed to 0.1 min
    feeds = {float(f) for f in re.findall(r"^G1 X\S+ Y\S+ F([0-9.]+)$", text, re.MULTILINE)}
    assert len(feeds) > 50 and max(feeds) <= 3000  # planned per segment, GRBL's 50 mm/s
    faster = tmp_path / "fast.toml"
    faster.write_text('[device]\nname = "grbl-servo"\nacceleration = 2.0\n')
    code, out2, err = run(
        ["plan", str(curve_json), "-c", str(faster), "-f", "gcode", "-o", str(target)], capsys
    )
    assert code == 0, err
    assert target.read_text() != text and out2 != out  # the limits change the file and the time


def test_plan_to_stdout_from_stdin(
    curve_json: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import io

    monkeypatch.setattr("sys.stdin", io.StringIO(curve_json.read_text()))
    code, out, err = run(["plan", "-", "-f", "gcode", "-o", "-"], capsys)
    assert code == 0, err
    assert out.startswith("; chitrakar") and out.rstrip().endswith("M2")
    assert "planned" in err and "standard output" in err  # the summary goes to stderr
    monkeypatch.setattr("sys.stdin", io.StringIO(curve_json.read_text()))
    code, out, err = run(["plan", "-", "-f", "svg", "-o", "-", "-q"], capsys)
    assert code == 0 and out.startswith("<?xml") and err == ""


@pytest.mark.subprocess
def test_plan_svg_through_a_pipe_into_vpype(curve_json: Path) -> None:
    import subprocess
    import sys

    chitrakar = [sys.executable, "-m", "chitrakar", "plan", str(curve_json), "-f", "svg", "-o", "-"]
    made = subprocess.run(chitrakar, capture_output=True, timeout=120, check=True)
    vpype = Path(sys.executable).with_name("vpype")
    stat = subprocess.run(
        [str(vpype), "read", "-", "stat"], input=made.stdout, capture_output=True, timeout=120
    )
    assert stat.returncode == 0, stat.stderr
    assert "Path count: 1" in stat.stdout.decode()


def test_plan_refusals(
    curve_json: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    target = tmp_path / "x.gcode"
    cases = {
        ("-f", "gcode", "--dry-run"): "for the robot",
        ("-f", "gcode", "--size", "150"): "150 has no unit; write one, e.g. '150mm'",
        ("-f", "gcode", "--paper", "a3x"): "cannot read 'a3x'",
        ("--device", "axidraw-v3", "-f", "gcode"): "AxiDraw V3 takes svg, not gcode",
        ("-f", "gcode", "--size", "280mm", "--margin", "5mm"): "does not fit the a4 portrait",
        ("-f", "hpgl", "--paper", "300x200mm"): "takes the papers",
    }
    for extra, message in cases.items():
        code, _, err = run(["plan", str(curve_json), "-o", str(target), *extra], capsys)
        assert code == 2 and message in err and err.count("\n") == 1, (extra, err)
        assert not target.exists()


def test_plan_errors(curve_json: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    far = tmp_path / "far.toml"
    far.write_text("[sheet]\norigin = [1.5, -0.5, 0.0]\n")
    code, _, err = run(["plan", str(curve_json), "-c", str(far), "-o", str(tmp_path / "x")], capsys)
    assert code == 2 and "point 0 at" in err and "out of reach" in err
    assert not (tmp_path / "x").exists()
    (tmp_path / "bad.json").write_text("{}")
    code, _, err = run(["plan", str(tmp_path / "bad.json")], capsys)
    assert code == 2 and "not a chitrakar curve" in err
    code, _, err = run(["plan", str(curve_json), "--size", "2m"], capsys)
    assert code == 2 and "does not fit" in err


# hostile inputs (from the hostile passes)


def test_plan_sizes_and_files_are_checked(
    curve_dir: Path, tmp_path: Path, cli: Callable[[list[str]], tuple[int, str, str]]
) -> None:
    curve = str(curve_dir / "curve.json")
    for size, says in (("1e-9mm", "drawing.size must be from"), ("5mm", "must be at least 10 mm")):
        tiny = ["plan", curve, "-f", "svg", "-s", size, "-o", str(tmp_path / "x.svg")]
        code, _, err = cli(tiny)
        assert says in usage_error_line(code, err)
    (tmp_path / "bad.toml").write_text("garbage [[[")
    for config, says in (("bad.toml", "not valid TOML"), ("none.toml", "no such file")):
        args = ["plan", curve, "-f", "gcode", "--gcode-config", str(tmp_path / config)]
        code, _, err = cli([*args, "-o", str(tmp_path / "d.gcode")])
        assert says in usage_error_line(code, err)
    (tmp_path / "a-file").write_text("")
    for target in (tmp_path / "a-file" / "draw.svg", Path("/proc/draw.svg"), tmp_path):
        code, _, err = cli(["plan", curve, "-f", "svg", "-o", str(target)])
        usage_error_line(code, err)
    assert not (tmp_path / "x.svg").exists()


def test_plan_dash_is_stdin_or_stdout_and_any_other_path_is_checked(
    curve_dir: Path,
    tmp_path: Path,
    cli: Callable[[list[str]], tuple[int, str, str]],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    curve = curve_dir / "curve.json"
    # '-' is standard input, read with the same checks of the curve as a file
    damaged = {**json.loads(curve.read_text()), "vertices": [[1, 2], [3, 4]]}
    monkeypatch.setattr("sys.stdin", io.StringIO(json.dumps(damaged)))
    code, out, err = cli(["plan", "-", "-f", "svg", "-o", "-"])
    assert "standard input: a closed curve needs at least 3" in usage_error_line(code, err)
    assert out == ""
    # '-o -' is standard output: no file, not even where nothing can be written (/proc),
    # while the default file there is refused before the work
    monkeypatch.chdir("/proc")
    monkeypatch.setattr("sys.stdin", io.StringIO(curve.read_text()))
    code, out, err = cli(["plan", "-", "-f", "svg", "-o", "-"])
    assert code == 0, err
    assert out.startswith("<?xml") and "standard output" in err
    code, _, err = cli(["plan", str(curve), "-f", "svg"])
    assert "cannot write into" in usage_error_line(code, err)
    monkeypatch.chdir(tmp_path)
    # an empty path is not the current folder; any other path is checked
    for args in (["plan", "", "-f", "svg"], ["plan", str(curve), "-f", "svg", "-o", ""]):
        code, _, err = cli(args)
        assert "must not be empty" in usage_error_line(code, err)
    (tmp_path / "a-file").write_text("")
    monkeypatch.setattr("sys.stdin", io.StringIO(curve.read_text()))
    target = tmp_path / "a-file" / "d.svg"
    code, _, err = cli(["plan", "-", "-f", "svg", "-o", str(target)])
    assert "cannot write into" in usage_error_line(code, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]


def test_plan_checks_the_gcode_profile_before_the_work(
    curve_dir: Path, tmp_path: Path, cli: Callable[[list[str]], tuple[int, str, str]]
) -> None:
    from importlib import resources

    curve = str(curve_dir / "curve.json")
    target = tmp_path / "d.gcode"
    # a copy of a packaged profile (vpype-gcode's format, vertical_flip = true) is accepted
    packaged = resources.files("chitrakar.data").joinpath("plotters.toml").read_text()
    mine = tmp_path / "mine.toml"
    mine.write_text(packaged.replace("[gwrite.grbl_servo]", "[gwrite.mine]"))
    args = ["plan", curve, "-f", "gcode", "--gcode-config", str(mine), "--gcode-profile", "mine"]
    code, _, err = cli([*args, "-o", str(target)])
    assert code == 0, err
    assert "M3 S90" in target.read_text()
    # plotted without the file that defines its profile: the error says which it names
    code, _, err = cli(["plot", str(target), "--port", "/dev/chitrakar-none"])
    assert code == 2 and "names the G-code profile 'mine'" in err and "--gcode-config" in err
    target.unlink()
    # a profile writing what plot refuses ($H homing in its start) writes no file
    homing = tmp_path / "homing.toml"
    homing.write_text(
        packaged.replace("[gwrite.grbl_servo]", "[gwrite.homing]").replace(
            "G21\\nG90", "$H\\nG21\\nG90", 1
        )
    )
    assert "$H" in homing.read_text()
    code, _, err = cli(
        ["plan", curve, "-f", "gcode", "--gcode-config", str(homing), "--gcode-profile", "homing",
         "-o", str(target)])  # fmt: skip
    assert code == 2 and "writes what `chitrakar plot` refuses" in err and "$H" in err
    assert not target.exists()
    # a drawing too large for A4 fails only in the work: each error here shows it came first
    too_large = ["--size", "280mm", "--margin", "5mm", "-o", str(target)]
    cases = {
        "[gwrite.mine]\nsegment = 5\n": "must be a table of text templates",
        "[gwrite.mine]\nflip = [1]\n": "must be a table of text templates",
        '[gwrite.mine]\nunit = "in"\n': "only unit = 'mm'",
        '[gwrite.other]\nsegment = "G1"\n': "unknown G-code profile 'mine'",
    }
    for text, says in cases.items():
        mine.write_text(text)
        code, _, err = cli([*args, *too_large])
        assert says in usage_error_line(code, err), text
    code, _, err = cli(["plan", curve, "-f", "gcode", "--gcode-profile", "nope", *too_large])
    assert "unknown G-code profile 'nope'" in usage_error_line(code, err)
    assert not target.exists()


@pytest.mark.subprocess
def test_plan_to_a_closed_or_gone_standard_output_is_one_line(curve_json: Path) -> None:
    import os
    import subprocess
    import sys

    def plan(**streams: Any) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "chitrakar", "plan", str(curve_json), "-f", "svg", "-o", "-"],
            stderr=subprocess.PIPE, text=True, timeout=120, check=False, **streams,
        )  # fmt: skip

    # closed (`>&-`): refused with the options, before the work
    done = plan(preexec_fn=lambda: os.close(1))
    assert "standard output is closed" in usage_error_line(done.returncode, done.stderr)
    # a pipe whose reader has gone: the write fails, as one line, not at the interpreter's exit
    reader, writer = os.pipe()
    os.close(reader)
    try:
        done = plan(stdout=writer)
    finally:
        os.close(writer)
    line = usage_error_line(done.returncode, done.stderr)
    assert "cannot write to standard output: Broken pipe" in line


def test_plan_never_echoes_binary_standard_input(
    curve_json: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    doc = json.loads(curve_json.read_text())
    for data in (
        bytes(range(256)) * 4,  # not JSON at all
        b"\xff\xfe" + json.dumps(doc).encode(),  # not UTF-8
        json.dumps({**doc, "width": "\x1b[2J\u202e\x9b"}).encode(),  # control characters
        json.dumps({**doc, "version": "\x1b]0;title\x07"}).encode(),
    ):
        monkeypatch.setattr("sys.stdin", io.TextIOWrapper(io.BytesIO(data)))
        code, _, err = run(["plan", "-", "-f", "svg", "-o", str(tmp_path / "d.svg")], capsys)
        line = usage_error_line(code, err)
        assert line.isascii() and line.isprintable(), line
    assert not (tmp_path / "d.svg").exists()
