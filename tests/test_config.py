from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from _harness import error_line, run_cli

from chitrakar.errors import ConfigError
from chitrakar.machine import config


def test_a_bare_size_in_the_configuration_is_refused_naming_the_unit() -> None:
    with pytest.raises(ConfigError, match="'150mm'"):
        config.load_config(drawing={"size": "150"})


def test_a_rate_with_a_unit_is_refused_saying_what_it_is_counted_in(tmp_path: Path) -> None:
    # lengths carry their unit; speeds and accelerations are plain numbers in m/s, m/s^2
    cases = {
        "[motion]\nspeed": "motion.speed: expected a number of m/s",
        "[motion]\nacceleration": "motion.acceleration: expected a number of m/s^2",
        '[device]\nname = "grbl-servo"\nspeed': "device.speed: expected a number of m/s",
    }
    for head, message in cases.items():
        path = tmp_path / "speed.toml"
        path.write_text(f'{head} = "100mm/s"\n')
        with pytest.raises(ConfigError, match=re.escape(message)):
            config.load_config(path)


def test_a_quoted_number_is_said_to_be_quoted(tmp_path: Path) -> None:
    path = tmp_path / "quoted.toml"
    path.write_text('[motion]\nacceleration = "0.5"\n')
    with pytest.raises(
        ConfigError, match=re.escape("motion.acceleration: write the number without quotes: 0.5")
    ):
        config.load_config(path)


def test_paper_sizes_and_orientation() -> None:
    a4 = config.parse_paper("a4")
    assert (a4.width, a4.height) == pytest.approx((0.21, 0.297)) and a4.orientation == "portrait"
    a4l = config.parse_paper("A4", "landscape")
    assert (a4l.width, a4l.height) == pytest.approx((0.297, 0.21))
    letter = config.parse_paper("letter")
    assert (letter.width, letter.height) == pytest.approx((0.2159, 0.2794))
    custom = config.parse_paper("300x200mm")  # as written: landscape
    assert (custom.width, custom.height, custom.orientation) == (0.3, 0.2, "landscape")
    assert config.parse_paper("300x200mm", "portrait").width == 0.2
    with pytest.raises(ConfigError, match="no unit"):
        config.parse_paper("300x200")
    with pytest.raises(ConfigError, match="a4"):
        config.parse_paper("b17")
    with pytest.raises(ConfigError, match="orientation"):
        config.parse_paper("a4", "sideways")


def test_device_presets() -> None:
    names = set(config.device_presets())
    assert {"ur5", "axidraw-v3", "axidraw-v3-a3", "axidraw-se-a3", "grbl-servo", "grbl-z"} <= names
    assert "hp7475a" in names
    robot = config.load_config()
    assert robot.device.name == "ur5" and not robot.device.is_plotter
    assert (robot.sheet.width, robot.sheet.height) == (0.5, 1.0)  # the robot keeps its sheet
    for name in names - {"ur5"}:
        c = config.load_config(device={"name": name})
        d = c.device
        assert d.is_plotter and d.speed > 0 and d.acceleration > 0 and d.formats
        # a plotter's sheet is its paper: A4 portrait by default, origin at its corner
        assert (c.sheet.width, c.sheet.height) == pytest.approx((0.21, 0.297))
        assert c.sheet.origin == (0.0, 0.0, 0.0)
    v3 = config.load_config(device={"name": "axidraw-v3"}).device
    assert v3.area == pytest.approx((0.3, 0.218)) and v3.rotate
    a3 = config.load_config(device={"name": "axidraw-v3-a3"}, paper={"size": "a3"})
    assert (a3.sheet.width, a3.sheet.height) == pytest.approx((0.297, 0.42))


def test_device_overrides_from_a_file(tmp_path: Path) -> None:
    f = tmp_path / "plotter.toml"
    f.write_text('[device]\nname = "grbl-z"\nspeed = 0.08\narea = ["600mm", "400mm"]\n')
    c = config.load_config(f)
    assert c.device.name == "grbl-z" and c.device.speed == 0.08
    assert c.device.area == pytest.approx((0.6, 0.4))
    assert c.device.acceleration == 0.5  # the preset's
    f.write_text('[device]\nname = "plotomatic"\n')
    with pytest.raises(ConfigError, match="unknown device 'plotomatic'"):
        config.load_config(f)
    f.write_text("[device]\nspeeed = 1\n")
    with pytest.raises(ConfigError, match="unknown key"):
        config.load_config(f)
    f.write_text('[device]\nname = "grbl-z"\narea = [600, 400]\n')
    with pytest.raises(ConfigError, match="no unit"):
        config.load_config(f)
    f.write_text('[device]\nname = "grbl-z"\narea = "600mm"\n')
    with pytest.raises(ConfigError, match=r"expected \[x, y\]"):
        config.load_config(f)


