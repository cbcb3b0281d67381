"""cli/machine.py: the plan and plot commands' checks before the work."""

from __future__ import annotations

import io
import json
import os
from collections.abc import Callable
from pathlib import Path

import pytest
from _harness import usage_error_line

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


def test_plot_refuses_a_fifo_and_an_empty_path(
    tmp_path: Path, cli: Callable[[list[str]], tuple[int, str, str]]
) -> None:
    fifo = tmp_path / "draw.gcode"
    os.mkfifo(fifo)
    code, _, err = cli(["plot", str(fifo), "--port", "/dev/chitrakar-none"])
    line = usage_error_line(code, err)
    assert "not a regular file" in line
    code, _, err = cli(["plot", "", "--port", "/dev/chitrakar-none"])
    assert "must not be empty" in usage_error_line(code, err)
