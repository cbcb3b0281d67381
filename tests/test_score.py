from __future__ import annotations

import numpy as np
import pytest

from chitrakar import score
from chitrakar.pipeline import PortraitParams, make_portrait


@pytest.fixture(scope="module")
def portrait():  # type: ignore[no-untyped-def]
    return make_portrait("sample:astronaut", PortraitParams(points=3000, seed=1, max_size=300))


def test_score_is_recorded_and_stated(portrait) -> None:  # type: ignore[no-untyped-def]
    s = portrait.score
    assert s is not None and 0.5 < s.ssim <= 1 and 0.5 < s.correlation <= 1
    assert s.sigma_px == pytest.approx(3.0)  # 1 % of the 300 px long side


def test_score_prefers_the_real_curve(portrait) -> None:  # type: ignore[no-untyped-def]
    tone, alpha = portrait.tone.tone, portrait.segmentation.alpha
    real = score.likeness(portrait.curve.vertices, tone, alpha)
    # the same vertices in a random order: same ink budget, no likeness left
    shuffled = portrait.curve.vertices[
        np.random.default_rng(0).permutation(len(portrait.curve.vertices))
    ]
    bad = score.likeness(shuffled, tone, alpha)
    # the curve of another photo drawn against this tone
    other = make_portrait("sample:camera", PortraitParams(points=3000, seed=1, max_size=300))
    wrong = score.likeness(other.curve.vertices * 300 / max(other.photo.rgb.shape), tone, alpha)
    assert real.ssim > bad.ssim + 0.1 and real.ssim > wrong.ssim + 0.1
    assert real.correlation > bad.correlation + 0.3 and real.correlation > wrong.correlation + 0.3


def test_more_points_score_higher_and_voronoi_beats_probabilistic() -> None:
    scores = {}
    for stippler in ("probabilistic", "voronoi"):
        for n in (1000, 4000):
            p = make_portrait(
                "sample:grace_hopper",
                PortraitParams(points=n, seed=2, max_size=300, stippler=stippler),
            )
            assert p.score is not None
            scores[stippler, n] = p.score.ssim
    assert scores["voronoi", 1000] > scores["probabilistic", 1000]
    assert scores["voronoi", 4000] > scores["probabilistic", 4000]
    assert scores["probabilistic", 4000] > scores["probabilistic", 1000]
