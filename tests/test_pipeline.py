from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from chitrakar.curve import geometry
from chitrakar.curve.records import CurveParams
from chitrakar.errors import ParameterError, SegmentationError
from chitrakar.params import OPTIONS, SEGMENTERS, PortraitParams
from chitrakar.photo import capture
from chitrakar.pipeline import STAGES, make_portrait


@pytest.fixture(scope="module")
def small_portrait():  # type: ignore[no-untyped-def]
    return make_portrait("sample:astronaut", PortraitParams(points=2000, seed=11, max_size=400))


def test_portrait_is_a_verified_jordan_curve(small_portrait) -> None:  # type: ignore[no-untyped-def]
    p = small_portrait
    assert p.curve.vertices.shape == (2000, 2)
    assert geometry.is_simple_closed(p.curve.vertices)
    assert max(p.photo.rgb.shape[:2]) <= 400
    assert p.curve.length_px == pytest.approx(geometry.tour_length(p.curve.vertices))
    assert p.curve.length_px <= p.curve.tour_length_px  # uncrossing only shortens
    assert list(p.timings_s) == list(STAGES)
    # every vertex is inside the person mask
    cols, rows = np.floor(p.curve.vertices).astype(int).T
    assert p.segmentation.mask[rows, cols].all()


@pytest.mark.slow
def test_same_seed_same_curve(small_portrait) -> None:  # type: ignore[no-untyped-def]
    again = make_portrait("sample:astronaut", PortraitParams(points=2000, seed=11, max_size=400))
    assert np.array_equal(again.curve.vertices, small_portrait.curve.vertices)
    other = make_portrait("sample:astronaut", PortraitParams(points=2000, seed=12, max_size=400))
    assert not np.array_equal(other.curve.vertices, small_portrait.curve.vertices)


def test_fresh_seed_is_recorded() -> None:
    p = make_portrait("sample:camera", PortraitParams(points=300, max_size=128, segmenter="none"))
    assert isinstance(p.params.seed, int)
    again = make_portrait("sample:camera", p.params)
    assert np.array_equal(again.curve.vertices, p.curve.vertices)


@pytest.mark.slow
@pytest.mark.parametrize("source", ["sample:grace_hopper", "sample:astronaut", "sample:camera"])
def test_every_sample_photo_gives_a_verified_curve(source: str) -> None:
    p = make_portrait(source, PortraitParams(points=3000, seed=1, max_size=500))
    assert len(p.curve.vertices) == 3000
    assert geometry.is_simple_closed(p.curve.vertices)


def test_loaded_photo_can_be_passed_in() -> None:
    photo = capture.load_image("sample:camera", max_size=200)
    p = make_portrait(photo, PortraitParams(points=500, seed=2, frame="full"))
    assert p.photo is photo


@pytest.mark.slow
def test_errors() -> None:
    with pytest.raises(ParameterError, match="between 3"):
        make_portrait("sample:camera", PortraitParams(points=2))
    # the working image grows for N points, but a photo with almost nothing dark stays short
    blank = np.ones((64, 64, 3))
    blank[20:30, 20:30] = 0.0
    sparse = capture.Photo(blank, "blank", (64, 64), (0.0, 0.0, 64.0, 64.0))
    with pytest.raises(ParameterError, match="more than the"):
        make_portrait(
            sparse,
            PortraitParams(points=5000, segmenter="none", frame="full", white_cutoff=0.5),
        )
    import skimage.data

    rocket = capture.Photo(skimage.data.rocket() / 255.0, "rocket", (640, 427), (0, 0, 640, 427))
    with pytest.raises(SegmentationError, match="no person"):
        make_portrait(rocket, PortraitParams(points=100, seed=1))
    assert make_portrait(
        rocket, PortraitParams(points=100, seed=1, segmenter="none")
    ).curve.vertices.size


@pytest.mark.slow
@pytest.mark.parametrize(
    "options",
    [
        {"solver": "lk"},
        {"uncross": "raster"},
        {"solver": "greedy-2opt", "effort": 0},
        {"lift": 0.3, "refine": 4},
    ],
)
def test_solver_and_uncross_choices(options: dict) -> None:
    p = make_portrait("sample:camera", PortraitParams(points=1500, seed=3, max_size=300, **options))
    assert geometry.is_simple_closed(p.curve.vertices)
    assert p.curve.tour_info.solver == p.params.solver
    assert (p.curve.raster_report is not None) == (p.params.uncross == "raster")


