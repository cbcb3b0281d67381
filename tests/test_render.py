from __future__ import annotations

import numpy as np

from chitrakar.output.render import render_curve, render_drawing


def test_a_wide_line_has_round_corners_like_a_pen_tip() -> None:
    # a square drawn with a 12 px pen: just outside each corner, within the pen's radius of
    # the vertex, a round tip leaves ink; Pillow's plain joins left a notch there
    square = np.array([[20.0, 20.0], [80.0, 20.0], [80.0, 80.0], [20.0, 80.0]])
    ink = 255 - np.asarray(render_curve(square, 100, 100, line_px=12.0), float)
    for x, y in square:  # the closing corner (the first vertex) too
        dx, dy = np.sign(x - 50), np.sign(y - 50)
        outside = ink[int(y + 3 * dy), int(x + 3 * dx)]  # 4.2 px from the vertex, r = 6
        assert outside > 200, (x, y, outside)
    assert ink[50, 50] == 0  # and nothing inside


def test_the_label_is_readable_over_the_line() -> None:
    # a drawing that is dark where the label goes: the label sits on a white ground
    rows = [[x, y] for y in range(96, 100) for x in (0.5, 99.5)[:: 1 if y % 2 else -1]]
    zigzag = np.array([[0.5, 90.0], *rows, [99.5, 90.0]], float)
    image = render_drawing(zigzag, 100, 100, pen_px=3.0, scale=6.0, label="0.5 mm pen")
    grey = np.asarray(image, float)
    strip = grey[int(grey.shape[0] * 0.975) :, : grey.shape[1] // 8]
    assert (strip == 255).mean() > 0.4  # the ground around the letters is white
