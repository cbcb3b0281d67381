from __future__ import annotations

import io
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


def test_the_svg_carries_the_pen_width() -> None:
    import vpype as vp

    xy, sheet = _star(), config.load_config().sheet
    text = plotter.svg_text(xy, sheet, pen=0.0003)
    layer = re.search(r"<g [^>]*>", text)
    assert layer and 'stroke-width="0.3mm"' in layer.group(0)  # in mm, on the line's layer
    # vpype reads a layer's stroke-width as its pen width (vp_pen_width, CSS px)
    doc = vp.read_multilayer_svg(io.StringIO(text), quantization=0.01)
    width = doc.layers[1].property(vp.METADATA_FIELD_PEN_WIDTH)
    assert width == pytest.approx(vp.convert_length("0.3mm"), rel=1e-5)
    assert 'stroke-width="' not in plotter.svg_text(xy, sheet)  # none given: none stated


def _vpype(svg: Path, *pipeline: str) -> tuple[str, list[np.ndarray]]:
    """``vpype read SVG PIPELINE... write OUT`` (the installed command) and ``stat`` of the
    result: its output, and the lines of the result (metres-free: CSS px, as read)."""
    import subprocess
    import sys

    import vpype as vp

    command = Path(sys.executable).with_name("vpype")
    out = svg.with_name(f"{svg.stem}-vpype.svg")
    done = subprocess.run(
        [str(command), "read", str(svg), *pipeline, "write", str(out), "stat"],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    doc = vp.read_multilayer_svg(str(out), quantization=0.01)
    lines = [
        np.column_stack([line.real, line.imag]) for layer in doc.layers.values() for line in layer
    ]
    return done.stdout, lines


def _one_simple_ring(lines: list[np.ndarray]) -> bool:
    import shapely

    if len(lines) != 1 or not np.allclose(lines[0][0], lines[0][-1]):
        return False
    return bool(shapely.LinearRing(lines[0][:-1]).is_ring)


#: The vpype pipeline docs/drawing.md recommends for a plan's SVG: no linesimplify (plan has
#: simplified the line already, keeping it simple).
VPYPE_RECIPE = ("linemerge", "linesort")


@pytest.mark.subprocess
def test_the_documented_vpype_recipe_keeps_one_simple_closed_line(
    curve_json: Path, tmp_path: Path
) -> None:
    from chitrakar.machine.request import DrawingRequest, plan_file
    from chitrakar.output.export import read_curve

    read = read_curve(curve_json)
    drawn = plan_file(
        read.vertices, read.width, read.height, DrawingRequest(fmt="svg", pen="0.3mm")
    )
    svg = tmp_path / "draw.svg"
    svg.write_text(drawn.text)
    stat, lines = _vpype(svg, *VPYPE_RECIPE)
    assert _one_simple_ring(lines)
    assert "Path count: 1" in stat
    # `vpype read ... stat` reports the pen width (CSS px: 0.3 mm is 1.134 px)
    found = re.search(r"vp_pen_width: ([0-9.]+)", stat)
    assert found and float(found.group(1)) == pytest.approx(0.3 * 96 / 25.4, rel=1e-4)


@pytest.mark.subprocess
def test_vpypes_default_linesimplify_can_make_a_simple_line_cross_itself(tmp_path: Path) -> None:
    # docs/drawing.md warns of it: vpype's linesimplify (Douglas-Peucker, 0.05 mm) ignores the
    # rest of the line; a vertex 0.04 mm off its neighbours' chord goes, and a strand that
    # passed between them is crossed. (The demo portrait's A4 SVG: 4 crossing pairs.)
    mm = 0.001
    ring = np.array(
        [[0, 0.04], [5, 0], [10, 0.04], [10, 10], [5.1, 10], [5.1, 0.02], [4.9, 0.02], [4.9, 10],
         [0, 10]]
    ) * mm + 0.05  # fmt: skip
    assert _one_simple_ring([np.vstack([ring, ring[:1]])])
    svg = tmp_path / "ring.svg"
    svg.write_text(plotter.svg_text(ring, config.load_config(device={"name": "axidraw-v3"}).sheet))
    assert _one_simple_ring(_vpype(svg, *VPYPE_RECIPE)[1])
    assert not _one_simple_ring(_vpype(svg, "linemerge", "linesimplify")[1])
