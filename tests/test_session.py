from __future__ import annotations

import json
import math
import signal
from collections.abc import Callable
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _harness import (
    chitrakar_process,
    error_line,
    process_ended,
    spans,
    usage_error_line,
    wait_until,
)
from fake_ur import FakeUR

from chitrakar.devices import resume, session, session_state
from chitrakar.devices.send import SendOptions
from chitrakar.errors import RobotError
from chitrakar.machine import config, place, plan, urscript
from chitrakar.machine.urscript import Program
from chitrakar.machine.urscript_check import check_script
from chitrakar.machine.urscript_reader import read_programs


@pytest.fixture(scope="module")
def drawing() -> tuple[config.DrawingConfig, list[Program], np.ndarray]:
    cfg = config.load_config(robot={"max_moves": 400})
    programs, base = _emit(cfg)
    return cfg, programs, base


def _emit(cfg: config.DrawingConfig, *, dry_run: bool = False) -> tuple[list[Program], np.ndarray]:
    """A 1000-vertex random walk as drawing programs (or a dry run), and its poses."""
    rng = np.random.default_rng(3)
    angle = np.cumsum(rng.normal(0, 0.8, 1000))
    xy = 0.25 + np.cumsum(np.column_stack([np.cos(angle), np.sin(angle)]) * 8e-4, axis=0) * 0.2
    xy = xy - xy.mean(axis=0) + [0.25, 0.5]
    m = cfg.motion
    p = plan.plan_motion(xy, speed=m.speed, acceleration=m.acceleration, cornering=m.cornering)
    base = place.sheet_to_base(p.path, cfg.sheet)
    q_start = np.array([0, -1.5, 1.5, -1.5, -1.5, 0])
    programs = urscript.emit_programs(base, p, cfg, q_start=q_start, dry_run=dry_run)
    return programs, np.round(base, 6)


def _text(programs: list[Program]) -> str:
    return "".join(p.text for p in programs)


def _drawn_vertices(texts: list[str], base: np.ndarray) -> list[int]:
    """The vertex index of every movep in ``texts`` (each pose found in the drawing)."""
    out = []
    for program in read_programs("".join(texts)):
        for move in (m for m in program.motions if m.kind == "movep"):
            xyz = np.array(move.target[:3])
            hit = np.flatnonzero(np.all(np.abs(base - xyz) < 5e-7, axis=1))
            assert len(hit) >= 1
            out.append(int(hit[-1]) if hit[-1] > 0 else 0)
    return out


def _run(fake: FakeUR, programs: list[Program], cfg: config.DrawingConfig, state: Path, **kw: Any):  # type: ignore[no-untyped-def]
    return session.draw_session(
        programs,
        _text(programs),
        "127.0.0.1",
        cfg,
        state_file=state,
        options=SendOptions(
            port=fake.secondary_port, dashboard_port=fake.dashboard_port, poll_interval=0.01
        ),
        **kw,
    )


@pytest.mark.slow
def test_resume_after_a_stop_continues_the_same_line(
    drawing, tmp_path: Path, make_fake_ur: Any
) -> None:  # type: ignore[no-untyped-def]
    cfg, programs, base = drawing
    state_file = tmp_path / "draw.script.session.json"
    control = session.SessionControl()
    seen: list[session.MoveProgress] = []

    def progress(p: session.MoveProgress) -> None:
        seen.append(p)
        if p.program == 1:
            control.stop()  # stop during the second program

    fake = make_fake_ur(run_polls=5)
    try:
        report, state = _run(fake, programs, cfg, state_file, control=control, on_progress=progress)
        first_run = [p.decode() for p in fake.programs]
    finally:
        fake.close()
    assert report.stopped and report.completed == 1
    saved = json.loads(state_file.read_text())
    assert saved["status"] == "stopped" and saved["completed"] == 1
    k = saved["acknowledged"]
    assert k == 400 == state.acknowledged  # the end of the program the controller finished
    # after the stop the pen was lifted where it stood
    assert "stop" in fake.commands
    assert (
        first_run[-1].startswith("def chitrakar_lift():")
        and "get_actual_tcp_pose()" in first_run[-1]
    )
    assert [p.move for p in seen] == sorted(p.move for p in seen) and seen[-1].moves == 1000

    fake = make_fake_ur(run_polls=2)
    resumed_progress: list[session.MoveProgress] = []
    try:
        report, state = _run(
            fake, programs, cfg, state_file, resume=True, on_progress=resumed_progress.append
        )
        second_run = [p.decode() for p in fake.programs]
    finally:
        fake.close()
    assert not report.stopped and state.status == "done" and state.acknowledged == 1000
    # numbered in the whole drawing, as before the stop: the resumed program is still the 2nd
    assert {p.programs for p in resumed_progress} == {len(programs)}
    assert resumed_progress[0].program == 1 and seen[-1].program == 1
    # before: the programs acknowledged; after: the resumed ones. Together: every vertex
    # 1..1000 exactly once, in order
    before = _drawn_vertices(first_run[: saved["completed"]], base)
    after = _drawn_vertices(second_run, base)
    assert before == list(range(1, k + 1)) and after == list(range(k + 1, 1001))
    # with a pen lift at k: lift where it stands, above vertex k, down onto it, then on
    resumed = second_run[0].splitlines()
    assert resumed[3].strip().startswith("movel(pose_add(get_actual_tcp_pose()")
    vertex_k = ", ".join(f"{v:.6f}" for v in base[k])
    above_k = ", ".join(f"{v:.6f}" for v in base[k] + [0, 0, cfg.motion.pen_up])
    assert above_k in resumed[4] and vertex_k in resumed[5] and resumed[5].endswith("# touch down")
    assert check_script("".join(second_run), cfg) == []


@pytest.mark.parametrize("k", [0, 1, 399, 400, 537, 999])
def test_resume_at_any_vertex(drawing, k: int) -> None:  # type: ignore[no-untyped-def]
    cfg, programs, base = drawing
    resumed, first = resume.resume_programs(programs, k, cfg)
    texts = [p.text for p in resumed]
    ranges = resume.program_ranges(programs)
    assert ranges[first].first <= k + 1 <= ranges[first].last
    before = [v for v in _drawn_vertices([p.text for p in programs], base) if v <= k]
    after = _drawn_vertices(texts, base)
    assert sorted(before + after) == list(range(1, 1001)) and after == list(range(k + 1, 1001))
    assert check_script("".join(texts), cfg) == []
    assert texts[0].count("# lift") == 2  # lifted where it stands, and at the program's end


