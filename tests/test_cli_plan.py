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


def test_check_says_in_one_line_that_a_plotter_file_or_a_photo_is_no_urscript(
    curve_json: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # it listed 20 "statement outside a def ... end program" lines and a count
    from PIL import Image

    files = {}
    for fmt in ("gcode", "svg", "hpgl"):
        files[fmt] = tmp_path / f"draw.{fmt}"
        code, _, err = run(["plan", str(curve_json), "-f", fmt, "-o", str(files[fmt])], capsys)
        assert code == 0, err
    files["jpeg"] = tmp_path / "photo.jpg"
    Image.new("RGB", (64, 48), (120, 90, 60)).save(files["jpeg"])
    files["curve"] = curve_json
    files["text"] = tmp_path / "notes.txt"
    files["text"].write_text("a shopping list\nmilk\neggs\n")
    looks = {
        "gcode": "G-code (chitrakar plot draws G-code",
        "svg": "an SVG drawing",
        "hpgl": "HPGL",
        "jpeg": "a JPEG image",
        "curve": f"a chitrakar curve.json (plan it first: chitrakar plan {curve_json} ",
        "text": "text with no def ... end program in it",
    }
    for kind, path in files.items():
        code, out, err = run(["check", str(path)], capsys)
        assert code == 2 and out == "", (kind, err)
        assert err.count("\n") == 1, (kind, err)
        assert err.startswith(f"chitrakar: error: {path}: not a URScript program: it looks like ")
        assert looks[kind] in err, (kind, err)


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


# issue 30: the size and pen the curve was made for, --fit, plan DIR, the speeds


def _curve_made_for(source: Path, folder: Path, drawing: dict[str, Any] | None) -> Path:
    """A copy of the curve file ``source`` recording ``drawing`` (None: no record)."""
    doc = json.loads(source.read_text())
    doc.pop("drawing", None)
    if drawing is not None:
        doc["drawing"] = drawing
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "curve.json").write_text(json.dumps(doc))
    return folder / "curve.json"


def _svg_line_mm(svg: Path) -> tuple[float, float]:
    """The width and height of the SVG's line, mm (as vpype reads it)."""
    import vpype as vp

    doc = vp.read_svg(str(svg), quantization=0.01)[0]
    x0, y0, x1, y1 = doc.bounds()
    mm = vp.convert_length("1mm")
    return (x1 - x0) / mm, (y1 - y0) / mm


def test_plan_takes_the_size_and_pen_the_curve_was_made_for(
    curve_json: Path, tmp_path: Path, cli: Callable[[list[str]], tuple[int, str, str]]
) -> None:
    curve = _curve_made_for(curve_json, tmp_path / "c", {"size_mm": 100.0, "pen_mm": 0.3})
    svg = tmp_path / "d.svg"
    code, _, err = cli(["plan", str(curve), "-f", "svg", "-o", str(svg)])
    assert code == 0, err
    assert "size 100 mm (the curve's own), pen 0.3 mm (the curve's own)" in err
    assert 'stroke-width="0.3mm"' in svg.read_text()
    made_for = _svg_line_mm(svg)
    # told otherwise: the flags win, and say so
    code, _, err = cli(["plan", str(curve), "-f", "svg", "-s", "150mm", "--pen", "0.5mm",
                        "-o", str(svg)])  # fmt: skip
    assert code == 0, err
    assert "size 150 mm (--size), pen 0.5 mm (--pen)" in err
    assert 'stroke-width="0.5mm"' in svg.read_text()
    assert _svg_line_mm(svg) == pytest.approx(tuple(v * 1.5 for v in made_for), rel=1e-3)
    # a configuration file that sets a size is told too; the pen stays the curve's
    cfg = tmp_path / "booth.toml"
    cfg.write_text('[drawing]\nsize = "120mm"\n')
    code, _, err = cli(["plan", str(curve), "-c", str(cfg), "-f", "svg", "-o", str(svg)])
    assert code == 0, err
    assert f"size 120 mm (from {cfg}), pen 0.3 mm (the curve's own)" in err
    # a curve that records none: the configuration's defaults, said as such
    bare = _curve_made_for(curve_json, tmp_path / "bare", None)
    code, _, err = cli(["plan", str(bare), "-f", "svg", "-o", str(svg)])
    assert code == 0, err
    assert "size 150 mm (the default: the curve records none)" in err


