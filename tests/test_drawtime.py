from __future__ import annotations

import json
from pathlib import Path

import pytest
from _harness import run_cli, usage_error_line

from chitrakar import drawtime
from chitrakar.errors import ParameterError
from chitrakar.machine.config import load_config
from chitrakar.machine.job import plan_drawing
from chitrakar.params import PortraitParams

#: A small working image: the sizing draws several curves, and the time follows the points
SMALL = {"max_size": 400}


def test_durations_are_read_with_their_unit() -> None:
    assert drawtime.parse_duration("5min") == 300.0
    assert drawtime.parse_duration("5 m") == 300.0
    assert drawtime.parse_duration("300") == drawtime.parse_duration("300s") == 300.0
    assert drawtime.parse_duration("0.5h") == 1800.0
    for wrong in ("", "five minutes", "5 parsecs", "0min", "-3s", "nan", "inf"):
        with pytest.raises(ParameterError, match="draw time"):
            drawtime.parse_duration(wrong)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("device", "minutes"),
    [("ur5", 2.0), ("ur5", 3.0), ("ur5", 5.0), ("axidraw-v3", 2.0), ("axidraw-v3", 4.0)],
)
def test_the_chosen_points_plan_to_the_asked_time(device: str, minutes: float) -> None:
    # the UR5 (the packaged robot) and a plotter profile: the planned time of the chosen
    # curve, planned again as `plan` plans it (reach checked), is within 10 % under the ask
    config = load_config(None, device={"name": device})
    sized = drawtime.size_to_time(
        "sample:grace_hopper", PortraitParams(seed=3, **SMALL), minutes * 60, config
    )
    assert sized.fits, sized.tries
    assert 0.9 * minutes * 60 <= sized.planned_s <= minutes * 60
    w, h = sized.prepared.photo.width, sized.prepared.photo.height
    again = plan_drawing(sized.portrait.curve.vertices, w, h, config)
    assert again.total_time == pytest.approx(sized.planned_s)
    assert sized.portrait.params.points == sized.points == len(sized.portrait.curve.vertices)
    assert sized.tries[0][0] == drawtime.PILOT_POINTS and len(sized.tries) <= 1 + 3
    doc = sized.as_dict()
    assert doc["points"] == sized.points and doc["device"] == config.device.label


def test_a_time_no_count_of_points_can_fill_is_refused_naming_the_range() -> None:
    config = load_config(None, device={"name": "ur5"})
    for seconds in (5.0, 10 * 3600.0):
        with pytest.raises(ParameterError) as error:
            drawtime.size_to_time(
                "sample:grace_hopper", PortraitParams(seed=3, **SMALL), seconds, config
            )
        message = str(error.value)
        assert "outside what the Universal Robots UR5" in message and "500 points" in message
        assert "100,000 points" in message and "\n" not in message


def test_draw_time_and_points_are_one_choice(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["portrait", "sample:camera", "-o", str(tmp_path / "out")]
    code, _, err = run_cli([*args, "--draw-time", "5min", "-n", "3000"], capsys)
    assert "--draw-time" in usage_error_line(code, err) and "not both" in err
    code, _, err = run_cli([*args, "--draw-time", "five"], capsys)
    assert "duration" in usage_error_line(code, err)
    code, _, err = run_cli([*args, "--device", "ur5"], capsys)
    assert "for --draw-time" in usage_error_line(code, err)
    code, _, err = run_cli([*args, "--draw-time", "3min", "-d", "no-such-device"], capsys)
    assert code != 0 and "no-such-device" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_portrait_and_variants_say_the_planned_time_and_the_points(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    base = ["sample:grace_hopper", "--max-size", "400", "-s", "5", "--draw-time", "2min"]
    code, out, err = run_cli(["portrait", *base, "-o", str(tmp_path / "one")], capsys)
    assert code == 0, err
    doc = json.loads((tmp_path / "one" / "curve.json").read_text())
    record = doc["draw_time"]
    assert record["fits"] and 108 <= record["planned_s"] <= 120 and "UR5" in record["device"]
    assert doc["params"]["points"] == record["points"]
    assert f"draw time: {record['points']:,} points plan to" in out
    # the replay command draws the same curve with --points, not by sizing again
    assert "--points" in doc["command"] and "--draw-time" not in doc["command"]
    code, out, err = run_cli(
        ["portrait", *base, "--variants", "2", "--workers", "1", "-o", str(tmp_path / "two")],
        capsys,
    )
    assert code == 0, err
    variants = json.loads((tmp_path / "two" / "variants.json").read_text())
    assert variants["draw_time"] == record  # the same seed, the same sizing
    assert variants["params"]["points"] == record["points"]
    assert f"{record['points']:,} vertices each" in out and "draw time:" in out
    first = json.loads((tmp_path / "two" / "variant-01" / "curve.json").read_text())
    assert first["draw_time"] == record and first["vertices"] == doc["vertices"]
