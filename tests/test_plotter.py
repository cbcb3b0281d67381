from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from chitrakar.errors import ConfigError, ReachabilityError
from chitrakar.machine import config, plotter
from chitrakar.machine.plan import plan_motion


@pytest.fixture(scope="module")
def square() -> tuple[np.ndarray, config.Sheet]:
    sheet = config.load_config().sheet
    xy = np.array([[0.2, 0.4], [0.3, 0.4], [0.3, 0.5], [0.2, 0.5]])
    return xy, sheet


def _star(n: int = 300, seed: int = 0) -> np.ndarray:
    """A simple closed curve (star-shaped: one vertex per angle), metres around (0.1, 0.15)."""
    rng = np.random.default_rng(seed)
    angle = np.sort(rng.uniform(0, 2 * np.pi, n))
    radius = 0.05 * (1 + 0.3 * rng.uniform(-1, 1, n))
    return np.column_stack([0.1 + radius * np.cos(angle), 0.15 + radius * np.sin(angle)])


def test_svg_in_millimetres(square: tuple[np.ndarray, config.Sheet], tmp_path: Path) -> None:
    import vpype as vp

    xy, sheet = square
    text = plotter.svg_text(xy, sheet)
    assert 'width="500mm"' in text and 'height="1000mm"' in text and "viewBox" in text
    path = tmp_path / "draw.svg"
    path.write_text(text)
    doc = vp.read_svg(str(path), quantization=0.01)[0]
    assert len(doc) == 1  # one line, no frame
    x0, y0, x1, y1 = (v / vp.convert_length("1mm") for v in doc.bounds())
    assert (x0, x1) == pytest.approx((200, 300), abs=0.01)
    assert (y0, y1) == pytest.approx((500, 600), abs=0.01)  # y down from the top of the sheet


def _gcode_moves(text: str) -> tuple[np.ndarray, np.ndarray]:
    moves = re.findall(r"^G1 X([-0-9.]+) Y([-0-9.]+) F([0-9.]+)$", text, re.MULTILINE)
    data = np.array(moves, float)
    return data[:, :2], data[:, 2]


@pytest.mark.parametrize("profile, down", [("grbl_servo", "M3 S90"), ("grbl_z", "G1 Z0")])
def test_gcode_carries_the_planned_feed_of_each_segment(profile: str, down: str) -> None:
    xy = _star()
    plan = plan_motion(xy, speed=0.05, acceleration=0.5, cornering=1e-5)
    text = plotter.gcode_text(plan, profile=profile, header="planned by a test\nsecond line")
    assert text.startswith("; planned by a test\n; second line\n")
    assert "G21" in text and down in text
    start = re.search(r"^G0 X([-0-9.]+) Y([-0-9.]+)$", text, re.MULTILINE)
    assert start is not None
    assert tuple(map(float, start.groups())) == pytest.approx(tuple(xy[0] * 1000), abs=5e-4)
    points, feeds = _gcode_moves(text)
    # the whole closed line, in mm, y up, ending where it started
    assert np.allclose(points, plan.path[1:] * 1000, atol=5e-4)
    assert np.allclose(points[-1], xy[0] * 1000, atol=5e-4)
    # each feed is the planned peak speed of its segment (mm/min), never above the limit
    assert np.allclose(feeds, plan.peak * 60_000, atol=0.5)
    assert feeds.max() <= 0.05 * 60_000 + 0.5
    assert len(np.unique(feeds)) > 10  # not one constant feed
    # pen down once, up once: one line
    assert text.count(down) == 1


def test_gcode_profile_errors(tmp_path: Path) -> None:
    plan = plan_motion(_star(20), speed=0.05, acceleration=0.5, cornering=1e-5)
    with pytest.raises(ConfigError, match="unknown G-code profile"):
        plotter.gcode_text(plan, profile="marlin9000")
    mine = tmp_path / "mine.toml"
    mine.write_text('[gwrite.mine]\nsegment = "G1 X{x:.2f} Y{y:.2f} E{extrude}\\n"\n')
    with pytest.raises(ConfigError, match=r"uses 'extrude'"):
        plotter.gcode_text(plan, profile="mine", profiles=mine)
    for template in ("G1 X{x[0]}", "G1 X{x.real.foo}", "G1 X{x:d}"):
        mine.write_text(f'[gwrite.mine]\nsegment = "{template}"\n')
        with pytest.raises(ConfigError, match=r"G-code profile 'mine': segment "):
            plotter.gcode_text(plan, profile="mine", profiles=mine)
    mine.write_text('[gwrite.mine]\nsegment = "G1 X{x:.1f} Y{y:.1f} F{f:.0f}\\n"\n')
    text = plotter.gcode_text(plan, profile="mine", profiles=mine)
    assert len(_gcode_moves(text)[0]) == 20
    with pytest.raises(ConfigError, match="no such"):
        plotter.gcode_text(plan, profile="mine", profiles=tmp_path / "missing.toml")


def _hpgl_strokes(text: str) -> int:
    return len(re.findall(r"PD", text))


def test_hpgl_is_one_stroke_on_the_paper() -> None:
    paper = config.parse_paper("a4")
    text = plotter.hpgl_text(_star(), paper)
    assert text.startswith("IN;") and _hpgl_strokes(text) == 1


def test_hpgl_never_splits_the_line_silently() -> None:
    # a square reaching the A4 page's edges: outside the HP 7475A's 274.7 x 192.1 mm range
    paper = config.parse_paper("a4")
    xy = np.array([[0.002, 0.002], [0.208, 0.002], [0.208, 0.295], [0.002, 0.295]])
    with pytest.raises(ReachabilityError, match=r"range on a4 portrait.*cut the line into \d+"):
        plotter.hpgl_text(xy, paper)
    with pytest.raises(ConfigError, match="takes the papers"):
        plotter.hpgl_text(_star(), config.parse_paper("300x200mm"))


def test_hpgl_for_a_larger_plotter_or_an_error() -> None:
    # a 380 x 380 mm square, centred on A2 portrait (420 x 594 mm)
    a2 = config.parse_paper("a2")
    xy = np.array([[0.02, 0.107], [0.4, 0.107], [0.4, 0.487], [0.02, 0.487]])
    text = plotter.hpgl_text(xy, a2, device="artisan")  # the Calcomp Artisan takes up to A1
    assert _hpgl_strokes(text) == 1
    with pytest.raises(ConfigError, match="takes the papers"):
        plotter.hpgl_text(xy, a2)  # the HP 7475A has no A2
    a3 = config.parse_paper("a3")
    big = np.array([[0.005, 0.05], [0.29, 0.05], [0.29, 0.37], [0.005, 0.37]])
    with pytest.raises(ReachabilityError, match=r"402.0 x 274.7 mm range on a3"):
        plotter.hpgl_text(big, a3)