def test_pause_and_play_through_the_dashboard(drawing, tmp_path: Path, make_fake_ur: Any) -> None:  # type: ignore[no-untyped-def]
    cfg, programs, _ = drawing
    control = session.SessionControl()
    states: list[str] = []

    def progress(p: session.MoveProgress) -> None:
        state = json.loads((tmp_path / "s.json").read_text())["status"]
        states.append(state)
        if p.program == 1 and not control.paused and "paused" not in states:
            control.pause()
        elif control.paused and states.count("paused") >= 3:
            control.play()

    fake = make_fake_ur(run_polls=3)
    try:
        report, state = _run(
            fake, programs, cfg, tmp_path / "s.json", control=control, on_progress=progress
        )
    finally:
        fake.close()
    assert "pause" in fake.commands and "play" in fake.commands
    assert fake.commands.index("pause") < fake.commands.index("play")
    assert states.count("paused") >= 3 and report.completed == 3 and state.status == "done"


def test_resume_refusals(drawing, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    cfg, programs, _ = drawing
    state_file = tmp_path / "s.json"
    with pytest.raises(session_state.SessionError, match="no session to resume"):
        session.draw_session(
            programs, _text(programs), "127.0.0.1", cfg, state_file=state_file, resume=True
        )
    session_state.save_state(
        state_file, session_state.SessionState("0" * 64, 3, 1000, 1, 400, "stopped")
    )
    with pytest.raises(session_state.SessionError, match="another version of the script"):
        session.draw_session(
            programs, _text(programs), "127.0.0.1", cfg, state_file=state_file, resume=True
        )
    digest = session_state.script_digest(_text(programs))
    session_state.save_state(
        state_file, session_state.SessionState(digest, 3, 1000, 3, 1000, "done")
    )
    with pytest.raises(session_state.SessionError, match="already finished"):
        session.draw_session(
            programs, _text(programs), "127.0.0.1", cfg, state_file=state_file, resume=True
        )
    # a damaged or edited state file is refused before anything is sent
    damaged = [
        ({"acknowledged": -5}, "acknowledged must be a vertex"),
        ({"acknowledged": 2000}, "acknowledged must be a vertex"),
        ({"acknowledged": "x"}, "acknowledged must be a vertex"),
        ({"vertices": 1.5}, "must be whole numbers"),
        ({"completed": 9}, "completed must be in 0..3"),
        ({"status": "drawing"}, "status must be one of"),
        ({"message": None}, "message must be text"),
        ({"vertices": 2000, "acknowledged": 10}, "records 3 programs and 2000 vertices"),
    ]
    good = asdict(session_state.SessionState(digest, 3, 1000, 1, 400, "stopped"))
    for changes, says in damaged:
        state_file.write_text(json.dumps({**good, **changes}))
        with pytest.raises(session_state.SessionError, match=says):
            session.draw_session(
                programs, _text(programs), "127.0.0.1", cfg, state_file=state_file, resume=True
            )


@pytest.mark.slow
def test_stop_mid_program_resumes_at_the_vertex_the_robot_reported(
    drawing, tmp_path: Path, make_fake_ur: Any
) -> None:  # type: ignore[no-untyped-def]
    cfg, programs, base = drawing
    state_file = tmp_path / "draw.script.session.json"
    control = session.SessionControl()
    seen: list[int] = []

    def progress(p: session.MoveProgress) -> None:
        seen.append(p.move)
        if p.move >= 550:
            control.stop()

    # the controller streams the tool position as the arm moves, each program over 40 polls
    fake = make_fake_ur(run_polls=40, stream_state=True, stream_poses=True)
    try:
        report, state = _run(fake, programs, cfg, state_file, control=control, on_progress=progress)
        first_run = [p.decode() for p in fake.programs]
        # the vertex the fake arm had passed when stopped: program 2 draws 401..800
        reached = 400 + fake.moves_done(1)
    finally:
        fake.close()
    assert report.stopped and report.completed == 1
    k = json.loads(state_file.read_text())["acknowledged"]
    assert k == state.acknowledged
    # inside the second program, where the arm came to rest (or one behind, in a blend)
    assert 550 <= k + 1 and reached - 1 <= k <= reached and k not in (400, 800)
    assert seen == sorted(seen)  # progress per move, forward only
    assert first_run[-1].startswith("def chitrakar_lift():")
    fake = make_fake_ur(run_polls=3)
    try:
        report, state = _run(fake, programs, cfg, state_file, resume=True)
        second_run = [p.decode() for p in fake.programs]
    finally:
        fake.close()
    assert state.status == "done"
    before = [v for v in _drawn_vertices(first_run, base) if v <= k]
    after = _drawn_vertices(second_run, base)
    # every vertex once: up to k before the stop, k+1.. after, with the pen lifted at k
    assert before == list(range(1, k + 1)) and after == list(range(k + 1, 1001))
    assert f"resume at vertex {k}," in second_run[0]
    vertex_k = ", ".join(f"{v:.6f}" for v in base[k])
    assert vertex_k in second_run[0].splitlines()[5]


@pytest.mark.slow
def test_a_resume_after_a_stop_goes_down_where_the_arm_stopped(
    drawing, tmp_path: Path, make_fake_ur: Any
) -> None:  # type: ignore[no-untyped-def]
    """Stopped mid-program and the pen lifted where it stood, then resumed on the same
    controller: the arm stands ``pen_up`` above the point where it stopped, and the resume
    goes down there, part-way along the move, not on the vertex before it (whose move up to
    the stop it used to draw again). This random walk crosses itself there: the line's pass
    82 vertices later is nearer to that point than the pass the arm stopped on, and is not
    taken (it would leave those 82 undrawn)."""
    cfg, programs, base = drawing
    state_file = tmp_path / "draw.script.session.json"
    control = session.SessionControl()

    def progress(p: session.MoveProgress) -> None:
        if p.move >= 550:
            control.stop()

    fake = make_fake_ur(run_polls=40, stream_state=True, stream_poses=True)
    report, state = _run(fake, programs, cfg, state_file, control=control, on_progress=progress)
    assert report.stopped and fake.programs[-1].startswith(b"def chitrakar_lift():")
    reached = 400 + fake.moves_done(1)  # the vertex the arm had passed when stopped
    lifted = fake.position
    assert lifted is not None and state.acknowledged <= reached
    before = len(fake.programs)
    seen: list[resume.Resumption] = []
    report, state = _run(fake, programs, cfg, state_file, resume=True, on_resume=seen.append)
    assert state.status == "done" and not report.stopped
    (plan,) = seen
    assert plan.vertex == reached and plan.down_at is not None and 0 < plan.fraction < 1
    assert plan.note.startswith(f"the arm stands {cfg.motion.pen_up * 1000:g} mm above the line")
    assert f"from vertex {reached} to {reached + 1} (lifted after a stop)" in plan.note
    resumed = [p.decode() for p in fake.programs[before:]]
    stood = (lifted[0], lifted[1], lifted[2] - cfg.motion.pen_up)
    assert math.dist(_touch_down(resumed[0].encode()), stood) < 2e-6
    assert _drawn_vertices(resumed, base) == list(range(reached + 1, 1001))
    assert check_script("".join(resumed), cfg) == []


def test_a_drawing_the_controller_ran_to_its_end_is_done(
    drawing, tmp_path: Path, make_fake_ur: Any
) -> None:  # type: ignore[no-untyped-def]
    """The sender killed in the last program, which the controller then ran to its end: the
    arm stands above the last vertex, and the resume sends nothing, the state says done."""
    cfg, programs, base = drawing
    state_file = tmp_path / "s.json"
    digest = session_state.script_digest(_text(programs))
    session_state.save_state(
        state_file, session_state.SessionState(digest, 3, 1000, 2, 900, "running", sent=3)
    )
    fake = make_fake_ur(run_polls=1, stream_state=True, stream_poses=True)
    x, y, z = base[1000]
    fake.jog((x, y, z + cfg.motion.pen_up))  # where the last program's lift leaves the arm
    seen: list[resume.Resumption] = []
    report, state = _run(fake, programs, cfg, state_file, resume=True, on_resume=seen.append)
    assert report.programs == 0 and fake.programs == [] and "stop" not in fake.commands
    assert seen[0].programs == [] and seen[0].note.startswith("the arm stands at or above")
    assert "program 3/3 ran to its end: nothing is left to draw" in seen[0].note
    assert state.status == "done" and json.loads(state_file.read_text())["status"] == "done"
    with pytest.raises(session_state.SessionError, match="already finished"):
        _run(fake, programs, cfg, state_file, resume=True)


@pytest.mark.slow
def test_the_checker_holds_resume_and_lift_programs_to_the_configuration(drawing) -> None:  # type: ignore[no-untyped-def]
    """The two programs a session adds pass the check, with every rule still applied to them:
    the TCP, the lift height and speeds, no movej, the lift in place only where it belongs."""
    cfg, programs, _ = drawing
    lift = urscript.lift_program(cfg).text
    assert lift.splitlines()[1].strip().startswith("set_tcp(")
    assert check_script(lift, cfg) == []
    texts = [p.text for p in resume.resume_programs(programs, 537, cfg)[0]]
    resumed = "".join(texts)
    assert check_script(resumed, cfg) == []

    def problems(text: str) -> list[str]:
        return [p.message for p in check_script(text, cfg)]

    here = urscript.render_move(urscript.lift_here(cfg.motion))
    # a lift-only program only on its own: not before (nor inside) a drawing
    assert any("send it on its own" in m for m in problems(lift + resumed))
    assert any("only in the first program" in m for m in problems(texts[0] + lift))
    # its TCP is the configured one, and it is set
    assert any("TCP differs" in m for m in problems(lift.replace("0.150000", "-0.500000", 1)))
    no_tcp = "\n".join(ln for ln in lift.splitlines() if "set_tcp" not in ln) + "\n"
    assert any("does not begin with set_tcp" in m for m in problems(no_tcp))
    # exactly pen_up, at most the approach speed and the configured acceleration
    assert any("not motion.pen_up" in m for m in problems(lift.replace("0.010000", "0.300000")))
    fast = lift.replace(f"v={cfg.motion.approach_speed:.4f}", "v=0.9000")
    assert any("above motion.approach_speed" in m for m in problems(fast))
    hard = lift.replace("a=0.5000", "a=4.0000")
    assert any("above motion.acceleration" in m for m in problems(hard))
    # a resumed drawing: no joint move, and the lift in place only as its first move
    lines = texts[0].splitlines()
    movej = next(ln for ln in programs[0].text.splitlines() if ln.strip().startswith("movej("))
    with_movej = "\n".join([*lines[:3], movej, *lines[3:]]) + "\n"
    assert any("no movej in a program that lifts" in m for m in problems(with_movej))
    late = "\n".join([*lines[:7], here, *lines[7:]]) + "\n"
    assert any("only as the first move" in m for m in problems(late))
    # after the lift, every rule of a program: e.g. the approach pen_up above the paper
    low = lines[4].replace(f"{float(lines[4].split('p[')[1].split(',')[2]):.6f}", "0.002000", 1)
    assert any(
        "does not start with the approach" in m
        for m in problems("\n".join([*lines[:4], low, *lines[5:]]) + "\n")
    )
    # and the reach check still runs: on the original joint move's branch
    q = np.array([float(v) for v in movej.split("[")[1].split("]")[0].split(",")])
    assert check_script(resumed, cfg, q_branch=q) == []


def test_a_resume_that_fails_its_check_sends_nothing(
    drawing, tmp_path: Path, make_fake_ur: Any
) -> None:  # type: ignore[no-untyped-def]
    cfg, programs, _ = drawing
    state_file = tmp_path / "s.json"
    digest = session_state.script_digest(_text(programs))
    session_state.save_state(
        state_file, session_state.SessionState(digest, 3, 1000, 1, 537, "stopped")
    )
    slow = config.load_config(robot={"max_moves": 400}, motion={"approach_speed": 0.01})
    fake = make_fake_ur(run_polls=1)
    try:
        with pytest.raises(session_state.SessionError, match="fail their check"):
            _run(fake, programs, slow, state_file, resume=True)
        assert fake.programs == [] and fake.commands == []
    finally:
        fake.close()
    # a dry run is not resumed (known by its poses: no touch-down, no lift)
    dry = read_programs(_text(_emit(cfg, dry_run=True)[0]))
    with pytest.raises(session_state.SessionError, match="dry run"):
        resume.resume_programs(dry, 537, cfg)


def test_the_moves_are_known_by_their_place_not_by_their_comments(drawing) -> None:  # type: ignore[no-untyped-def]
    # a hand edit of the comments (a script that passes its check, which ignores them) changes
    # nothing the session sends: the touch-down and the lift are found by position; it used to
    # fail resuming at vertex 0 with a KeyError, and took the comment-less script for a dry run
    cfg, programs, _ = drawing
    text = _text(programs)
    edited = read_programs(
        text.replace("# touch down", "# pen to paper").replace("# lift", "# pen up")
    )
    for vertex in (0, 1, 399, 400, 537):
        again, j = resume.resume_programs(edited, vertex, cfg)
        first, k = resume.resume_programs(programs, vertex, cfg)
        assert j == k
        assert [_strip(p) for p in again] == [_strip(p) for p in first]


def _strip(program: Program) -> list[tuple[str, tuple[float, ...], float, float]]:
    """What a program moves to, and how: its moves without their comments."""
    return [(m.kind, tuple(m.target), m.a, m.v) for m in program.motions]


#: A drawing of 13 moves in two programs, and the resume at vertex 10 and the lift program a
#: session sends for it: the bytes pinned (read from text, so no planner numbers are involved)
PINNED = Path(__file__).parent / "data" / "urscript"


def test_resume_and_lift_programs_are_pinned_to_the_byte() -> None:
    cfg = config.load_config(robot={"max_moves": 10})
    script = (PINNED / "drawing.script").read_text()
    programs = read_programs(script)
    assert "".join(urscript.render_program(p) for p in programs) == script
    resumed, first = resume.resume_programs(programs, 10, cfg)
    assert first == 1 and [p.text for p in resumed] == [
        (PINNED / "resumed-at-10.script").read_text()
    ]
    lift = (PINNED / "lift.script").read_text()
    assert urscript.lift_program(cfg).text == lift
    assert check_script(resumed[0].text, cfg) == [] and check_script(lift, cfg) == []


# hostile: the second pass (issue 27)


@pytest.fixture(scope="module")
def tour(curve_json: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Program]]:
    """A portrait's tour (3,000 stipples) planned for the robot, in three programs: the line
    comes back within a millimetre of itself constantly, as every drawing's does."""
    from chitrakar.cli import main

    script = tmp_path_factory.mktemp("tour") / "draw.script"
    main(["plan", str(curve_json), "-o", str(script), "-q"])
    return script, read_programs(script.read_text())


