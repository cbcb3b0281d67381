from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from _harness import run_cli, usage_error_line
from PIL import Image

from chitrakar.output import score
from chitrakar.params import PortraitParams
from chitrakar.pipeline import make_portrait


@pytest.fixture(scope="module")
def portrait():  # type: ignore[no-untyped-def]
    # the tone score measures how well the line follows the tone: the paper's mapping does that
    params = PortraitParams(
        points=3000, seed=1, max_size=300, tone_map="linear", importance="none", features=0.0
    )
    return make_portrait("sample:astronaut", params)


def test_score_is_recorded_and_stated(portrait) -> None:  # type: ignore[no-untyped-def]
    s = portrait.tone_ssim
    assert s is not None and 0.5 < s.ssim <= 1 and 0.5 < s.correlation <= 1
    # 1 % of the long side (the head-and-shoulders crop, at the source's own resolution)
    assert s.sigma_px == pytest.approx(0.01 * max(portrait.photo.width, portrait.photo.height))


def test_a_flat_picture_has_no_correlation_and_its_json_no_nan() -> None:
    import json
    import warnings

    square = np.array([[4.0, 4.0], [60.0, 4.0], [60.0, 60.0], [4.0, 60.0]])
    white = np.ones((64, 64), np.float32)  # a blank photo: the target is flat
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's "invalid value in divide" would be one
        s = score.tone_ssim(square, white)
    assert np.isnan(s.correlation) and np.isfinite(s.ssim)
    doc = s.as_dict()
    assert doc["correlation"] is None
    json.dumps(doc, allow_nan=False)  # strict JSON: no bare NaN in curve.json


@pytest.mark.slow
def test_score_prefers_the_real_curve(portrait) -> None:  # type: ignore[no-untyped-def]
    tone, alpha = portrait.tone.tone, portrait.segmentation.alpha
    real = score.tone_ssim(portrait.curve.vertices, tone, alpha)
    # the same vertices in a random order: same ink budget, no likeness left
    shuffled = portrait.curve.vertices[
        np.random.default_rng(0).permutation(len(portrait.curve.vertices))
    ]
    bad = score.tone_ssim(shuffled, tone, alpha)
    # the curve of another photo drawn against this tone
    other = make_portrait("sample:camera", PortraitParams(points=3000, seed=1, max_size=300))
    wrong = score.tone_ssim(other.curve.vertices * 300 / max(other.photo.rgb.shape), tone, alpha)
    assert real.ssim > bad.ssim + 0.1 and real.ssim > wrong.ssim + 0.1
    assert real.correlation > bad.correlation + 0.3 and real.correlation > wrong.correlation + 0.3


@pytest.mark.slow
def test_more_points_score_higher_and_voronoi_beats_probabilistic() -> None:
    scores = {}
    for stippler in ("probabilistic", "voronoi"):
        for n in (1000, 4000):
            p = make_portrait(
                "sample:grace_hopper",
                PortraitParams(points=n, seed=2, max_size=300, stippler=stippler),
            )
            assert p.tone_ssim is not None
            scores[stippler, n] = p.tone_ssim.ssim
    assert scores["voronoi", 1000] > scores["probabilistic", 1000]
    assert scores["voronoi", 4000] > scores["probabilistic", 4000]
    assert scores["probabilistic", 4000] > scores["probabilistic", 1000]


@pytest.mark.slow
def test_face_likeness_prefers_the_drawing_known_to_be_better() -> None:
    # Grace Hopper at 3,000 points: the face-aware line mapping keeps her glasses and mouth
    # (dlib's identity distance 0.57-0.59 over two seeds), the paper's mapping loses them
    # (0.68-0.73), and the same points joined in random order are no face at all
    base = PortraitParams(points=3000, seed=1, max_size=400)
    better = make_portrait("sample:grace_hopper", base)
    paper = make_portrait(
        "sample:grace_hopper",
        PortraitParams(  # the paper's: its mapping and its plain tour (no lift, no refinement)
            points=3000,
            seed=1,
            max_size=400,
            tone_map="linear",
            contrast=1.0,
            importance="none",
            features=0.0,
            lift=0.0,
            refine=0,
        ),
    )
    assert better.face_likeness is not None and paper.face_likeness is not None
    assert better.landmarks is not None
    w, h = better.photo.width, better.photo.height
    shuffled = better.curve.vertices[np.random.default_rng(0).permutation(3000)]
    scrambled = score.face_likeness(
        shuffled, better.photo.rgb, better.landmarks, pen_px=base.pen_px(w, h), identity=False
    )
    assert better.face_likeness.value > paper.face_likeness.value + 0.2
    assert better.face_likeness.value > scrambled.value + 0.2
    assert better.face_likeness.landmark_error < 0.1 < scrambled.landmark_error
    assert better.face_likeness.pen_px == pytest.approx(0.5 / 150 * max(w, h))
    doc = better.face_likeness.as_dict()
    assert set(doc) == {"value", "landmark_error", "presence", "identity", "ranked_by", "pen_px"}
    assert doc["ranked_by"] == "landmarks" and doc["identity"] is None