def test_lift_and_refine_are_checked() -> None:
    with pytest.raises(ParameterError, match="lift"):
        PortraitParams(lift=-0.1).validate()
    with pytest.raises(ParameterError, match="lift"):
        PortraitParams(lift=float("nan")).validate()
    with pytest.raises(ParameterError, match="refine"):
        PortraitParams(refine=-1).validate()
    curve = CurveParams.of(PortraitParams(seed=1, lift=0.2, refine=3))
    assert (curve.lift, curve.refine) == (0.2, 3)


@pytest.mark.slow
def test_time_budget_run_replays_from_its_kicks() -> None:
    params = PortraitParams(points=1500, seed=4, max_size=300, time_budget=0.3)
    timed = make_portrait("sample:camera", params)
    assert timed.curve.tour_info.kicks > 0
    effort = timed.curve.tour_info.kicks / timed.params.points
    replay = make_portrait(
        "sample:camera", PortraitParams(points=1500, seed=4, max_size=300, effort=effort)
    )
    assert np.array_equal(replay.curve.vertices, timed.curve.vertices)


@pytest.mark.slow
def test_feature_aware_density_puts_more_points_on_the_face_features() -> None:
    from chitrakar.person import face, face_geometry

    # the paper's mapping, with and without the feature density (--importance none)
    paper = {"tone_map": "linear", "contrast": 1.0, "importance": "none", "max_size": 400}
    plain = make_portrait(
        "sample:astronaut", PortraitParams(points=3000, seed=5, features=0.0, **paper)
    )
    boosted = make_portrait(
        "sample:astronaut", PortraitParams(points=3000, seed=5, features=3.0, **paper)
    )
    assert boosted.face_box is not None and plain.face_box is not None
    marks = face.face_landmarks(plain.photo.rgb)
    assert marks is not None
    mask = face_geometry.feature_mask(plain.photo.rgb.shape[:2], marks) > 0.5

    def on_features(p) -> int:  # type: ignore[no-untyped-def]
        cols, rows = np.floor(p.curve.vertices).astype(int).T
        return int(mask[rows, cols].sum())

    assert on_features(boosted) > 1.5 * on_features(plain)
    assert geometry.is_simple_closed(boosted.curve.vertices)
    assert boosted.face_ssim is not None and np.isfinite(boosted.face_ssim.ssim)


@pytest.mark.slow
def test_portrait_framing_crops_to_head_and_shoulders() -> None:
    params = PortraitParams(points=1500, seed=1, max_size=400)
    framed = make_portrait("sample:astronaut", params)
    x0, y0, x1, y1 = framed.photo.source_box
    assert 0 <= x0 < 178 and 273 < x1 <= 512  # the face (x 178-273) inside, the rest cut
    assert (x1 - x0) * (y1 - y0) < 0.7 * 512 * 512
    assert (y1 - y0) / (x1 - x0) == pytest.approx(1.25, rel=0.05)  # 4:5 portrait
    full = make_portrait("sample:astronaut", dataclasses.replace(params, frame="full"))
    assert full.photo.source_box == (0.0, 0.0, 512.0, 512.0)
    # a portrait photo is framed tighter still: the face is a third of the drawing
    gh = make_portrait("sample:grace_hopper", params)
    x0, y0, x1, y1 = gh.photo.source_box
    assert 0 < x0 < 160 and 360 < x1 < 512 and (y1 - y0) / (x1 - x0) == pytest.approx(1.25, 0.05)


@pytest.mark.slow
def test_small_face_in_a_large_photo_gets_the_points(tmp_path) -> None:  # type: ignore[no-untyped-def]
    import skimage.data
    from PIL import Image

    canvas = np.full((1200, 1800, 3), 215, np.uint8)
    canvas[500:1012, 1100:1612] = skimage.data.astronaut()  # a small sitter, off centre
    Image.fromarray(canvas).save(tmp_path / "wide.png")
    p = make_portrait(str(tmp_path / "wide.png"), PortraitParams(points=2000, seed=1, max_size=500))
    x0, y0, x1, y1 = p.photo.source_box
    assert x0 < 1100 + 178 and 1100 + 273 < x1 and y0 < 500 + 83 and 500 + 179 < y1
    assert (x1 - x0) < 600  # cropped to the sitter, read from the full-resolution file
    _cols, _rows = np.floor(p.curve.vertices).astype(int).T
    assert geometry.is_simple_closed(p.curve.vertices)
    # the crop at full resolution, neither shrunk nor enlarged (2,000 points have room)
    assert max(p.photo.rgb.shape[:2]) == round(max(x1 - x0, y1 - y0))
    assert p.framing is not None and p.framing.region == "model" and p.framing.crop is not None


