"""machine/request.py: the one planning function ``chitrakar plan`` and the Studio call."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from chitrakar.errors import ChitrakarError, ConfigError
from chitrakar.machine import plotter
from chitrakar.machine.request import (
    DrawingRequest,
    check_format,
    file_format,
    plan_file,
    plan_for,
    request_config,
)


def _ring(n: int = 200, seed: int = 0) -> np.ndarray:
    """A simple closed curve in a 400 x 500 px image (one vertex per angle)."""
    rng = np.random.default_rng(seed)
    angle = np.sort(rng.uniform(0, 2 * np.pi, n))
    radius = 150 * (1 + 0.3 * rng.uniform(-1, 1, n))
    return np.column_stack([200 + radius * np.cos(angle), 250 + radius * np.sin(angle)])


def test_a_plotter_format_without_a_device_is_drawn_on_its_plotter() -> None:
    assert request_config(DrawingRequest(fmt="svg")).device.name == "axidraw-v3"
    assert request_config(DrawingRequest(fmt="hpgl")).device.name == "hp7475a"
    assert request_config(DrawingRequest(fmt="urscript")).device.name == "ur5"
    assert request_config(DrawingRequest()).device.name == "ur5"  # the Studio's plan
    assert request_config(DrawingRequest(device="ur5", fmt="svg")).device.name == "ur5"
    chosen = request_config(DrawingRequest(device="grbl-servo", paper="a3", size="200mm"))
    assert chosen.paper.name == "a3" and chosen.drawing.size == pytest.approx(0.2)
    with pytest.raises(ConfigError, match="unknown device"):
        request_config(DrawingRequest(device="etch-a-sketch"))


def test_the_format_is_checked_against_the_device_and_the_dry_run() -> None:
    axidraw = request_config(DrawingRequest(device="axidraw-v3"))
    assert file_format(DrawingRequest(), axidraw) == "svg"
    with pytest.raises(ChitrakarError, match="AxiDraw V3 takes svg, not gcode"):
        check_format("gcode", axidraw)
    ur5 = request_config(DrawingRequest())
    assert file_format(DrawingRequest(), ur5) == "urscript"
    with pytest.raises(ChitrakarError, match="dry run plans a URScript"):
        file_format(DrawingRequest(fmt="svg", dry_run=True), ur5)


def test_plan_file_is_the_plan_and_the_file_the_studio_makes(tmp_path: Path) -> None:
    ring = _ring()
    seen: list[str] = []
    drawn = plan_file(ring, 400, 500, DrawingRequest(fmt="gcode"), before_work=seen.append)
    assert seen == ["gcode"] and drawn.fmt == "gcode"
    assert drawn.config.device.name == "grbl-servo"
    # the Studio: the same plan, then the file of the format asked for
    job = plan_for(ring, 400, 500, drawn.config, "gcode")
    assert plotter.drawing_file(job, drawn.config, "gcode") == drawn.text


def test_a_gcode_profile_that_writes_what_plot_refuses_is_refused(tmp_path: Path) -> None:
    profiles = tmp_path / "homing.toml"
    profiles.write_text(
        '[gwrite.homing]\ndocument_start = "$H\\nG21\\n"\n'
        'segment_first = "G0 X{x:.3f} Y{y:.3f}\\n"\n'
        'segment = "G1 X{x:.3f} Y{y:.3f} F{f:.0f}\\n"\nline_end = "M3 S0\\n"\n'
    )
    request = DrawingRequest(fmt="gcode", gcode_profile="homing", gcode_config=profiles)
    with pytest.raises(ChitrakarError, match="'homing' writes what `chitrakar plot` refuses"):
        plan_file(_ring(), 400, 500, request)


def test_the_studio_takes_the_devices_own_paper_and_plan_keeps_the_files(tmp_path: Path) -> None:
    # a server configuration with a landscape A3 [paper]: choosing the AxiDraw V3 in the Studio
    # draws on its own A4 portrait (an A3 would not fit its travel), as before the planning was
    # shared; `plan -d axidraw-v3` keeps the file's paper, as it always did
    config = tmp_path / "studio.toml"
    config.write_text('[paper]\nsize = "a3"\norientation = "landscape"\n')
    studio = request_config(DrawingRequest(device="axidraw-v3", device_paper=True), config)
    assert (studio.paper.name, studio.paper.orientation) == ("a4", "portrait")
    a5 = request_config(DrawingRequest(paper="a5", device_paper=True), config)
    assert (a5.paper.name, a5.paper.orientation) == ("a5", "portrait")
    cli = request_config(DrawingRequest(device="grbl-servo"), config)
    assert (cli.paper.name, cli.paper.orientation) == ("a3", "landscape")


def test_the_studio_plans_another_device_on_its_own_paper(tmp_path: Path) -> None:
    from chitrakar.web import create_app
    from chitrakar.web.forms import DrawingSetup

    config = tmp_path / "studio.toml"
    config.write_text('[paper]\nsize = "a3"\norientation = "landscape"\n')
    studio = create_app(tmp_path / "data", config_path=config).state.studio
    try:
        chosen = studio.plans_for(DrawingSetup(device="axidraw-v3")).config
        assert (chosen.paper.name, chosen.paper.orientation) == ("a4", "portrait")
        hp = studio.plans_for(DrawingSetup(device="hp7475a", paper="a4")).config
        assert (hp.paper.name, hp.paper.orientation) == ("a4", "portrait")
    finally:
        studio.close()
