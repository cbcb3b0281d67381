from __future__ import annotations

import re

import pytest

from chitrakar.errors import ConfigError
from chitrakar.machine import units


def test_lengths_with_units() -> None:
    assert units.parse_length("150mm") == pytest.approx(0.15)
    assert units.parse_length("15cm") == pytest.approx(0.15)
    assert units.parse_length("6in") == pytest.approx(0.1524)
    assert units.parse_length(" 0.2 m ") == pytest.approx(0.2)
    assert units.parse_length(3, bare_metres=True) == 3.0
    assert units.parse_length(0) == 0.0
    for bad in ("ten mm", "5 parsecs", "", True, None, "nanmm"):
        with pytest.raises(ConfigError):
            units.parse_length(bad)


def test_a_bare_number_is_refused_naming_the_unit() -> None:
    for bare in (150, 0.15, "150", " 150 "):
        with pytest.raises(ConfigError, match=r"drawing.size: 150|drawing.size: 0.15"):
            units.parse_length(bare, name="drawing.size")


def test_lengths_are_vpypes() -> None:
    import json
    import subprocess
    import sys

    import vpype as vp

    texts = ["150mm", "6in", "2.5cm", "0.15m", "-3mm", "1e-3m", ".5in", "12pt", "1ft", "2pc"]
    expected = [vp.convert_length(t) / vp.convert_length("1m") for t in texts]
    # here vpype is imported, so it reads every length
    assert [units.parse_length(t) for t in texts] == pytest.approx(expected, rel=1e-12)
    # in a fresh process the common units are converted without importing vpype, identically
    code = (
        "import json, sys; from chitrakar.machine.units import parse_length as p; "
        f"v = [p(t) for t in {texts[:7]!r}]; "
        "print(json.dumps(['vpype' in sys.modules, v]))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    imported, values = json.loads(out.stdout)
    assert imported is False
    assert values == pytest.approx(expected[:7], rel=1e-12)


def test_rates_with_units() -> None:
    # the speeds of `plan --speed-down/--speed-up/--accel`: a length with its unit per time
    assert units.parse_rate("50mm/s") == pytest.approx(0.05)
    assert units.parse_rate("3000mm/min") == pytest.approx(0.05)  # a G-code feed
    assert units.parse_rate(" 8.7 in / s ") == pytest.approx(0.22098)
    assert units.parse_rate("500mm/s^2", squared=True) == pytest.approx(0.5)
    assert units.parse_rate("0.5m/s2", squared=True) == pytest.approx(0.5)
    refused = {
        ("50", False): "50 has no unit; write one, e.g. '50mm/s'",
        ("500", True): "500 has no unit; write one, e.g. '500mm/s^2'",
        ("50mm", False): "cannot read '50mm' as a speed",
        ("50mm/s^2", False): "as a speed",
        ("50mm/s", True): "as an acceleration",
        ("fast/s", False): "cannot read length",
    }
    for (text, squared), says in refused.items():
        with pytest.raises(ConfigError, match=re.escape(says)):
            units.parse_rate(text, squared=squared)