@pytest.mark.slow
def test_person_choice_on_two_people() -> None:
    import skimage.data

    from chitrakar.person import segment

    gh = capture.load_image("sample:grace_hopper").rgb
    both = np.full((600, 1200, 3), 1.0)
    both[:, :512] = gh[:, :512]
    both[44:556, 640:1152] = skimage.data.astronaut() / 255.0
    model = segment.get_segmenter("mediapipe")
    from chitrakar.person.face import find_all_faces

    faces = [f.box for f in find_all_faces(both)]
    people, _ = segment.find_people(model(both), faces=faces)
    assert len(people) == 2 and people[0].box[0] < people[1].box[0]
    assert all(p.face is not None for p in people)
    photo = capture.Photo(both, "two", (1200, 600), (0.0, 0.0, 1200.0, 600.0))
    first = make_portrait(photo, PortraitParams(points=800, seed=1, person=1, frame="full"))
    second = make_portrait(photo, PortraitParams(points=800, seed=1, person=2, frame="full"))
    assert first.curve.vertices[:, 0].max() < 600 < second.curve.vertices[:, 0].min()
    with pytest.raises(SegmentationError, match="has 2 person"):
        make_portrait(photo, PortraitParams(points=800, seed=1, person=3))


@pytest.mark.slow
def test_scoring_later_gives_the_same_portrait() -> None:
    from chitrakar.pipeline import score_portrait

    params = PortraitParams(points=1200, seed=8, max_size=300)
    scored = make_portrait("sample:astronaut", params)
    later = make_portrait("sample:astronaut", params, score=False)
    assert later.tone_ssim is None and "score" not in later.timings_s
    later = score_portrait(later)
    assert later.tone_ssim == scored.tone_ssim and later.face_ssim == scored.face_ssim
    assert np.array_equal(later.curve.vertices, scored.curve.vertices)
    assert list(later.timings_s) == list(scored.timings_s)


@pytest.mark.slow
def test_a_64_px_face_thumbnail_at_100k_points(hard_photos) -> None:  # type: ignore[no-untyped-def]
    from chitrakar.person.framing import PIXELS_PER_POINT

    params = PortraitParams(points=100_000, seed=1, solver="greedy-2opt", effort=0.0)
    p = make_portrait(str(hard_photos["face64"]), params)
    assert len(p.curve.vertices) == 100_000
    assert geometry.is_simple_closed(p.curve.vertices)
    # the resolution rule: the 64 px photo is enlarged until the person has 2 px a point
    assert p.framing is not None and p.framing.region == "model"
    assert p.segmentation.mask.sum() >= PIXELS_PER_POINT * 100_000
    assert p.framing.pixels_per_point >= PIXELS_PER_POINT
    x0, y0, x1, y1 = p.photo.source_box  # the head, cropped from the 64 px photo and enlarged
    assert 0 <= x0 < x1 <= 64 and 0 <= y0 < y1 <= 64 and p.photo.width > 7 * (x1 - x0)


@pytest.mark.parametrize("side", [48, 100])
def test_a_whole_person_thumbnail_at_the_default_points(astronaut, tmp_path, side: int) -> None:  # type: ignore[no-untyped-def]
    from PIL import Image

    from chitrakar.params import MIN_SIDE

    # the head crop of a 100 px photo is about 30 px: it was refused as too small to read
    path = tmp_path / f"astronaut{side}.png"
    Image.fromarray(astronaut).resize((side, side), Image.LANCZOS).save(path)
    p = make_portrait(str(path), PortraitParams(seed=1, solver="greedy-2opt", effort=0.0))
    assert len(p.curve.vertices) == 10_000 and geometry.is_simple_closed(p.curve.vertices)
    x0, y0, x1, y1 = p.photo.source_box
    assert 0 <= x0 < x1 <= side and 0 <= y0 < y1 <= side
    assert min(x1 - x0, y1 - y0) >= MIN_SIDE


