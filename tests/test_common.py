"""cli/_common.py: the option types every command shares."""

from __future__ import annotations

import pytest

# hostile inputs (from the hostile passes)


@pytest.mark.parametrize(
    "argv",
    [
        ["capture", "http://127.0.0.1:9/snap.jpg", "--timeout", "nan"],
        ["send", "draw.script", "--host", "127.0.0.1", "--poll-interval", "nan"],
        ["plot", "draw.gcode", "--port", "/dev/null", "--timeout", "inf"],
        ["score", ".", "--sigma", "-1"],
    ],
)
def test_seconds_options_must_be_positive_and_finite(argv: list[str]) -> None:
    # click's float type lets NaN and infinity through: a NaN poll interval or timeout would
    # spin or wait forever, so these are usage errors before anything is read or connected
    from click.testing import CliRunner

    from chitrakar.cli import cli

    result = CliRunner().invoke(cli, argv)
    assert result.exit_code == 2
    assert "must be a positive finite number" in result.output
