from __future__ import annotations

import itertools
import json
import time
from pathlib import Path

import numpy as np
import pytest
from _harness import (
    SMALL_PORTRAIT,
    chitrakar_process,
    finished_job,
    make_variant_folder,
    newer_file,
    process_ended,
    run_cli,
    usage_error_line,
    wait_until,
)
from _harness import run_cli as run
from PIL import Image

from chitrakar.cli import main
from chitrakar.errors import ParameterError
from chitrakar.output.variants_file import pick_variant


@pytest.fixture(scope="module")
def variants_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("variants")
    main(
        [
            "portrait",
            "sample:astronaut",
            "-o",
            str(out),
            "-n",
            "1500",
            "--seed",
            "40",
            "--variants",
            "4",
            "--max-size",
            "300",
            "-q",
        ]
    )
    return out


@pytest.mark.slow
def test_variants_layout_and_document(variants_dir: Path) -> None:
    doc = json.loads((variants_dir / "variants.json").read_text())
    assert doc["format"] == "chitrakar-variants" and doc["chosen"] is None
    assert [v["seed"] for v in doc["variants"]] == [40, 41, 42, 43]
    for v in doc["variants"]:
        folder = variants_dir / v["dir"]
        curve = json.loads((folder / "curve.json").read_text())
        assert curve["seed"] == v["seed"] and curve["points"] == 1500
        assert v["score"]["ssim"] == curve["score"]["ssim"]
        assert {Path(f).name for f in v["files"]} >= {"curve.json", "curve.svg", "curve.png"}
    curves = [
        json.loads((variants_dir / v["dir"] / "curve.json").read_text())["vertices"]
        for v in doc["variants"]
    ]
    assert all(a != b for a, b in itertools.pairwise(curves))  # different seeds differ
    with Image.open(variants_dir / "contact-sheet.png") as sheet:
        assert sheet.size[0] > 4 * 100