@pytest.mark.slow
@pytest.mark.parametrize(("name", "points"), [("face112", 10_000), ("scene", 10_000)])
def test_thumbnail_and_small_face_in_a_scene(hard_photos, name: str, points: int) -> None:  # type: ignore[no-untyped-def]
    p = make_portrait(str(hard_photos[name]), PortraitParams(points=points, seed=2))
    assert len(p.curve.vertices) == points and geometry.is_simple_closed(p.curve.vertices)
    assert p.framing is not None and len(p.framing.faces) == 1
    assert p.framing.pixels_per_point >= 2.0
    if name == "scene":  # the 37 px face: cropped to head and shoulders, then enlarged
        fx0, _, fx1, _ = p.framing.face  # type: ignore[misc]
        assert 30 < fx1 - fx0 < 45
        x0, y0, x1, y1 = p.photo.source_box
        assert p.framing.crop == (x0, y0, x1, y1) and x1 - x0 < 150
        assert p.photo.width > 1.3 * (x1 - x0)


@pytest.mark.slow
def test_greyscale_speaker_the_model_misses_on_the_whole_photo(hard_photos) -> None:  # type: ignore[no-untyped-def]
    from chitrakar.person import face, segment

    whole = capture.load_image(hard_photos["lectern"])
    faces = [f.box for f in face.find_all_faces(whole.rgb)]
    found, _ = segment.find_sitters(segment.get_segmenter("mediapipe")(whole.rgb), faces=faces)
    # what failed before: no person region on the whole photo, only the two faces
    assert len(faces) == 2 and [p.has_region for p in found] == [False, False]
    p = make_portrait(str(hard_photos["lectern"]), PortraitParams(points=3000, seed=3))
    assert geometry.is_simple_closed(p.curve.vertices)
    assert p.framing is not None and p.framing.face is not None
    assert p.framing.face[0] > 400  # the speaker (the larger face), not the one seated behind
    assert p.framing.region == "model"  # segmented in the head-and-shoulders crop
    assert p.photo.source_box == p.framing.crop
    second = make_portrait(
        str(hard_photos["lectern"]), PortraitParams(points=3000, seed=3, person=1)
    )
    assert second.framing is not None and second.framing.face is not None
    assert second.framing.face[2] < 300  # person 1 from the left: the one seated behind


def _blind(rgb: np.ndarray) -> np.ndarray:
    return np.zeros(rgb.shape[:2])


@pytest.mark.slow
def test_face_grown_region_when_the_model_finds_no_person(monkeypatch: pytest.MonkeyPatch) -> None:
    from chitrakar.output import export
    from chitrakar.person import segment

    # a segmenter of its own: registered, and a name the parameters take
    monkeypatch.setitem(segment.SEGMENTERS, "blind", lambda: _blind)
    names = dataclasses.replace(OPTIONS["segmenter"], choices=(*SEGMENTERS, "blind"))
    monkeypatch.setitem(OPTIONS, "segmenter", names)
    p = make_portrait("sample:astronaut", PortraitParams(points=3000, seed=4, segmenter="blind"))
    assert geometry.is_simple_closed(p.curve.vertices)
    assert p.framing is not None and p.framing.region == "face" and p.framing.note
    cols, rows = np.floor(p.curve.vertices).astype(int).T
    assert p.segmentation.mask[rows, cols].all()
    # head and shoulders around the face, not the whole crop
    assert 0.3 < p.segmentation.mask.mean() < 0.9
    doc = export.curve_document(p, [])
    assert doc["framing"]["region"] == "face" and doc["framing"]["face"] is not None
    # without a face as well there is nothing to draw
    import skimage.data

    rocket = capture.Photo(skimage.data.rocket() / 255.0, "rocket", (640, 427), (0, 0, 640, 427))
    with pytest.raises(SegmentationError, match="no person"):
        make_portrait(rocket, PortraitParams(points=100, seed=1, segmenter="blind"))