def _arm_samples(texts: list[str], first: list[int], hz: float = 5.0) -> list[list[Any]]:
    """For each program, what an arm drawing it streams, sampled at ``hz`` as `send` polls:
    (the vertex it has passed, its position), the fake arm's path (between the targets,
    corners cut by their blends) from where the last program left it."""
    from fake_ur import ArmPath

    out, position = [], None
    for text, start in zip(texts, first, strict=True):
        arm = ArmPath(text.encode(), position)
        times = np.arange(0.5 / hz, arm.duration, 1 / hz)
        out.append([(start + arm.moves_done(t), arm.at(t)) for t in times])
        position = arm.at(arm.duration)
    return out


def test_a_tour_that_passes_near_itself_is_never_acknowledged_ahead_of_the_arm(
    tour, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:  # type: ignore[no-untyped-def]
    """The positions an arm streams as it draws a tour, at 5 Hz, through the session: the
    vertex acknowledged after each is never one the arm has not passed; stopped anywhere, the
    rest read afterwards makes it exact, or one behind (stopped in a corner's blend, past the
    vertex or not cannot be told). It used to take the nearest of the next 256 targets within
    2 mm, which is often a later pass of the line: ahead of the arm."""
    _, programs = tour
    cfg = config.load_config()
    samples = _arm_samples(
        [p.text for p in programs], [r.first - 1 for r in resume.program_ranges(programs)]
    )
    behind: list[int] = []
    replay: dict[str, Any] = {}

    def send(texts, host, options, *, on_progress, on_pose, expected_seconds, **kw):  # type: ignore[no-untyped-def]
        for k, program in enumerate(samples):
            for n, (truth, position) in enumerate(program):
                on_pose(k, position)
                # says what was acknowledged (the time left: no estimate beyond the start)
                on_progress(k, len(texts), 0.0, sum(expected_seconds[k:]))
                acknowledged = replay["move"] - 1
                assert acknowledged <= truth, f"vertex {acknowledged} acknowledged at {truth}"
                behind.append(truth - acknowledged)
                if (k, n) == replay.get("stop"):
                    replay["truth"], replay["rest"] = truth, position
                    return session.SendReport(k + 1, k, True, 0.0)
        return session.SendReport(len(texts), len(texts), False, 0.0)

    def progress(p: session.MoveProgress) -> None:
        replay["move"] = p.move

    monkeypatch.setattr(session, "send_programs", send)
    monkeypatch.setattr(session, "_lift", lambda *a, **kw: None)
    monkeypatch.setattr(session, "_pose_at_rest", lambda *a: replay["rest"], raising=False)
    state_file = tmp_path / "s.json"
    _, state = session.draw_session(
        programs, _text(programs), "127.0.0.1", cfg, state_file=state_file, on_progress=progress
    )
    assert state.status == "done" and len(behind) > 300
    # behind, but not by much: the line's own near passes, not a lost arm
    assert np.median(behind) <= 1 and np.percentile(behind, 90) <= 5
    # stopped: where the arm came to rest, never ahead (40 stops a program: with 13 the share
    # of exact ones moved by 10 points between two tours of the same portrait)
    stops = [
        (k, int(f * len(program)))
        for k, program in enumerate(samples)
        for f in np.linspace(0.05, 0.95, 40)
    ]
    rest = []
    for stop in stops:
        replay["stop"] = stop
        _, state = session.draw_session(
            programs,
            _text(programs),
            "127.0.0.1",
            cfg,
            state_file=state_file,
            new_sheet=True,
            on_progress=progress,
        )
        assert state.status == "stopped" and state.acknowledged <= replay["truth"], stop
        rest.append(replay["truth"] - state.acknowledged)
    assert rest.count(0) >= 0.7 * len(stops) and rest.count(0) + rest.count(1) >= 0.95 * len(stops)


def test_an_arm_at_rest_on_a_tour_is_found_where_it_stands(tour) -> None:  # type: ignore[no-untyped-def]
    """Where an arm drawing a portrait's tour stands at rest (the fake arm's path, between
    the targets, corners cut by their blends, sampled at 5 Hz), with nothing of its program
    acknowledged and the whole program to search: found at the vertex it has passed, and the
    resume goes down where it stands. The line comes back within a millimetre of itself
    constantly: it is placed on the first pass of the line within reach, never ahead (the
    nearest segment of all, exact on this tour, is a later pass where the line crosses or
    nearly touches itself: the random walk's), but for a point within
    :data:`~chitrakar.devices.resume.SNAP` (5 um) of the next vertex along its move, taken
    as on it. Lifted by ``pen_up`` (our lift after a stop), found the same."""
    _, programs = tour
    cfg = config.load_config()
    ranges = resume.program_ranges(programs)
    lift = cfg.sheet.axes[2] * cfg.motion.pen_up
    samples = _arm_samples([p.text for p in programs], [r.first - 1 for r in ranges])
    points = {v: np.array(m.target[:3]) for v, m in resume.vertex_moves(programs).items()}
    found: list[int] = []
    for k, program in enumerate(samples):
        for truth, position in program:
            for seen in (np.array(position), position + lift):
                place = resume.locate_arm(programs, ranges[k].first - 1, k + 1, seen, lift)
                assert place is not None, (k, truth)
                found.append(place.vertex - truth)
                if place.vertex > truth:  # snapped onto the next vertex
                    a, b = points[truth], points[truth + 1]
                    along = np.dot(np.array(position) - a, b - a) / np.linalg.norm(b - a)
                    assert place.vertex == truth + 1 and math.dist(a, b) - along <= resume.SNAP
                if place.point is not None and place.vertex == truth:
                    assert math.dist(place.point, position) < 1e-9  # down where it stands
    # 802 rests (401, and each lifted) on this tour: 792 exact, 8 behind (an earlier pass
    # of the line within reach: from 2 to 109 vertices drawn again), 2 ahead by the snap
    assert len(found) > 600 and found.count(0) >= 0.97 * len(found) and max(found) <= 1
    assert found.count(1) <= 0.01 * len(found)


def _executed(fake: FakeUR, vertices: np.ndarray) -> list[int]:
    """The vertices the fake arm drew: each program's ``movep`` targets it reached, in order,
    found among ``vertices`` (the drawing's, by position)."""
    out = []
    for index, text in enumerate(fake.programs):
        moves = [m for p in read_programs(text.decode()) for m in p.motions if m.kind == "movep"]
        for move in moves[: fake.moves_done(index)]:
            hit = np.flatnonzero(np.all(np.abs(vertices - move.target[:3]) < 5e-7, axis=1))
            out.append(int(hit[-1]))
    return out


@pytest.mark.slow
def test_stopped_mid_tour_and_resumed_every_vertex_is_drawn(
    tour, tmp_path: Path, make_fake_ur: Any, monkeypatch: pytest.MonkeyPatch
) -> None:  # type: ignore[no-untyped-def]
    """End to end on 127.0.0.1: the fake arm streams where it is between the targets as it
    draws a portrait's tour; the vertex acknowledged after each position is never ahead of
    the arm there; stopped in the second program and resumed, the vertices the arm drew in
    the two runs are every vertex of the drawing, none skipped (and none twice but the one a
    corner's blend may hide). It used to acknowledge vertices ahead of the arm (a later pass
    of the line near it), which the resume then skipped, and lagged behind at a stop."""
    _, programs = tour
    cfg = config.load_config()
    ranges = resume.program_ranges(programs)
    moves = [m for p in programs for m in p.motions if m.kind == "movep"]
    vertices = np.array([programs[0].touch_down().target[:3], *(m.target[:3] for m in moves)])
    total = ranges[-1].last
    state_file = tmp_path / "draw.script.session.json"
    control = session.SessionControl()
    fake = make_fake_ur(run_polls=60, stream_state=True, stream_poses=True)
    fake.record_passed = True
    last: list[tuple[float, float, float]] = []
    ahead: list[tuple[int, int]] = []
    send_programs = session.send_programs

    def send(*args: Any, on_pose: Any = None, **kw: Any) -> Any:
        def pose(index: int, tcp: tuple[float, float, float]) -> None:
            on_pose(index, tcp)
            last[:] = [tcp]  # what the next progress says was acknowledged at

        return send_programs(*args, on_pose=pose if on_pose else None, **kw)

    def progress(p: session.MoveProgress) -> None:
        if last and last[0] in fake.passed_at:
            index, done = fake.passed_at[last[0]]
            if p.move - 1 > ranges[index].first - 1 + done:
                ahead.append((p.move - 1, ranges[index].first - 1 + done))
        if ahead or p.move >= ranges[1].first + 400:
            control.stop()

    monkeypatch.setattr(session, "send_programs", send)
    report, state = _run(fake, programs, cfg, state_file, control=control, on_progress=progress)
    passed = ranges[1].first - 1 + fake.moves_done(1)
    first_run = _executed(fake, vertices)
    fake.close()
    assert not ahead, f"acknowledged vertex {ahead[0][0]} where the arm had passed {ahead[0][1]}"
    assert report.stopped and report.completed == 1
    assert len(fake.passed_at) > 60  # between the targets: not a target each
    k = json.loads(state_file.read_text())["acknowledged"]
    assert k == state.acknowledged and passed - 1 <= k <= passed  # where it came to rest

    fake = make_fake_ur(run_polls=3)
    _, state = _run(fake, programs, cfg, state_file, resume=True)
    second_run = _executed(fake, vertices)
    assert state.status == "done" and f"resume at vertex {k}," in fake.programs[0].decode()
    assert set(first_run) | set(second_run) == set(range(1, total + 1))
    assert len(set(first_run) & set(second_run)) <= 1


def _unused_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_a_fresh_send_keeps_a_stopped_session_and_is_refused_over_it(
    drawing, tmp_path: Path, make_fake_ur: Any
) -> None:  # type: ignore[no-untyped-def]
    """A stopped drawing's resume point survives a fresh send: refused without ``new_sheet``
    (saying where it stopped), and with it kept until the first program goes to the
    controller (here: it cannot be reached). It used to be overwritten with vertex 0 at
    once."""
    cfg, programs, _ = drawing
    text = _text(programs)
    state_file = tmp_path / "s.json"
    session_state.save_state(
        state_file,
        session_state.SessionState(session_state.script_digest(text), 3, 1000, 1, 537, "stopped"),
    )
    before = state_file.read_bytes()
    fake = make_fake_ur(run_polls=1)
    with pytest.raises(session_state.UnfinishedSession) as refused:
        _run(fake, programs, cfg, state_file)
    assert "stopped at vertex 537 of 1,000" in str(refused.value)
    assert fake.programs == [] and fake.commands == [] and state_file.read_bytes() == before
    # asked for, but the controller cannot be reached: the state is the stopped one still
    port = _unused_port()
    for resuming, new_sheet in ((False, True), (True, False)):
        with pytest.raises(RobotError, match="refused"):
            session.draw_session(
                programs, text, "127.0.0.1", cfg, state_file=state_file,
                options=SendOptions(port=port, dashboard_port=port, timeout=1.0),
                resume=resuming, new_sheet=new_sheet,
            )  # fmt: skip
        assert state_file.read_bytes() == before
    # another version of the script, or a damaged state: refused as well (the sheet is drawn)
    session_state.save_state(
        state_file, session_state.SessionState("0" * 64, 3, 1000, 1, 537, "failed")
    )
    with pytest.raises(session_state.UnfinishedSession, match="another version of this script"):
        _run(fake, programs, cfg, state_file)
    state_file.write_text("{")
    with pytest.raises(session_state.UnfinishedSession, match="damaged or not one of ours"):
        _run(fake, programs, cfg, state_file)
    # a finished one is not in the way; and new_sheet draws it all again
    session_state.save_state(
        state_file,
        session_state.SessionState(session_state.script_digest(text), 3, 1000, 3, 1000, "done"),
    )
    _, state = _run(fake, programs, cfg, state_file)
    assert state.status == "done" and len(fake.programs) == 3
    session_state.save_state(state_file, replace(state, status="stopped", acknowledged=537))
    _, state = _run(fake, programs, cfg, state_file, new_sheet=True)
    assert state.status == "done" and len(fake.programs) == 6


def _own_script(scripts: dict[str, Path], folder: Path) -> tuple[Path, Path]:
    """A copy of the shared planned script (4 programs of at most 60 moves, 218 in all) and
    its configuration in ``folder``: its session is this test's alone."""
    script, config_file = folder / "draw.script", folder / "robot.toml"
    script.write_text(scripts["real"].read_text())
    config_file.write_text(scripts["config"].read_text())
    return script, config_file


def _send(script: Path, config_file: Path, fake: FakeUR, *extra: str) -> list[str]:
    return [
        "send", str(script), "-c", str(config_file), "--host", "127.0.0.1",
        "--port", str(fake.secondary_port), "--dashboard-port", str(fake.dashboard_port),
        "--poll-interval", "0.01", *extra,
    ]  # fmt: skip


def test_send_names_new_sheet_and_where_it_stopped(
    scripts: dict[str, Path], tmp_path: Path, make_fake_ur: Any, cli: Any
) -> None:
    script, config_file = _own_script(scripts, tmp_path)
    digest = session_state.script_digest(script.read_text())
    state_file = session_state.state_path(script)
    stopped = session_state.SessionState(digest, 4, 218, 1, 97, "stopped", "interrupted (Ctrl-C)")
    session_state.save_state(state_file, stopped)
    fake = make_fake_ur(run_polls=1)
    code, out, err = cli(_send(script, config_file, fake))
    line = usage_error_line(code, err)
    assert "unfinished, stopped at vertex 97 of 218 (interrupted (Ctrl-C))" in line
    assert "--resume" in line and "--new-sheet" in line and "sending" not in out + err
    assert fake.programs == [] and json.loads(state_file.read_text())["acknowledged"] == 97
    code, _, err = cli(_send(script, config_file, fake, "--resume", "--new-sheet"))
    assert "exclude each other" in usage_error_line(code, err)
    code, _, err = cli(_send(script, config_file, fake, "--new-sheet"))
    assert code == 0, err
    assert len(fake.programs) == 4 and json.loads(state_file.read_text())["status"] == "done"


@pytest.mark.subprocess
def test_a_send_killed_before_its_first_report_is_refused_then_resumed_each_vertex_once(
    scripts: dict[str, Path], tmp_path: Path, make_fake_ur: Any, cli: Any
) -> None:
    """``chitrakar send`` killed (SIGKILL) once the controller has taken its first program,
    before the sender's first report of it: the controller runs what it took, and the state
    on disk (written before the program went) says the drawing began. A send again is refused
    naming --resume and --new-sheet; --resume goes on from the first program's start once the
    controller is free, and every vertex is drawn once. The state used to be first written at
    the first report: such a kill left none, and a send again drew over the arm's drawing."""
    script, config_file = _own_script(scripts, tmp_path)
    state_file = session_state.state_path(script)
    planned = spans([p.text.encode() for p in read_programs(script.read_text())])
    assert len(planned) == 4 and planned[-1][1] == 218
    # the killed send's program runs until stopped on the pendant; the later ones briefly
    fake = make_fake_ur(run_polls=2, program_polls={0: 10**9}, stream_state=True, stream_poses=True)
    fake.hold_progress()
    proc = chitrakar_process(*_send(script, config_file, fake))
    try:
        wait_until(
            fake.progress_held.is_set, 60, "its first report, held", unless=process_ended(proc)
        )
        assert len(fake.programs) == 1 and fake.state == "PLAYING"
        saved = json.loads(state_file.read_text())  # on disk before the program went
        assert saved["status"] == "running" and saved["acknowledged"] == saved["completed"] == 0
    finally:
        proc.kill()
        proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    fake.release_progress(answer=False)  # the question it waited on is left unanswered
    assert json.loads(state_file.read_text()) == saved
    # a send again: refused, naming where it was cut off and both ways on; nothing sent
    asked = len(fake.commands)
    code, out, err = cli(_send(script, config_file, fake))
    line = usage_error_line(code, err)
    assert "this drawing is unfinished, cut off while running at vertex 0 of 218" in line
    assert "--resume" in line and "--new-sheet" in line and "sending" not in out + err
    assert len(fake.programs) == 1 and len(fake.commands) == asked
    # a resume while the arm still runs that program: refused, nothing sent over it
    code, _, err = cli(_send(script, config_file, fake, "--resume"))
    assert code == 3 and "a program is already under way" in error_line(err), err
    assert len(fake.programs) == 1 and json.loads(state_file.read_text()) == saved
    # stopped on the pendant, before its pen came down: resumed from the first vertex
    assert fake.answer("stop") == "Stopped" and fake.moves_done(0) == 0
    code, _, err = cli(_send(script, config_file, fake, "--resume"))
    assert code == 0, err
    assert json.loads(state_file.read_text())["status"] == "done"
    resumed = fake.programs[1:]
    assert resumed[0].startswith(b"def chitrakar_resume_001():")
    assert b"resume at vertex 0, program 1 of 4, vertices 1..60 of 218" in resumed[0]
    # every vertex once: none by the killed send's program, each by one program after it
    assert spans(resumed) == planned
    assert [fake.moves_done(k) for k in range(1, 5)] == [b - a + 1 for a, b in planned]


def _touch_down(program: bytes) -> tuple[float, float, float]:
    """Where a resume program puts its pen down (its touch-down's pose, x y z)."""
    line = next(ln for ln in program.decode().splitlines() if ln.endswith("# touch down"))
    x, y, z = (float(v) for v in line.split("p[")[1].split(",")[:3])
    return x, y, z


@pytest.mark.subprocess
@pytest.mark.parametrize(
    "ending",
    [
        "ran to its end",
        "stopped on the pendant",
        "stopped on the pendant, the flange reported",
        "jogged",
        "the flange reported, not its offset",
    ],
)
def test_a_send_killed_mid_program_resumes_where_the_arm_stands(
    scripts: dict[str, Path], tmp_path: Path, make_fake_ur: Any, cli: Any, ending: str
) -> None:
    """``chitrakar send`` killed (SIGKILL) in the middle of its second program: the
    controller runs that program on with no sender (to its end, or until stopped on the
    pendant), the arm beyond the last vertex acknowledged on disk (saved at most twice a
    second). ``--resume``, once nothing runs, reads where the arm stands and goes on from
    there: from the next program, or from the point on the line where it stopped, each
    vertex drawn once. An arm moved by hand (not on that line) goes on from the last vertex
    acknowledged, and says so. The resume used to go on from that vertex whatever the
    controller had drawn since: it drew the rest of the killed send's program twice.

    A controller that reports, once the program has ended, the pose of its default TCP (the
    flange, not the pen tip) and that TCP's offset is placed as exactly (the pose turned back
    into the pen tip's); one that does not report the offset leaves the position it gives
    unplaceable, and the resume goes on from the last vertex acknowledged, saying so."""
    script, config_file = _own_script(scripts, tmp_path)
    state_file = session_state.state_path(script)
    planned = spans([p.text.encode() for p in read_programs(script.read_text())])
    assert planned[:2] == [(1, 60), (61, 120)] and planned[-1][1] == 218
    # the second program takes 400 polls; the sender's reports of it held after 150
    fake = make_fake_ur(run_polls=2, program_polls={1: 400}, stream_state=True, stream_poses=True)
    fake.hold_progress(program=1, polls=150)
    proc = chitrakar_process(*_send(script, config_file, fake))
    try:
        wait_until(fake.progress_held.is_set, 60, "its report, held", unless=process_ended(proc))
        assert len(fake.programs) == 2 and fake.state == "PLAYING"
    finally:
        proc.kill()
        proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    fake.release_progress(answer=False)
    saved = json.loads(state_file.read_text())
    acked = saved["acknowledged"]
    # on disk: running, the controller may have taken 2 programs, a vertex behind the arm
    assert saved["status"] == "running" and saved["sent"] == 2
    assert 60 <= acked <= 60 + fake.moves_done(1) < 120
    if ending == "ran to its end":
        fake.run_to_end()
        assert fake.moves_done(1) == 60
    else:
        fake.run_polls_more(100)  # on with no sender, then stopped on the pendant
        assert fake.answer("stop") == "Stopped"
    reached = 60 + fake.moves_done(1)  # the last vertex the arm has passed
    assert acked < reached
    stood = fake.position
    assert stood is not None
    if "the flange reported" in ending:
        # the controller's default TCP once no program runs: the pose is the flange's,
        # 0.15 m above the pen tip (the drawing's TCP, as its programs set it)
        fake.idle_tcp = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        fake.report_tcp_offset = ending == "stopped on the pendant, the flange reported"
        assert b"set_tcp(p[0.000000, 0.000000, 0.150000," in fake.programs[1]
    if ending == "jogged":
        fake.jog((stood[0] + 0.02, stood[1], stood[2] + 0.03))
    code, out, err = cli(_send(script, config_file, fake, "--resume"))
    assert code == 0, err
    assert json.loads(state_file.read_text())["status"] == "done"
    note = out.splitlines()[1]
    resumed = fake.programs[2:]
    drawn = [(1, 60), (61, reached)]  # by the killed send's programs, as far as the arm went
    if ending == "ran to its end":
        assert note.startswith("the arm stands at or above vertex 120, between drawing moves")
        assert ": program 2/4 ran to its end; the resume starts there" in note
        assert f"(the last vertex acknowledged was {acked})" in note, note
        assert out.startswith("resuming at vertex 120: 2 of 4 programs")
        assert b"resume at vertex 120, program 3 of 4, vertices 121..180 of 218" in resumed[0]
    elif ending.startswith("stopped on the pendant"):
        # down again exactly where the arm stopped, part-way along its move
        where = f" of the way from vertex {reached} to {reached + 1}; the resume starts there"
        assert note.startswith("the arm stands on the line 0.") and where in note, note
        assert out.startswith(f"resuming at vertex {reached} + 0.")
        assert f"resume at vertex {reached},".encode() in resumed[0]
        assert math.dist(_touch_down(resumed[0]), stood) < 2e-6
        assert check_script(resumed[0].decode(), config.load_config(config_file)) == []
    else:
        assert note.startswith("the arm stands ") and " mm from the line the controller " in note
        kept = f"resuming at the last vertex acknowledged, {acked} (what was drawn after it"
        assert f"drawn since vertex {acked} (moved by hand?); {kept}" in note, note
        assert f"resume at vertex {acked},".encode() in resumed[0]
        drawn = [(1, 60), (61, acked)]  # counted to where it goes on from
    # every vertex once: those the arm passed before the resume, and the resumed programs'
    after = spans(resumed)
    vertices = [v for a, b in [*drawn, *after] for v in range(a, b + 1)]
    assert vertices == list(range(1, 219)), (drawn, after)
    assert [b for _, b in after] == [b for _, b in planned[-len(after) :]]
    assert [fake.moves_done(k) for k in range(2, 2 + len(after))] == [b - a + 1 for a, b in after]


def _failing_state_writes(
    monkeypatch: pytest.MonkeyPatch, path: Path, fails: Callable[[dict[str, Any]], bool]
) -> None:
    """Writes of ``path`` fail with ENOSPC, as on a full disk, from the first state that
    ``fails`` (in the real atomic_write: the temp file removed, the file left as it was)."""
    import errno
    import io

    from chitrakar import _fileio

    real = _fileio.atomic_write
    full = [False]

    def atomic_write(target: Path, write: Any) -> None:
        if Path(target) == path and not full[0]:
            buffer = io.BytesIO()
            write(buffer)
            full[0] = fails(json.loads(buffer.getvalue()))
        if Path(target) == path and full[0]:

            def write(handle: Any) -> None:
                raise OSError(errno.ENOSPC, "No space left on device")

        return real(target, write)

    monkeypatch.setattr(_fileio, "atomic_write", atomic_write)


def test_a_full_disk_mid_drawing_stops_lifts_and_keeps_the_last_state(
    scripts: dict[str, Path],
    tmp_path: Path,
    make_fake_ur: Any,
    monkeypatch: pytest.MonkeyPatch,
    cli: Any,
) -> None:
    """The state file cannot be written mid-drawing (ENOSPC): the drawing stops as a stop
    does (stop, the pen lifted where it stands, exit 4 naming the vertex and the resume), and
    the last state written stays on disk. It used to send stop without lifting the pen, exit
    2 ("nothing was sent") and leave the state "running". No room for a send's first state:
    nothing sent, send it again; for a resume's, the earlier state kept: resume it (it said
    "send it again", which a fresh send over the unfinished session refuses)."""
    script, config_file = _own_script(scripts, tmp_path)
    state_file = session_state.state_path(script)
    # no room for a fresh send's first state: nothing sent, nothing to resume
    _failing_state_writes(monkeypatch, state_file, lambda doc: True)
    fake = make_fake_ur(run_polls=1)
    code, _, err = cli(_send(script, config_file, fake))
    line = err.strip().splitlines()[-1]
    assert code == 4 and line.startswith("chitrakar: error: the drawing was not started: ")
    assert line.endswith("; once there is room, send it again"), line
    assert fake.programs == [] and not state_file.exists()
    monkeypatch.undo()
    # full once the second program is under way: the first one's end is the last written
    _failing_state_writes(monkeypatch, state_file, lambda doc: doc["acknowledged"] > 60)
    # the second program long enough for a write of its progress (at most two a second)
    fake = make_fake_ur(run_polls=20, program_polls={1: 300}, stream_state=True, stream_poses=True)
    code, _, err = cli(_send(script, config_file, fake))
    line = err.strip().splitlines()[-1]
    assert code == 4 and line.startswith("chitrakar: error: the drawing was stopped at vertex ")
    assert "No space left on device" in line and "pen lifted" in line
    assert "the state file keeps vertex 60," in line
    assert f"continue with: chitrakar send {script} --resume" in line
    assert "stop" in fake.commands and fake.programs[-1].startswith(b"def chitrakar_lift():")
    assert len(fake.programs) == 3  # the first program, the second stopped, the lift
    saved = json.loads(state_file.read_text())  # the last one written, whole
    assert saved["acknowledged"] == 60 and saved["completed"] == 1
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    # a resume with no room for its first state: nothing sent, the state kept, resumed later
    monkeypatch.undo()
    _failing_state_writes(monkeypatch, state_file, lambda doc: True)
    fake = make_fake_ur(run_polls=1)
    code, _, err = cli(_send(script, config_file, fake, "--resume"))
    line = err.strip().splitlines()[-1]
    assert code == 4 and line.startswith("chitrakar: error: the drawing was not started: ")
    assert f"; once there is room, continue with: chitrakar send {script} --resume" in line
    assert fake.programs == [] and json.loads(state_file.read_text()) == saved
    # and it resumes from there, once there is room
    monkeypatch.undo()
    fake = make_fake_ur(run_polls=1)
    code, _, err = cli(_send(script, config_file, fake, "--resume"))
    assert code == 0, err
    assert b"resume at vertex 60," in fake.programs[0]


@pytest.mark.parametrize("how", ["stop", "Ctrl-C"])
def test_a_refused_lift_says_where_it_stopped_and_that_the_pen_may_be_down(
    drawing, tmp_path: Path, make_fake_ur: Any, how: str
) -> None:  # type: ignore[no-untyped-def]
    """After a stop or Ctrl-C, the controller refuses the program that lifts the pen: the
    error says the drawing was stopped at vertex N and that the pen may still be on the
    paper. It used to say "stopped, but could not lift the pen" and neither."""
    cfg, programs, _ = drawing
    control = session.SessionControl()
    # the second program (the lift) is aborted by the controller as it arrives
    fake = make_fake_ur(run_polls=5, program_polls={0: 10**9}, runtime_exception=(1, "arrival"))

    def progress(p: session.MoveProgress) -> None:
        if fake.polls >= 3:
            if how == "Ctrl-C":
                raise KeyboardInterrupt
            control.stop()

    with pytest.raises(RobotError) as refused:
        _run(fake, programs, cfg, tmp_path / "s.json", control=control, on_progress=progress)
    message = str(refused.value)
    assert message.startswith("the drawing was stopped at vertex 0 of 1,000, but the pen could")
    assert "THE PEN MAY STILL BE ON THE PAPER" in message and "runtime error" in message
    assert "stop" in fake.commands and fake.programs[1].startswith(b"def chitrakar_lift():")
    assert json.loads((tmp_path / "s.json").read_text())["status"] == "stopped"


def test_a_full_disk_at_the_start_or_at_the_end_of_a_drawing(
    drawing, tmp_path: Path, make_fake_ur: Any, monkeypatch: pytest.MonkeyPatch
) -> None:  # type: ignore[no-untyped-def]
    """No room for the first state: stopped before the first program goes (nothing sent, no
    stop, no lift), the state file as it was. No room for the last one: the finished
    drawing's stale state file is removed, so that nothing resumes it."""
    cfg, programs, _ = drawing
    state_file = tmp_path / "s.json"
    _failing_state_writes(monkeypatch, state_file, lambda doc: True)
    fake = make_fake_ur(run_polls=5)
    with pytest.raises(
        session_state.StateNotSaved, match="nothing was sent to the robot"
    ) as stopped:
        _run(fake, programs, cfg, state_file)
    assert str(stopped.value).startswith("the drawing was not started: its session state")
    assert not stopped.value.resumable and not state_file.exists()
    assert fake.programs == [] and "stop" not in fake.commands
    monkeypatch.undo()
    _failing_state_writes(monkeypatch, state_file, lambda doc: doc["status"] == "done")
    fake = make_fake_ur(run_polls=1)
    _, state = _run(fake, programs, cfg, state_file)
    assert state.status == "done" and not state_file.exists()


def test_one_session_per_state_file_and_one_sender_per_robot(
    drawing, tmp_path: Path, make_fake_ur: Any
) -> None:  # type: ignore[no-untyped-def]
    import threading

    cfg, programs, _ = drawing
    state_file = tmp_path / "draw.script.session.json"
    fake = make_fake_ur(run_polls=2, program_polls={0: 10**9})  # the first runs until stopped
    control = session.SessionControl()
    outcome: list[object] = []
    first = threading.Thread(
        target=lambda: outcome.append(_run(fake, programs, cfg, state_file, control=control))
    )
    first.start()
    try:
        wait_until(fake.program_arrived.is_set, 10, "the first drawing's program")
        wait_until(state_file.exists, 10, "its state written (before the program went)")
        # the same sheet's session, even to another robot, and the same robot for another
        # sheet: both refused at once, nothing sent, the running session's state untouched
        other = make_fake_ur()
        with pytest.raises(RobotError, match=r"session in .* is in use"):
            _run(other, programs, cfg, state_file, new_sheet=True)
        with pytest.raises(RobotError, match=r"robot at 127\.0\.0\.1:.* is in use"):
            _run(fake, programs, cfg, tmp_path / "other.session.json")
        assert other.programs == [] and len(fake.programs) == 1
        assert json.loads(state_file.read_text())["status"] == "running"
    finally:
        control.stop()
        first.join(30)
    report, _ = outcome[0]  # type: ignore[misc]
    # its stop and its lift under the same lock: the lift came right after its own stop
    assert report.stopped and fake.programs[-1].startswith(b"def chitrakar_lift():")
