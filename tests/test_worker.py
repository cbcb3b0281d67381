from __future__ import annotations

import os
import signal
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from _harness import (
    alive,
    at_work,
    children,
    chitrakar_process,
    process_ended,
    run_cli,
    usage_error_line,
    wait_until,
)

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


# hostile inputs (from the hostile passes)


@pytest.mark.subprocess
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
@pytest.mark.parametrize(
    ("extra", "helpers"),
    [([], 1), (["--variants", "2", "--workers", "2"], 2)],
    ids=["curve helper", "variant workers"],
)
def test_helpers_die_with_a_killed_portrait(extra: list[str], helpers: int, tmp_path: Path) -> None:
    args = ["portrait", "sample:astronaut", "-n", "30000", "--max-size", "500", "-q"]
    proc = chitrakar_process(*args, *extra, "-o", str(tmp_path / "o"))
    try:
        ended = process_ended(proc)
        wait_until(lambda: len(children(proc.pid)) >= helpers, 60, "the helpers", unless=ended)
        started = children(proc.pid)
        wait_until(at_work(started, 0.3), 60, "0.3 s of the helpers' work", unless=ended)
    finally:
        proc.kill()
    proc.wait()
    wait_until(lambda: not any(alive(p) for p in started), 10, f"helpers {started} to end")
    # nobody holds the caller's pipes any more: they read to the end at once
    reader = threading.Thread(target=proc.communicate, daemon=True)
    reader.start()
    reader.join(10)
    assert not reader.is_alive()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the helper is Linux's")
def test_a_helper_stopped_at_once_ends_on_sigterm(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # a mistake found after the helper was forked stops it at once; forked while the run
    # turns SIGTERM into Ctrl-C, it used to swallow the SIGTERM and wait for SIGKILL (5 s)
    from chitrakar import worker

    monkeypatch.delenv(worker.ENV_SWITCH, raising=False)
    codes: list[int | None] = []
    close = worker.CurveWorker.close

    def recorded(self: worker.CurveWorker) -> None:
        close(self)
        codes.append(self._process.exitcode)

    monkeypatch.setattr(worker.CurveWorker, "close", recorded)
    for _ in range(4):
        code, _, err = run_cli(
            ["portrait", "sample:camera", "-n", "2", "-o", str(tmp_path)], capsys
        )
        usage_error_line(code, err)
    assert codes == [-signal.SIGTERM] * 4


def test_close_under_a_request_still_being_written_raises_nothing_in_its_thread(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """close() while the sending thread is still writing a large request (the child reads it
    only after its warm-up): the thread ends quietly (a clean-clone run saw a TypeError from
    the write loop, the connection's handle gone under it)."""
    raised: list[BaseException] = []
    monkeypatch.setattr(threading, "excepthook", lambda args: raised.append(args.exc_value))
    for _ in range(3):
        helper = worker.start()
        assert helper is not None
        big = np.zeros((2000, 2000))  # 32 MB: far more than a pipe holds
        sender = threading.Thread(target=helper._send, args=(("draw", big, big, None, None),))
        sender.start()
        helper.close()
        sender.join(30)
        assert not sender.is_alive()
    assert raised == []
