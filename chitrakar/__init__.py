"""Chitrakar: a face photo becomes a portrait drawn as one closed, non-self-intersecting line.

The pipeline runs one way, one module per stage, each with a small pure function as its front
door (paths in ``chitrakar``)::

    photo.capture.load_image -> person.face.find_all_faces -> (crop)
        person.segment.segment_person -> tone.tone_image -> curve.stipple.stipple
        -> curve.tour.solve_tour -> curve.uncross.uncross -> output.export.write_outputs

(faces, crop and segmentation together: ``person.framing.frame_sitter``; stipple, tour and
uncross together: ``curve.draw_curve``; every stage: ``pipeline.make_portrait``). A curve is
drawn with ``machine.job.plan_drawing`` (placement, motion, URScript) and sent by
``devices.send``.

The subpackages are layered, each importing only from the layers below it (``make lint``
checks this, and that no import cycle comes back): ``cli`` > ``web`` > the orchestration
(``study``, ``variants``, ``pipeline``, ``worker``, ``warm``) > ``output`` > ``robot`` >
``drawing`` > ``curve``, ``tone``, ``person`` > ``photo`` > the leaves (``params``, the option
table and the stages' vocabularies, ``_fileio``, ``_jit``; below them ``errors``,
``_version``, ``_cache``, ``data``); the layers are ``[tool.importlinter]`` in ``pyproject.toml``.

The front doors are also names of this package (``chitrakar.make_portrait``, ...): each is
imported on first use, so ``import chitrakar`` alone loads neither numpy nor numba.

Conventions used everywhere in the package:

* Images are ``float64`` arrays in ``[0, 1]``, shape ``(H, W)`` (grey) or ``(H, W, 3)`` (RGB).
* Points are ``(N, 2)`` ``float64`` arrays of ``(x, y)`` pixel coordinates, x to the right and
  y down, with the origin at the top-left corner of the top-left pixel (pixel ``(row, col)``
  covers ``col <= x < col + 1``, ``row <= y < row + 1``).
* A tour is an ``(N,)`` integer array of point indices; the curve is closed implicitly (the last
  point joins the first, which is not repeated).
* Randomness is always an argument, ``rng: numpy.random.Generator | int | None``.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from ._version import __version__

if TYPE_CHECKING:
    from .curve import draw_curve
    from .curve.stipple import stipple
    from .curve.tour import solve_tour
    from .curve.uncross import uncross
    from .machine.job import plan_drawing
    from .output.export import read_curve, write_outputs
    from .params import PortraitParams
    from .person.segment import segment_person
    from .photo.capture import load_image
    from .pipeline import make_portrait
    from .tone import tone_image

__all__ = [
    "PortraitParams",
    "__version__",
    "draw_curve",
    "load_image",
    "make_portrait",
    "plan_drawing",
    "read_curve",
    "segment_person",
    "solve_tour",
    "stipple",
    "tone_image",
    "uncross",
    "write_outputs",
]

# Where each front door lives; imported on first use (the pipeline needs numpy and numba, and
# `chitrakar --help`, the web job processes and `import chitrakar` do not).
_HOMES = {
    "PortraitParams": ".params",
    "draw_curve": ".curve",
    "load_image": ".photo.capture",
    "make_portrait": ".pipeline",
    "plan_drawing": ".machine.job",
    "read_curve": ".output.export",
    "segment_person": ".person.segment",
    "solve_tour": ".curve.tour",
    "stipple": ".curve.stipple",
    "tone_image": ".tone",
    "uncross": ".curve.uncross",
    "write_outputs": ".output.export",
}


def __getattr__(name: str) -> Any:
    if name not in _HOMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(_HOMES[name], __name__), name)
    globals()[name] = value  # the next look-up finds it without this function
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