def test_face_likeness_ranks_by_the_recogniser_when_it_has_one() -> None:
    # among the seeds of one photo FaceMesh's landmark error does not follow dlib's distance
    # (benchmarks/likeness.py --variants): where the distance is known, it alone ranks
    near_marks_far_face = score.FaceLikeness(0.02, 1.0, 0.62, 1.0)
    far_marks_near_face = score.FaceLikeness(0.09, 1.0, 0.41, 1.0)
    assert far_marks_near_face.value > near_marks_far_face.value
    assert far_marks_near_face.ranked_by == "identity"
    # dlib's own "same person" threshold is where the value halves
    assert score.FaceLikeness(0.5, 0.0, score.IDENTITY_HALF, 1.0).value == pytest.approx(0.5)
    # without it, the landmarks rank as before
    assert (
        score.FaceLikeness(0.02, 1.0, None, 1.0).value
        > score.FaceLikeness(0.09, 1.0, None, 1.0).value
    )
    assert score.FaceLikeness(0.02, 1.0, None, 1.0).ranked_by == "landmarks"


def test_identity_finds_the_photo_face_once_and_knows_the_better_drawing() -> None:
    # dlib is a default dependency: this runs wherever chitrakar is installed
    assert score.identity_available()
    base = PortraitParams(points=3000, seed=1, max_size=400)
    drawn = make_portrait("sample:grace_hopper", base, score=False)
    assert drawn.landmarks is not None
    w, h = drawn.photo.width, drawn.photo.height
    pen = base.pen_px(w, h)
    # found ahead (as make_variants does before forking its workers): the scoring reuses it
    assert score.prepare_identity(drawn.photo.rgb, drawn.landmarks)
    cached = score._PHOTO_FACE
    kept = score.face_likeness(drawn.curve.vertices, drawn.photo.rgb, drawn.landmarks, pen_px=pen)
    assert score._PHOTO_FACE is cached
    again = score.face_likeness(drawn.curve.vertices, drawn.photo.rgb, drawn.landmarks, pen_px=pen)
    assert score._PHOTO_FACE is cached  # the photo's face was not looked for again
    assert kept.identity is not None and again.identity == kept.identity
    shuffled = drawn.curve.vertices[np.random.default_rng(0).permutation(3000)]
    scrambled = score.face_likeness(shuffled, drawn.photo.rgb, drawn.landmarks, pen_px=pen)
    assert scrambled.identity is not None and scrambled.identity > kept.identity + 0.1
    assert kept.value > scrambled.value and kept.ranked_by == "identity"


@pytest.mark.slow
def test_score_command_rescores_an_enlarged_photo(
    tmp_path, monkeypatch: pytest.MonkeyPatch
) -> None:  # type: ignore[no-untyped-def]
    # a 128 px photo is enlarged by the resolution rule: the rescoring must read it back at the
    # working size, not at the source's (it used to say "not the photo this curve was made from")
    import json

    import skimage.data
    from click.testing import CliRunner
    from PIL import Image

    from chitrakar.cli import cli

    Image.fromarray(skimage.data.astronaut()).resize((128, 128)).save(tmp_path / "small.png")
    monkeypatch.chdir(tmp_path)
    runner = CliRunner()
    made = runner.invoke(cli, ["portrait", "small.png", "-o", "out", "-n", "2000", "-s", "1", "-q"])
    assert made.exit_code == 0, made.output
    doc = json.loads((tmp_path / "out" / "curve.json").read_text())
    x0, y0, x1, y1 = doc["source_box"]
    assert max(doc["width"], doc["height"]) > 1.2 * max(x1 - x0, y1 - y0)  # the crop enlarged
    scored = runner.invoke(cli, ["score", "out"])
    assert scored.exit_code == 0, scored.output
    assert f"landmark error {doc['likeness']['landmark_error']:.4f}" in scored.output
    if "identity distance" not in scored.output:  # with dlib (an extra) the value follows it
        assert f"face likeness {doc['likeness']['value']:.4f}" in scored.output


