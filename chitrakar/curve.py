"""Stages 4 to 6 behind one front door: tone image to stipples to a verified Jordan curve.

:func:`draw_curve` runs stipple → tour → uncross → verify, the seeded and compiled (numba)
part of the pipeline. This module itself is light: it holds the choices and defaults of those
stages and the plain records they return, and imports the compiled modules only when
:func:`draw_curve` runs, so options can be validated and finished curves held (the CLI, the
web app, ``chitrakar plan``) without loading numba.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

    from .scratch import ScratchReport

#: Default kicks per point of the iterated local search.
DEFAULT_EFFORT = 0.6

#: Tour heuristics by name, with a one-line description.
SOLVERS: dict[str, str] = {
    "ils": "greedy edge; 2-opt, Or-opt and 3-opt; then double-bridge kicks (effort x n)",
    "lk": (
        "alpha-nearness candidates (LKH's), a chained sequential 4-opt descent, then kicks "
        "repaired with Lin-Kernighan flip chains: slower, shorter (quality mode)"
    ),
    "greedy-2opt": "greedy edge, then 2-opt + Or-opt only; no kicks (fastest)",
}

#: Crossing removal methods: the exact grid search, or the paper's raster method.
UNCROSS_METHODS = ("exact", "raster")


@dataclass(frozen=True)
class TourInfo:
    """How a tour was made (recorded in ``curve.json``)."""

    solver: str
    kicks: int
    kicks_kept: int
    seconds: dict[str, float]


@dataclass(frozen=True)
class UncrossResult:
    """Outcome of :func:`chitrakar.uncross.uncross`.

    Attributes
    ----------
    points : (N, 2) float64 ndarray
        The points, snapped to the exact grid; equal to the input unless some were nudged.
    tour : (N,) int64 ndarray
        The crossing-free tour.
    crossings_found : int
        Intersecting edge pairs in the input tour.
    fixes : int
        2-opt exchanges applied.
    rounds : int
        Detection passes run.
    nudged : int
        Vertices moved (by at most ``max_nudge_px``) to break collinear degeneracies.
    max_nudge_px : float
        Largest distance any point moved.
    """

    points: np.ndarray
    tour: np.ndarray
    crossings_found: int
    fixes: int
    rounds: int
    nudged: int
    max_nudge_px: float


@dataclass(frozen=True)
class RasterReport:
    """What the raster method (the paper's Algorithm 2) did before the exact pass finished."""

    passes: int
    fixes: int
    missed: int
    connectivity: int


@dataclass(frozen=True)
class CurveParams:
    """The options of the curve stages (a part of :class:`chitrakar.pipeline.PortraitParams`)."""

    points: int
    seed: int
    stippler: str = "voronoi"
    solver: str = "ils"
    effort: float = DEFAULT_EFFORT
    time_budget: float | None = None
    uncross: str = "exact"
    raster_connectivity: int = 8
    #: The tour runs along the tone's level lines: each point is lifted by the (smoothed) tone
    #: times this many image long sides, and the tour made short in 3-d (0: a plain tour).
    lift: float = 0.0
    #: Rounds of vertex moves after the tour (:func:`chitrakar.refine.refine_vertices`).
    refine: int = 0
    #: Repair edges that run over the background (:mod:`chitrakar.scratch`); off only to
    #: measure what it does (``benchmarks/scratch.py``).
    repair_scratches: bool = True


@dataclass
class Curve:
    """What the curve stages made of a tone image: the stipples and the verified Jordan curve."""

    stipples: np.ndarray
    vertices: np.ndarray
    length_px: float
    tour_length_px: float
    uncross_report: UncrossResult
    tour_info: TourInfo
    raster_report: RasterReport | None
    timings_s: dict[str, float]
    scratch: ScratchReport | None = None


def as_vertices(vertices: object) -> np.ndarray:
    """The vertices of a closed curve read from a file, as an (N, 2) float array, checked.

    Raises
    ------
    GeometryError
        Not a list of ``[x, y]`` numbers, fewer than 3, or one that is not finite.
    """
    import numpy as np

    from .errors import GeometryError

    try:
        v = np.asarray(vertices, dtype=np.float64)
    except (TypeError, ValueError):
        raise GeometryError("the curve's vertices are not a list of [x, y] numbers") from None
    if v.ndim != 2 or v.shape[1] != 2:
        raise GeometryError(f"the curve's vertices must be [x, y] pairs, got shape {v.shape}")
    if len(v) < 3:
        raise GeometryError(f"a closed curve needs at least 3 vertices, this one has {len(v)}")
    bad = np.flatnonzero(~np.isfinite(v).all(axis=1))
    if len(bad):
        raise GeometryError(f"vertex {bad[0]} of the curve is not finite: {v[bad[0]].tolist()}")
    return v


#: ``(tone, density, params, on_stage, person) -> Curve``: where the curve stages run (this
#: process: :func:`draw_curve`; a helper process: :class:`chitrakar.worker.CurveWorker`).
CurveDrawer = Callable[
    [
        "np.ndarray",
        "np.ndarray",
        CurveParams,
        "Callable[[str], None] | None",
        "np.ndarray | None",
    ],
    Curve,
]


@contextmanager
def timed(
    timings: dict[str, float], name: str, on_stage: Callable[[str], None] | None
) -> Iterator[None]:
    """Record the wall time of a stage in ``timings[name]``, announcing it to ``on_stage``."""
    if on_stage is not None:
        on_stage(name)
    start = time.perf_counter()
    yield
    timings[name] = round(time.perf_counter() - start, 4)


#: The tone is smoothed over this many pixels before it lifts the points (``CurveParams.lift``).
LIFT_SIGMA = 2.0
#: ``PortraitParams``' default lift (chosen by ``benchmarks/likeness.py``; 0.3 and more were worse).
DEFAULT_LIFT = 0.1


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
        Stipple weights (:func:`chitrakar.stipple.darkness` and the tone options).
    params : CurveParams
    on_stage : callable, optional
        Called with each stage name as it starts.
    person : (H, W) bool ndarray, optional
        The person mask: edges that run over the background (outside it) are repaired in
        the tour (:func:`chitrakar.scratch.clear_scratches`, unless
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
