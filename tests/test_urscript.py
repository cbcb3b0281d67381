from __future__ import annotations

import itertools
import re
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _harness import edited, refused_by_check_and_send, run_cli
from hypothesis import given, settings
from hypothesis import strategies as st

from chitrakar.machine import config, place, plan, urscript, urscript_check, urscript_reader
from chitrakar.machine.urscript_reader import read_programs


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
    # each touch-down and lift from rest to rest: the cruise plus the time to reach its speed
    touch_s = cfg.motion.pen_up / cfg.motion.approach_speed + cfg.motion.approach_speed / 0.5
    assert urscript.touch_seconds(cfg.motion) == pytest.approx(touch_s)
    assert sum(q.planned_s for q in programs) == pytest.approx(
        p.total_time + 2 * touch_s * len(programs)
    )
    # each program states its planned time; the sender's time-left estimate reads it back
    for q in programs:
        assert f"  # planned {q.planned_s:.3f} s\n" in q.text
        [read] = read_programs(q.text)
        assert read.seconds == pytest.approx(q.planned_s, abs=1e-3)
        unstated = q.text.replace(f"  # planned {q.planned_s:.3f} s\n", "")
        [older] = read_programs(unstated)
        assert older.planned_s is None and older.seconds > 0  # estimated from the moves
    # (the joint configuration here is made up: the kinematic check is in the hostile inputs below)
    assert urscript_check.check_script(text, cfg, kinematics=False) == []


def test_blends_are_bounded_and_never_overlap(setup) -> None:  # type: ignore[no-untyped-def]
    cfg, _, base, programs = setup
    radii = [float(r) for r in re.findall(r"r=([0-9.]+)\)", programs[0].text)]
    assert max(radii) <= cfg.motion.blend + 1e-12
    r = urscript.blend_radii(base, cfg.motion.blend)
    lengths = np.linalg.norm(np.diff(base, axis=0), axis=1)
    assert (r[1:-1] <= 0.49 * np.minimum(lengths[:-1], lengths[1:]) + 1e-12).all()
    assert (r[1:-1] + r[2:] <= lengths[1:] + 1e-12).all()


@pytest.mark.slow
def test_checker_rejects_overlapping_blends_and_out_of_sheet(setup) -> None:  # type: ignore[no-untyped-def]
    cfg, _, _, programs = setup
    text = programs[0].text
    lines = text.splitlines()
    i = next(k for k, ln in enumerate(lines) if "movep" in ln and "r=0.0000" in ln and k > 10)
    lines[i] = re.sub(r"r=[0-9.]+\)", "r=0.050000)", lines[i])
    problems = urscript_check.check_script("\n".join(lines) + "\n", cfg, kinematics=False)
    assert any("exceeds 0.49" in p.message for p in problems)
    assert any("overlaps" in p.message for p in problems)
    far = re.sub(r"movep\(p\[[0-9.-]+,", "movep(p[1.900000,", text, count=1)
    far_problems = urscript_check.check_script(far, cfg, kinematics=False)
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
        found = urscript_check.check_script(bad, cfg, kinematics=False)
        assert any(message in p.message for p in found), message


def test_dry_run_is_lifted_everywhere(setup) -> None:  # type: ignore[no-untyped-def]
    cfg, p, base, _ = setup
    dry = urscript.emit_programs(base, p, cfg, q_start=np.zeros(6), dry_run=True)
    zs = [
        float(z) for z in re.findall(r"p\[[^,]+, [^,]+, ([-0-9.]+),", "".join(d.text for d in dry))
    ]
    assert min(zs) == pytest.approx(cfg.motion.pen_up)
    assert "touch down" not in dry[0].text and "# lift" not in dry[-1].text
    report = urscript_check.inspect_script("".join(d.text for d in dry), cfg, kinematics=False)
    assert report.problems == [] and report.pen_up_only(cfg)


# --- one model: what the emitter writes, the reader gives back -------------------------------


def _as_written(program: urscript.Program) -> urscript.Program:
    """``program`` with its planned time as its text states it (to the millisecond; the
    emitter's record keeps the plan's exact sum)."""
    if program.planned_s is None:
        return program
    return replace(program, planned_s=float(f"{program.planned_s:.3f}"))


def _round_trips(programs: list[urscript.Program]) -> None:
    text = "".join(p.text for p in programs)
    read = read_programs(text)
    assert read == [_as_written(p) for p in programs]
    assert [p.text for p in read] == [p.text for p in programs]
    assert "".join(urscript.render_program(p) for p in read) == text