@pytest.mark.slow
def test_a_variant_regenerates_exactly_from_its_own_command(
    variants_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    curve = json.loads((variants_dir / "variant-03" / "curve.json").read_text())
    argv = curve["command"][1:]
    argv[argv.index("-o") + 1] = str(tmp_path / "again")
    code, _, err = run([*argv, "-q", "--no-stages"], capsys)
    assert code == 0, err
    again = json.loads((tmp_path / "again" / "curve.json").read_text())
    assert again["vertices"] == curve["vertices"]


@pytest.mark.slow
def test_pick(variants_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _out, err = run(["pick", str(variants_dir), "2"], capsys)
    assert code == 0, err
    chosen = variants_dir / "chosen"
    assert (chosen / "curve.json").read_bytes() == (
        variants_dir / "variant-02" / "curve.json"
    ).read_bytes()
    assert json.loads((variants_dir / "variants.json").read_text())["chosen"] == 2
    code, _, err = run(["pick", str(variants_dir), "9"], capsys)
    assert code == 2 and "no variant 9" in err
    with pytest.raises(ParameterError, match="no such file"):
        pick_variant(variants_dir / "nothing", 1)


@pytest.mark.slow
def test_score_command(variants_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(["score", str(variants_dir / "variant-01")], capsys)
    assert code == 0, err
    doc = json.loads((variants_dir / "variant-01" / "curve.json").read_text())
    # rescored from tone.png, whose 8-bit tone moves the fourth decimal at most
    rescored = float(out.split("tone SSIM ")[1].split(",")[0])
    sigma = 0.01 * max(doc["width"], doc["height"])
    assert rescored == pytest.approx(doc["score"]["ssim"], abs=2e-4)
    assert f"sigma {sigma:.1f} px" in out
    # the face as drawn, scored again from the sample photo (the same number as curve.json's)
    assert f"face likeness {doc['likeness']['value']:.4f}" in out and "0.5 mm pen" in out
    # the folder stands for its chosen variant, as for plan and animate
    assert run(["pick", str(variants_dir), "2"], capsys)[0] == 0
    code, out, err = run(["score", str(variants_dir)], capsys)
    assert code == 0 and out.startswith(f"{variants_dir / 'chosen'}: tone SSIM"), err


def test_variant_count_limits(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(
        ["portrait", "sample:camera", "--variants", "0", "-o", str(tmp_path)], capsys
    )
    assert code == 2 and "--variants" in err
    assert not np.any([p.exists() for p in tmp_path.iterdir()])


@pytest.mark.slow
def test_most_alike_follows_the_recogniser_when_one_is_installed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # dlib is an extra (not installed here by `make test`): a stand-in for its distance, one
    # per drawing, checks the wiring; tests/test_score.py runs the real one where it is
    from chitrakar import variants
    from chitrakar.output import score
    from chitrakar.output.variants_file import variant_likeness
    from chitrakar.params import PortraitParams
    from chitrakar.variants import make_variants

    distances = iter([0.66, 0.41, 0.58])
    monkeypatch.setattr(score, "_identity", lambda drawing, photo: next(distances))
    ahead: list[tuple[int, ...]] = []  # the photo's face is found once, before the workers
    monkeypatch.setattr(
        variants, "prepare_identity", lambda rgb, marks: ahead.append(rgb.shape) or True
    )
    doc = make_variants(
        "sample:astronaut",
        PortraitParams(points=800, seed=7, max_size=240),
        3,
        tmp_path,
        command_for=lambda p, d: ["chitrakar"],
        workers=1,
        identity=True,
    )
    ranks = [variant_likeness(v) for v in doc["variants"]]
    assert [v["likeness"]["ranked_by"] for v in doc["variants"]] == ["identity"] * 3
    assert [v["likeness"]["identity"] for v in doc["variants"]] == [0.66, 0.41, 0.58]
    best = max(doc["variants"], key=lambda v: variant_likeness(v) or 0.0)
    assert best["seed"] == 8  # the second variant: the smallest distance
    assert ranks[1] > ranks[2] > ranks[0]
    assert len(ahead) == 1 and ahead[0][2] == 3
    # and without the recogniser the landmarks rank, as before
    plain = make_variants(
        "sample:astronaut",
        PortraitParams(points=800, seed=7, max_size=240),
        1,
        tmp_path / "plain",
        command_for=lambda p, d: ["chitrakar"],
        workers=1,
        identity=False,
    )
    assert plain["variants"][0]["likeness"]["ranked_by"] == "landmarks"
    assert len(ahead) == 1  # no recogniser asked for: nothing found ahead


def test_contact_sheet_says_what_its_likeness_is_and_wraps_a_long_label() -> None:
    from chitrakar.output.pictures import contact_sheet
    from chitrakar.variants import _likeness_legend

    marks = {"likeness": {"value": 0.7, "ranked_by": "landmarks"}}
    dlib = {"likeness": {"value": 0.6, "ranked_by": "identity"}}
    assert "recogniser" in _likeness_legend([dlib] * 2)
    assert "landmarks" in _likeness_legend([marks])
    assert _likeness_legend([marks, dlib]) == ""  # no one meaning: the sheet says none
    # no face found: the number is the tone's SSIM, and the sheet says so (not "landmarks")
    no_face = {"likeness": None, "score": {"ssim": 0.5, "correlation": None}}
    assert "no face was found" in _likeness_legend([no_face, no_face])
    assert _likeness_legend([{"likeness": None, "score": None}]) == ""  # no number at all
    square = np.array([[10.0, 10.0], [90.0, 10.0], [90.0, 90.0], [10.0, 90.0]])
    short = contact_sheet([square], 100, 100, [None], thumb_height=120, label="pen")
    long = contact_sheet(
        [square], 100, 100, [None], thumb_height=120, label="a clause much wider; than one thumb"
    )
    # a line a clause at least (wrapped to the sheet: tests/test_pictures.py), never cut
    assert long.width == short.width and long.height >= short.height + 34


@pytest.mark.slow
def test_variants_spread_over_the_styles_each_labelled_and_replayed(variants_dir: Path) -> None:
    # the default style (auto) spreads the variants: the style auto draws at 1,500 points
    # first, then the others in turn; each variant records and replays its own style
    doc = json.loads((variants_dir / "variants.json").read_text())
    assert doc["params"]["style"] == "auto"
    assert [v["style"] for v in doc["variants"]] == ["open", "engraved", "outlined", "open"]
    for v in doc["variants"]:
        curve = json.loads((variants_dir / v["dir"] / "curve.json").read_text())
        command = curve["command"]
        assert curve["params"]["style"] == v["style"] == command[command.index("--style") + 1]


def test_an_explicit_style_keeps_every_variant_in_it() -> None:
    from chitrakar.params import ENGRAVED_FROM_POINTS, PortraitParams
    from chitrakar.variants import variant_styles

    assert variant_styles(PortraitParams(style="open"), 4) == ["open"] * 4
    dense = PortraitParams(points=ENGRAVED_FROM_POINTS)  # auto engraved first where it is default
    assert variant_styles(dense, 4) == ["engraved", "open", "outlined", "engraved"]
    # the paper's linear tone map has no floor: auto keeps every variant open
    assert variant_styles(PortraitParams(tone_map="linear"), 2) == ["open", "open"]


def test_the_contact_sheet_names_each_variants_style() -> None:
    from chitrakar.output.pictures import contact_sheet

    square = np.array([[10.0, 10.0], [90.0, 10.0], [90.0, 90.0], [10.0, 90.0]])
    plain = contact_sheet([square] * 2, 100, 100, [None] * 2, thumb_height=120)
    named = contact_sheet(
        [square] * 2, 100, 100, [None] * 2, thumb_height=120, styles=["open", "engraved"]
    )
    assert named.size == plain.size
    a, b = np.asarray(plain), np.asarray(named)
    changed = np.nonzero((a != b).any(axis=2))
    # only the labels above the thumbnails differ (the drawings are the same)
    assert changed[0].size and changed[0].max() < 12 + 34


# hostile inputs (from the hostile passes)


@pytest.mark.subprocess
def test_an_interrupted_variants_rerun_keeps_variants_json_true(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "me"
    args = ["portrait", *SMALL_PORTRAIT, "-o", str(out), "--variants", "2", "--workers", "1"]
    code, _, err = run_cli([*args, "-s", "10", "--no-stages"], capsys)
    assert code == 0, err
    mark = time.time_ns()
    proc = chitrakar_process(*args, "-s", "20")
    try:
        wait_until(
            newer_file(tmp_path, "curve.json", mark),
            60,
            "a new variant",
            unless=process_ended(proc),
        )
    finally:
        proc.kill()
        proc.communicate()
    doc = json.loads((out / "variants.json").read_text())
    for v in doc["variants"]:
        assert json.loads((out / v["dir"] / "curve.json").read_text())["seed"] == v["seed"]
    assert [v["seed"] for v in doc["variants"]] == [10, 11]
    code, _, err = run_cli(["pick", str(out), "2"], capsys)
    assert code == 0, err
    assert json.loads((out / "chosen" / "curve.json").read_text())["seed"] == 11


@pytest.mark.parametrize(
    "files", [["variant-01/../../../../etc/hostname"], ["/etc/hostname"], ["variant-01/link"]]
)
def test_pick_copies_nothing_from_outside_the_folder(
    files: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "me"
    make_variant_folder(out, files)
    (out / "variant-01" / "link").symlink_to("/etc/hostname")
    code, _, err = run_cli(["pick", str(out), "1"], capsys)
    usage_error_line(code, err)
    assert not (out / "chosen").exists()


def test_pick_is_refused_during_a_run_into_the_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from chitrakar.output.outdir import folder_lock

    out = tmp_path / "me"
    make_variant_folder(out, ["variant-01/curve.json"])
    with folder_lock(out):  # a portrait run into the same folder
        code, _, err = run_cli(["pick", str(out), "1"], capsys)
        assert "another chitrakar run" in usage_error_line(code, err)
    assert not (out / "chosen").exists()
    code, _, err = run_cli(["pick", str(out), "1"], capsys)
    assert code == 0, err
    assert (out / "chosen" / "curve.json").read_text() == "{}"
    assert json.loads((out / "variants.json").read_text())["chosen"] == 1


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("{not json", "not a readable variants.json"),
        ('{"format": "chitrakar-variants", "variants": [{"index": 1}]}', "'seed' is missing"),
        ('{"format": "chitrakar-variants", "variants": "x"}', "not a list of variants"),
        ("[]", "not a chitrakar variants file"),
    ],
)
def test_pick_with_a_bad_variants_json_is_one_line(
    text: str, says: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "variants.json").write_text(text)
    code, _, err = run_cli(["pick", str(tmp_path), "1"], capsys)
    assert says in usage_error_line(code, err)


class Killed(BaseException):
    """A SIGKILL between two steps, as far as the files are concerned."""


@pytest.mark.parametrize("cut", ["write_variants_json", "staged_folder"])
def test_a_pick_cut_short_leaves_one_choice(
    cut: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from chitrakar.output import outdir, variants_file
    from chitrakar.web.store import JobStore

    job = finished_job(tmp_path, 1, chosen=1)
    folder = tmp_path / "jobs" / job

    def killed(*args: object, **kwargs: object) -> None:
        raise Killed

    monkeypatch.setattr(variants_file if cut == "write_variants_json" else outdir, cut, killed)
    with pytest.raises(Killed):
        pick_variant(folder, 2)  # killed between writing the record and copying chosen/
    monkeypatch.undo()

    def held() -> int | None:  # the variant chosen/ holds a copy of
        copy = (folder / "chosen" / "curve.json").read_bytes()
        found = [
            k for k in (1, 2) if (folder / f"variant-{k:02d}" / "curve.json").read_bytes() == copy
        ]
        return found[0] if len(found) == 1 else None

    store = JobStore(tmp_path)  # the Studio reads the job back (a restart)
    shown = store.chosen(job)
    store.close()
    recorded = json.loads((folder / "variants.json").read_text())["chosen"]
    # it showed variant 1 chosen while chosen/ held variant 2
    assert shown == recorded == held(), (shown, recorded, held())


@pytest.mark.slow
def test_the_summary_names_each_variants_look(
    variants_dir: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # the terminal's line per variant says its look, as the contact sheet does
    from chitrakar.cli import _common
    from chitrakar.cli.portrait import _report_variants
    from chitrakar.params import PortraitParams

    monkeypatch.setitem(_common._VERBOSITY, "level", 1)  # as a run without -q
    doc = json.loads((variants_dir / "variants.json").read_text())
    _report_variants(doc, PortraitParams(points=1500), 4, variants_dir, 1.0)
    printed = capsys.readouterr()
    lines = [ln for ln in (printed.out + printed.err).splitlines() if " seed " in ln]
    assert len(lines) == 4
    for line, v in zip(lines, doc["variants"], strict=True):
        assert f"seed {v['seed']}  {v['style']:<8}  likeness " in line, line
