from __future__ import annotations

import itertools
import re

import numpy as np
import pytest

from chitrakar.machine import config, place, plan, urscript


@pytest.fixture(scope="module")
def setup():  # type: ignore[no-untyped-def]
    cfg = config.load_config(robot={"max_moves": 400})
    rng = np.random.default_rng(3)
    angle = np.cumsum(rng.normal(0, 0.8, 1000))
    xy = 0.25 + np.cumsum(np.column_stack([np.cos(angle), np.sin(angle)]) * 8e-4, axis=0) * 0.2
    xy = xy - xy.mean(axis=0) + [0.25, 0.5]
    m = cfg.motion
    p = plan.plan_motion(xy, speed=m.speed, acceleration=m.acceleration, cornering=m.cornering)
    base = place.sheet_to_base(p.path, cfg.sheet)
    programs = urscript.emit_programs(base, p, cfg, q_start=np.array([0, -1.5, 1.5, -1.5, -1.5, 0]))
    return cfg, p, base, programs


def test_chunks_structure_and_moves(setup) -> None:  # type: ignore[no-untyped-def]
    cfg, p, _base, programs = setup
    assert len(programs) == 3  # 1000 moves in programs of at most 400
    assert [q.moves for q in programs] == [400, 400, 200]
    text = "".join(q.text for q in programs)
    assert text.isascii()
    assert text.count("def chitrakar_") == 3 and text.count("\nend\n") == 3
    assert text.count("movej(") == 1 and "movej(" in programs[0].text
    # every program approaches from above, touches down, and ends by lifting the pen
    for q in programs:
        assert q.text.count("# above the start") == q.text.count("# touch down") == 1
        assert q.text.count("# lift") == 1
        assert q.text.rstrip().splitlines()[-2].endswith("# lift")
        # no seam leaves the pen on the paper: the last move of every program is the lift
        moves = [ln.strip() for ln in q.text.splitlines() if ln.strip().startswith("move")]
        assert moves[-1].endswith("# lift") and "movep" not in moves[-1]
    # each program ends with a stop (r=0), lifts, and the next comes down exactly there
    lifted = f"{cfg.motion.pen_up:.6f}"
    for a, b in itertools.pairwise(programs):
        last_move = [ln for ln in a.text.splitlines() if ln.strip().startswith("movep")][-1]
        assert last_move.rstrip().endswith("r=0.000000)")
        xy = last_move.split("p[")[1].split(", ")[:2]
        lift = a.text.splitlines()[-2]
        approach, touch = b.text.splitlines()[4:6]
        assert approach.strip().startswith("movel(") and "above the start" in approach
        assert approach.split("p[")[1].split(", ")[:3] == [*xy, lifted]
        assert lift.split("p[")[1].split(", ")[:3] == [*xy, lifted]
        assert touch.split("p[")[1].split(", ")[:2] == xy and touch.endswith("# touch down")
    touch_s = cfg.motion.pen_up / cfg.motion.approach_speed
    assert sum(q.planned_s for q in programs) == pytest.approx(
        p.total_time + 2 * touch_s * len(programs)
    )
    # each program states its planned time; the sender's time-left estimate reads it back
    from chitrakar.machine.urscript import planned_seconds

    for q in programs:
        assert f"  # planned {q.planned_s:.3f} s\n" in q.text
        assert planned_seconds(q.text) == pytest.approx(q.planned_s, abs=1e-3)
        unstated = q.text.replace(f"  # planned {q.planned_s:.3f} s\n", "")
        assert planned_seconds(unstated) > 0  # older scripts: estimated from the moves
    # (the joint configuration here is made up: the kinematic check is in test_hostile.py)
    assert urscript.check_script(text, cfg, kinematics=False) == []


def test_blends_are_bounded_and_never_overlap(setup) -> None:  # type: ignore[no-untyped-def]
    cfg, _, base, programs = setup
    radii = [float(r) for r in re.findall(r"r=([0-9.]+)\)", programs[0].text)]
    assert max(radii) <= cfg.motion.blend + 1e-12
    r = urscript.blend_radii(base, cfg.motion.blend)
    lengths = np.linalg.norm(np.diff(base, axis=0), axis=1)
    assert (r[1:-1] <= 0.45 * np.minimum(lengths[:-1], lengths[1:]) + 1e-12).all()
    assert (r[1:-1] + r[2:] <= lengths[1:] + 1e-12).all()


@pytest.mark.slow
def test_checker_rejects_overlapping_blends_and_out_of_sheet(setup) -> None:  # type: ignore[no-untyped-def]
    cfg, _, _, programs = setup
    text = programs[0].text
    lines = text.splitlines()
    i = next(k for k, ln in enumerate(lines) if "movep" in ln and "r=0.0000" in ln and k > 10)
    lines[i] = re.sub(r"r=[0-9.]+\)", "r=0.050000)", lines[i])
    problems = urscript.check_script("\n".join(lines) + "\n", cfg, kinematics=False)
    assert any("exceeds 0.45" in p.message for p in problems)
    assert any("overlaps" in p.message for p in problems)
    far = re.sub(r"movep\(p\[[0-9.-]+,", "movep(p[1.900000,", text, count=1)
    far_problems = urscript.check_script(far, cfg, kinematics=False)
    assert any("outside the sheet box" in p.message for p in far_problems)
    for bad, message in [
        (text.replace("end\n", ""), "not closed"),
        ("movel(p[0,0,0,0,0,0], a=1, v=1)\n", "outside a def"),
        (text.replace("set_tcp", "popup", 1), "unexpected statement"),
        (text.replace("a=1.2000", "a=99.0", 1), "acceleration"),
        (text.replace("v=0.2500", "v=5.0", 1), "speed"),
        (text + "# caf\u00e9\n", "non-ASCII"),
        (text.replace("3.141593", "3.0", 1), "orientation"),
    ]:
        found = urscript.check_script(bad, cfg, kinematics=False)
        assert any(message in p.message for p in found), message


def test_dry_run_is_lifted_everywhere(setup) -> None:  # type: ignore[no-untyped-def]
    cfg, p, base, _ = setup
    dry = urscript.emit_programs(base, p, cfg, q_start=np.zeros(6), dry_run=True)
    zs = [
        float(z) for z in re.findall(r"p\[[^,]+, [^,]+, ([-0-9.]+),", "".join(d.text for d in dry))
    ]
    assert min(zs) == pytest.approx(cfg.motion.pen_up)
    assert "touch down" not in dry[0].text and "# lift" not in dry[-1].text
    report = urscript.inspect_script("".join(d.text for d in dry), cfg, kinematics=False)
    assert report.problems == [] and report.pen_up_only(cfg)