def test_the_long_side_may_lie_along_the_papers_long_side() -> None:
    # 260 x 130 mm fits A4 landscape (297 x 210 with 10 mm margins); only placing checks it
    c = config.load_config(
        device={"name": "grbl-servo"},
        paper={"size": "a4", "orientation": "landscape"},
        drawing={"size": "260mm", "margin": "10mm"},
    )
    assert c.drawing.size == pytest.approx(0.26)
    with pytest.raises(ConfigError, match="280 mm does not fit the 297 x 210 mm paper"):
        config.load_config(
            device={"name": "grbl-servo"},
            paper={"size": "a4", "orientation": "landscape"},
            drawing={"size": "280mm", "margin": "10mm"},
        )


def test_packaged_defaults_are_the_papers_setup() -> None:
    c = config.load_config()
    assert (c.sheet.width, c.sheet.height) == (0.5, 1.0)  # 50 x 100 cm
    assert c.drawing.size == pytest.approx(0.15)  # 150 mm portrait
    assert c.robot.model == "ur5" and c.robot.max_moves == 1000
    assert np.allclose(c.sheet.axes, np.eye(3))


def test_user_file_overrides_and_validation(tmp_path: Path) -> None:
    f = tmp_path / "my.toml"
    f.write_text(
        '[drawing]\nsize = "100mm"\n[sheet]\nx_axis = [0, 1, 0]\n[robot]\nhost = "10.0.0.2"\n'
    )
    c = config.load_config(f)
    assert c.drawing.size == pytest.approx(0.1) and c.robot.host == "10.0.0.2"
    assert np.allclose(c.sheet.axes[1], [-1, 0, 0])  # y axis = z x x_axis
    assert c.motion.speed == 0.25  # untouched keys keep their defaults
    cases = {
        "[drawing]\nsize = '1000mm'\n": "does not fit",
        "[colour]\nx = 1\n": "unknown section",
        "[motion]\nsped = 1\n": "unknown key",
        "[motion]\nspeed = -1\n": "motion.speed must be from",
        "[robot]\nmodel = 'kuka'\n": "not supported",
        "[sheet\n": "not valid TOML",
        "[sheet]\nx_axis = [0, 0, 1]\n": "vertical",
    }
    for text, message in cases.items():
        f.write_text(text)
        with pytest.raises(ConfigError, match=message):
            config.load_config(f)
    with pytest.raises(ConfigError, match="no such"):
        config.load_config(tmp_path / "missing.toml")


# hostile inputs (from the hostile passes)


