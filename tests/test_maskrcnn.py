"""Mask R-CNN segmenter: selection and post-processing on synthetic outputs; wiring with torch."""

from __future__ import annotations

import copy
import subprocess
import sys
import urllib.error
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from chitrakar.errors import ParameterError, SegmentationError
from chitrakar.person import maskrcnn, segment
from chitrakar.person.face import Face

DOG = 18  # a COCO label that is not a person


def _output(
    instances: list[tuple[int, float, tuple[int, int, int, int]]],
    shape: tuple[int, int],
    value: float = 0.9,
) -> dict[str, np.ndarray]:
    """A torchvision-style result: each instance a ``value`` rectangle ``(x0, y0, x1, y1)``."""
    masks = np.zeros((len(instances), 1, *shape), np.float32)
    for i, (_, _, (x0, y0, x1, y1)) in enumerate(instances):
        masks[i, 0, y0:y1, x0:x1] = value
    return {
        "boxes": np.array([box for _, _, box in instances], np.float32).reshape(-1, 4),
        "labels": np.array([label for label, _, _ in instances], np.int64),
        "scores": np.array([score for _, score, _ in instances], np.float32),
        "masks": masks,
    }


def _person(
    box: tuple[int, int, int, int], shape: tuple[int, int] = (100, 200)
) -> maskrcnn.PersonInstance:
    mask = np.zeros(shape)
    x0, y0, x1, y1 = box
    mask[y0:y1, x0:x1] = 0.9
    return maskrcnn.PersonInstance(mask, (float(x0), float(y0), float(x1), float(y1)), 0.9)


def _face(box: tuple[float, float, float, float]) -> Face:
    return Face(box=box, score=0.9, keypoints=np.zeros((6, 2)))


class _StubModel:
    """Stands in for a torchvision model where no forward pass is needed."""

    def __init__(self) -> None:
        self.transform = SimpleNamespace(min_size=(800,), max_size=1333)
        self.roi_heads = SimpleNamespace(score_thresh=0.05)

    def to(self, device: str) -> _StubModel:
        return self

    def eval(self) -> _StubModel:
        return self


# --- post-processing -------------------------------------------------------------------------


def test_postprocess_keeps_confident_people_only() -> None:
    out = _output(
        [
            (maskrcnn.PERSON_LABEL, 0.9, (10, 10, 40, 80)),
            (DOG, 0.95, (50, 10, 90, 80)),  # not a person
            (maskrcnn.PERSON_LABEL, 0.3, (100, 10, 140, 80)),  # not sure enough
        ],
        (100, 200),
    )
    people = maskrcnn.postprocess(out, (100, 200, 3), score_threshold=0.5)
    assert len(people) == 1
    (p,) = people
    assert p.score == pytest.approx(0.9)
    assert p.box == pytest.approx((10, 10, 40, 80))
    assert p.mask.shape == (100, 200) and p.mask.dtype == np.float64
    assert p.mask[50, 20] == pytest.approx(0.9) and p.mask[50, 60] == 0.0
    assert len(maskrcnn.postprocess(out, (100, 200), score_threshold=0.2)) == 2
    # an instance whose mask is nowhere sure is no person region
    faint = _output([(maskrcnn.PERSON_LABEL, 0.9, (10, 10, 40, 80))], (100, 200), value=0.4)
    assert maskrcnn.postprocess(faint, (100, 200)) == []


def test_postprocess_resizes_masks_and_boxes_to_the_photo() -> None:
    # the model saw a half-size copy: 50 x 100 for a 100 x 200 photo
    out = _output([(maskrcnn.PERSON_LABEL, 0.8, (20, 10, 40, 40))], (50, 100))
    (p,) = maskrcnn.postprocess(out, (100, 200, 3))
    assert p.mask.shape == (100, 200)
    assert p.box == pytest.approx((40, 20, 80, 80))
    assert p.mask[50, 60] == pytest.approx(0.9)  # well inside
    assert p.mask[10, 10] == 0.0 and p.mask[90, 150] == 0.0  # well outside
    assert ((p.mask >= 0) & (p.mask <= 1)).all()
    assert (p.mask > 0.45).sum() == pytest.approx(40 * 60, rel=0.1)  # the area doubled twice


