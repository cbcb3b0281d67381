"""Stage 7a: put the curve on paper: pixels -> sheet (metres, y up) -> robot base frame.

The portrait keeps its aspect ratio with its long side at ``drawing.size``, centred at
``drawing.position`` on the sheet; image y (down) becomes sheet y (up). Before planning, the
path is cleaned for the machine: vertices closer than ``min_step`` are merged and the line is
simplified within ``tolerance``; both only drop vertices, which could in principle make the
curve touch itself, so the result is verified simple again (and left unsimplified if not).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from ..curve.geometry import is_simple_closed
from ..errors import ParameterError, ReachabilityError
from .config import DrawingConfig, Sheet

#: The smallest line ``plan`` draws, metres across (its longer side): below it a pen's own
#: width (0.3-0.5 mm) fills the portrait in.
MIN_LINE_EXTENT = 0.01


@dataclass(frozen=True)
class Placement:
    """Where a curve went: sheet coordinates and how they were made."""

    sheet_xy: np.ndarray  # (N, 2) metres on the sheet, y up, closed implicitly
    scale: float  # metres per pixel
    centre: tuple[float, float]  # portrait centre on the sheet, metres
    merged: int  # vertices dropped as closer than min_step
    simplified: int  # vertices dropped by the simplification
    simplify_kept_simple: bool  # False if the simplified curve failed the check and was undone
    size: float = 0.0  # the frame's long side on paper, metres (drawing.size, or as fitted)
    fitted: bool = False  # scaled to fill the printable area (drawing.fit)
    frame: tuple[float, float] = (0.0, 0.0)  # the frame's width and height on paper, metres
    # the line's bounding box on the sheet (x0, y0, x1, y1), before simplifying dropped any
    # vertex: what a drawing of another size must keep inside the paper
    line_box: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    @property
    def line_size(self) -> tuple[float, float]:
        """The line's width and height on paper, metres."""
        x0, y0, x1, y1 = self.line_box
        return x1 - x0, y1 - y0


def printable_box(config: DrawingConfig) -> tuple[float, float, float, float]:
    """The part of the sheet a drawing may cover, ``(x0, y0, x1, y1)`` metres: inside the
    margin and, for a plotter that does not turn its page (a GRBL plotter), inside its work
    area, measured from the paper's origin corner (:func:`chitrakar.machine.job.check_fits_device`
    checks the same). An HPGL plotter's ranges are vpype's, checked on the file."""
    sheet, margin, device = config.sheet, config.drawing.margin, config.device
    x0, y0, x1, y1 = margin, margin, sheet.width - margin, sheet.height - margin
    if device.is_plotter and not device.rotate and device.formats[0] != "hpgl":
        x1, y1 = min(x1, device.area[0]), min(y1, device.area[1])
    return x0, y0, x1, y1


def largest_factor(
    xy: np.ndarray, centre: tuple[float, float], box: tuple[float, float, float, float]
) -> float:
    """The largest ``k`` for which ``centre + k (xy - centre)`` lies inside ``box``
    (``x0, y0, x1, y1``): how much larger a drawing of the points ``xy`` may be, scaled
    about ``centre``; 0 if the centre is outside the box.

    >>> largest_factor(np.array([[-1.0, -1.0], [1.0, 2.0]]), (0.0, 0.0), (-2, -2, 2, 2))
    1.0
    """
    rel = np.asarray(xy, float) - np.asarray(centre, float)
    k = math.inf
    for axis, (lo, hi) in enumerate(((box[0], box[2]), (box[1], box[3]))):
        c, top, bottom = centre[axis], rel[:, axis].max(), rel[:, axis].min()
        if top > 0:
            k = min(k, (hi - c) / top)
        if bottom < 0:
            k = min(k, (lo - c) / bottom)
    return max(float(k), 0.0)


def floor_tenth_mm(length: float) -> float:
    """``length`` (metres) rounded down to 0.1 mm, the rounding's own error forgiven: a size
    said to fit must fit (the placement's checks allow 1e-12 m).

    >>> round(floor_tenth_mm(0.1404 - 1e-15) * 1000, 6)
    140.4
    """
    return math.floor(length * 1e4 + 1e-9) / 1e4


