from __future__ import annotations

import numpy as np
import pytest

from chitrakar.errors import ConfigError, ReachabilityError
from chitrakar.machine import config
from chitrakar.machine.job import plan_drawing, travel_time
from chitrakar.machine.plan import integrated_time, plan_motion, sample_trajectory
from chitrakar.machine.urscript import touch_seconds

PLOTTERS = [n for n, d in config.device_presets().items() if d["kind"] == "plotter"]


def _portrait_like(n: int = 400, seed: int = 1) -> tuple[np.ndarray, int, int]:
    """A simple closed curve in pixels (one vertex per angle) on a 400 x 500 px image."""
    rng = np.random.default_rng(seed)
    angle = np.sort(rng.uniform(0, 2 * np.pi, n))
    radius = 1 + 0.25 * rng.uniform(-1, 1, n)
    xy = np.column_stack(
        [200 + 190 * radius / 1.25 * np.cos(angle), 250 + 240 * radius / 1.25 * np.sin(angle)]
    )
    return xy, 400, 500


def _trapezoid_integral(distance: float, vmax: float, acc: float, dt: float = 1e-5) -> float:
    """Time to cover ``distance`` from rest to rest, by stepping speed and position."""
    s, v, t = 0.0, 0.0, 0.0
    while s < distance:
        braking = np.sqrt(max(2 * acc * (distance - s), 0.0))
        v = min(vmax, v + acc * dt, braking + acc * dt)
        s += v * dt
        t += dt
    return t


@pytest.mark.slow
@pytest.mark.parametrize("name", PLOTTERS)
def test_plotter_time_against_an_integrated_trajectory(name: str) -> None:
    cfg = config.load_config(device={"name": name})
    job = plan_drawing(*_portrait_like(), cfg)
    d = cfg.device
    assert job.device is d and not job.programs
    plan = job.plan
    # the plan uses the device's own limits
    assert plan.speed == d.speed and plan.acceleration == d.acceleration
    _, v = sample_trajectory(plan, dt=1e-4)
    assert v.max() <= d.speed * (1 + 1e-9)
    assert np.abs(np.diff(v) / 1e-4).max() <= d.acceleration * (1 + 1e-3)
    drawn = integrated_time(plan, dt=1e-4)
    assert plan.total_time == pytest.approx(drawn, rel=1e-3)
    # the rest: travel from the origin corner to the start and back, one pen lowering and lift
    start = float(np.hypot(*plan.path[0]))
    travel = _trapezoid_integral(start, d.travel_speed, d.acceleration)
    assert travel_time(start, d) == pytest.approx(travel, rel=1e-3)
    expected = drawn + 2 * travel + d.pen_down_s + d.pen_up_s
    assert job.total_time == pytest.approx(expected, rel=1e-3)
    assert job.summary()["planned_s"] == job.total_time


def test_each_device_gets_its_own_time() -> None:
    curve = _portrait_like()
    times = {
        n: plan_drawing(*curve, config.load_config(device={"name": n})).total_time for n in PLOTTERS
    }
    assert times["hp7475a"] < times["axidraw-v3"] < times["grbl-servo"]
    robot = plan_drawing(*curve, config.load_config(), check_reach=False)
    assert robot.total_time not in times.values()


def test_the_robot_plan_stops_at_every_seam_and_its_bound_has_the_same_lifts() -> None:
    # every program but the last ends with a blend radius of 0 and lifts the pen: the arm comes
    # to rest there, so the plan must too (it went through at full corner speed, and
    # under-timed every seam); the line bound printed beside the plan has the same touch-downs
    # and lifts (it had none, so the two did not compare, as stop-and-go always did)
    cfg = config.load_config(robot={"max_moves": 100})
    job = plan_drawing(*_portrait_like(), cfg, check_reach=False)
    plan = job.plan
    seams = [p.span.last for p in job.programs[:-1] if p.span is not None]
    assert len(seams) == 3 and plan.stops == tuple(seams)
    assert (plan.junction[seams] == 0).all() and (plan.junction[1:-1] == 0).sum() == 3
    assert integrated_time(plan, dt=1e-4) == pytest.approx(plan.total_time, rel=1e-3)
    summary = job.summary()
    lifts = summary["planned_s"] - summary["drawing_s"]
    assert lifts == pytest.approx(2 * len(job.programs) * touch_seconds(cfg.motion))
    assert summary["line_bound_s"] == pytest.approx(plan.line_bound_time + lifts)
    assert plan.line_bound_time <= plan.total_time
    unstopped = plan_motion(
        plan.path, speed=plan.speed, acceleration=plan.acceleration, closed=False,
        cornering=cfg.motion.cornering, blend=cfg.motion.blend,
    )  # fmt: skip
    assert plan.line_bound_time > unstopped.line_bound_time  # the bound rests at the seams too


def test_a_drawing_too_large_for_a4_is_refused() -> None:
    curve = _portrait_like()
    with pytest.raises(ConfigError, match=r"300 mm does not fit the 210 x 297 mm paper"):
        config.load_config(device={"name": "grbl-servo"}, drawing={"size": "300mm"})
    # fits the long side but not the width (400 x 500 px: 224 x 280 mm on 210 mm)
    cfg = config.load_config(
        device={"name": "grbl-servo"}, drawing={"size": "280mm", "margin": "5mm"}
    )
    with pytest.raises(
        ReachabilityError, match=r"224 x 280 mm drawing .* a4 portrait \(210 x 297 mm\)"
    ):
        plan_drawing(*curve, cfg)
    # the same drawing on A3 is fine
    a3 = config.load_config(
        device={"name": "axidraw-v3-a3"}, drawing={"size": "280mm"}, paper={"size": "a3"}
    )
    assert plan_drawing(*curve, a3).plan.length > 0


def test_outside_the_work_area_is_refused_not_cropped() -> None:
    curve = _portrait_like()
    # A3 portrait on a GRBL plotter of 420 x 297 mm: the drawing reaches y = 360 mm
    cfg = config.load_config(
        device={"name": "grbl-servo"}, drawing={"size": "300mm"}, paper={"size": "a3"}
    )
    with pytest.raises(ReachabilityError, match=r"outside the GRBL .* 420 x 297 mm work area"):
        plan_drawing(*curve, cfg)
    # an AxiDraw V3 turns portrait pages, but an A3 page is larger than its travel either way
    v3 = config.load_config(device={"name": "axidraw-v3"}, paper={"size": "a3"})
    with pytest.raises(ReachabilityError, match=r"300 x 218 mm travel either way round"):
        plan_drawing(*curve, v3)
    assert plan_drawing(
        *curve, config.load_config(device={"name": "axidraw-v3-a3"}, paper={"size": "a3"})
    )
