"""cli/portrait.py and cli/photo.py, and the command line as a whole: portrait, pick, score,
capture and people; bad input said in one line; the entry point and what it loads."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _harness import run_cli as run
from PIL import Image

from chitrakar._version import __version__


def test_version_and_help(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(["--version"], capsys)
    assert code == 0 and __version__ in out
    code, out, _ = run(["portrait", "--help"], capsys)
    assert code == 0 and "--points" in out and "sample:grace_hopper" in out


def test_bare_chitrakar_prints_the_command_list(capsys: pytest.CaptureFixture[str]) -> None:
    # as `git` or `pip` do: the help on standard output, exit status 0, no "error:"
    code, out, err = run([], capsys)
    assert code == 0 and err == "", err
    assert out.startswith("Usage: chitrakar") and "Commands:" in out and "portrait" in out


def test_the_command_list_reads_whole_on_an_80_column_terminal() -> None:
    import click

    from chitrakar.cli import cli

    help_text = cli.get_help(click.Context(cli, info_name="chitrakar", terminal_width=80))
    listed = help_text.split("Commands:\n", 1)[1].splitlines()
    assert len(listed) == len(cli.commands)  # one line each, none wrapped
    for line in listed:
        name, summary = line.split(maxsplit=1)
        # click cuts a first sentence too long for its column with "..."
        assert not summary.endswith("..."), line
        assert summary.endswith("."), line
        assert summary == cli.commands[name].get_short_help_str(limit=1000), line


def test_every_option_says_what_it_does() -> None:
    import click

    from chitrakar.cli import cli

    for name, command in cli.commands.items():
        for option in command.params:
            if isinstance(option, click.Option):
                assert option.help, f"{name} {option.opts[-1]} has no help text"
                # a bare "[device] name" reads as a riddle: say it is the --config file's key
                assert "[default: [device]" not in option.help, f"{name} {option.opts[-1]}"
                if "[device] name" in option.help:
                    assert "--config" in option.help, f"{name} {option.opts[-1]}"


@pytest.mark.slow
def test_portrait_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out_dir = tmp_path / "demo"
    code, out, err = run(
        [
            "portrait",
            "sample:astronaut",
            "-o",
            str(out_dir),
            "-n",
            "1500",
            "--seed",
            "9",
            "--max-size",
            "300",
            "--no-stages",
        ],
        capsys,
    )
    assert code == 0, err
    assert "1,500 vertices" in out and "simple: yes" in out and "seed 9" in out
    doc = json.loads((out_dir / "curve.json").read_text())
    skin = doc["skin"]
    assert (
        f"skin: 99 % within {skin['gap_p99']:.3f}, longest straight "
        f"{skin['straight_max']:.3f} face widths" in out
    )
    # the summary line reports the longest edge and its longest run over the background
    scratch = doc["scratch"]
    assert f"longest edge {scratch['longest_edge_px']:.0f} px" in out
    assert f"over background {scratch['longest_background_px']:.0f} px" in out
    vertices = np.array(doc["vertices"])
    edges = np.hypot(*(np.roll(vertices, -1, 0) - vertices).T)
    assert scratch["longest_edge_px"] == pytest.approx(edges.max(), abs=1e-3)
    assert 0 <= scratch["longest_background_share"] <= 0.02
    # the recorded command regenerates the same vertices; -q prints nothing, -v the stages
    replay = doc["command"][1:]
    replay[replay.index("-o") + 1] = str(tmp_path / "again")
    code, out, err = run([*replay, "--no-stages", "-q"], capsys)
    assert code == 0 and out == "" and err == "", err
    code, out, err = run([*replay, "--no-stages", "-v"], capsys)
    assert code == 0 and "1,500 vertices" in out and "  tour: " in err
    again = json.loads((tmp_path / "again" / "curve.json").read_text())
    assert again["vertices"] == doc["vertices"]


@pytest.mark.slow
def test_a_photo_named_by_a_relative_path_is_found_again_from_anywhere(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from skimage import data

    photos = tmp_path / "photos"
    photos.mkdir()
    Image.fromarray(data.astronaut()).resize((256, 256)).save(photos / "me.png")
    monkeypatch.chdir(photos)
    args = ["portrait", "me.png", "-o", str(tmp_path / "me"), "-n", "800", "--no-stages", "-q"]
    code, _, err = run(args, capsys)
    assert code == 0, err
    doc = json.loads((tmp_path / "me" / "curve.json").read_text())
    assert doc["source"] == "me.png" and doc["source_path"] == str(photos / "me.png")
    assert doc["command"][2] == str(photos / "me.png")  # the replay works from any folder
    monkeypatch.chdir(tmp_path)
    code, out, err = run(["score", str(tmp_path / "me")], capsys)
    assert code == 0, err
    assert "face likeness" in out and "not scored" not in out, out


def bad_inputs(tmp: Path) -> dict[str, list[str]]:
    (tmp / "notes.txt").write_text("hello")
    (tmp / "empty.png").write_bytes(b"")
    Image.fromarray(np.zeros((600, 600, 3), np.uint8)).save(tmp / "full.jpg")
    data = (tmp / "full.jpg").read_bytes()
    (tmp / "cut.jpg").write_bytes(data[: len(data) // 3])
    Image.new("RGB", (31, 31)).save(tmp / "tiny.png")
    light = np.full((200, 200, 3), 255, np.uint8)
    light[90:100, 90:100] = 0  # the working image grows for N points, the dark spot stays few
    Image.fromarray(light).save(tmp / "light.png")
    return {
        "missing": ["portrait", str(tmp / "nope.jpg")],
        "directory": ["portrait", str(tmp)],
        "not an image": ["portrait", str(tmp / "notes.txt")],
        "truncated": ["portrait", str(tmp / "cut.jpg")],
        "zero bytes": ["portrait", str(tmp / "empty.png")],
        "too small": ["portrait", str(tmp / "tiny.png")],
        "n too small": ["portrait", "sample:camera", "-n", "2"],
        "n too large": ["portrait", "sample:camera", "-n", "1000001"],
        "n beyond dark pixels": [
            *("portrait", str(tmp / "light.png"), "-n", "20000", "--white-cutoff", "0.5"),
            *("--segmenter", "none", "--frame", "full"),
        ],
        "bad option value": ["portrait", "sample:camera", "--segmenter", "sam"],
        "not a number": ["portrait", "sample:camera", "-n", "many"],
    }


@pytest.mark.parametrize(
    "case",
    [
        "missing",
        "directory",
        "not an image",
        "truncated",
        "zero bytes",
        "too small",
        "n too small",
        "n too large",
        "n beyond dark pixels",
        "bad option value",
        "not a number",
    ],
)
def test_bad_input_one_line_exit_2_no_files(
    case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    inputs = tmp_path / "in"
    inputs.mkdir()
    out_dir = tmp_path / "out"
    args = [*bad_inputs(inputs)[case], "-o", str(out_dir), "-q"]
    code, _, err = run(args, capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("chitrakar: error: "), err
    assert "Traceback" not in err
    assert not out_dir.exists() or not any(out_dir.iterdir())


@pytest.mark.slow
def test_no_person_suggests_segmenter_none(
    rocket_png: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = run(["portrait", str(rocket_png), "-o", str(tmp_path / "o"), "-q"], capsys)
    assert code == 2 and "--segmenter none" in err
    code, _, err = run(
        [
            "portrait",
            str(rocket_png),
            "-o",
            str(tmp_path / "o"),
            "-q",
            "-n",
            "500",
            "--segmenter",
            "none",
            "--allow-no-face",
            "--no-stages",
        ],
        capsys,
    )
    assert code == 0, err


@pytest.mark.subprocess
def test_real_entry_point_has_no_traceback(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "chitrakar", "portrait", str(tmp_path / "missing.png")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"chitrakar: error: {tmp_path / 'missing.png'}: no such file"


@pytest.mark.slow
def test_cli_and_pipeline_load_without_numba() -> None:
    # the parent process of a portrait run never loads the compilers (chitrakar.worker)
    code = (
        "import sys, chitrakar.cli, chitrakar.pipeline, chitrakar.output.export; "
        "heavy = ('numba', 'llvmlite', 'chitrakar.curve.tour'); "
        "print(sorted(m for m in heavy if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


@pytest.mark.subprocess
def test_the_command_line_starts_without_numpy() -> None:
    # `chitrakar --help`, a typo, `chitrakar check` answer in a tenth of a second: each command
    # imports what it needs when it runs
    code = (
        "import sys, chitrakar.cli; "
        "print(sorted(m for m in ('numpy', 'scipy', 'PIL') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


@pytest.fixture()
def snapshot_server():  # type: ignore[no-untyped-def]
    """A camera on 127.0.0.1 that serves the astronaut as a JPEG snapshot."""
    import http.server
    import io
    import threading

    import skimage.data

    buf = io.BytesIO()
    Image.fromarray(skimage.data.astronaut()).save(buf, format="JPEG", quality=92)
    body = buf.getvalue()

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            self.send_response(200)
            self.send_header("Content-Type", "image/jpeg")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args: object) -> None:
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}/snapshot.cgi"
    server.shutdown()
    server.server_close()
    thread.join()


@pytest.mark.slow
def test_capture_and_portrait_from_a_camera(
    snapshot_server: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = run(["capture", snapshot_server, "-o", str(tmp_path / "shot.jpg")], capsys)
    assert code == 0, err
    with Image.open(tmp_path / "shot.jpg") as shot:
        assert shot.size == (512, 512)
    out_dir = tmp_path / "cam"
    code, _out, err = run(
        [
            "portrait",
            "--camera",
            snapshot_server,
            "-o",
            str(out_dir),
            "-n",
            "1500",
            "--max-size",
            "300",
            "--no-stages",
            "-q",
        ],
        capsys,
    )
    assert code == 0, err
    doc = json.loads((out_dir / "curve.json").read_text())
    assert (out_dir / "photo.jpg").exists() and doc["source"] == "photo.jpg"
    # recorded where the frame is once the run's folder is in place, not where it was made
    assert doc["source_path"] == str((out_dir / "photo.jpg").resolve())
    # the folder moved elsewhere: score finds the frame beside the curve
    import shutil

    moved = tmp_path / "elsewhere" / "cam"
    shutil.copytree(out_dir, moved)
    (out_dir / "photo.jpg").unlink()
    code, said, err = run(["score", str(moved)], capsys)
    assert code == 0 and "face likeness" in said and "not scored" not in said, said + err
    code, _, err = run(
        [
            "capture",
            "http://127.0.0.1:9/none.jpg",
            "-o",
            str(tmp_path / "x.jpg"),
            "--timeout",
            "0.5",
        ],
        capsys,
    )
    assert code == 3 and len(err.strip().splitlines()) == 1  # a camera failure
    assert not (tmp_path / "x.jpg").exists()


@pytest.mark.slow
def test_people_lists_and_marks_two_sitters(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import skimage.data

    from chitrakar.photo.capture import load_image

    gh = np.round(load_image("sample:grace_hopper").rgb * 255).astype(np.uint8)
    both = np.full((600, 1200, 3), 255, np.uint8)
    both[:, :512] = gh[:, :512]
    both[44:556, 640:1152] = skimage.data.astronaut()
    Image.fromarray(both).save(tmp_path / "two.png")
    code, out, err = run(
        ["people", str(tmp_path / "two.png"), "-o", str(tmp_path / "p.png")], capsys
    )
    assert code == 0, err
    assert "1: box" in out and "2: box" in out and "(default)" in out and "2 person(s)" in out
    with Image.open(tmp_path / "p.png") as marked:
        assert marked.size == (1000, 500)
    # boxes in the photo's own pixels (1200 x 600), not the 1000 px working image's
    second = next(line for line in out.splitlines() if line.strip().startswith("2: box"))
    x0, _, x1, _ = (int(v) for v in second.split("(")[1].split(")")[0].split(","))
    assert 600 < x0 < 700 and 900 < x1 <= 1200, second  # in working px x1 would be < 850
    code, _, err = run(["people", str(tmp_path / "two.png"), "-o", str(tmp_path / "p.jpg")], capsys)
    assert code == 0, err
    with Image.open(tmp_path / "p.jpg") as marked:
        assert marked.format == "JPEG"  # what its name says
    code, _, err = run(["people", str(tmp_path / "two.png"), "-o", str(tmp_path / "p.gif")], capsys)
    assert code == 2 and ".png, .jpg or .webp" in err and not (tmp_path / "p.gif").exists()
    code, _, err = run(
        [
            "portrait",
            str(tmp_path / "two.png"),
            "--person",
            "2",
            "-n",
            "800",
            "-o",
            str(tmp_path / "p2"),
            "--no-stages",
            "-q",
        ],
        capsys,
    )
    assert code == 0, err
    box = json.loads((tmp_path / "p2" / "curve.json").read_text())["source_box"]
    assert box[0] > 600  # framed on the astronaut, the second sitter from the left


@pytest.mark.slow
def test_people_lists_faces_no_region_holds(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], hard_photos: dict[str, Path]
) -> None:
    code, out, err = run(
        ["people", str(hard_photos["lectern"]), "-o", str(tmp_path / "m.png")], capsys
    )
    assert code == 0, err
    # the selfie model sees no one in the hall; the two faces are listed all the same
    assert out.count("no person region found") == 2 and "2: a face at" in out
    assert "(0 region(s), 2 face(s) only, 2 face(s) in all)" in out
    default = [line for line in out.splitlines() if "(default)" in line]
    assert len(default) == 1 and default[0].strip().startswith("2:")  # the speaker, larger face
    assert (tmp_path / "m.png").exists()


@pytest.mark.slow
def test_summary_and_curve_json_say_when_the_region_is_grown_from_the_face(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from chitrakar.person import segment

    # a segmentation model that sees no one: the portrait is drawn in the face-grown region
    monkeypatch.setitem(
        segment.SEGMENTERS, "mediapipe", lambda: lambda rgb: np.zeros(rgb.shape[:2])
    )
    out_dir = tmp_path / "out"
    code, out, err = run(
        ["portrait", "sample:astronaut", "-n", "1500", "-s", "1", "-o", str(out_dir), "-q"], capsys
    )
    assert code == 0, err
    assert out.splitlines()[-1].startswith("note: the segmentation model found no person")
    doc = json.loads((out_dir / "curve.json").read_text())
    assert doc["framing"]["region"] == "face" and len(doc["framing"]["faces"]) == 1
    assert doc["framing"]["crop"] == doc["source_box"]


@pytest.mark.slow
def test_a_run_that_replaces_a_pick_says_how_to_make_it_again(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import shlex

    out = tmp_path / "me"
    make = ["portrait", "sample:astronaut", "-n", "600", "--max-size", "300", "--variants", "2"]
    code, _, err = run([*make, "-o", str(out), "--no-stages", "-q"], capsys)
    assert code == 0, err
    code, _, err = run(["pick", str(out), "2", "-q"], capsys)
    assert code == 0, err
    picked = json.loads((out / "chosen" / "curve.json").read_text())["vertices"]
    code, said, err = run([*make, "-o", str(out), "--no-stages", "-q"], capsys)
    assert code == 0, err
    note = next(line for line in said.splitlines() if "replaced the variant chosen" in line)
    again = shlex.split(note.split("by: ", 1)[1])
    assert again[again.index("-o") + 1] == str(tmp_path / "me-chosen-before")
    code, _, err = run([*again[1:], "--no-stages", "-q"], capsys)
    assert code == 0, err
    assert (
        json.loads((tmp_path / "me-chosen-before" / "curve.json").read_text())["vertices"] == picked
    )


@pytest.mark.slow
def test_variants_of_a_flat_photo_can_be_picked(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import warnings

    # no face, no tone: the likeness is the tone's SSIM and the correlation is undefined (null)
    Image.fromarray(np.full((300, 300, 3), 200, np.uint8)).save(tmp_path / "flat.png")
    out = tmp_path / "flat"
    args = ["portrait", str(tmp_path / "flat.png"), "-o", str(out), "-n", "500", "--variants", "2"]
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # no numpy 0 / 0 on the terminal
        code, said, err = run(
            [*args, "--segmenter", "none", "--allow-no-face", "--no-stages"], capsys
        )
    assert code == 0, err
    assert "highest likeness by the tone's SSIM" in said
    doc = json.loads((out / "variants.json").read_text())
    assert doc["variants"][0]["score"]["correlation"] is None
    code, _, err = run(["pick", str(out), "1", "-q"], capsys)
    assert code == 0, err
    assert (out / "chosen" / "curve.json").exists()


@pytest.mark.slow
def test_a_replaced_camera_pick_keeps_its_frame(
    snapshot_server: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import shlex

    out = tmp_path / "cam"
    make = ["portrait", "--camera", snapshot_server, "-o", str(out), "-n", "600"]
    make += ["--max-size", "300", "--variants", "2", "--no-stages", "-q"]
    code, _, err = run(make, capsys)
    assert code == 0, err
    frame = (out / "photo.jpg").read_bytes()
    code, _, err = run(["pick", str(out), "1", "-q"], capsys)
    assert code == 0, err
    picked = json.loads((out / "chosen" / "curve.json").read_text())["vertices"]
    code, said, err = run(make, capsys)  # a new frame is written over photo.jpg
    assert code == 0, err
    note = next(line for line in said.splitlines() if "replaced the variant chosen" in line)
    again = shlex.split(note.split("by: ", 1)[1])
    kept = tmp_path / "cam-chosen-before.jpg"  # the old frame, copied before the run
    assert again[2] == str(kept.resolve()) and kept.read_bytes() == frame
    code, _, err = run([*again[1:], "--no-stages", "-q"], capsys)
    assert code == 0, err
    assert (
        json.loads((tmp_path / "cam-chosen-before" / "curve.json").read_text())["vertices"]
        == picked
    )


def test_portrait_refuses_a_photo_without_a_face(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import json

    import skimage.data

    Image.fromarray(skimage.data.coffee()).save(tmp_path / "coffee.png")
    args = ["portrait", str(tmp_path / "coffee.png"), "-n", "300", "--no-stages", "-q"]
    code, _, err = run([*args, "-o", str(tmp_path / "refused")], capsys)
    assert code == 2, err
    assert "no face found on coffee.png" in err and "--allow-no-face" in err
    assert not (tmp_path / "refused").exists()
    # the same decision in people: the spoon's reflection is not a face
    code, out, err = run(
        ["people", str(tmp_path / "coffee.png"), "-o", str(tmp_path / "p.png")], capsys
    )
    assert code == 0, err
    assert "0 face(s) in all" in out
    code, _, err = run([*args, "-o", str(tmp_path / "drawn"), "--allow-no-face"], capsys)
    assert code == 0, err
    doc = json.loads((tmp_path / "drawn" / "curve.json").read_text())
    assert doc["command"][-1] == "--allow-no-face"  # the replay draws it too


def test_the_drawing_bar_shows_one_time_left(monkeypatch: pytest.MonkeyPatch) -> None:
    import io

    from chitrakar.cli import _common, machine

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    screen = Terminal()
    monkeypatch.setattr(machine.sys, "stderr", screen)
    monkeypatch.setitem(_common._VERBOSITY, "level", 1)
    bar = machine._progress_bar("move")
    assert bar is not None
    for done in range(0, 400, 40):  # a rate, from which tqdm would estimate its own
        bar.total, bar.n = 400, done
        bar.set_description("program 2/9, ~3.1 min left")
        bar.refresh()
    bar.close()
    shown = screen.getvalue().replace("\r", "\n").splitlines()
    last = next(line for line in reversed(shown) if "moves" in line)
    assert last.count("left") == 1 and "program 2/9, ~3.1 min left" in last, last
    assert "<" not in last and "/s" not in last, last  # no tqdm estimate, no rate