def test_postprocess_sorts_left_to_right_and_takes_other_layouts() -> None:
    boxes = [(120, 10, 160, 90), (5, 20, 40, 90), (60, 0, 100, 90)]
    out = _output(
        [(maskrcnn.PERSON_LABEL, s, b) for s, b in zip((0.7, 0.8, 0.9), boxes, strict=True)],
        (100, 200),
    )
    people = maskrcnn.postprocess(out, (100, 200))
    assert [p.box[0] for p in people] == [5, 60, 120]
    assert [p.center_x for p in people] == pytest.approx([22.5, 80, 140])
    # (N, H, W) masks and 8-bit masks are read too
    out["masks"] = (out["masks"][:, 0] > 0).astype(np.uint8) * 255
    people = maskrcnn.postprocess(out, (100, 200))
    assert [p.box[0] for p in people] == [5, 60, 120]
    assert people[0].mask.max() == 1.0


def test_postprocess_no_detection_and_bad_shapes() -> None:
    assert maskrcnn.postprocess(_output([], (100, 200)), (100, 200)) == []
    out = _output([(maskrcnn.PERSON_LABEL, 0.9, (10, 10, 40, 80))], (100, 200))
    out["scores"] = np.array([0.9, 0.8], np.float32)
    with pytest.raises(ValueError, match="expected N boxes"):
        maskrcnn.postprocess(out, (100, 200))


# --- choosing the person ---------------------------------------------------------------------


def test_the_person_holding_the_face_beats_a_larger_one() -> None:
    big = _person((0, 0, 110, 100))  # nearer the camera, turned away: no face
    sitter = _person((130, 20, 180, 100))
    face = _face((140, 25, 170, 55))
    assert maskrcnn.select_person([big, sitter], [face], (100, 200)) == 1
    assert maskrcnn.select_person([big, sitter], [face.box], (100, 200)) == 1  # bare boxes
    assert maskrcnn.select_person([big, sitter], [], (100, 200)) == 0  # no face: the largest


def test_the_largest_face_wins_and_unheld_faces_are_ignored() -> None:
    left, right = _person((10, 10, 60, 100)), _person((120, 10, 170, 100))
    small, large = _face((20, 15, 40, 35)), _face((125, 15, 165, 55))
    assert maskrcnn.select_person([left, right], [small, large], (100, 200)) == 1
    # a bigger face on the wall behind them belongs to nobody
    poster = _face((70, 0, 115, 45))
    assert maskrcnn.select_person([left, right], [poster, small], (100, 200)) == 0
    # equal people, no face: the more central one
    middle = _person((80, 10, 130, 100))
    assert maskrcnn.select_person([left, middle], [], (100, 200)) == 1


def test_index_overrides_and_is_checked() -> None:
    people = [_person((0, 0, 50, 100)), _person((60, 0, 110, 100)), _person((120, 0, 170, 100))]
    face = _face((10, 10, 40, 40))
    assert maskrcnn.select_person(people, [face], (100, 200)) == 0
    assert maskrcnn.select_person(people, [face], (100, 200), index=3) == 2
    for bad in (0, 4):
        with pytest.raises(SegmentationError, match=r"person .*has 3 person\(s\), numbered 1..3"):
            maskrcnn.select_person(people, [face], (100, 200), index=bad)


def test_no_person_suggests_segmenter_none() -> None:
    with pytest.raises(SegmentationError, match=r"no person found.*segmenter none"):
        maskrcnn.select_person([], [_face((10, 10, 40, 40))], (100, 200))


# --- keeping hair ----------------------------------------------------------------------------


def test_keep_hair_keeps_unsure_pixels_on_the_person_only() -> None:
    yy, xx = np.mgrid[:120, :200]
    r = np.hypot(yy - 60, xx - 60)
    prob = np.full((120, 200), 0.05)
    prob[r < 45] = 0.4  # hair: unsure, around the head
    prob[r < 30] = 0.9  # the confident head
    prob[40:60, 150:170] = 0.4  # an unsure blob elsewhere
    kept = maskrcnn.keep_hair(prob, 0.35)
    assert ((kept >= 0) & (kept <= 1)).all()
    assert (kept[r < 45] > 0.5).all(), "hair connected to the head is kept"
    assert (kept[40:60, 150:170] < 0.5).all(), "the detached blob is not"
    assert (kept[prob == 0.05] < 0.5).all()
    # still soft and in the same order: the head is surer than the hair
    assert kept[60, 60] > kept[60, 100] > 0.5 and kept[60, 60] < 1
    assert maskrcnn.keep_hair(np.ones((3, 3)))[1, 1] == 1.0
    # the shared post-processing then keeps the hair in the person's region
    mask, _ = segment.person_mask(kept)
    assert mask[r < 44].all() and not mask[50, 160]
    # None: the instance mask as it is
    np.testing.assert_array_equal(maskrcnn.keep_hair(prob, None), prob)


# --- the segmenter, without a model run ------------------------------------------------------


