"""Lengths with units: ``"150mm"``, ``"15cm"``, ``"0.15m"``, ``"6in"`` (read as vpype reads them)
into metres, for the drawing configuration (:mod:`chitrakar.machine.config`) and the options that
take a length (``--size 150mm``).
"""

from __future__ import annotations

import math
import re
import sys

from ..errors import ConfigError

_NUMBER = re.compile(r"^\s*[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?\s*$")
#: vpype's CSS pixels per metre (96 px per inch).
METRE_PX = 3779.527559055118
#: Metres per unit for the four units people write (vpype's definitions, by the inch).
_COMMON_UNITS = {"mm": 0.001, "cm": 0.01, "m": 1.0, "in": 0.0254}
_COMMON = re.compile(r"^([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(mm|cm|m|in)$")


def parse_length(value: object, *, name: str = "length", bare_metres: bool = False) -> float:
    """A length in metres from a string with a unit, read by ``vpype.convert_length``
    (mm, cm, m and in are converted the same way without importing vpype).

    A bare number is refused (is ``150`` millimetres or metres?), except 0, and except with
    ``bare_metres`` for the keys documented in metres (vectors such as ``sheet.origin``).

    Examples
    --------
    >>> parse_length("150mm"), parse_length("6in"), parse_length("0.2m")
    (0.15, 0.1524, 0.2)
    """
    if isinstance(value, bool) or not isinstance(value, int | float | str):
        raise ConfigError(f"{name}: expected a length such as '150mm', got {value!r}")
    text = str(value).strip()
    if isinstance(value, int | float) or _NUMBER.match(text):
        number = float(text)
        if not (bare_metres or number == 0):
            raise ConfigError(
                f"{name}: {text} has no unit; write one, e.g. '{text}mm' (or in, cm, m)"
            )
        out = number
    elif (common := _COMMON.match(text)) and "vpype" not in sys.modules:
        # the units people write, converted as vpype does (tests/test_config.py checks that):
        # importing vpype costs a portrait run 0.2-0.3 s
        out = float(common.group(1)) * _COMMON_UNITS[common.group(2)]
    else:
        import vpype as vp  # its unit table: mm, cm, m, in, pt, pc, ft, yd...

        try:
            out = vp.convert_length(text.replace(" ", "")) / METRE_PX
        except ValueError:
            raise ConfigError(f"{name}: cannot read length {value!r} (try '150mm')") from None
    if not math.isfinite(out):
        raise ConfigError(f"{name}: length must be finite, got {value!r}")
    return round(out, 12)


#: A rate as people write one: a length with its unit, then per second (or minute), e.g.
#: ``"50mm/s"``, ``"3000mm/min"``, ``"8.7in/s"``; an acceleration per second squared
#: (``"500mm/s^2"``, ``"500mm/s2"``, ``"0.5m/s**2"``).
_RATE = re.compile(
    r"^\s*(?P<length>[^/\s][^/]*?)\s*/\s*(?P<per>s|sec|min)\s*(?P<power>\^2|\*\*2|2|²)?\s*$"
)
_PER_SECONDS = {"s": 1.0, "sec": 1.0, "min": 60.0}


def parse_rate(value: object, *, name: str = "speed", squared: bool = False) -> float:
    """A speed in m/s (or with ``squared`` an acceleration in m/s^2) from a length with its
    unit over a time: ``"50mm/s"``, ``"3000mm/min"`` (a G-code feed), ``"500mm/s^2"``.

    A bare number is refused (is ``50`` mm/s or m/s?), as :func:`parse_length` refuses one.

    Examples
    --------
    >>> parse_rate("50mm/s"), parse_rate("3000mm/min"), parse_rate("500mm/s^2", squared=True)
    (0.05, 0.05, 0.5)
    """
    unit, what = ("mm/s^2", "an acceleration") if squared else ("mm/s", "a speed")
    text = str(value).strip() if isinstance(value, str) else None
    match = _RATE.match(text) if text else None
    if text is not None and _NUMBER.match(text):
        raise ConfigError(f"{name}: {text} has no unit; write one, e.g. '{text}{unit}'")
    if match is None or bool(match.group("power")) != squared:
        raise ConfigError(f"{name}: cannot read {value!r} as {what} (try '50{unit}')")
    length = parse_length(match.group("length"), name=name)
    seconds = _PER_SECONDS[match.group("per")]
    out = length / (seconds**2 if squared else seconds)
    return round(out, 12)
