from __future__ import annotations

import numpy as np
import pytest

from chitrakar.curve import geometry
from chitrakar.errors import ReachabilityError
from chitrakar.machine import config, place


@pytest.fixture(scope="module")
def cfg() -> config.DrawingConfig:
    return config.load_config()


def test_pixels_to_sheet_keeps_aspect_flips_y_and_centres(cfg: config.DrawingConfig) -> None:
    px = np.array([[0.0, 0.0], [200.0, 0.0], [200.0, 100.0], [0.0, 100.0]])
    xy, scale, centre = place.to_sheet(px, 200, 100, cfg)
    assert scale == pytest.approx(0.15 / 200)  # long side -> 150 mm
    assert centre == (0.25, 0.5)
    assert xy[0] == pytest.approx([0.25 - 0.075, 0.5 + 0.0375])  # top-left pixel -> upper left
    assert xy[2] == pytest.approx([0.25 + 0.075, 0.5 - 0.0375])
    base = place.sheet_to_base(xy, cfg.sheet, 0.01)
    assert base[:, 2] == pytest.approx(0.01)
    assert base[0, :2] == pytest.approx(np.array(cfg.sheet.origin[:2]) + xy[0])


def test_drawing_outside_the_sheet_is_refused() -> None:
    c = config.load_config(drawing={"position": [0.05, 0.5]})
    with pytest.raises(ReachabilityError, match="does not fit"):
        place.to_sheet(np.array([[0.0, 0.0], [100.0, 0.0], [50.0, 100.0]]), 100, 100, c)


@pytest.mark.slow
def test_merge_and_simplify_keep_the_curve_simple(cfg: config.DrawingConfig) -> None:
    from chitrakar.params import PortraitParams
    from chitrakar.pipeline import make_portrait

    # probabilistic stipples come in clumps: some neighbours closer than min_step to merge
    params = PortraitParams(points=4000, seed=2, max_size=400, stippler="probabilistic")
    p = make_portrait("sample:camera", params)
    coarse = config.load_config(drawing={"tolerance": "0.3mm", "min_step": "0.2mm"})
    placed = place.place(p.curve.vertices, p.photo.width, p.photo.height, coarse)
    assert placed.merged > 0 and placed.simplified > 0
    assert len(placed.sheet_xy) < 4000
    assert geometry.is_simple_closed(placed.sheet_xy)
    # every kept vertex is one of the input vertices (only dropping, never moving)
    full, _, _ = place.to_sheet(p.curve.vertices, p.photo.width, p.photo.height, coarse)
    d = np.abs(placed.sheet_xy[:, None, :] - full[None, :, :]).sum(axis=2).min(axis=1)
    assert d.max() < 1e-12


def test_merge_close_drops_near_duplicates() -> None:
    xy = np.array([[0, 0], [1e-5, 0], [1, 0], [1, 1], [1, 1 + 1e-6], [0, 1], [1e-6, 1e-6]], float)
    out = place.merge_close(xy, 1e-3)
    assert out.tolist() == [[0, 0], [1, 0], [1, 1], [0, 1]]


