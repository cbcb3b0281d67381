"""The package root: its front doors, imported on first use; `import chitrakar` stays light."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys

import pytest

import chitrakar

HOMES = {
    "PortraitParams": "chitrakar.params",
    "draw_curve": "chitrakar.curve",
    "load_image": "chitrakar.photo.capture",
    "make_portrait": "chitrakar.pipeline",
    "plan_drawing": "chitrakar.machine.job",
    "read_curve": "chitrakar.output.export",
    "segment_person": "chitrakar.person.segment",
    "solve_tour": "chitrakar.curve.tour",
    "stipple": "chitrakar.curve.stipple",
    "tone_image": "chitrakar.tone",
    "uncross": "chitrakar.curve.uncross",
    "write_outputs": "chitrakar.output.export",
}
HEAVY = ("numpy", "numba", "scipy", "PIL", "shapely", "fastapi", "uvicorn", "click")


def _in_fresh_python(code: str) -> object:
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    return json.loads(out.stdout)


def test_every_front_door_is_the_stage_function_itself() -> None:
    assert sorted(chitrakar.__all__) == sorted([*HOMES, "__version__"])
    for name, home in HOMES.items():
        assert getattr(chitrakar, name) is getattr(importlib.import_module(home), name), name
    assert chitrakar.__version__ == importlib.import_module("chitrakar._version").__version__
    assert set(chitrakar.__all__) <= set(dir(chitrakar))


def test_an_unknown_name_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="has no attribute 'no_such_thing'"):
        chitrakar.no_such_thing  # type: ignore[attr-defined]  # noqa: B018
    assert not hasattr(chitrakar, "tour")  # the modules stay in their subpackages


@pytest.mark.subprocess
def test_import_chitrakar_alone_loads_no_numpy_nor_numba() -> None:
    loaded = _in_fresh_python(
        "import json, sys, chitrakar; "
        f"print(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))"
    )
    assert loaded == []


@pytest.mark.subprocess
def test_a_front_door_is_imported_on_first_use() -> None:
    loaded = _in_fresh_python(
        "import json, sys, chitrakar; before = 'chitrakar.pipeline' in sys.modules; "
        "f = chitrakar.make_portrait; "
        "print(json.dumps([before, f.__module__, 'numpy' in sys.modules]))"
    )
    assert loaded == [False, "chitrakar.pipeline", True]
