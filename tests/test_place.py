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
