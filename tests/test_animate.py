"""The time-lapse (chitrakar.output.animate, ``chitrakar animate``, the Studio's download):
frames, pace, ink, the files decoded back, the command's errors; the hostile inputs at the end."""

from __future__ import annotations

import dataclasses
import itertools
import json
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _harness import wobbly_ring, write_curve
from PIL import Image, ImageSequence

from chitrakar.errors import ChitrakarError, MissingDependencyError, OutputError
from chitrakar.machine.config import load_config
from chitrakar.machine.job import plan_drawing
from chitrakar.machine.request import DrawingRequest, request_config
from chitrakar.output import animate
from chitrakar.output.animate import (
    AnimationSettings,
    Timeline,
    animation_frames,
    frame_layout,
    timeline_from_plan,
    write_animation,
)
from chitrakar.output.export import read_curve
from chitrakar.output.render import render_curve, render_drawing

SMALL = {"long_side_px": 160}


def ring_timeline(n: int = 400, pen_px: float = 3.0) -> Timeline:
    """The wobbly ring, closed, drawn at a steady pace of 1 s per vertex."""
    ring = wobbly_ring(n)
    path = np.vstack([ring, ring[:1]])
    return Timeline(path, np.arange(len(path), dtype=float), 300, 300, pen_px)


def drawing_part(frame: Image.Image, timeline: Timeline, settings: AnimationSettings) -> np.ndarray:
    w, h = frame_layout(timeline, settings).drawing_size
    return np.asarray(frame)[:h, :w]


@pytest.mark.parametrize(("duration", "fps"), [(2.0, 10.0), (1.5, 30.0), (20.0, 30.0)])
def test_the_video_has_duration_times_fps_frames(duration: float, fps: float) -> None:
    settings = AnimationSettings(duration_s=duration, fps=fps, long_side_px=64)
    frames = list(f.size for f in animation_frames(ring_timeline(60), settings))
    assert len(frames) == settings.frames == round(duration * fps)
    assert len(set(frames)) == 1 and all(side % 2 == 0 for side in frames[0])


def test_the_last_frames_are_the_drawing_at_the_pens_width() -> None:
    timeline = ring_timeline(pen_px=4.0)
    settings = AnimationSettings(duration_s=4, fps=10, **SMALL)
    frames = [drawing_part(f, timeline, settings) for f in animation_frames(timeline, settings)]
    scale = 160 / 300
    still = np.asarray(render_curve(timeline.path[:-1], 300, 300, scale=scale, line_px=4 * scale))
    # the pen's width: the same still picture as the portrait's own (render_drawing)
    assert np.array_equal(
        still, np.asarray(render_drawing(timeline.path[:-1], 300, 300, pen_px=4.0, scale=scale))
    )
    held = settings.hold_frames + 1  # the hold, and the drawing frame at the end of the plan
    assert held > 1
    for frame in frames[-held:]:
        assert np.array_equal(frame, still)
    assert not np.array_equal(frames[-held - 1], still)  # still drawing just before
    # a thicker pen puts more ink down
    thick = render_curve(timeline.path[:-1], 300, 300, scale=scale, line_px=8 * scale)
    assert np.asarray(thick).sum() < still.sum()


def test_the_ink_only_grows_and_starts_from_a_blank_sheet() -> None:
    timeline = ring_timeline()
    settings = AnimationSettings(duration_s=3, fps=20, **SMALL)
    frames = [
        drawing_part(f, timeline, settings).copy() for f in animation_frames(timeline, settings)
    ]
    assert (frames[0] == 255).all()
    ink = [int((255 - f.astype(int)).sum()) for f in frames]
    for before, after in itertools.pairwise(frames):
        assert (after <= before).all()  # no pixel ever gets lighter
    drawing = len(frames) - settings.hold_frames
    assert all(a < b for a, b in itertools.pairwise(ink[:drawing]))