def to_sheet(
    vertices_px: np.ndarray, width_px: int, height_px: int, config: DrawingConfig
) -> tuple[np.ndarray, float, tuple[float, float]]:
    """Scale and place pixel vertices on the sheet (metres, y up).

    The frame (``width_px`` x ``height_px``, the portrait's picture) is what gets its long side
    at ``drawing.size``, so it must hold every vertex; and the line itself must come out at
    least :data:`MIN_LINE_EXTENT` across on paper. With ``drawing.fit`` the line's own bounding
    box is scaled to the largest that fits the :func:`printable_box`, centred in it (the size
    is then unused).

    Raises
    ------
    ParameterError
        A vertex outside the frame, or a line smaller than :data:`MIN_LINE_EXTENT`.
    ReachabilityError
        The frame does not fit the sheet inside its margins (the message gives the largest
        ``drawing.size`` that does).
    """
    sheet, drawing = config.sheet, config.drawing
    v = np.asarray(vertices_px, float)
    if not (width_px >= 1 and height_px >= 1):
        raise ParameterError(f"the frame must be at least 1 x 1 px, got {width_px} x {height_px}")
    outside = (v[:, 0] < 0) | (v[:, 0] > width_px) | (v[:, 1] < 0) | (v[:, 1] > height_px)
    if outside.any():
        k = int(np.argmax(outside))
        raise ParameterError(
            f"vertex {k} at ({v[k, 0]:g}, {v[k, 1]:g}) px lies outside the curve's "
            f"{width_px} x {height_px} px frame"
        )
    if drawing.fit and len(v):
        box = printable_box(config)
        lo_px, hi_px = v.min(axis=0), v.max(axis=0)
        room = np.array([box[2] - box[0], box[3] - box[1]])
        with np.errstate(divide="ignore"):
            scale = float(np.min(room / np.maximum(hi_px - lo_px, 0.0)))
        cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
        ox, oy = (lo_px + hi_px) / 2  # the line's centre goes to the box's
    else:
        scale = drawing.size / max(width_px, height_px)
        cx, cy = drawing.position or (sheet.width / 2, sheet.height / 2)
        ox, oy = width_px / 2, height_px / 2
    extent = float(np.ptp(v, axis=0).max()) * scale if len(v) else 0.0
    if extent < MIN_LINE_EXTENT:
        asked = (
            "fitted inside the margins"
            if drawing.fit
            else f"drawing size {drawing.size * 1000:.3g} mm"
        )
        raise ParameterError(
            f"the line would be {extent * 1000:.3g} mm across on paper ({asked} for its "
            f"{width_px} x {height_px} px frame); it must be at least "
            f"{MIN_LINE_EXTENT * 1000:g} mm"
        )
    xy = np.column_stack([cx + (v[:, 0] - ox) * scale, cy - (v[:, 1] - oy) * scale])
    if drawing.fit:
        return xy, scale, (cx, cy)  # inside the box by construction
    lo = drawing.margin
    half_w, half_h = width_px * scale / 2, height_px * scale / 2
    if (
        cx - half_w < lo - 1e-12
        or cy - half_h < lo - 1e-12
        or cx + half_w > sheet.width - lo + 1e-12
        or cy + half_h > sheet.height - lo + 1e-12
    ):
        where = (
            f"{config.paper.label} page"
            if config.device.is_plotter
            else f"{sheet.width * 1000:.0f} x {sheet.height * 1000:.0f} mm sheet"
        )
        corners = np.array([[cx - half_w, cy - half_h], [cx + half_w, cy + half_h]])
        margins = (lo, lo, sheet.width - lo, sheet.height - lo)
        most = floor_tenth_mm(largest_factor(corners, (cx, cy), margins) * drawing.size) * 1000
        raise ReachabilityError(
            f"a {width_px * scale * 1000:.0f} x {height_px * scale * 1000:.0f} mm drawing centred "
            f"at ({cx * 1000:.0f}, {cy * 1000:.0f}) mm does not fit the {where} inside its "
            f"{lo * 1000:g} mm margin: {most:.1f} mm at most there (drawing.size, "
            "drawing.position, drawing.margin)",
            advice="{fit} fills the page inside the margin",
        )
    return xy, scale, (cx, cy)


def merge_close(xy: np.ndarray, min_step: float) -> np.ndarray:
    """Drop vertices closer than ``min_step`` to the last kept one (the closing edge too)."""
    if min_step <= 0 or len(xy) < 4:
        return xy
    keep = [0]
    last = xy[0]
    for i in range(1, len(xy)):
        if np.hypot(*(xy[i] - last)) >= min_step:
            keep.append(i)
            last = xy[i]
    while len(keep) > 3 and np.hypot(*(xy[keep[-1]] - xy[0])) < min_step:
        keep.pop()
    return xy[keep]


def simplify_closed(xy: np.ndarray, tolerance: float) -> np.ndarray:
    """Douglas-Peucker with topology preserved (shapely), on the closed ring."""
    if tolerance <= 0 or len(xy) < 5:
        return xy
    ring = shapely.LinearRing(xy)
    out = shapely.simplify(ring, tolerance, preserve_topology=True)
    coords = np.asarray(out.coords)[:-1]
    return coords if len(coords) >= 3 else xy


def place(
    vertices_px: np.ndarray, width_px: int, height_px: int, config: DrawingConfig
) -> Placement:
    """Put a pixel curve on the sheet and prepare it for the machine.

    Raises
    ------
    ReachabilityError
        If the drawing does not fit the sheet inside its margins.
    """
    xy, scale, centre = to_sheet(vertices_px, width_px, height_px, config)
    merged = merge_close(xy, config.drawing.min_step)
    simple = simplify_closed(merged, config.drawing.tolerance)
    kept = True
    if len(simple) < len(merged) and not is_simple_closed(simple):
        simple, kept = merged, False
    if not is_simple_closed(simple):
        # merging alone can only join vertices closer than min_step; fall back to the input
        simple = xy
    return Placement(
        sheet_xy=simple,
        scale=scale,
        centre=centre,
        merged=len(xy) - len(merged),
        simplified=len(merged) - len(simple) if kept else 0,
        simplify_kept_simple=kept,
        size=scale * max(width_px, height_px),
        fitted=config.drawing.fit,
        frame=(scale * width_px, scale * height_px),
        line_box=(*map(float, xy.min(axis=0)), *map(float, xy.max(axis=0))),  # type: ignore[arg-type]
    )


def sheet_to_base(sheet_xy: np.ndarray, sheet: Sheet, z: float | np.ndarray = 0.0) -> np.ndarray:
    """Sheet coordinates (metres, y up) plus a height above the paper -> base frame (N, 3)."""
    ex, ey, ez = sheet.axes
    xy = np.asarray(sheet_xy, float)
    height = np.broadcast_to(np.asarray(z, float), (len(xy),))
    return (
        np.asarray(sheet.origin)[None, :]
        + xy[:, :1] * ex[None, :]
        + xy[:, 1:2] * ey[None, :]
        + height[:, None] * ez[None, :]
    )