def test_plan_refuses_configuration_beyond_the_limits(
    scripts: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    fast = scripts["dir"] / "fast.toml"
    fast.write_text("[motion]\njoint_speed = 1e6\n")
    target = scripts["dir"] / "fast.script"
    code, _, err = run_cli(
        ["plan", str(scripts["curve"]), "-c", str(fast), "-o", str(target)], capsys
    )
    assert code == 2 and "motion.joint_speed" in error_line(err)
    assert not target.exists()


CONFIG_CASES = {
    "[drawing]\nmargin = '-1mm'\n": "drawing.margin",
    "[drawing]\nmin_step = '-0.1mm'\n": "drawing.min_step",
    "[drawing]\ntolerance = -0.001\n": "drawing.tolerance",
    "[drawing]\nsize = '1e-9mm'\n": "drawing.size",
    "[drawing]\nposition = 'left'\n": "drawing.position",
    "[drawing]\nposition = ['600mm', '500mm']\n": "drawing.position",
    "[motion]\nspeed = 50\n": "motion.speed",
    "[motion]\nspeed = 'fast'\n": "motion.speed",
    "[motion]\nacceleration = 0\n": "motion.acceleration",
    "[motion]\nacceleration = nan\n": "motion.acceleration",
    "[motion]\ncornering = '-0.2mm'\n": "motion.cornering",
    "[motion]\nblend = '-1mm'\n": "motion.blend",
    "[motion]\npen_up = 0\n": "motion.pen_up",
    "[motion]\npen_up = 1\n": "motion.pen_up",
    "[motion]\napproach_speed = 0\n": "motion.approach_speed",
    "[motion]\ntravel_speed = 2\n": "motion.travel_speed",
    "[motion]\njoint_speed = 1e6\n": "motion.joint_speed",
    "[tool]\ntcp = [0, 0, 0.15]\n": "tool.tcp",
    "[tool]\ntcp = [0, 0, inf, 0, 0, 0]\n": "tool.tcp",
    "[tool]\norientation = ['down', 0, 0]\n": "tool.orientation",
    "[sheet]\nx_axis = [0, 0, 0]\n": "sheet.x_axis",
    "[sheet]\nwidth = '-5mm'\n": "sheet.width",
    "[sheet]\norigin = [0, 0]\n": "sheet.origin",
    "[robot]\nmax_moves = 1e9\n": "robot.max_moves",
    "[robot]\nmax_moves = 5\n": "robot.max_moves",
    "[robot]\nport = 70000\n": "robot.port",
    "[robot]\nport = 3.5\n": "robot.port",
    "[robot]\ndashboard_port = 0\n": "robot.dashboard_port",
    "[robot]\nhost = 5\n": "robot.host",
}


@pytest.mark.parametrize("text", list(CONFIG_CASES))
def test_every_config_key_is_validated_by_name(text: str, tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        config.load_config(path)
    assert CONFIG_CASES[text] in str(info.value) and "\n" not in str(info.value)


def test_unknown_override_keys_are_named() -> None:
    with pytest.raises(ConfigError, match=r"unknown key\(s\) in \[motion\]: \['sped'\]"):
        config.load_config(motion={"sped": 0.1})
    with pytest.raises(ConfigError, match="unknown configuration section 'colour'"):
        config.load_config(colour={"x": 1})


def test_a_pen_lift_must_clear_the_paper(tmp_path: Path) -> None:
    # a lift of a tenth of a micrometre drags the pen (and makes a "dry run" draw): at least
    # 0.5 mm (docs/decisions.md), a whole number of them as usual
    path = tmp_path / "low.toml"
    for low in ("0.0001mm", "0.4mm", "1e-9m"):
        path.write_text(f'[motion]\npen_up = "{low}"\n')
        with pytest.raises(ConfigError, match=r"motion.pen_up must be from 0.5 to 100 mm"):
            config.load_config(path)
    path.write_text('[motion]\npen_up = "0.5mm"\n')
    assert config.load_config(path).motion.pen_up == pytest.approx(0.0005)


# the Studio's GRBL plotter ([plotter], issue 28)


def test_the_plotter_section_names_a_port_a_baud_rate_and_a_gcode_plotter(tmp_path: Path) -> None:
    assert config.load_config().plotter == config.PlotterPort()  # none by default
    assert not config.load_config().plotter.configured
    path = tmp_path / "plotter.toml"
    path.write_text(
        '[plotter]\nport = "socket://127.0.0.1:2323"\nbaud = 250000\ndevice = "grbl-z"\n'
    )
    plotter = config.load_config(path).plotter
    assert (plotter.port, plotter.baud, plotter.device) == (
        "socket://127.0.0.1:2323",
        250000,
        "grbl-z",
    )
    assert plotter.configured and plotter.timeout == 5.0
    for port in ("/dev/ttyUSB0", "COM3", "rfc2217://plotter.local:4000", "socket://[::1]:23"):
        assert config.load_config(plotter={"port": port}).plotter.port == port


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"port": 3}, "plotter.port: expected a serial port as a string"),
        ({"port": "http://plotter/"}, "pyserial opens no http:// URL"),
        ({"port": "socket://plotter"}, "is not socket://HOST:PORT"),
        ({"port": "socket://plotter:0"}, "is not socket://HOST:PORT"),
        ({"port": "/dev/tty\nUSB0"}, "not a serial port name or URL"),
        ({"baud": 0}, "plotter.baud must be from 50 to 4000000"),
        ({"baud": "115200"}, "plotter.baud: expected a whole number"),
        ({"device": "ur5"}, "plotter.device: 'ur5' is not a G-code plotter; one of grbl-servo"),
        ({"device": "axidraw-v3"}, "not a G-code plotter"),
        ({"timeout": 0}, "plotter.timeout must be from 0.1 to 120 s"),
        ({"timeout": "5s"}, "plotter.timeout: expected a number of s"),
    ],
)
def test_a_bad_plotter_value_is_refused_by_name(values: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=re.escape(message)):
        config.load_config(plotter=values)


def test_an_unknown_plotter_key_is_named(tmp_path: Path) -> None:
    path = tmp_path / "plotter.toml"
    path.write_text('[plotter]\nserial = "/dev/ttyUSB0"\n')
    with pytest.raises(ConfigError, match=re.escape("unknown key(s) in [plotter]: ['serial']")):
        config.load_config(path)