#: SHA-256 of the vertices ``make demo`` writes to curve.json (``chitrakar portrait
#: sample:grace_hopper --seed 2026``, default options), per machine: the bits of a curve depend
#: on the numeric packages' versions and on the CPU numpy, numba and LiteRT compile or dispatch
#: for (the same seed gave a different curve on a new machine, 2026-12-21; and on 2026-12-22 the
#: same code, packages and numpy CPU features gave another on an AMD Zen 2, so the key has LLVM's
#: name for the CPU too, and the old pin, whose CPU name was not recorded, went). A change of a
#: number here is a change of every user's curve for the same seed on that machine: make it only
#: on purpose (new defaults), never as a side effect of moving code.
#: (Changed on purpose by issue 12's head framing; with ``frame="shoulders"`` this machine gave
#: 306970dc..., the curve before; by its fifth round's face power 3, where 1.5 gave
#: 22cd6520...; and by the tone's illuminant mean summed without BLAS, so that the bits no
#: longer follow BLAS's thread count, 9c5dcfaa... before; and by the ``ils`` solver's last pass
#: of chained 3-opt moves, issue 29, which changes every curve: the AMD Zen 2's pin, 8e2d4e61:
#: d0ca09c7..., went with it, not remade there, and this AMD EPYC's is pinned instead, where
#: the code before gave 3cfe7b10...; and by the hair drawn lighter beyond the face and the
#: tone's contrast 1.3, 2026-12-24, where the code before gave f785d303...)
DEMO_VERTICES_SHA256 = {
    "08488c4c": "d940fbe2790514285ed26adb6dcda34bbdc8661cc1fd3210508234818b0c809a",
}


def _numeric_machine() -> str:
    """What a curve's bits depend on besides the code: package versions and the CPU."""
    import hashlib
    from importlib.metadata import version

    from llvmlite import binding
    from numpy._core._multiarray_umath import __cpu_features__

    packages = ("numpy", "scipy", "numba", "llvmlite", "ai-edge-litert", "scikit-image", "pillow")
    text = " ".join(f"{name}={version(name)}" for name in packages)
    text += " " + ",".join(sorted(k for k, on in __cpu_features__.items() if on))
    # the features alone are not enough: numba compiles for the CPU model LLVM names
    text += " " + binding.get_host_cpu_name()
    return hashlib.sha256(text.encode()).hexdigest()[:8]


@pytest.fixture(scope="module")
def demo_curve() -> dict[str, Any]:
    """The curve.json document of ``make demo``'s portrait (made once for the two checks)."""
    from chitrakar.output.export import curve_document

    return curve_document(make_portrait("sample:grace_hopper", PortraitParams(seed=2026)))


@pytest.mark.slow
def test_the_demo_curve_is_a_simple_ring_of_its_length_on_any_machine(
    demo_curve: dict[str, Any],
) -> None:
    """What holds whatever the CPU (the bits are pinned per machine below): the vertex count,
    the written length is the written ring's to 1e-6, and the ring does not cross itself."""
    import shapely

    vertices = np.asarray(demo_curve["vertices"], dtype=float)
    assert vertices.shape == (10_000, 2)
    ring = shapely.LinearRing(vertices)
    assert shapely.is_ring(ring)  # closed and simple: no crossing
    assert ring.length == pytest.approx(demo_curve["length_px"], rel=1e-6)


@pytest.mark.slow
def test_the_demo_curve_is_the_same_vertex_for_vertex(demo_curve: dict[str, Any]) -> None:
    import hashlib
    import json

    from chitrakar.output.export import curve_document

    vertices = demo_curve["vertices"]
    assert len(vertices) == 10_000
    digest = hashlib.sha256(json.dumps(vertices).encode()).hexdigest()
    machine = _numeric_machine()
    if machine not in DEMO_VERTICES_SHA256:
        # another machine or other package versions: the same seed twice must still agree
        again = curve_document(make_portrait("sample:grace_hopper", PortraitParams(seed=2026)))
        assert hashlib.sha256(json.dumps(again["vertices"]).encode()).hexdigest() == digest
        pytest.skip(f"no pinned demo curve for machine {machine} (its curve: {digest[:8]}...)")
    assert digest == DEMO_VERTICES_SHA256[machine]


# -- the looks (issue 29): --style ---------------------------------------------------------------


