"""machine/job.py: planning a drawing from a curve read from disk."""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from _harness import error_line, wobbly_ring, write_curve

from chitrakar.errors import GeometryError
from chitrakar.machine import config as config_module

# hostile inputs (from the hostile passes)


def _swapped() -> list[list[float]]:
    v = wobbly_ring().tolist()
    v[10], v[11] = v[11], v[10]
    return v


@pytest.mark.parametrize(
    ("case", "vertices", "message"),
    [
        ("bowtie", [[50, 50], [250, 250], [250, 50], [50, 250]], "not a simple closed ring"),
        ("two swapped vertices", _swapped(), "not a simple closed ring"),
        ("two vertices", [[50, 50], [250, 250]], "at least 3 vertices"),
        ("three collinear", [[50, 50], [150, 150], [250, 250]], "not a simple closed ring"),
        ("NaN vertex", [[50, 50], [250, 50], [math.nan, 250]], "vertex 2 of the curve is not"),
        ("not pairs", [[50, 50, 1], [250, 50, 1], [50, 250, 1]], "must be \\[x, y\\] pairs"),
    ],
)
def test_plan_refuses_a_curve_that_is_not_a_simple_ring(
    case: str,
    vertices: list[list[float]],
    message: str,
    tmp_path: Path,
    cli: Callable[[list[str]], tuple[int, str, str]],
) -> None:
    curve = write_curve(tmp_path / "curve.json", vertices)
    for fmt in ("urscript", "svg"):
        target = tmp_path / f"draw.{fmt}"
        code, _, err = cli(["plan", str(curve), "-f", fmt, "-o", str(target)])
        assert code == 2 and re.search(message, error_line(err)), (case, err)
        assert not target.exists()


def test_plan_drawing_verifies_its_input() -> None:
    from chitrakar.machine.job import plan_drawing

    cfg = config_module.load_config()
    with pytest.raises(GeometryError, match=r"Self-intersection"):
        plan_drawing(np.array([[50, 50], [250, 250], [250, 50], [50, 250]]), 300, 300, cfg)