def test_plan_fit_fills_the_paper_and_a_refusal_gives_the_largest_size(
    curve_json: Path, tmp_path: Path, cli: Callable[[list[str]], tuple[int, str, str]]
) -> None:
    import re

    svg = tmp_path / "d.svg"
    a5 = ["plan", str(curve_json), "-f", "svg", "-p", "a5", "-m", "35mm", "-o", str(svg)]
    code, _, err = cli(a5)
    line = usage_error_line(code, err)
    found = re.search(r"does not fit the a5 portrait .* margin: ([0-9.]+) mm at most there", line)
    assert found and line.endswith("--fit fills the page inside the margin"), line
    assert "150 mm is the size the curve was made for" in line
    code, _, err = cli([*a5, "-s", f"{found.group(1)}mm"])  # the largest that fits does
    assert code == 0, err
    code, _, err = cli([*a5, "--fit"])
    assert code == 0, err
    width, height = _svg_line_mm(svg)
    room = (148 - 70, 210 - 70)
    assert width <= room[0] + 0.1 and height <= room[1] + 0.1
    assert min(room[0] - width, room[1] - height) <= 0.1  # fills the margins to 0.1 mm
    assert f"the line {width:.1f} x {height:.1f} mm" in err and "(--fit)" in err
    code, _, err = cli([*a5, "--fit", "-s", "100mm"])
    assert "give a size or fit, not both" in usage_error_line(code, err)


def test_plan_reads_a_portraits_folder(
    curve_json: Path, tmp_path: Path, cli: Callable[[list[str]], tuple[int, str, str]]
) -> None:
    folder = tmp_path / "me"
    single = _curve_made_for(curve_json, folder, {"size_mm": 120.0, "pen_mm": 0.5})
    svg = tmp_path / "d.svg"
    code, _, err = cli(["plan", str(folder), "-f", "svg", "-o", str(svg)])
    assert code == 0, err
    assert err.startswith(f"{single}: size 120 mm")
    chosen = _curve_made_for(curve_json, folder / "chosen", {"size_mm": 110.0, "pen_mm": 0.5})
    code, _, err = cli(["plan", str(folder), "-f", "svg", "-o", str(svg)])
    assert code == 0, err
    assert err.startswith(f"{chosen}: size 110 mm")  # the variant pick chose comes first
    empty = tmp_path / "empty"
    empty.mkdir()
    code, _, err = cli(["plan", str(empty), "-f", "svg", "-o", str(svg)])
    line = usage_error_line(code, err)
    assert str(empty / "chosen" / "curve.json") in line and str(empty / "curve.json") in line


def test_plan_speeds_change_the_time_the_feeds_and_the_robots_speeds(
    curve_json: Path, tmp_path: Path, cli: Callable[[list[str]], tuple[int, str, str]]
) -> None:
    import re

    def planned(out: str) -> float:
        found = re.search(r"planned ([0-9.]+) (min|s)", out)
        assert found, out
        return float(found.group(1)) * (60 if found.group(2) == "min" else 1)

    gcode = tmp_path / "d.gcode"
    base = ["plan", str(curve_json), "-f", "gcode", "-o", str(gcode)]
    code, out, err = cli(base)
    assert code == 0, err
    default_time, default_text = planned(out), gcode.read_text()
    code, out, err = cli([*base, "--speed-down", "1500mm/min", "--accel", "250mm/s^2",
                          "--speed-up", "80mm/s"])  # fmt: skip
    assert code == 0, err
    assert "pen down 25 mm/s, pen up 80 mm/s, 250 mm/s^2" in err
    assert "look-ahead at 25 mm/s, 250 mm/s^2" in out and planned(out) > 1.2 * default_time
    text = gcode.read_text()
    feeds = [float(f) for f in re.findall(r"^G1 X\S+ Y\S+ F([0-9.]+)$", text, re.MULTILINE)]
    assert max(feeds) <= 1500 and text != default_text
    assert "$120=$121=250" in text and "pen-up moves (G0) planned at 80 mm/s" in text
    # the robot: the URScript's speeds, within its limits
    script = tmp_path / "d.script"
    robot = ["plan", str(curve_json), "-o", str(script)]
    code, out, err = cli([*robot, "--speed-down", "100mm/s", "--speed-up", "150mm/s"])
    assert code == 0, err
    text = script.read_text()
    speeds = [float(v) for v in re.findall(r"movep\(.*v=([0-9.]+)", text)]
    assert max(speeds) <= 0.1 and "v=0.1500)  # above the start" in text
    for flag, value, says in (
        ("--speed-down", "2m/s", "--speed-down: motion.speed must be from 0.001 to 1 m/s"),
        ("--accel", "6m/s^2", "--accel: motion.acceleration must be more than 0 and at most 5"),
        ("--speed-down", "50", "--speed-down: 50 has no unit; write one, e.g. '50mm/s'"),
        ("--accel", "500mm/s", "--accel: cannot read '500mm/s' as an acceleration"),
    ):
        code, _, err = cli([*robot, flag, value])
        assert says in usage_error_line(code, err), (flag, value)
    code, _, err = cli([*base, "--speed-down", "3m/s"])
    assert "--speed-down: device.speed must be more than 0 and at most 2 m/s" in usage_error_line(
        code, err
    )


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