def _walk(seed: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    angle = np.cumsum(rng.normal(0, 0.8, n))
    xy = np.cumsum(np.column_stack([np.cos(angle), np.sin(angle)]) * 8e-4, axis=0) * 0.2
    return xy - xy.mean(axis=0) + [0.25, 0.5]


def test_the_reader_gives_back_every_program_the_emitter_writes(setup) -> None:  # type: ignore[no-untyped-def]
    from chitrakar.devices import resume

    cfg, p, base, programs = setup
    _round_trips(programs)
    assert [q.kind for q in programs] == ["drawing"] * 3
    assert [q.span for q in programs] == [
        urscript.Span(1, 3, 1, 400, 1000),
        urscript.Span(2, 3, 401, 800, 1000),
        urscript.Span(3, 3, 801, 1000, 1000),
    ]
    dry = urscript.emit_programs(base, p, cfg, q_start=np.zeros(6), dry_run=True)
    _round_trips(dry)
    assert all(q.dry_run for q in read_programs(dry[0].text))
    lift = urscript.lift_program(cfg)
    _round_trips([lift])
    assert read_programs(lift.text)[0].kind == "lift"
    for k in (0, 399, 400, 537, 999):
        resumed, _ = resume.resume_programs(programs, k, cfg)
        _round_trips(resumed)
        assert read_programs(resumed[0].text)[0].kind == "resume"


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    n=st.integers(3, 60),
    max_moves=st.integers(10, 25),
    dry_run=st.booleans(),
    vertex=st.floats(0, 1, exclude_max=True),
)
def test_round_trip_of_any_drawing_and_its_resume(
    seed: int, n: int, max_moves: int, dry_run: bool, vertex: float
) -> None:
    from chitrakar.devices import resume

    cfg = config.load_config(robot={"max_moves": max_moves})
    m = cfg.motion
    p = plan.plan_motion(
        _walk(seed, n), speed=m.speed, acceleration=m.acceleration, cornering=m.cornering
    )
    base = place.sheet_to_base(p.path, cfg.sheet)
    q_start = np.random.default_rng(seed).uniform(-3, 3, 6)
    programs = urscript.emit_programs(base, p, cfg, q_start=q_start, dry_run=dry_run)
    _round_trips(programs)
    assert sum(q.moves for q in programs) == len(base) - 1
    if not dry_run:
        resumed, _ = resume.resume_programs(programs, int(vertex * (len(base) - 1)), cfg)
        _round_trips(resumed)


def test_only_the_reader_holds_urscript_regexes() -> None:
    """No module but :mod:`chitrakar.machine.urscript_reader` matches URScript with a regex:
    every call of the ``re`` module, and every pattern compiled, in the package is looked at."""
    import ast
    from pathlib import Path

    import chitrakar

    words = ("movep", "movel", "movej", "set_tcp", "def ", "end", "planned", "vertices", "p\\[")
    words += ("pose_add", "get_actual_tcp_pose", "_NUM", "program ", "lift", "touch")
    offenders, reader_patterns = [], 0
    for path in sorted(Path(chitrakar.__file__).parent.rglob("*.py")):
        source = path.read_text()
        for node in ast.walk(ast.parse(source)):
            if not (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Attribute)
                and isinstance(node.func.value, ast.Name)
                and node.func.value.id == "re"
                and node.args
            ):
                continue
            pattern = ast.get_source_segment(source, node.args[0]) or ""
            if not any(word in pattern for word in words):
                continue
            if path.name == "urscript_reader.py":
                reader_patterns += 1
            else:
                offenders.append(f"{path.name}:{node.lineno}: {pattern[:60]}")
    assert offenders == []
    assert reader_patterns >= 6  # the test sees the reader's own patterns


def test_a_planned_time_that_is_not_a_number_is_not_read(setup) -> None:  # type: ignore[no-untyped-def]
    cfg, _, _, programs = setup
    stated = f"  # planned {programs[0].planned_s:.3f} s\n"
    garbled = programs[0].text.replace(stated, "  # planned 1.2.3 s\n")
    [read] = read_programs(garbled)
    assert read.planned_s is None and read.seconds > 0  # estimated from the moves instead
    assert urscript_check.check_script(garbled, cfg, kinematics=False) == []


# hostile inputs (from the hostile passes)


def test_planned_scripts_pass_the_check(scripts: dict[str, Path]) -> None:
    cfg = config.load_config(scripts["config"])
    for name in ("real", "dry"):
        report = urscript_check.inspect_script(scripts[name].read_text(), cfg)
        assert report.problems == [] and report.programs >= 3
        assert report.pen_up_only(cfg) == (name == "dry")


