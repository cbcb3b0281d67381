"""Every parameter of a portrait, with its default and its check: :class:`PortraitParams`."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import tone
from .curve import stipple
from .curve.records import (
    DEFAULT_EFFORT,
    DEFAULT_LIFT,
    DEFAULT_REFINE,
    SOLVERS,
    UNCROSS_METHODS,
    CurveParams,
)
from .errors import ParameterError
from .person import segment
from .person.importance import DEFAULT_BODY, DEFAULT_FEATURES
from .photo import capture

#: How tone becomes stipple density: ``line`` inks the drawing to the tone at the pen's width
#: (:func:`chitrakar.stipple.line_density`); ``linear`` is the paper's density = darkness.
TONE_MAPS = ("line", "linear")
#: Where the points go: ``face`` spends them on the head (:mod:`chitrakar.importance`),
#: ``none`` follows the tone alone.
IMPORTANCE_MAPS = ("face", "none")
#: The drawing's long side and the pen's width on paper, in mm (as ``[drawing] size`` and
#: ``[pen] width`` of the drawing configuration).
DEFAULT_SIZE_MM = 150.0
DEFAULT_PEN_MM = 0.5
#: The most kicks per point ``--effort`` takes: 100 x the default's length gain is long gone
#: by then, and beyond it a run takes hours (``--time-budget`` bounds a run by time instead).
MAX_EFFORT = 100.0
#: The float parameters, each of which must be finite (checked by :meth:`PortraitParams.validate`),
#: with the flag that sets each one where it is not the name's.
_FLOAT_OPTIONS = {
    "mask_threshold": None,
    "feather_px": None,
    "sigma": None,
    "enhance_weight": None,
    "gamma": None,
    "black": None,
    "white": None,
    "contrast": None,
    "white_cutoff": None,
    "features": None,
    "body": None,
    "size_mm": "--size",
    "pen_mm": "--pen",
    "effort": None,
    "time_budget": None,
    "lift": None,
}


@dataclass(frozen=True)
class PortraitParams:
    """Every parameter of a portrait; all of them are recorded in ``curve.json``."""

    points: int = 10_000
    seed: int | None = None
    max_size: int = capture.DEFAULT_MAX_SIZE
    segmenter: str = "mediapipe"
    frame: str = "portrait"
    person: int | None = None
    weights: str | None = None
    mask_threshold: float = 0.5
    feather_px: float = 4.0
    cat: str = "CAT16"
    sigma: float = 1.0
    laplace_radius: int = 1
    enhance: str = "add"
    enhance_weight: float = 1.0
    stippler: str = "voronoi"
    gamma: float = 1.0
    black: float = 0.0
    white: float = 1.0
    contrast: float = 1.0
    invert: bool = False
    white_cutoff: float = 1.0
    features: float = DEFAULT_FEATURES
    tone_map: str = "line"
    importance: str = "face"
    body: float = DEFAULT_BODY
    size_mm: float = DEFAULT_SIZE_MM
    pen_mm: float = DEFAULT_PEN_MM
    solver: str = "ils"
    effort: float = DEFAULT_EFFORT
    time_budget: float | None = None
    uncross: str = "exact"
    raster_connectivity: int = 8
    #: The tour runs along the tone's level lines (:attr:`chitrakar.curve.CurveParams.lift`;
    #: 0: a plain tour).
    lift: float = DEFAULT_LIFT
    #: Rounds of vertex moves after the tour, so the line's ink follows the density
    #: (:func:`chitrakar.curve.refine.refine_vertices`; 0: none).
    refine: int = DEFAULT_REFINE

    def validate(self) -> None:
        """Raise :class:`ParameterError` for any impossible value (NaN and infinity too)."""
        for name, flag in _FLOAT_OPTIONS.items():
            value = getattr(self, name)
            if value is not None and not math.isfinite(value):
                flag = flag or "--" + name.replace("_", "-")
                raise ParameterError(f"{flag} must be a finite number, got {value}")
        if not stipple.MIN_POINTS <= self.points <= stipple.MAX_POINTS:
            raise ParameterError(
                f"--points must be between {stipple.MIN_POINTS} and {stipple.MAX_POINTS:,}, "
                f"got {self.points:,}"
            )
        if self.seed is not None and not 0 <= self.seed < 2**63:
            raise ParameterError(f"--seed must be between 0 and 2**63 - 1, got {self.seed}")
        if self.max_size < capture.MIN_SIDE:
            raise ParameterError(
                f"--max-size must be at least {capture.MIN_SIDE}, got {self.max_size}"
            )
        if self.frame not in ("portrait", "full"):
            raise ParameterError(f"--frame must be portrait or full, got {self.frame!r}")
        if self.person is not None and self.person < 1:
            raise ParameterError(f"--person counts from 1, got {self.person}")
        if self.segmenter not in segment.SEGMENTERS:
            raise ParameterError(f"unknown segmenter {self.segmenter!r}")
        if self.enhance not in tone.ENHANCE_MODES:
            raise ParameterError(f"--enhance must be one of {tone.ENHANCE_MODES}")
        if self.laplace_radius != 1:
            raise ParameterError("only the paper's radius-1 (3 x 3) Laplacian is implemented")
        if self.enhance_weight < 0:
            raise ParameterError(
                f"--enhance-weight must not be negative, got {self.enhance_weight}"
            )
        if self.gamma <= 0:
            raise ParameterError(f"--gamma must be positive, got {self.gamma}")
        if not 0.0 <= self.black < self.white <= 1.0:
            raise ParameterError(
                f"need 0 <= --black < --white <= 1, got {self.black}, {self.white}"
            )
        if self.contrast <= 0:
            raise ParameterError(f"--contrast must be positive, got {self.contrast}")
        if not 0.0 <= self.features <= 20.0:
            raise ParameterError(f"--features must be in [0, 20], got {self.features}")
        if self.tone_map not in TONE_MAPS:
            raise ParameterError(f"--tone-map must be one of {TONE_MAPS}, got {self.tone_map!r}")
        if self.importance not in IMPORTANCE_MAPS:
            raise ParameterError(
                f"--importance must be one of {IMPORTANCE_MAPS}, got {self.importance!r}"
            )
        if not 0.0 <= self.body <= 1.0:
            raise ParameterError(f"--body must be in [0, 1], got {self.body}")
        if not 10.0 <= self.size_mm <= 5000.0:
            raise ParameterError(f"--size must be between 10 mm and 5 m, got {self.size_mm} mm")
        if not 0.05 <= self.pen_mm <= 0.1 * self.size_mm:
            raise ParameterError(
                f"--pen must be between 0.05 mm and a tenth of the size, got {self.pen_mm} mm"
            )
        if not 0.0 < self.white_cutoff <= 1.0:
            raise ParameterError(f"--white-cutoff must be in (0, 1], got {self.white_cutoff}")
        if self.stippler not in stipple.STIPPLERS:
            raise ParameterError(f"unknown stippler {self.stippler!r}")
        if self.solver not in SOLVERS:
            raise ParameterError(f"unknown tour solver {self.solver!r}")
        if not 0 <= self.effort <= MAX_EFFORT:
            raise ParameterError(
                f"--effort must be between 0 and {MAX_EFFORT:g} kicks per point, got {self.effort}"
            )
        if self.time_budget is not None and not 0 < self.time_budget <= 3600:
            raise ParameterError(f"--time-budget must be in (0, 3600] s, got {self.time_budget}")
        if self.uncross not in UNCROSS_METHODS:
            raise ParameterError(f"--uncross must be one of {UNCROSS_METHODS}")
        if not 0.0 <= self.lift <= 10.0:
            raise ParameterError(f"--lift must be in [0, 10], got {self.lift}")
        if not 0 <= self.refine <= 100:
            raise ParameterError(f"--refine must be between 0 and 100 rounds, got {self.refine}")
        if self.raster_connectivity not in (4, 8):
            raise ParameterError("raster connectivity must be 4 or 8")

    def curve_params(self) -> CurveParams:
        """The options of the curve stages (:func:`chitrakar.curve.draw_curve`)."""
        assert self.seed is not None
        return CurveParams(
            points=self.points,
            seed=self.seed,
            stippler=self.stippler,
            solver=self.solver,
            effort=self.effort,
            time_budget=self.time_budget,
            uncross=self.uncross,
            raster_connectivity=self.raster_connectivity,
            lift=self.lift,
            refine=self.refine,
        )

    def pen_px(self, width: int, height: int) -> float:
        """The pen's width in pixels of a ``width`` x ``height`` working image."""
        return self.pen_mm / self.size_mm * max(width, height)

    def with_seed(self) -> PortraitParams:
        """The same parameters with a concrete seed (drawn fresh if none was given)."""
        if self.seed is not None:
            return self
        fresh = int(np.random.SeedSequence().generate_state(1, np.uint32)[0])
        return dataclasses.replace(self, seed=fresh)


