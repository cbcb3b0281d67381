from __future__ import annotations

import os
import signal
import sys

import numpy as np
import pytest

from chitrakar import worker
from chitrakar.curve import draw_curve
from chitrakar.curve.records import CurveParams
from chitrakar.errors import ParameterError
from chitrakar.params import PortraitParams
from chitrakar.pipeline import make_portrait

pytestmark = pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="the helper process runs on Linux only"
)


@pytest.mark.slow
def test_helper_draws_the_same_curve_as_this_process() -> None:
    params = PortraitParams(points=1500, seed=4, max_size=300)
    here = make_portrait("sample:astronaut", params)
    stages: list[str] = []
    with worker.CurveWorker(stippler="voronoi", solver="ils", uncross="exact") as helper:
        there = make_portrait("sample:astronaut", params, on_stage=stages.append, drawer=helper)
    assert np.array_equal(here.curve.vertices, there.curve.vertices)
    assert np.array_equal(here.curve.stipples, there.curve.stipples)
    assert here.curve.tour_info.kicks == there.curve.tour_info.kicks
    # the helper's stages are announced in order, between the parent's own
    assert stages == [
        "load", "segment", "tone", "features", "stipple", "tour", "uncross", "verify", "score",
    ]  # fmt: skip
    assert set(there.timings_s) == set(stages)


def test_errors_in_the_helper_reach_the_caller_as_they_are() -> None:
    tone = np.ones((20, 20))
    density = np.zeros((20, 20))
    density[:3, :3] = 1.0  # nine pixels with any darkness
    with worker.CurveWorker() as helper:
        with pytest.raises(ParameterError, match="more than the 9 pixels"):
            helper(tone, density, CurveParams(points=50, seed=1))
    with pytest.raises(ParameterError, match="more than the 9 pixels"):
        draw_curve(tone, density, CurveParams(points=50, seed=1))


def test_a_dead_helper_is_a_clear_error() -> None:
    helper = worker.CurveWorker()
    try:
        pid = helper._process.pid
        assert pid is not None
        os.kill(pid, signal.SIGKILL)
        helper._process.join(timeout=10)
        tone = np.random.default_rng(0).random((30, 30))
        with pytest.raises(worker.WorkerError, match="stopped unexpectedly"):
            helper(tone, 1 - tone, CurveParams(points=100, seed=1))
    finally:
        helper.close()
    assert not helper._process.is_alive()


def test_close_stops_an_idle_helper_and_the_switch_turns_it_off(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    helper = worker.start()
    assert helper is not None
    helper.close()
    assert not helper._process.is_alive()
    monkeypatch.setenv(worker.ENV_SWITCH, "0")
    assert worker.start() is None


@pytest.mark.subprocess
def test_the_cli_run_with_and_without_the_helper_is_the_same(tmp_path) -> None:  # type: ignore[no-untyped-def]
    import json
    import subprocess

    docs = []
    for switch in ("1", "0"):
        out = tmp_path / f"w{switch}"
        args = ["sample:camera", "-n", "800", "--seed", "3", "--max-size", "200", "-q"]
        proc = subprocess.run(
            [sys.executable, "-m", "chitrakar", "portrait", *args, "-o", str(out)],
            env={**os.environ, worker.ENV_SWITCH: switch},
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert proc.returncode == 0, proc.stderr
        assert proc.stderr == ""
        docs.append(json.loads((out / "curve.json").read_text()))
    assert docs[0]["vertices"] == docs[1]["vertices"]
    assert docs[0]["length_px"] == docs[1]["length_px"]