# hostile inputs (from the hostile passes)


def test_score_refuses_an_unrelated_tone_image(
    curve_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "curve.json").write_bytes((curve_dir / "curve.json").read_bytes())
    Image.new("LA", (64, 48)).save(tmp_path / "tone.png")
    code, _, err = run_cli(["score", str(tmp_path)], capsys)
    assert "not this curve's tone.png" in usage_error_line(code, err)
    (tmp_path / "tone.png").write_text("not a picture")
    code, _, err = run_cli(["score", str(tmp_path)], capsys)
    assert "not a readable tone image" in usage_error_line(code, err)


def test_a_dlib_that_does_not_load_falls_back_to_the_landmarks(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # a dlib that is found but fails to import (a wheel whose shared library does not load on
    # this machine): "most alike" must rank by the landmarks, as stated, not fail the run
    import sys

    (tmp_path / "dlib.py").write_text(
        "raise ImportError('libdlib.so: cannot open shared object file')\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "dlib", raising=False)
    monkeypatch.setattr(score, "_AVAILABLE", None, raising=False)
    monkeypatch.setattr(score, "_DLIB", None)
    assert not score.identity_available()
    drawn = make_portrait(
        "sample:grace_hopper", PortraitParams(points=600, seed=1, max_size=240), score=False
    )
    assert drawn.landmarks is not None
    assert not score.prepare_identity(drawn.photo.rgb, drawn.landmarks)
    face = score.face_likeness(
        drawn.curve.vertices, drawn.photo.rgb, drawn.landmarks, pen_px=2.0, identity=True
    )
    assert face.identity is None and face.ranked_by == "landmarks"


def test_score_takes_a_variants_folder_for_its_chosen_variant(
    curve_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # as plan and animate take it; score said "FOLDER/curve.json: no such file"
    import json
    import shutil

    folder = tmp_path / "variants"
    shutil.copytree(curve_dir, folder / "variant-01")
    (folder / "variants.json").write_text(json.dumps({"format": "chitrakar-variants"}))
    code, _, err = run_cli(["score", str(folder)], capsys)
    line = usage_error_line(code, err)
    assert "holds variants and none is chosen" in line
    assert f"chitrakar pick {folder} N" in line and f"score {folder / 'variant-01'}" in line
    shutil.copytree(folder / "variant-01", folder / "chosen")
    code, out, err = run_cli(["score", str(folder)], capsys)
    assert code == 0, err
    code, alone, err = run_cli(["score", str(folder / "chosen")], capsys)
    assert code == 0, err
    assert out == alone and out.startswith(f"{folder / 'chosen'}: tone SSIM")


@pytest.mark.parametrize("photo", ["sample:grace_hopper", "sample:camera"])
def test_a_portrait_states_the_likeness_score_finds_again(
    photo: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # one curve had two numbers: portrait said 0.666 by the landmarks, score 0.5905 by dlib.
    # Now both follow dlib's identity distance where it is measured (Grace Hopper's face);
    # where dlib finds no face (the small cameraman) both fall back to the landmarks, and say so
    import json
    import re

    folder = tmp_path / "me"
    args = ["portrait", photo, "-n", "1500", "--max-size", "300", "-s", "1", "-o", str(folder)]
    code, made, err = run_cli(args, capsys)
    assert code == 0, err
    likeness = json.loads((folder / "curve.json").read_text())["likeness"]
    expected = {"sample:grace_hopper": "identity", "sample:camera": "landmarks"}[photo]
    assert likeness["ranked_by"] == expected
    assert (likeness["identity"] is None) == (expected == "landmarks")
    by = score.RANKED_BY[expected][0]
    said = re.search(rf"face likeness ([0-9.]+) by {re.escape(by)}[ ,(]", made)
    assert said and float(said.group(1)) == pytest.approx(likeness["value"], abs=5e-4), made
    code, again, err = run_cli(["score", str(folder)], capsys)
    assert code == 0, err
    assert f"face likeness {likeness['value']:.4f} by {by}" in again, again
