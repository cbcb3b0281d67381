"""Stages 4 to 6 behind one front door: tone image to stipples to a verified Jordan curve.

:func:`draw_curve` runs stipple -> tour -> uncross -> verify, the seeded and compiled (numba)
part of the pipeline. The package's front door stays light: the choices, defaults and records
live in :mod:`chitrakar.curve.records`, and the compiled modules (``stipple``, ``tour``,
``uncross``, ``scratch``) are imported only when :func:`draw_curve` runs, so options can be
validated and finished curves held (the CLI, the web app, ``chitrakar plan``) without loading
numba.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from .records import Curve, CurveParams, timed

if TYPE_CHECKING:
    import numpy as np


#: The tone is smoothed over this many pixels before it lifts the points (``CurveParams.lift``).
LIFT_SIGMA = 2.0


def tone_lift(tone_image: np.ndarray, points: np.ndarray, lift: float) -> np.ndarray:
    """Each point's third coordinate for a tour along the tone: ``lift`` x long side x tone."""
    import numpy as np
    from scipy import ndimage

    smooth = ndimage.gaussian_filter(np.asarray(tone_image, np.float64), LIFT_SIGMA)
    at = ndimage.map_coordinates(
        smooth, [points[:, 1] - 0.5, points[:, 0] - 0.5], order=1, mode="nearest"
    )
    return np.asarray(lift * max(smooth.shape) * at, np.float64)


def draw_curve(
    tone_image: np.ndarray,
    density: np.ndarray,
    params: CurveParams,
    on_stage: Callable[[str], None] | None = None,
    person: np.ndarray | None = None,
) -> Curve:
    """Stipple, tour, repair scratches, uncross and verify.

    Parameters
    ----------
    tone_image : (H, W) float64 ndarray
        The tone the stipples are placed on (0 black, 1 white).
    density : (H, W) float64 ndarray
        Stipple weights (:func:`chitrakar.curve.stipple.darkness` and the tone options).
    params : CurveParams
    on_stage : callable, optional
        Called with each stage name as it starts.
    person : (H, W) bool ndarray, optional
        The person mask: edges that run over the background (outside it) are repaired in
        the tour (:func:`chitrakar.curve.scratch.clear_scratches`, unless
        ``params.repair_scratches`` is off) and measured in ``Curve.scratch``.

    Returns
    -------
    Curve
        Verified simple (shapely) and closed; an internal error is raised otherwise.
    """
    import numpy as np

    from . import geometry, scratch, stipple, tour, uncross

    seeds = np.random.SeedSequence(params.seed).spawn(3)
    stipple_rng, uncross_rng, tour_rng = (np.random.default_rng(s) for s in seeds)
    timings: dict[str, float] = {}
    with timed(timings, "stipple", on_stage):
        points = stipple.stipple(
            tone_image, params.points, method=params.stippler, rng=stipple_rng, weights=density
        )
        points = geometry.prepare_points(points)
    moves, polished = 0, True
    with timed(timings, "tour", on_stage):
        lift = None if params.lift <= 0 else tone_lift(tone_image, points, params.lift)
        order, tour_info = tour.solve_tour_info(
            points,
            solver=params.solver,
            effort=params.effort,
            time_budget=params.time_budget,
            rng=tour_rng,
            lift=lift,
        )
        if person is not None and params.repair_scratches:
            # part of the tour stage: how the points are joined, no edge over the background
            start = time.perf_counter()
            order, moves, polished = scratch.clear_scratches(points, order, person)
            seconds = {**tour_info.seconds, "repair": round(time.perf_counter() - start, 4)}
            tour_info = dataclasses.replace(tour_info, seconds=seconds)
        if params.refine > 0:
            # part of the tour stage too: the vertices nudged so the line's ink follows the
            # density (refine.py); the points become the moved vertices, in tour order
            from . import refine

            start = time.perf_counter()
            moved = refine.refine_vertices(
                points[order], density, rounds=params.refine, person=person
            )
            points = refine.snap_distinct(moved, points[order])
            order = np.arange(len(points), dtype=np.int64)
            seconds = {**tour_info.seconds, "refine": round(time.perf_counter() - start, 4)}
            tour_info = dataclasses.replace(tour_info, seconds=seconds)
        tour_length = geometry.tour_length(points, order)
    raster_report = None
    with timed(timings, "uncross", on_stage):
        if params.uncross == "raster":
            result, raster_report = uncross.uncross_raster(
                points, order, connectivity=params.raster_connectivity, rng=uncross_rng
            )
        else:
            result = uncross.uncross(points, order, rng=uncross_rng, verify=False)
        vertices = result.points[result.tour]
        # a 2-opt exchange of two crossing edges can put one over the background again:
        # repair and uncross once more (at most twice)
        for _ in range(2):
            if person is None or not params.repair_scratches:
                break
            if not scratch.has_scratches(vertices, person):
                break
            again, more, polished = scratch.clear_scratches(result.points, result.tour, person)
            if more == 0:
                break
            moves += more
            second = uncross.uncross(result.points, again, rng=uncross_rng, verify=False)
            result = dataclasses.replace(
                second,
                crossings_found=result.crossings_found + second.crossings_found,
                fixes=result.fixes + second.fixes,
                rounds=result.rounds + second.rounds,
                nudged=int(np.count_nonzero((second.points != points).any(axis=1))),
                max_nudge_px=float(np.hypot(*(second.points - points).T).max()),
            )
            vertices = result.points[result.tour]
    with timed(timings, "verify", on_stage):
        if not geometry.is_simple_closed(vertices):
            raise RuntimeError("internal error: the curve failed the shapely simplicity check")
    report = (
        None
        if person is None
        else scratch.scratch_report(vertices, person, repaired=moves, polished=polished)
    )
    return Curve(
        stipples=points,
        vertices=vertices,
        length_px=geometry.tour_length(vertices),
        tour_length_px=tour_length,
        uncross_report=result,
        tour_info=tour_info,
        raster_report=raster_report,
        timings_s=timings,
        scratch=report,
    )
