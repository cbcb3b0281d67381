"""The curve stages' plain records (no numba, no numpy at import).

Stages 4 to 6 (stipple, tour, uncross) return these records; :func:`chitrakar.curve.draw_curve`
bundles them into a :class:`Curve`. Kept apart from the compiled modules so finished curves can be
held without loading numba; the stages' choices and defaults are in :mod:`chitrakar.params`.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING

from ..params import OPTIONS

if TYPE_CHECKING:
    import numpy as np

    from ..params import PortraitParams


@dataclass(frozen=True)
class ScratchReport:
    """The longest edge of a curve and its longest run over the background (``curve.json``).

    Attributes
    ----------
    longest_edge_px : float
        Length of the curve's longest edge.
    longest_background_px : float
        Longest stretch of any edge that lies outside the person mask.
    long_side_px : int
        The image's long side, for the shares below.
    scratches : int
        Edges whose run over the background is longer than ``threshold_px`` (left after
        the repair).
    threshold_px : float
        :data:`~chitrakar.curve.scratch.SCRATCH_SHARE` of the long side.
    repaired : int
        Moves :func:`~chitrakar.curve.scratch.repair_scratches` applied to take edges off the
        background.
    polished : bool
        False when the repaired tour was kept without the final local search
        (:func:`~chitrakar.curve.scratch.clear_scratches`): it then has a few long edges on the
        person.
    """

    longest_edge_px: float
    longest_background_px: float
    long_side_px: int
    scratches: int
    threshold_px: float
    repaired: int = 0
    polished: bool = True

    @property
    def longest_edge_share(self) -> float:
        """:attr:`longest_edge_px` as a share of the long side."""
        return self.longest_edge_px / self.long_side_px

    @property
    def longest_background_share(self) -> float:
        """:attr:`longest_background_px` as a share of the long side."""
        return self.longest_background_px / self.long_side_px

    def as_dict(self) -> dict[str, float | int]:
        """The ``curve.json`` record (shares rounded to 1e-4)."""
        return {
            "longest_edge_px": round(self.longest_edge_px, 3),
            "longest_edge_share": round(self.longest_edge_share, 4),
            "longest_background_px": round(self.longest_background_px, 3),
            "longest_background_share": round(self.longest_background_share, 4),
            "long_side_px": self.long_side_px,
            "threshold_px": round(self.threshold_px, 3),
            "scratches": self.scratches,
            "repaired": self.repaired,
            "polished": self.polished,
        }


@dataclass(frozen=True)
class TourInfo:
    """How a tour was made (recorded in ``curve.json``)."""

    solver: str
    kicks: int
    kicks_kept: int
    seconds: dict[str, float]


@dataclass(frozen=True)
class UncrossResult:
    """Outcome of :func:`chitrakar.curve.uncross.uncross`.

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
    """The options of the curve stages: a part of :class:`chitrakar.params.PortraitParams`,
    with its names and defaults (:meth:`of`)."""

    points: int
    seed: int
    stippler: str = OPTIONS["stippler"].default
    solver: str = OPTIONS["solver"].default
    effort: float = OPTIONS["effort"].default
    time_budget: float | None = None
    uncross: str = OPTIONS["uncross"].default
    raster_connectivity: int = OPTIONS["raster_connectivity"].default
    #: The tour runs along the tone's level lines: each point is lifted by the (smoothed) tone
    #: times this many image long sides, and the tour made short in 3-d (0: a plain tour;
    #: a portrait's default is :data:`chitrakar.params.DEFAULT_LIFT`).
    lift: float = 0.0
    #: Rounds of vertex moves after the tour (:func:`chitrakar.curve.refine.refine_vertices`;
    #: a portrait's default is :data:`chitrakar.params.DEFAULT_REFINE`).
    refine: int = 0
    #: Repair edges that run over the background (:mod:`chitrakar.curve.scratch`); off only to
    #: measure what it does (``benchmarks/scratch.py``).
    repair_scratches: bool = True

    @classmethod
    def of(cls, params: PortraitParams) -> CurveParams:
        """The curve stages' part of ``params``, whose seed must be drawn
        (:meth:`~chitrakar.params.PortraitParams.with_seed`)."""
        assert params.seed is not None
        names = [f.name for f in dataclasses.fields(cls) if f.name != "repair_scratches"]
        return cls(**{name: getattr(params, name) for name in names})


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

    from ..errors import GeometryError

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
