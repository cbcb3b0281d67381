from __future__ import annotations

import numpy as np
import pytest

from chitrakar.machine import plan


def test_single_segment_triangle_and_trapezoid() -> None:
    line = np.array([[0.0, 0.0], [0.1, 0.0]])
    tri = plan.plan_motion(line, speed=1.0, acceleration=1.0, cornering=0, closed=False)
    assert tri.total_time == pytest.approx(2 * np.sqrt(0.1))
    trap = plan.plan_motion(line, speed=0.1, acceleration=1.0, cornering=0, closed=False)
    # accelerate 0.1 s over 5 mm, cruise 90 mm at 0.1 m/s, decelerate 0.1 s
    assert trap.total_time == pytest.approx(0.1 + 0.9 + 0.1)
    assert trap.peak[0] == pytest.approx(0.1)


def test_straight_chain_runs_through_and_reversal_stops() -> None:
    xs = np.linspace(0, 0.1, 11)
    straight = np.column_stack([xs, np.zeros(11)])
    p = plan.plan_motion(straight, speed=1.0, acceleration=1.0, cornering=1e-4, closed=False)
    one = plan.plan_motion(
        straight[[0, -1]], speed=1.0, acceleration=1.0, cornering=0, closed=False
    )
    assert p.total_time == pytest.approx(one.total_time)  # no slowing at collinear vertices
    back = np.array([[0, 0], [0.05, 0], [0, 0]], float)
    r = plan.plan_motion(back, speed=1.0, acceleration=1.0, cornering=1e-3, closed=False)
    assert r.junction[1] == 0.0


def test_junction_speeds_respect_acceleration_and_corner_limits() -> None:
    rng = np.random.default_rng(0)
    path = np.cumsum(rng.normal(0, 1e-3, (500, 2)), axis=0)
    p = plan.plan_motion(path, speed=0.25, acceleration=1.2, cornering=2e-4)
    v, lengths = p.junction, p.lengths
    assert v[0] == v[-1] == 0
    # no segment needs more than the acceleration limit to change speed
    assert (np.abs(v[1:] ** 2 - v[:-1] ** 2) <= 2 * 1.2 * lengths + 1e-12).all()
    limits = plan.junction_limits(p.path, 0.25, 1.2, 2e-4)
    assert (v <= limits + 1e-12).all()
    assert (p.peak <= 0.25 + 1e-12).all()


def test_plan_beats_stop_and_go_and_matches_numerical_integration() -> None:
    rng = np.random.default_rng(1)
    angle = np.cumsum(rng.normal(0, 0.6, 3000))
    path = np.cumsum(np.column_stack([np.cos(angle), np.sin(angle)]) * 1e-3, axis=0)
    p = plan.plan_motion(path, speed=0.25, acceleration=1.2, cornering=2e-4)
    assert p.total_time < 0.6 * p.stop_and_go_time
    zero = np.zeros_like(p.lengths)
    assert p.stop_and_go_time == pytest.approx(
        (2 * np.sqrt(p.lengths / 1.2)).sum()  # short strokes never reach 0.25 m/s
        if (p.lengths < 0.25**2 / 1.2).all()
        else plan.segment_times(p.lengths, zero, zero, 0.25, 1.2).sum()
    )
    assert plan.integrated_time(p, dt=1e-4) == pytest.approx(p.total_time, rel=0.01)


def test_blend_arcs_cap_corner_speeds() -> None:
    # a right-angle corner between 1 mm strokes: the blend is 0.49 mm, and the arc it drives
    # has radius r / tan(45 deg) = 0.49 mm, so the corner is taken at sqrt(a * 0.49 mm)
    corner = np.array([[0.0, 0.0], [1e-3, 0.0], [1e-3, 1e-3]])
    grbl = plan.junction_limits(corner, 0.25, 1.2, 2e-3)
    capped = plan.junction_limits(corner, 0.25, 1.2, 2e-3, blend=1e-3)
    assert plan.BLEND_FRACTION == 0.49
    assert capped[1] == pytest.approx(np.sqrt(1.2 * 0.49e-3))
    assert capped[1] < grbl[1]  # 2 mm of deviation alone would allow more
    # a right angle on long strokes: the 1 mm blend drives a 1 mm arc, wider than the 0.2 mm
    # deviation's 0.48 mm one, so the deviation is the tighter limit and the cap changes nothing
    long = np.array([[0.0, 0.0], [0.1, 0.0], [0.1, 0.1]])
    assert plan.junction_limits(long, 0.25, 1.2, 2e-4, blend=1e-3)[1] == pytest.approx(
        plan.junction_limits(long, 0.25, 1.2, 2e-4)[1]
    )
    # a gentle bend (5.7 deg) with a 1 mm blend: an arc of 1 mm / tan(2.86 deg) = 20 mm
    bend = np.array([[0.0, 0.0], [0.1, 0.0], [0.2, 0.01]])
    turn = np.arctan2(0.01, 0.1)
    assert plan.junction_limits(bend, 0.25, 1.2, 2e-4, blend=1e-3)[1] == pytest.approx(
        np.sqrt(1.2 * 1e-3 / np.tan(turn / 2))
    )
    # straight on: no limit from either rule
    line = np.array([[0.0, 0.0], [1e-3, 0.0], [2e-3, 0.0]])
    assert plan.junction_limits(line, 0.25, 1.2, 2e-4, blend=1e-3)[1] == 0.25
    path = np.cumsum(np.random.default_rng(2).normal(0, 1e-3, (400, 2)), axis=0)
    with_arcs = plan.plan_motion(path, speed=0.25, acceleration=1.2, cornering=2e-4, blend=1e-3)
    assert plan.integrated_time(with_arcs, dt=1e-4) == pytest.approx(with_arcs.total_time, rel=0.01)
    assert (
        with_arcs.total_time
        >= plan.plan_motion(path, speed=0.25, acceleration=1.2, cornering=2e-4).total_time
    )


def test_line_bound_is_below_every_plan_that_follows_the_line() -> None:
    corner = np.array([[0.0, 0.0], [1e-3, 0.0], [1e-3, 1e-3]])
    # half of a 1 mm stroke, a right angle: an arc of 0.5 mm / tan(45 deg)
    limits = plan.line_bound_limits(corner, 0.25, 1.2)
    assert limits[1] == pytest.approx(np.sqrt(1.2 * 0.5e-3))
    assert limits[0] == limits[-1] == 0.0
    line = np.array([[0.0, 0.0], [1e-3, 0.0], [2e-3, 0.0]])
    assert plan.line_bound_limits(line, 0.25, 1.2)[1] == 0.25
    rng = np.random.default_rng(5)
    angle = np.cumsum(rng.normal(0, 1.0, 2000))
    path = np.cumsum(np.column_stack([np.cos(angle), np.sin(angle)]) * 1e-3, axis=0)
    for cornering in (1e-4, 2e-4, 1e-3, 5e-3):
        p = plan.plan_motion(path, speed=0.25, acceleration=1.2, cornering=cornering, blend=1e-3)
        assert p.line_bound_time <= p.total_time
    assert p.line_bound_time < p.stop_and_go_time