@pytest.mark.slow
def test_the_style_is_drawn_recorded_and_replays_exactly(
    tmp_path: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    import json

    from _harness import run_cli

    from chitrakar import pipeline

    small = ["-n", "1500", "--max-size", "300", "--seed", "3", "-q", "--no-stages"]
    curves = {}
    for style in ("auto", "engraved"):
        code, _, err = run_cli(
            ["portrait", "sample:astronaut", "-o", str(tmp_path / style), "--style", style, *small],
            capsys,
        )
        assert code == 0, err
        curves[style] = json.loads((tmp_path / style / "curve.json").read_text())
    # auto is resolved before drawing: the record and the replay say the style drawn
    drawn = {s: c["params"]["style"] for s, c in curves.items()}
    assert drawn == {"auto": "open", "engraved": "engraved"}
    for c in curves.values():
        command = c["command"]
        assert command[command.index("--style") + 1] == c["params"]["style"]
    # engraved keeps a floor of line on the skin: its widest gap is smaller
    assert curves["engraved"]["skin"]["gap_p99"] < curves["auto"]["skin"]["gap_p99"]
    assert curves["engraved"]["vertices"] != curves["auto"]["vertices"]
    # the engraved curve's own command draws it again, vertex for vertex
    argv = curves["engraved"]["command"][1:]
    argv[argv.index("-o") + 1] = str(tmp_path / "again")
    code, _, err = run_cli([*argv, "-q", "--no-stages"], capsys)
    assert code == 0, err
    again = json.loads((tmp_path / "again" / "curve.json").read_text())
    assert again["vertices"] == curves["engraved"]["vertices"]
    # a style's density made from another style's preparation is the one it makes itself
    base = PortraitParams(points=1500, max_size=300, seed=3, style="open")
    prepared = pipeline.prepare_portrait("sample:astronaut", base)
    engraved = dataclasses.replace(base, style="engraved")
    restyled = pipeline.restyle_portrait(prepared, engraved)
    direct = pipeline.prepare_portrait("sample:astronaut", engraved)
    assert restyled.style == direct.style == "engraved"
    assert np.array_equal(restyled.density, direct.density) and restyled.ink == direct.ink
    assert pipeline.restyle_portrait(prepared, base) is prepared


def test_the_outlined_style_inks_the_persons_outline_and_restyles_as_it_prepares() -> None:
    """outlined: open, with a stroke along the person's outline against the blank
    background; the target (shared by the variants) is the same, the density gains the
    outline, and a restyled preparation is the one made directly."""
    from scipy import ndimage

    from chitrakar import pipeline

    base = PortraitParams(points=1500, max_size=300, seed=3, style="open")
    opened = pipeline.prepare_portrait("sample:astronaut", base)
    outlined = dataclasses.replace(base, style="outlined")
    direct = pipeline.prepare_portrait("sample:astronaut", outlined)
    restyled = pipeline.restyle_portrait(opened, outlined)
    assert direct.style == restyled.style == "outlined"
    assert np.array_equal(direct.target, opened.target)
    assert np.array_equal(restyled.density, direct.density) and restyled.ink == direct.ink
    person = ndimage.gaussian_filter(opened.segmentation.alpha, 1.0) > 0.5
    edge = person & ~ndimage.binary_erosion(person, border_value=1)
    deep = ndimage.binary_erosion(person, iterations=6, border_value=1)
    # the density's share on the outline grows; deep inside the person, the points it takes
    # come from everywhere else (the same budget), nowhere more
    on_edge = direct.density[edge].sum() / direct.density.sum()
    assert on_edge > 1.5 * opened.density[edge].sum() / opened.density.sum()
    assert (direct.density[deep] <= opened.density[deep] + 1e-12).all()


def test_the_outlined_style_draws_no_outline_the_segmenter_did_not_see(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A head and shoulders grown from the face (the segmenter saw no one), or the whole photo
    (``--segmenter none``): their outline is a guess or the frame, not the person's, and the
    outlined style draws none (its density is the open style's)."""
    from chitrakar import pipeline
    from chitrakar.person import segment

    monkeypatch.setitem(segment.SEGMENTERS, "blind", lambda: _blind)
    names = dataclasses.replace(OPTIONS["segmenter"], choices=(*SEGMENTERS, "blind"))
    monkeypatch.setitem(OPTIONS, "segmenter", names)
    for segmenter in ("blind", "none"):
        base = PortraitParams(points=1500, max_size=300, seed=3, style="open", segmenter=segmenter)
        opened = pipeline.prepare_portrait("sample:astronaut", base)
        assert opened.framing is not None and opened.framing.region != "model"
        outlined = pipeline.restyle_portrait(opened, dataclasses.replace(base, style="outlined"))
        assert outlined.style == "outlined"
        assert np.array_equal(outlined.density, opened.density)