def _portrait_ring(n: int = 600) -> tuple[np.ndarray, int, int]:
    """A simple closed curve that does not fill its 400 x 520 px frame (a portrait's does not),
    off its centre."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    r = 1 + 0.15 * np.sin(7 * t)
    return np.column_stack([180 + 130 * r * np.cos(t), 280 + 190 * r * np.sin(t)]), 400, 520


@pytest.mark.parametrize("paper", ["a5", "a4", "a3"])
@pytest.mark.parametrize("orientation", ["portrait", "landscape"])
@pytest.mark.parametrize("device", ["axidraw-v3-a3", "ur5"])
def test_fit_fills_the_paper_inside_its_margins(paper: str, orientation: str, device: str) -> None:
    vertices, w, h = _portrait_ring()
    margin = 0.015
    c = config.load_config(
        device={"name": device},
        paper={"size": paper, "orientation": orientation},
        drawing={"fit": True, "margin": "15mm"},
    )
    placed = place.place(vertices, w, h, c)
    lo, hi = placed.sheet_xy.min(axis=0), placed.sheet_xy.max(axis=0)
    room = np.array([c.sheet.width, c.sheet.height]) - margin
    # inside the margins, centred, and touching them (to 0.1 mm) on one axis at least
    assert (lo >= margin - 1e-9).all() and (hi <= room + 1e-9).all()
    assert (lo + hi) / 2 == pytest.approx([c.sheet.width / 2, c.sheet.height / 2], abs=1e-4)
    touching = (np.abs(lo - margin) <= 1e-4) & (np.abs(hi - room) <= 1e-4)
    assert touching.any(), (lo, hi, room)
    assert placed.fitted and placed.size == pytest.approx(placed.scale * max(w, h))
    assert placed.line_size == pytest.approx(tuple(hi - lo), abs=1e-4)  # simplified: within it


def test_fit_stays_inside_a_plotters_work_area() -> None:
    from chitrakar.machine.job import plan_drawing

    # a GRBL plotter's 420 x 297 mm area does not hold an A3 portrait page's 420 mm height
    vertices, w, h = _portrait_ring()
    c = config.load_config(
        device={"name": "grbl-servo"}, paper={"size": "a3"}, drawing={"fit": True}
    )
    placed = place.place(vertices, w, h, c)
    hi = placed.sheet_xy.max(axis=0)
    assert hi[1] == pytest.approx(0.297, abs=1e-4)  # the area's edge, not the paper's margin
    plan_drawing(vertices, w, h, c)  # and the device check agrees


def test_a_drawing_that_does_not_fit_is_refused_with_the_largest_size_that_does() -> None:
    import re

    from chitrakar.machine.job import plan_drawing

    vertices, w, h = _portrait_ring()
    for device, paper, margin in (("axidraw-v3-a3", "a3", "15mm"), ("ur5", "a5", "20mm")):
        for size in ("380mm", "400mm"):
            c = config.load_config(
                device={"name": device}, paper={"size": paper}, drawing={"margin": margin}
            )
            c = _sized(c, size)
            with pytest.raises(ReachabilityError, match="does not fit") as refused:
                place.to_sheet(vertices, w, h, c)
            found = re.search(r": ([0-9.]+) mm at most there", str(refused.value))
            assert found, refused.value
            most = float(found.group(1))
            place.to_sheet(vertices, w, h, _sized(c, f"{most}mm"))  # that size fits
            with pytest.raises(ReachabilityError):
                place.to_sheet(vertices, w, h, _sized(c, f"{most + 0.1}mm"))  # and no more
    # on a plotter whose work area is smaller than the paper: the largest inside both
    c = config.load_config(device={"name": "grbl-servo"}, paper={"size": "a3"})
    c = _sized(c, "330mm")
    with pytest.raises(ReachabilityError, match="work area") as refused:
        plan_drawing(vertices, w, h, c)
    found = re.search(r": ([0-9.]+) mm at most there", str(refused.value))
    assert found, refused.value
    most = float(found.group(1))
    plan_drawing(vertices, w, h, _sized(c, f"{most}mm"))
    # the whole line's box is the bound: simplifying may drop its outermost vertex (by less
    # than the 0.05 mm tolerance) at a size a little larger
    with pytest.raises(ReachabilityError, match="work area"):
        plan_drawing(vertices, w, h, _sized(c, f"{most + 0.3}mm"))


def test_a_page_centred_beyond_the_work_area_says_no_size_fits() -> None:
    from chitrakar.machine.job import plan_drawing

    vertices, w, h = _portrait_ring()
    # an A2 page on a 420 x 297 mm plotter: its centre (210, 297) mm is on the area's edge
    # and the drawing is centred on it, so no size keeps it inside ("0.0 mm at most there")
    c = config.load_config(device={"name": "grbl-servo"}, paper={"size": "a2"})
    with pytest.raises(ReachabilityError, match="work area") as refused:
        plan_drawing(vertices, w, h, c)
    message = str(refused.value)
    assert "the drawing's centre (210, 297) mm is not inside it, so no size fits" in message
    assert "0.0 mm" not in message


def _sized(c: config.DrawingConfig, size: str) -> config.DrawingConfig:
    import dataclasses

    from chitrakar.machine.units import parse_length

    return dataclasses.replace(c, drawing=dataclasses.replace(c.drawing, size=parse_length(size)))


def test_fit_is_a_choice_of_its_own() -> None:
    with pytest.raises(config.ConfigError, match=r"drawing\.position must be"):
        config.load_config(drawing={"fit": True, "position": [0.2, 0.3]})
    with pytest.raises(config.ConfigError, match=r"drawing\.fit: expected true or false"):
        config.load_config(drawing={"fit": "yes"})
    with pytest.raises(config.ConfigError, match="leaves nothing"):
        config.load_config(paper={"size": "a5"}, drawing={"fit": True, "margin": "80mm"})