def test_segmenter_chooses_by_face_or_index_and_configures_the_model() -> None:
    model = _StubModel()
    people = [_person((0, 0, 110, 100)), _person((130, 20, 180, 100))]
    rgb = np.zeros((100, 200, 3))
    calls: list[int] = []

    def faces(image: np.ndarray) -> list[Face]:
        calls.append(1)
        return [_face((140, 25, 170, 55))]

    seg = maskrcnn.MaskRCNNSegmenter.from_model(model, max_size=400, face_detector=faces)
    assert model.transform.min_size == (400,) and model.transform.max_size == 400
    assert model.roi_heads.score_thresh == 0.5
    prob = seg.choose(rgb, people)
    assert seg.last_choice == 1 and len(seg.last_people) == 2 and calls == [1]
    np.testing.assert_array_equal(prob, maskrcnn.keep_hair(people[1].mask))
    # person K: no face detection needed
    seg = maskrcnn.MaskRCNNSegmenter.from_model(
        model, person_index=1, keep_threshold=None, face_detector=faces
    )
    np.testing.assert_array_equal(seg.choose(rgb, people), people[0].mask)
    assert calls == [1]
    # one person: taken as it is
    seg = maskrcnn.MaskRCNNSegmenter.from_model(model, face_detector=faces)
    assert seg.choose(rgb, people[:1]).shape == (100, 200) and calls == [1]


@pytest.mark.parametrize(
    ("option", "value"),
    [("score_threshold", 1.5), ("max_size", 16), ("person_index", 0), ("keep_threshold", 0.0)],
)
def test_segmenter_checks_its_options(option: str, value: Any) -> None:
    with pytest.raises(ParameterError, match=option.replace("person_index", "person counts")):
        maskrcnn.MaskRCNNSegmenter.from_model(_StubModel(), **{option: value})


# --- without PyTorch -------------------------------------------------------------------------


def test_needs_torch_only_when_used(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "torch", None)  # `import torch` now raises ImportError
    expected = "the maskrcnn segmenter needs PyTorch: pip install 'chitrakar[maskrcnn]'"
    with pytest.raises(SegmentationError) as info:
        maskrcnn.MaskRCNNSegmenter()
    assert str(info.value) == expected
    with pytest.raises(SegmentationError, match="needs PyTorch"):
        maskrcnn.load_model("weights.pth")
    with pytest.raises(SegmentationError, match="needs PyTorch"):
        maskrcnn.cached_weights_path()