def replay_command(photo: str, params: PortraitParams, outdir: Path, kicks: int) -> list[str]:
    """The command line that regenerates this exact curve (seed and kicks included)."""
    effort = params.effort if params.time_budget is None else kicks / params.points
    argv = [
        "chitrakar",
        "portrait",
        photo,
        "-o",
        str(outdir),
        "--points",
        str(params.points),
        "--seed",
        str(params.seed),
        "--segmenter",
        params.segmenter,
        "--frame",
        params.frame,
        "--stippler",
        params.stippler,
        "--enhance",
        params.enhance,
        "--enhance-weight",
        repr(params.enhance_weight),
        "--gamma",
        repr(params.gamma),
        "--black",
        repr(params.black),
        "--white",
        repr(params.white),
        "--contrast",
        repr(params.contrast),
        "--white-cutoff",
        repr(params.white_cutoff),
        "--features",
        repr(params.features),
        "--importance",
        params.importance,
        "--body",
        repr(params.body),
        "--tone-map",
        params.tone_map,
        "--size",
        f"{params.size_mm:g}mm",
        "--pen",
        f"{params.pen_mm:g}mm",
        "--max-size",
        str(params.max_size),
        "--solver",
        params.solver,
        "--effort",
        repr(effort),
        "--uncross",
        params.uncross,
    ]
    if params.person is not None:
        argv += ["--person", str(params.person)]
    if params.weights is not None:
        argv += ["--weights", params.weights]
    return [*argv, "--invert"] if params.invert else argv
