"""A portrait sized to the sitter's time: the number of points whose drawing plans to it.

The paper: "a portrait can be created with any resolution depending upon the time availability
of the person". ``--draw-time 5min`` asks for a drawing the configured device plans to draw in
at most 5 minutes and at least 90 % of that (:data:`TOLERANCE`). The planned time is the motion
plan's (:func:`chitrakar.machine.job.plan_drawing`: the line at the device's limits, with its
pen lifts and travel), of the curve itself, so nothing here knows the planner's numbers: a
pilot curve at :data:`PILOT_POINTS` is drawn and planned, a first count is guessed from it with
a time that grows as ``points ** 0.7`` (:data:`GUESS_EXPONENT`), and each further count is
corrected from the plans of the real curves drawn so far (the secant of log time against log
points), until one plans inside the band. The photo is loaded once; the same seed draws every
try, so the chosen curve is the one ``--points N --seed S`` draws.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from .errors import ParameterError
from .params import MIN_POINTS, PortraitParams

if TYPE_CHECKING:  # imported where used: the command line parses a duration without numpy
    from .machine.config import DrawingConfig
    from .output.portrait import Portrait
    from .photo.capture import Photo
    from .pipeline import Prepared

#: The planned time must be at most the asked time and at least this much less.
TOLERANCE = 0.10
#: The count of the pilot curve, the first drawn (a quick tour: about 0.5 s here).
PILOT_POINTS = 2_000
#: The first guess's growth of the planned time with the points (the UR5 plans 3,000, 10,000
#: and 30,000 points of the demo photo to 1.8, 4.0 and 9.0 min: exponents 0.66 and 0.74); the
#: corrections measure it on the curves themselves.
GUESS_EXPONENT = 0.7
#: The fewest and most points a sized drawing takes: the range of times it can be asked for.
SIZED_MIN_POINTS = 500
SIZED_MAX_POINTS = 100_000
#: Curves drawn after the pilot before the closest is taken.
MAX_TRIES = 5

_DURATION = re.compile(r"^\s*(\d+(?:\.\d*)?|\.\d+)\s*(s|sec|min|m|h)?\s*$", re.IGNORECASE)
_UNIT_S = {"s": 1.0, "sec": 1.0, "min": 60.0, "m": 60.0, "h": 3600.0}


def parse_duration(text: str | float) -> float:
    """Seconds of a duration: ``300``, ``300s``, ``5min``, ``5m``, ``1.5h``.

    >>> parse_duration("5min"), parse_duration("90s"), parse_duration("1.5h"), parse_duration(42)
    (300.0, 90.0, 5400.0, 42.0)
    """
    if isinstance(text, int | float):
        seconds = float(text)
    else:
        found = _DURATION.match(text)
        if found is None:
            raise ParameterError(
                f"draw time must be a duration such as 5min, 300s or 1.5h, got {text!r}",
                param="draw_time",
            )
        seconds = float(found.group(1)) * _UNIT_S[(found.group(2) or "s").lower()]
    if not (math.isfinite(seconds) and seconds > 0):
        raise ParameterError(
            f"draw time must be a positive duration, got {text!r}", param="draw_time"
        )
    return seconds


def minutes(seconds: float) -> str:
    """``4.0 min`` (``45 s`` under a minute), the seconds to the nearest one, half up, as the
    Studio says a planned time (``words.js``; :func:`chitrakar.output.animate.whole_seconds`):
    an f-string's rounding is half to even, and said 4.5 s as 4 where the Studio says 5.

    >>> minutes(4.5), minutes(59.4), minutes(59.6), minutes(281.1)
    ('5 s', '59 s', '1.0 min', '4.7 min')
    """
    from .output.animate import whole_seconds  # numpy and Pillow: loaded by then

    whole = whole_seconds(seconds)
    return f"{whole} s" if whole < 60 else f"{seconds / 60:.1f} min"


@dataclass(frozen=True)
class SizedDrawing:
    """The points chosen for an asked drawing time, and the plan they were chosen by.

    Attributes
    ----------
    asked_s : float
        The time asked for.
    points : int
        The points chosen.
    planned_s : float
        The planned time of the chosen curve (the seed's) on ``device``.
    device : str
        The device it was planned for (its label).
    seed : int
        The seed whose curve was planned.
    tries : tuple of (int, float)
        Every curve drawn and planned: (points, planned seconds), the pilot first.
    prepared, portrait
        The photo prepared at ``points`` and the chosen (unscored) portrait.
    """

    asked_s: float
    points: int
    planned_s: float
    device: str
    seed: int
    tries: tuple[tuple[int, float], ...]
    prepared: Prepared = dataclasses.field(repr=False, compare=False)
    portrait: Portrait = dataclasses.field(repr=False, compare=False)

    @property
    def fits(self) -> bool:
        """Whether the planned time is inside the band (:data:`TOLERANCE`)."""
        return (1 - TOLERANCE) * self.asked_s <= self.planned_s <= self.asked_s

    def as_dict(self) -> dict[str, Any]:
        """The record ``curve.json`` and ``variants.json`` keep (``draw_time``)."""
        return {
            "asked_s": round(self.asked_s, 3),
            "points": self.points,
            "planned_s": round(self.planned_s, 3),
            "device": self.device,
            "seed": self.seed,
            "fits": self.fits,
            "tries": [[n, round(t, 3)] for n, t in self.tries],
        }


def describe(record: dict[str, Any]) -> str:
    """What a ``draw_time`` record (:meth:`SizedDrawing.as_dict`) says, in a summary's words.

    >>> describe({"asked_s": 300, "points": 12070, "planned_s": 276.6, "device": "UR5",
    ...           "fits": True})
    'draw time: 12,070 points plan to 4.6 min on the UR5 (asked 5.0 min)'
    """
    text = (
        f"draw time: {record['points']:,} points plan to {minutes(record['planned_s'])} on the "
        f"{record['device']} (asked {minutes(record['asked_s'])})"
    )
    if not record.get("fits", True):
        text += f"; no count of points planned within {TOLERANCE:.0%} of it: the closest"
    return text


def size_to_time(
    source: str | Photo,
    params: PortraitParams,
    seconds: float,
    config: DrawingConfig,
    *,
    require_face: bool = False,
    on_try: Callable[[int, float], None] | None = None,
) -> SizedDrawing:
    """Choose the points of ``params`` (its seed drawn if None) so that the curve plans to
    ``seconds`` on ``config``'s device (see the module docstring).

    Raises
    ------
    ParameterError
        ``seconds`` is outside what the device can draw of this photo between
        :data:`SIZED_MIN_POINTS` and :data:`SIZED_MAX_POINTS` (the message names the range).
    """
    from .machine.job import plan_drawing
    from .photo import capture
    from .pipeline import finish_portrait, prepare_portrait

    if not (math.isfinite(seconds) and seconds > 0):
        raise ParameterError(f"draw time must be positive, got {seconds}", param="draw_time")
    params = params.with_seed()
    assert params.seed is not None
    photo = (
        source
        if isinstance(source, capture.Photo)
        else capture.load_image(source, max_size=params.max_size)
    )
    drawn: dict[int, tuple[float, Prepared, Portrait]] = {}

    def plan(points: int) -> float:
        if points not in drawn:
            at = dataclasses.replace(params, points=points)
            prepared = prepare_portrait(photo, at, require_face=require_face)
            portrait = finish_portrait(prepared, at, score=False)
            w, h = prepared.photo.width, prepared.photo.height
            # the reach check does not change the time (plan checks it before sending)
            job = plan_drawing(portrait.curve.vertices, w, h, config, check_reach=False)
            drawn[points] = (job.total_time, prepared, portrait)
            if on_try is not None:
                on_try(points, job.total_time)
        return drawn[points][0]

    target = (1 - TOLERANCE / 2) * seconds
    pilot = plan(PILOT_POINTS)
    shortest = pilot * (SIZED_MIN_POINTS / PILOT_POINTS) ** GUESS_EXPONENT
    longest = pilot * (SIZED_MAX_POINTS / PILOT_POINTS) ** GUESS_EXPONENT
    if not shortest <= seconds <= longest:
        raise ParameterError(
            f"draw time {minutes(seconds)} is outside what the {config.device.label} draws of "
            f"this photo: {minutes(shortest)} ({SIZED_MIN_POINTS:,} points) to "
            f"{minutes(longest)} ({SIZED_MAX_POINTS:,} points)",
            param="draw_time",
        )
    points = _clamp(PILOT_POINTS * (target / pilot) ** (1 / GUESS_EXPONENT))
    for _ in range(MAX_TRIES):
        planned = plan(points)
        if (1 - TOLERANCE) * seconds <= planned <= seconds:
            break
        points = _next_guess(drawn, target)
        if points in drawn:
            break
    chosen = _closest(drawn, seconds)
    planned, prepared, portrait = drawn[chosen]
    return SizedDrawing(
        asked_s=seconds,
        points=chosen,
        planned_s=planned,
        device=config.device.label,
        seed=params.seed,
        tries=tuple((n, t) for n, (t, _, _) in drawn.items()),
        prepared=prepared,
        portrait=portrait,
    )


def _clamp(points: float) -> int:
    return max(SIZED_MIN_POINTS, MIN_POINTS, min(SIZED_MAX_POINTS, round(points)))


def _next_guess(drawn: dict[int, tuple[float, Prepared, Portrait]], target: float) -> int:
    """The count the secant of log time against log points through the two tries nearest
    ``target`` gives (its slope kept between 0.3 and 1.2: a noisy pair must not run away)."""
    near = sorted(drawn, key=lambda n: abs(math.log(drawn[n][0] / target)))[:2]
    (n1, n2), (t1, t2) = near, (drawn[near[0]][0], drawn[near[1]][0])
    slope = math.log(t2 / t1) / math.log(n2 / n1) if n1 != n2 and t1 != t2 else GUESS_EXPONENT
    slope = min(1.2, max(0.3, slope))
    return _clamp(n1 * (target / t1) ** (1 / slope))


def _closest(drawn: dict[int, tuple[float, Prepared, Portrait]], seconds: float) -> int:
    """The try inside the band nearest its middle; else the longest that is not over the asked
    time; else the shortest."""
    band = [n for n, (t, _, _) in drawn.items() if (1 - TOLERANCE) * seconds <= t <= seconds]
    if band:
        return min(band, key=lambda n: abs(drawn[n][0] - (1 - TOLERANCE / 2) * seconds))
    under = [n for n, (t, _, _) in drawn.items() if t <= seconds]
    if under:
        return max(under, key=lambda n: drawn[n][0])
    return min(drawn, key=lambda n: drawn[n][0])