def test_tcp_must_equal_the_configured_one(
    scripts: dict[str, Path], make_fake_ur: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    text = scripts["real"].read_text()
    bad = re.sub(r"set_tcp\(p\[[^\]]*\]\)", "set_tcp(p[0, 0, -0.5, 0, 0, 0])", text, count=1)
    assert bad != text
    refused_by_check_and_send(
        edited(scripts, "tcp.script", bad),
        scripts,
        make_fake_ur,
        capsys,
        r"TCP differs from \[tool\]",
    )


def test_joint_move_within_ur5_limits_and_onto_the_approach(
    scripts: dict[str, Path], make_fake_ur: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    text = scripts["real"].read_text()
    wild = re.sub(r"movej\(.*\)", "movej([0, 0, 0, 0, 0, 0], a=1000, v=1000)", text, count=1)
    cfg = config.load_config(scripts["config"])
    messages = [p.message for p in urscript_check.inspect_script(wild, cfg).problems]
    assert any("joint speed 1000 rad/s" in m for m in messages)
    assert any("joint acceleration 1000" in m for m in messages)
    assert any("movej puts the pen tip" in m for m in messages)
    refused_by_check_and_send(
        edited(scripts, "movej.script", wild), scripts, make_fake_ur, capsys, "joint speed"
    )
    # slow and gentle, but to other joints: the pen would not arrive above the start
    joints = re.search(r"movej\(\[([^\]]*)\]", text)
    assert joints is not None
    q = [float(v) for v in joints.group(1).split(",")]
    q[1] += 0.05
    moved = text.replace(joints.group(1), ", ".join(f"{v:.6f}" for v in q), 1)
    problems = urscript_check.inspect_script(moved, cfg).problems
    assert len(problems) == 1 and "movej puts the pen tip" in problems[0].message
    # a second joint move, in a later program, could change the arm's branch mid-drawing
    movej = re.search(r"  movej\(.*\)\n", text)
    assert movej is not None
    second = text.index("def chitrakar_002():")
    tcp_end = text.index("\n", text.index("set_tcp", second)) + 1
    twice = text[:tcp_end] + movej.group(0) + text[tcp_end:]
    problems = urscript_check.inspect_script(twice, cfg).problems
    assert [p.message for p in problems][:1] == ["movej only at the start of the first program"]


def test_every_program_starts_with_the_approach_above_the_paper(
    scripts: dict[str, Path], make_fake_ur: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    lines = scripts["real"].read_text().splitlines()
    approaches = [i for i, line in enumerate(lines) if "# above the start" in line]
    assert len(approaches) >= 3  # one per program
    for i in (approaches[0], approaches[1]):  # the first program's, and a later one's
        cut = "\n".join(lines[:i] + lines[i + 1 :]) + "\n"
        refused_by_check_and_send(
            edited(scripts, "no-approach.script", cut),
            scripts,
            make_fake_ur,
            capsys,
            "does not start with the approach 10 mm above the paper",
        )
    touches = [i for i, line in enumerate(lines) if line.endswith("# touch down")]
    cut = "\n".join(lines[: touches[1]] + lines[touches[1] + 1 :]) + "\n"
    problems = urscript_check.inspect_script(cut, config.load_config(scripts["config"])).problems
    assert [p.message for p in problems] == [
        "program 2 moves the pen 0.000 mm above the paper with no straight touch-down from "
        "the approach"
    ]
    lifts = [i for i, line in enumerate(lines) if line.endswith("# lift")]
    cut = "\n".join(lines[: lifts[0]] + lines[lifts[0] + 1 :]) + "\n"
    problems = urscript_check.inspect_script(cut, config.load_config(scripts["config"])).problems
    assert any("does not end by lifting the pen" in p.message for p in problems)


def test_every_pose_must_be_reachable_on_the_joint_moves_branch(scripts: dict[str, Path]) -> None:
    cfg = config.load_config(scripts["config"])
    lines = scripts["real"].read_text().splitlines()
    i = next(k for k, line in enumerate(lines) if line.strip().startswith("movep(")) + 20
    # a far corner of the sheet: inside the sheet box, but not on the way the arm draws
    lines[i] = re.sub(r"p\[[^,]+, [^,]+,", "p[0.740000, 0.490000,", lines[i])
    problems = urscript_check.inspect_script("\n".join(lines) + "\n", cfg).problems
    assert len(problems) == 1 and problems[0].line == i + 1
    assert "the arm cannot draw this as written: point" in problems[0].message
    assert "(0.740, 0.490, 0.000) m needs a jump" in problems[0].message
    assert (
        urscript_check.inspect_script("\n".join(lines) + "\n", cfg, kinematics=False).problems == []
    )


def test_a_script_without_programs_is_refused(
    scripts: dict[str, Path], make_fake_ur: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    for text in ("", "# only a comment\n"):
        refused_by_check_and_send(
            edited(scripts, "empty.script", text), scripts, make_fake_ur, capsys, "no program"
        )


def test_tool_speeds_within_the_configured_ones_with_the_stated_tolerance(
    scripts: dict[str, Path],
) -> None:
    cfg = config.load_config(scripts["config"])
    text = scripts["real"].read_text()
    first = re.search(r"movep\(.*v=([0-9.]+), r=", text)
    assert first is not None

    def with_speed(v: str) -> list[str]:
        at = first.start(1)
        changed = text[:at] + v + text[first.end(1) :]
        return [p.message for p in urscript_check.inspect_script(changed, cfg).problems]

    # speed 0.25 m/s; written with 4 decimals, allowed up to 0.25 x 1.001 + 0.00005
    assert with_speed("0.2502") == []
    assert with_speed("0.2504") == ["speed 0.2504 m/s above motion.speed = 0.25 m/s"]
    assert with_speed("0.9") == ["speed 0.9 m/s above motion.speed = 0.25 m/s"]
    touch = text.replace("v=0.0200)  # touch down", "v=0.2000)  # touch down", 1)
    assert [p.message for p in urscript_check.inspect_script(touch, cfg).problems] == [
        "speed 0.2 m/s above motion.approach_speed = 0.02 m/s"
    ]
    accel = text.replace("a=1.2000, v=", "a=3.0000, v=", 1)
    assert [p.message for p in urscript_check.inspect_script(accel, cfg).problems] == [
        "acceleration 3 m/s^2 above motion.acceleration = 1.2 m/s^2"
    ]
    # the same script held to a slower configuration than it was planned with
    slow = config.load_config(scripts["config"], motion={"speed": 0.1})
    assert any(
        "above motion.speed = 0.1" in p.message
        for p in urscript_check.inspect_script(text, slow).problems
    )


def test_split_programs_matches_what_the_check_counts(scripts: dict[str, Path]) -> None:
    text = scripts["real"].read_text()
    cfg = config.load_config(scripts["config"])
    assert (
        len(urscript_reader.split_programs(text))
        == urscript_check.inspect_script(text, cfg).programs
    )


@pytest.mark.parametrize("command", ["check", "send"])
def test_an_empty_script_is_an_error(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    script = tmp_path / "empty.script"
    for text in ("", "# nothing here\n"):
        script.write_text(text)
        host = ["--host", "127.0.0.1"] if command == "send" else []
        code, _, err = run_cli([command, str(script), *host], capsys)
        # check lists its problems above the error line; send says it in one line
        assert code == 2 and "no program (def ... end)" in err and "Traceback" not in err


def test_a_file_that_is_no_urscript_is_named_for_what_it_looks_like(
    setup: Any, tmp_path: Path, make_fake_ur: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    _, _, _, programs = setup
    script = "".join(p.text for p in programs)
    not_a_script = urscript_reader.not_a_script
    # a script, however broken, is the checker's to take apart line by line
    assert not_a_script(script) is None
    assert not_a_script(script.replace("end\n", "", 1)) is None
    assert not_a_script(script.split("\n", 1)[1]) is None  # its def lost: our moves, outside
    assert not_a_script("") is None and not_a_script("# only a comment\n") is None
    assert not_a_script("; from a slicer\nG28\nM3 S90\nG1 X1 Y2 F3000\n") == "G-code"
    assert not_a_script("IN;SP1;PU100,200;PD10,10,20,-5;") == "HPGL"
    assert not_a_script("\ufffdPNG\r\n\x1a\n\x00\x00") == "a PNG image"
    assert not_a_script('{"format": "chitrakar-curve", "version": 1}') == "a chitrakar curve.json"
    # send refuses it in the same one line, before it reaches the robot
    gcode = tmp_path / "draw.gcode"
    gcode.write_text("G21\nG90\nG0 X10 Y10\nG1 X20 Y10 F1200\n")
    fake = make_fake_ur()
    code, _, err = run_cli(
        ["send", str(gcode), "--host", "127.0.0.1", "--port", str(fake.secondary_port)], capsys
    )
    assert code == 2 and err.count("\n") == 1, err
    assert "not a URScript program: it looks like G-code (chitrakar plot draws" in err
    assert fake.programs == [] and fake.commands == []
