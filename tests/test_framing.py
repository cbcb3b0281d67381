from __future__ import annotations

import numpy as np
import pytest

from chitrakar.params import PortraitParams
from chitrakar.person import face
from chitrakar.person.framing import FRAMINGS, frame_sitter, frame_size
from chitrakar.photo import capture


def test_the_portrait_frame_is_the_head_with_many_points_and_widens_with_few() -> None:
    photo = capture.load_image("sample:grace_hopper")
    widths = {}
    for frame, points in [("portrait", 10_000), ("portrait", 3_000), ("shoulders", 10_000)]:
        params = PortraitParams(points=points, frame=frame, max_size=400)
        framing = frame_sitter(photo, params).framing
        assert framing.crop is not None and framing.face is not None
        x0, y0, x1, y1 = framing.crop
        fx0, fy0, fx1, fy1 = framing.face
        assert x0 <= fx0 and fx1 <= x1 and y0 <= fy0 and fy1 <= y1  # the face inside
        assert (y1 - y0) / (x1 - x0) == pytest.approx(1.25, rel=0.02)  # 4:5
        widths[frame, points] = (x1 - x0) / (fx1 - fx0)
    # the head: 1.6 face widths at 10,000 points; head and shoulders (2.2) at 3,000 or asked for
    assert widths["portrait", 10_000] == pytest.approx(FRAMINGS["portrait"][0], rel=0.01)
    assert widths["portrait", 3_000] == pytest.approx(FRAMINGS["shoulders"][0], rel=0.01)
    assert widths["shoulders", 10_000] == pytest.approx(FRAMINGS["shoulders"][0], rel=0.01)
    sizes = [frame_size("portrait", n)[0] for n in (1_000, 3_000, 5_000, 10_000, 100_000)]
    assert sizes == sorted(sizes, reverse=True) and sizes[0] == sizes[1] and sizes[3] == sizes[4]


@pytest.mark.parametrize("frame", ["portrait", "full"])
def test_the_sitter_is_found_once_as_the_stages_would_find_it(frame: str) -> None:
    """The sitter's face and landmarks come with the framing: what a detection and FaceMesh
    on the working photo give (for ``full``, the whole photo's own first detections)."""
    photo = capture.load_image("sample:astronaut", max_size=400)
    sitter = frame_sitter(photo, PortraitParams(points=2000, frame=frame, max_size=400))
    assert (sitter.photo is photo) == (frame == "full")
    again = face.detect_faces(sitter.photo.rgb)
    assert sitter.face is not None and sitter.face.box == again[0].box
    np.testing.assert_array_equal(sitter.face.keypoints, again[0].keypoints)
    marks = face.face_landmarks(sitter.photo.rgb, again[0])
    assert sitter.landmarks is not None and marks is not None
    np.testing.assert_array_equal(sitter.landmarks, marks)


def test_the_search_s_first_look_is_detect_faces() -> None:
    rgb = capture.load_image("sample:grace_hopper", max_size=300).rgb
    search = face.search_faces(rgb)
    assert [f.box for f in search.first] == [f.box for f in face.detect_faces(rgb)]
    assert [f.box for f in search.faces] == [f.box for f in face.find_all_faces(rgb)]