@pytest.mark.subprocess
def test_module_imports_without_torch() -> None:
    code = (
        "import sys; sys.modules['torch'] = sys.modules['torchvision'] = None; "
        "import chitrakar.person.maskrcnn, chitrakar.person.segment; print('ok')"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok"


# --- with PyTorch: the real torchvision model, random weights (the only ones offline) ---------

_NEEDS = "the Mask R-CNN wiring tests need torchvision: pip install 'chitrakar[maskrcnn]'"


@pytest.fixture(scope="module")
def random_model() -> Any:
    """torchvision's Mask R-CNN with random weights: it finds no person at score 0.5."""
    tv = pytest.importorskip("torchvision", reason=_NEEDS)
    import torch

    torch.manual_seed(0)
    return tv.models.detection.maskrcnn_resnet50_fpn(weights=None, weights_backbone=None).eval()


@pytest.fixture(scope="module")
def rigged_model(random_model: Any) -> Any:
    """The same network biased to call every proposal a person with a confident mask.

    Random weights score each of the 91 labels about 1/91 and put every mask pixel near 0.5;
    the biases make the detections and masks real enough to run every step after the model.
    """
    import torch

    model = copy.deepcopy(random_model)
    with torch.no_grad():
        model.roi_heads.box_predictor.cls_score.bias[maskrcnn.PERSON_LABEL] = 20.0
        model.roi_heads.mask_predictor.mask_fcn_logits.bias[maskrcnn.PERSON_LABEL] = 3.0
    model.roi_heads.detections_per_img = 5  # a photo's few people, not 100 overlapping boxes
    return model


@pytest.fixture(scope="module")
def saved_weights(random_model: Any, tmp_path_factory: pytest.TempPathFactory) -> Path:
    import torch

    path = tmp_path_factory.mktemp("weights") / "random.pth"
    torch.save(random_model.state_dict(), path)
    return path


def test_random_weights_find_no_person(random_model: Any, astronaut: np.ndarray) -> None:
    seg = maskrcnn.MaskRCNNSegmenter.from_model(random_model, max_size=256)
    with pytest.raises(SegmentationError, match=r"no person found.*segmenter none"):
        seg(astronaut / 255.0)
    assert seg.last_people == []


def test_the_model_output_runs_through_the_pipeline(
    rigged_model: Any, astronaut: np.ndarray
) -> None:
    rgb = astronaut / 255.0
    seg = maskrcnn.MaskRCNNSegmenter.from_model(rigged_model, max_size=256)
    people = seg.people(rgb)
    assert people, "the rigged model calls every proposal a person"
    for p in people:
        assert p.mask.shape == (512, 512) and p.mask.dtype == np.float64
        assert ((p.mask >= 0) & (p.mask <= 1)).all() and p.mask.max() > 0.5
        assert p.score >= 0.5
        x0, y0, x1, y1 = p.box
        assert 0 <= x0 < x1 <= 512 and 0 <= y0 < y1 <= 512
    assert [p.center_x for p in people] == sorted(p.center_x for p in people)
    # the choice among them uses the real face detector (the astronaut's face is found)
    prob = seg.choose(rgb, people)
    assert seg.last_choice is not None
    chosen = people[seg.last_choice]
    np.testing.assert_array_equal(prob, maskrcnn.keep_hair(chosen.mask))
    assert prob.shape == (512, 512) and ((prob >= 0) & (prob <= 1)).all()
    from chitrakar.person.face import detect_faces

    faces = detect_faces(rgb)
    assert faces
    if any(maskrcnn._holding(p.mask, f.box) >= maskrcnn.FACE_HOLD for p in people for f in faces):
        assert any(maskrcnn._holding(chosen.mask, f.box) >= maskrcnn.FACE_HOLD for f in faces)
    else:  # random boxes need not cover the face: then the largest person is taken
        assert chosen.area == max(p.area for p in people)
    # the whole segmenter, then the shared post-processing
    result = segment.segment_person(rgb, segmenter=seg)
    np.testing.assert_array_equal(result.probability, prob)  # the model is deterministic
    assert result.mask.shape == (512, 512) and result.mask.any()
    assert (result.alpha[~result.mask] == 0).all()


def test_load_model_round_trip(random_model: Any, saved_weights: Path, tmp_path: Path) -> None:
    import torch

    model = maskrcnn.load_model(saved_weights)
    assert not model.training
    loaded, original = model.state_dict(), random_model.state_dict()
    assert loaded.keys() == original.keys()
    assert all(torch.equal(loaded[k], original[k]) for k in original)
    # a training checkpoint with the state dict inside loads too
    wrapped = tmp_path / "checkpoint.pth"
    torch.save({"model": original, "epoch": 25}, wrapped)
    model = maskrcnn.load_model(wrapped)
    key = "roi_heads.mask_predictor.mask_fcn_logits.weight"
    assert torch.equal(model.state_dict()[key], original[key])


def test_bad_weights_files(tmp_path: Path) -> None:
    pytest.importorskip("torchvision", reason=_NEEDS)
    import torch

    with pytest.raises(SegmentationError, match="weights file not found"):
        maskrcnn.load_model(tmp_path / "missing.pth")
    text = tmp_path / "notes.pth"
    text.write_text("not weights")
    with pytest.raises(SegmentationError, match=r"could not read .* as PyTorch weights"):
        maskrcnn.load_model(text)
    other = tmp_path / "other.pth"
    torch.save({"fc.weight": torch.zeros(2, 2)}, other)
    with pytest.raises(SegmentationError, match="is not a Mask R-CNN ResNet-50-FPN state dict"):
        maskrcnn.load_model(other)


def test_cached_coco_weights(
    saved_weights: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import torch

    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    cached = maskrcnn.cached_weights_path()
    assert cached.parent == tmp_path / "hub" / "checkpoints"
    assert cached.name.startswith("maskrcnn_resnet50_fpn_coco") and cached.suffix == ".pth"
    # an empty cache: one line saying how to get them, and no download attempt
    with pytest.raises(SegmentationError) as info:
        maskrcnn.load_model()
    message = str(info.value)
    assert message.startswith("Mask R-CNN weights not found") and str(cached) in message
    assert 'maskrcnn_resnet50_fpn(weights="DEFAULT")' in message and "--weights FILE" in message
    assert "\n" not in message

    def offline(*args: Any, **kwargs: Any) -> None:
        raise urllib.error.URLError("no network")

    monkeypatch.setattr(torch.hub, "load_state_dict_from_url", offline)
    with pytest.raises(SegmentationError, match=r"weights not found.*download failed"):
        maskrcnn.load_model(download=True)
    # weights in the cache are found without being asked for, by the segmenter too
    cached.parent.mkdir(parents=True)
    cached.symlink_to(saved_weights)
    seg = maskrcnn.MaskRCNNSegmenter(max_size=128)
    assert not seg.model.training and seg.model.transform.max_size == 128
