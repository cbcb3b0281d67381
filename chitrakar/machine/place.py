"""Stage 7a: put the curve on paper: pixels -> sheet (metres, y up) -> robot base frame.

The portrait keeps its aspect ratio with its long side at ``drawing.size``, centred at
``drawing.position`` on the sheet; image y (down) becomes sheet y (up). Before planning, the
path is cleaned for the machine: vertices closer than ``min_step`` are merged and the line is
simplified within ``tolerance``; both only drop vertices, which could in principle make the
curve touch itself, so the result is verified simple again (and left unsimplified if not).
"""

from __future__ import annotations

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


def to_sheet(
    vertices_px: np.ndarray, width_px: int, height_px: int, config: DrawingConfig
) -> tuple[np.ndarray, float, tuple[float, float]]:
    """Scale and place pixel vertices on the sheet (metres, y up).

    The frame (``width_px`` x ``height_px``, the portrait's picture) is what gets its long side
    at ``drawing.size``, so it must hold every vertex; and the line itself must come out at
    least :data:`MIN_LINE_EXTENT` across on paper.

    Raises
    ------
    ParameterError
        A vertex outside the frame, or a line smaller than :data:`MIN_LINE_EXTENT`.
    ReachabilityError
        The frame does not fit the sheet inside its margins.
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
    scale = drawing.size / max(width_px, height_px)
    extent = float(np.ptp(v, axis=0).max()) * scale if len(v) else 0.0
    if extent < MIN_LINE_EXTENT:
        raise ParameterError(
            f"the line would be {extent * 1000:.3g} mm across on paper (drawing size "
            f"{drawing.size * 1000:.3g} mm for its {width_px} x {height_px} px frame); "
            f"it must be at least {MIN_LINE_EXTENT * 1000:g} mm"
        )
    cx, cy = drawing.position or (sheet.width / 2, sheet.height / 2)
    xy = np.column_stack(
        [cx + (v[:, 0] - width_px / 2) * scale, cy - (v[:, 1] - height_px / 2) * scale]
    )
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
        raise ReachabilityError(
            f"a {width_px * scale * 1000:.0f} x {height_px * scale * 1000:.0f} mm drawing centred "
            f"at ({cx * 1000:.0f}, {cy * 1000:.0f}) mm does not fit the {where} inside its "
            f"{lo * 1000:.0f} mm margin (drawing.size, drawing.position, drawing.margin)"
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