def test_the_pace_is_the_plans() -> None:
    """Half the vertices take 90 % of the time: at half time the pen is still in that half."""
    ring = wobbly_ring(400)
    path = np.vstack([ring, ring[:1]])
    steps = np.where(np.arange(400) < 200, 9.0, 1.0)  # the first half slow
    times = np.concatenate([[0.0], np.cumsum(steps)])
    timeline = Timeline(path, times, 300, 300, 3.0)
    settings = AnimationSettings(duration_s=2.2, fps=10, clock=False, **SMALL)
    frames = [np.asarray(f).copy() for f in animation_frames(timeline, settings)]
    drawing = settings.frames - settings.hold_frames
    middle = frames[(drawing - 1) // 2]  # the planned time's middle
    scale = 160 / 300
    first = render_curve(path[:150], 300, 300, scale=scale, line_px=3 * scale)  # closed: a chord
    second = np.asarray(render_curve(path[230:400], 300, 300, scale=scale, line_px=3 * scale))
    # the slow half about half drawn (the frame at t = 1800 / 2 s: vertex 100 of 200), none of
    # the fast half
    assert (middle[second < 128] > 200).mean() > 0.9
    assert (middle[np.asarray(first) < 128] < 128).mean() > 0.3


def test_the_clock_says_the_planned_time() -> None:
    assert animate.clock_text(0, 95) == "0:00 / 1:35"
    assert animate.clock_text(2399.4, 2400) == "39:59 / 40:00"
    assert animate.clock_text(59, 3600) == "0:00:59 / 1:00:00"
    # to the nearest second, the Studio's rule: a finished clock says the planned time as
    # `plan` prints it, to the second (the demo ring's robot plan, 4.55 s, ended at 0:04, and
    # the plotter's, 13.99 s, at 0:13); the hours too when the total rounds to one
    assert animate.clock_text(4.548, 4.548) == "0:05 / 0:05"
    assert animate.clock_text(13.987, 13.987) == "0:14 / 0:14"
    assert animate.clock_text(2399.9, 2400) == "40:00 / 40:00"
    assert animate.clock_text(3599.6, 3599.6) == "1:00:00 / 1:00:00"
    assert animate.clock_text(0.4, 95) == "0:00 / 1:35"
    assert animate.clock_text(-1, 1) == "0:00 / 0:01"
    timeline = ring_timeline()
    on = AnimationSettings(duration_s=1, fps=10, **SMALL)
    off = AnimationSettings(duration_s=1, fps=10, clock=False, **SMALL)
    assert frame_layout(timeline, on).size[1] > frame_layout(timeline, off).size[1] == 160
    strips = [np.asarray(f)[160:].copy() for f in animation_frames(timeline, on)]
    assert (strips[0] < 128).any() and not np.array_equal(strips[0], strips[5])


@pytest.mark.parametrize("long_side", [64, 100, 160, 250, 400, 1080])
def test_the_caption_never_runs_into_the_clock(long_side: int) -> None:
    # at --resolution 400 the caption ran under the clock: "0.5 mm p0:52 / 1:41"
    timeline = ring_timeline()
    timeline = dataclasses.replace(timeline, times=timeline.times * 6000 / timeline.total_s)
    caption = "Universal Robots UR5, 150 mm, 0.5 mm pen"

    def last_strip(text: str) -> np.ndarray:
        settings = AnimationSettings(duration_s=1, fps=4, long_side_px=long_side, caption=text)
        top = frame_layout(timeline, settings).drawing_size[1]
        *_, last = animation_frames(timeline, settings)
        return np.asarray(last)[top + 1 :].copy()  # below the strip's rule

    clock = np.nonzero((last_strip("") < 250).any(axis=0))[0]
    both = last_strip(caption)
    width = both.shape[1]
    assert clock.size and clock.min() > 0 and clock.max() < width - 1  # the clock is whole
    words = np.nonzero((both != last_strip("")).any(axis=0))[0]
    if words.size:  # shortened or left out where there is no room, never under the clock
        assert words.max() < clock.min() - 2, (words.max(), clock.min())
    if long_side >= 400:
        assert words.size  # room for the caption, or some of it


def test_a_caption_is_shortened_by_clauses_then_cut() -> None:
    fits = animate.fit_caption
    caption = "Universal Robots UR5, 150 mm, 0.5 mm pen"
    assert fits(caption, 100, len) == caption
    assert fits(caption, 30, len) == "Universal Robots UR5, 150 mm"
    assert fits(caption, 12, len) == "Universal R…"
    assert fits(caption, 4, len) == ""  # "U…" says nothing


def test_a_plan_becomes_a_timeline_in_the_curves_frame() -> None:
    ring = wobbly_ring(400)
    config = load_config(None)
    job = plan_drawing(ring, 300, 300, config, check_reach=False, motion_only=True)
    assert job.programs == []
    full = plan_drawing(ring, 300, 300, config, check_reach=False)
    assert np.array_equal(full.plan.times, job.plan.times)  # the same motion, no program
    timeline = timeline_from_plan(job.plan, job.placement, 300, 300, pen_mm=0.5)
    # every vertex drawn is one of the curve's (the plan only drops vertices), in order
    nearest = [int(np.argmin(np.hypot(*(ring - p).T))) for p in timeline.path[:-1]]
    assert np.allclose(timeline.path[:-1], ring[nearest], atol=1e-9)
    assert nearest == sorted(nearest) and np.array_equal(timeline.path[0], timeline.path[-1])
    assert timeline.total_s == pytest.approx(job.plan.total_time)
    assert timeline.pen_px == pytest.approx(0.5 / (config.drawing.size * 1000) * 300)


@pytest.mark.parametrize("device", [None, "axidraw-v3"])
def test_the_clock_ends_at_the_time_plan_prints(device: str | None) -> None:
    # the touch-downs and lifts (the robot's, at every program's ends) and the plotter's travel
    # are in the time-lapse as pauses: its clock and `plan` tell the same time
    ring = wobbly_ring(2500)
    config = request_config(DrawingRequest(device=device)) if device else load_config(None)
    if not device:
        config = dataclasses.replace(config, robot=dataclasses.replace(config.robot, max_moves=100))
    full = plan_drawing(ring, 300, 300, config, check_reach=False)
    motion = plan_drawing(ring, 300, 300, config, check_reach=False, motion_only=True)
    assert motion.total_time == pytest.approx(full.total_time)
    assert full.total_time > full.plan.total_time + 1.0  # pauses worth a second and more
    for job in (full, motion):
        timeline = timeline_from_plan(
            job.plan, job.placement, 300, 300, pen_mm=0.5, pauses=job.pauses
        )
        assert timeline.total_s == pytest.approx(full.total_time)
        assert len(timeline.path) == len(job.plan.path) + len(job.pauses)
        if not device:  # the pen stands at each program's first and last vertex
            assert len(full.programs) == len(job.pauses) // 2 >= 2


# -- the files --


def test_a_gif_decodes_to_the_frames(tmp_path: Path) -> None:
    timeline = ring_timeline()
    settings = AnimationSettings(duration_s=2, fps=15, **SMALL)
    report = write_animation(tmp_path / "t.gif", timeline, settings)
    assert report.fmt == "gif" and report.frames == 30 and report.bytes > 0
    made = [np.asarray(f).copy() for f in animation_frames(timeline, settings)]
    with Image.open(tmp_path / "t.gif") as gif:
        assert gif.size == report.size == made[0].shape[::-1]
        decoded = [
            (np.asarray(frame.convert("L")).copy(), frame.info["duration"])
            for frame in ImageSequence.Iterator(gif)
        ]
    assert len(decoded) == 30
    assert sum(d for _, d in decoded) == pytest.approx(2000, abs=10)  # in 1/100 s steps
    for (picture, _), ours in zip(decoded, made, strict=True):
        assert np.abs(picture.astype(int) - ours).max() <= 1  # grey 254 is shown white
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.gif"]  # no temp file left


def test_an_mp4_decodes_to_the_frames(tmp_path: Path) -> None:
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg", reason="MP4 needs the video extra")
    timeline = ring_timeline()
    settings = AnimationSettings(duration_s=2, fps=12, **SMALL)
    report = write_animation(tmp_path / "t.mp4", timeline, settings)
    w, h = report.size
    # decoded by the same bundled ffmpeg (imageio-ffmpeg's own reader leaves its pipes open)
    decode = [imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-i", str(tmp_path / "t.mp4")]
    raw = subprocess.run(
        [*decode, "-f", "rawvideo", "-pix_fmt", "gray", "pipe:1"], capture_output=True, check=True
    ).stdout
    frames = np.frombuffer(raw, np.uint8).reshape(-1, h, w)
    assert len(frames) == report.frames == 24
    probe = subprocess.run([*decode, "-f", "null", "-"], capture_output=True, text=True)
    assert probe.returncode == 0 and not probe.stderr  # a well-formed file
    last = list(animation_frames(timeline, settings))[-1]
    assert np.abs(frames[-1].astype(int) - np.asarray(last)).mean() < 4  # lossy, but that
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.mp4"]


def test_a_failed_write_leaves_the_old_file_and_no_temp(tmp_path: Path) -> None:
    target = tmp_path / "t.gif"
    target.write_bytes(b"the old one")

    def stop(k: int) -> None:
        if k == 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_animation(
            target, ring_timeline(), AnimationSettings(duration_s=1, fps=10, **SMALL), on_frame=stop
        )
    assert target.read_bytes() == b"the old one"
    assert [p.name for p in tmp_path.iterdir()] == ["t.gif"]


def test_an_mp4_without_its_encoder_names_the_extra(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setattr(animate, "encoder_available", lambda fmt: fmt == "gif")
    with pytest.raises(MissingDependencyError, match=r"chitrakar\[video\]"):
        write_animation(tmp_path / "t.mp4", ring_timeline(), AnimationSettings(duration_s=1))
    assert not list(tmp_path.iterdir())


# -- the command --


def test_animate_writes_a_gif_of_a_curve_or_a_portrait_folder(
    cli: Any, curve_json: Path, tmp_path: Path
) -> None:
    out = tmp_path / "drawing.gif"
    code, stdout, err = cli(
        [
            "animate",
            str(curve_json),
            "-o",
            str(out),
            "--duration",
            "2",
            "--fps",
            "10",
            "--resolution",
            "200",
        ]
    )
    assert code == 0, err
    assert "Universal Robots UR5" in stdout and "20 frames" in stdout and str(out) in stdout
    # a GIF of a few dozen kB is said in kB ("0.0 MB" said nothing)
    kb = round(out.stat().st_size / 1000)
    assert stdout.rstrip().endswith(f"{out} ({kb} kB)"), stdout
    doc = json.loads(curve_json.read_text())
    assert f"{doc['drawing']['pen_mm']:g} mm pen" in stdout
    with Image.open(out) as gif:
        assert gif.n_frames == 20 and max(gif.size) >= 200
    # the folder the portrait was written to stands for its curve
    again = tmp_path / "again.gif"
    code, _, err = cli(
        [
            "animate",
            str(curve_json.parent),
            "-o",
            str(again),
            "--duration",
            "2",
            "--fps",
            "10",
            "--resolution",
            "200",
            "-q",
        ]
    )
    assert code == 0, err
    assert again.read_bytes() == out.read_bytes()


def test_animate_paces_the_device_asked_for(cli: Any, tmp_path: Path) -> None:
    curve = write_curve(tmp_path / "curve.json", wobbly_ring())
    code, stdout, err = cli(
        [
            "animate",
            str(curve),
            "-d",
            "axidraw-v3",
            "-o",
            str(tmp_path / "a.gif"),
            "--duration",
            "1",
            "--fps",
            "10",
            "--resolution",
            "100",
        ]
    )
    assert code == 0, err
    assert "AxiDraw" in stdout


@pytest.mark.parametrize(
    ("out", "says"),
    [
        ("drawing.avi", "a time-lapse is written as .gif or .mp4, not .avi"),
        ("drawing", "not a file without a suffix"),
    ],
)
def test_animate_refuses_a_suffix_it_does_not_write(
    cli: Any, curve_json: Path, tmp_path: Path, out: str, says: str
) -> None:
    code, _, err = cli(["animate", str(curve_json), "-o", str(tmp_path / out)])
    assert code == 2 and says in err and len(err.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())


def test_animate_refuses_an_output_it_cannot_write(
    cli: Any, curve_json: Path, tmp_path: Path
) -> None:
    folder = tmp_path / "a.gif"
    folder.mkdir()
    code, _, err = cli(["animate", str(curve_json), "-o", str(folder)])
    assert code == 2 and "a.gif" in err and len(err.strip().splitlines()) == 1
    (tmp_path / "file").write_text("a file, not a folder")
    code, _, err = cli(["animate", str(curve_json), "-o", str(tmp_path / "file" / "t.gif")])
    assert code == 2 and "file" in err and len(err.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.gif", "file"]


def test_animate_without_the_video_extra_names_it(
    cli: Any, curve_json: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(animate, "encoder_available", lambda fmt: fmt == "gif")
    code, _, err = cli(["animate", str(curve_json), "-o", str(tmp_path / "t.mp4")])
    assert (
        code == 2 and "pip install 'chitrakar[video]'" in err and len(err.strip().splitlines()) == 1
    )
    assert not list(tmp_path.iterdir())


def test_animate_of_a_folder_without_a_curve_says_so(cli: Any, tmp_path: Path) -> None:
    code, _, err = cli(["animate", str(tmp_path), "-o", str(tmp_path / "t.gif")])
    assert code == 2 and "without a curve.json" in err


# -- the Studio --


def test_the_studio_makes_a_variants_time_lapse_once(
    client: Any, done_job: dict[str, Any], data_dir: Path
) -> None:
    info = client.get("/api/timelapse").json()
    assert "gif" in info["formats"] and info["duration_s"] == 20
    base = f"/api/jobs/{done_job['id']}/variants/1"
    response = client.get(f"{base}/timelapse.gif")
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == "image/gif"
    assert response.headers["content-disposition"].endswith('-01-timelapse-ur5.gif"')
    kept = list((data_dir / "jobs" / done_job["id"]).glob("variant-01/timelapse-*.gif"))
    assert len(kept) == 1 and kept[0].read_bytes() == response.content
    from io import BytesIO

    with Image.open(BytesIO(response.content)) as gif:
        assert gif.n_frames == AnimationSettings().frames
    before = kept[0].stat().st_mtime_ns
    assert client.get(f"{base}/timelapse.gif").content == response.content
    assert kept[0].stat().st_mtime_ns == before  # served from the variant's folder
    assert client.get(f"{base}/timelapse.avi").status_code == 404


# -- hostile inputs --


@pytest.mark.parametrize(
    "settings",
    [
        {"duration_s": float("nan")},
        {"duration_s": 0.0},
        {"duration_s": 1e9},
        {"fps": 60.0},
        {"fps": 0.5},
        {"long_side_px": 10},
        {"duration_s": 0.05, "fps": 10},
    ],
)
def test_impossible_settings_are_refused(settings: dict[str, float]) -> None:
    with pytest.raises(ChitrakarError):
        AnimationSettings(**settings)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("path", "times"),
    [
        ([[0, 0]], [0.0]),
        ([[0, 0], [1, 1]], [0.0, -1.0]),
        ([[0, 0], [1, 1]], [1.0, 2.0]),
        ([[0, 0], [np.nan, 1]], [0.0, 1.0]),
        ([[0, 0], [1, 1], [2, 2]], [0.0, 1.0]),
    ],
)
def test_impossible_timelines_are_refused(path: list[list[float]], times: list[float]) -> None:
    with pytest.raises(ChitrakarError):
        Timeline(np.array(path, float), np.array(times), 10, 10, 1.0)


def test_a_plan_of_no_time_shows_the_drawing_at_once() -> None:
    ring = wobbly_ring(50)
    timeline = Timeline(np.vstack([ring, ring[:1]]), np.zeros(51), 300, 300, 2.0)
    settings = AnimationSettings(duration_s=1, fps=10, **SMALL)
    frames = [np.asarray(f).copy() for f in animation_frames(timeline, settings)]
    assert all(np.array_equal(f, frames[-1]) for f in frames)


def test_a_curves_drawing_record_is_checked(tmp_path: Path) -> None:
    curve = read_curve(write_curve(tmp_path / "c.json", wobbly_ring()))
    assert animate.drawn_with(curve.doc) == (150.0, 0.5)  # no record: the defaults
    assert animate.drawn_with({"drawing": {"size_mm": 400, "pen_mm": 0.3}}) == (400.0, 0.3)
    assert animate.drawn_with({"drawing": {"size_mm": "x", "pen_mm": True}}) == (150.0, 0.5)
    with pytest.raises(ChitrakarError, match="drawing record"):
        animate.drawn_with({"drawing": {"size_mm": 100, "pen_mm": 50}})


def test_an_output_that_is_a_link_is_refused(tmp_path: Path) -> None:
    (tmp_path / "elsewhere.gif").write_bytes(b"x")
    (tmp_path / "t.gif").symlink_to(tmp_path / "elsewhere.gif")
    with pytest.raises(OutputError, match="symbolic link"):
        write_animation(
            tmp_path / "t.gif", ring_timeline(), AnimationSettings(duration_s=1, **SMALL)
        )
    assert (tmp_path / "elsewhere.gif").read_bytes() == b"x"


def test_animate_reads_a_curve_from_standard_input(
    cli: Any, curve_json: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import io

    monkeypatch.setattr("sys.stdin", io.StringIO(curve_json.read_text()))
    out = tmp_path / "t.gif"
    code, _, err = cli(["animate", "-", "-o", str(out), "--duration", "1", "--fps", "10", "-q"])
    assert code == 0, err
    with Image.open(out) as gif:
        assert gif.n_frames == 10


def test_animate_refuses_settings_out_of_range_naming_the_flag(
    cli: Any, curve_json: Path, tmp_path: Path
) -> None:
    for flag, value, says in (
        ("--fps", "60", "--fps must be between 1 and 50, got 60"),
        ("--resolution", "20", "--resolution must be between 64 and 4096 px"),
        ("--duration", "nan", "--duration"),
    ):
        code, _, err = cli(["animate", str(curve_json), "-o", str(tmp_path / "t.gif"), flag, value])
        assert code == 2 and says in err and len(err.strip().splitlines()) == 1, err
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_an_interrupted_write_of_either_format_leaves_nothing(tmp_path: Path, suffix: str) -> None:
    if suffix == ".mp4":
        pytest.importorskip("imageio_ffmpeg", reason="MP4 needs the video extra")

    def stop(k: int) -> None:
        if k == 3:
            raise KeyboardInterrupt

    settings = AnimationSettings(duration_s=1, fps=10, **SMALL)
    with pytest.raises(KeyboardInterrupt):
        write_animation(tmp_path / f"t{suffix}", ring_timeline(), settings, on_frame=stop)
    assert not list(tmp_path.iterdir())
