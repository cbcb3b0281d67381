from __future__ import annotations

import numpy as np
import pytest
import skimage.data

from chitrakar.errors import SegmentationError
from chitrakar.person import segment


@pytest.fixture(scope="module")
def mediapipe() -> segment.Segmenter:
    return segment.get_segmenter("mediapipe")


def test_mediapipe_finds_the_astronaut(mediapipe: segment.Segmenter, astronaut: np.ndarray) -> None:
    rgb = astronaut / 255.0
    seg = segment.segment_person(rgb, segmenter=mediapipe)
    assert seg.mask.shape == rgb.shape[:2]
    assert seg.mask[100, 190] and seg.mask[300, 150]  # face, chest
    assert not seg.mask[40, 480] and not seg.mask[20, 60]  # wall, flag
    assert 0.2 < seg.mask.mean() < 0.8
    assert (seg.alpha[~seg.mask] == 0).all() and seg.alpha.max() == 1.0


def test_mediapipe_on_grey_camera(mediapipe: segment.Segmenter) -> None:
    grey = skimage.data.camera() / 255.0
    seg = segment.segment_person(np.repeat(grey[..., None], 3, axis=2), segmenter=mediapipe)
    assert seg.mask[120, 250]  # the cameraman's head
    assert not seg.mask[20, 20]


def test_no_person(mediapipe: segment.Segmenter) -> None:
    with pytest.raises(SegmentationError, match="segmenter none") as error:
        segment.segment_person(skimage.data.rocket() / 255.0, segmenter=mediapipe)
    rendered = error.value.render(lambda name: f"--{name}")
    assert rendered.endswith("use --segmenter none --allow_no_face to draw the whole photo")


def test_none_keeps_everything(astronaut: np.ndarray) -> None:
    seg = segment.segment_person(astronaut / 255.0, segmenter="none")
    assert seg.mask.all() and (seg.alpha == 1).all()


def test_person_mask_post_processing() -> None:
    prob = np.zeros((100, 100))
    prob[10:60, 10:60] = 0.9  # the person...
    prob[30:35, 30:35] = 0.1  # ...with a hole
    prob[80:90, 80:90] = 0.9  # a smaller blob elsewhere
    mask, alpha = segment.person_mask(prob, feather_px=4)
    assert mask[32, 32], "hole filled"
    assert not mask[85, 85], "only the largest region kept"
    assert mask.sum() == 50 * 50
    assert alpha[10, 30] == pytest.approx(0.25)  # edge pixel: distance 1 of 4
    assert alpha[35, 35] == 1.0 and alpha[0, 0] == 0.0


def test_unknown_segmenter() -> None:
    with pytest.raises(SegmentationError, match="unknown"):
        segment.get_segmenter("sam")


def test_find_sitters_adds_the_faces_no_region_holds() -> None:
    probability = np.zeros((100, 200))
    probability[20:90, 120:180] = 0.9  # one person region, on the right
    faces = [(130.0, 25.0, 160.0, 55.0), (20.0, 30.0, 60.0, 70.0)]  # theirs, and one alone
    people, labels = segment.find_sitters(probability, faces=faces)
    assert [p.index for p in people] == [1, 2]
    alone, region = people
    assert not alone.has_region and alone.face == faces[1] and alone.area == 0.0
    assert region.has_region and region.face == faces[0]
    # the default is the larger face, even without a region; --person K counts both kinds
    assert segment.choose_person(people, labels.shape, None) is alone
    assert segment.choose_person(people, labels.shape, 2) is region
    mask = segment.region_mask(probability, labels, people, region)
    assert mask.sum() == 70 * 60
    alpha = segment.feather(mask, 4.0)
    assert alpha[55, 150] == 1.0 and 0 < alpha[20, 150] < 1 and alpha[10, 150] == 0
    # no region and no face: nobody
    nobody, labels = segment.find_sitters(np.zeros((50, 50)))
    assert nobody == []
    with pytest.raises(SegmentationError, match="no person found"):
        raise segment.no_person_error(labels)
