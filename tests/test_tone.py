from __future__ import annotations

import numpy as np
import pytest

from chitrakar import tone
from chitrakar.errors import ParameterError


@pytest.mark.slow
def test_cat_removes_a_colour_cast(astronaut: np.ndarray) -> None:
    import colour

    # a warm cast applied in linear light, scaled so that white keeps its luminance
    gains = np.array([1.25, 1.0, 0.7])
    gains /= gains @ np.array([0.2126, 0.7152, 0.0722])
    flat = np.full((16, 16, 3), 0.5)
    cast = colour.cctf_encoding(colour.cctf_decoding(flat) * gains)
    grey, _ = tone.cat_greyscale(flat)
    grey_cast, xy = tone.cat_greyscale(cast)
    assert xy[0] > 0.33 and xy[1] > 0.33  # the estimated illuminant is warmer than D65
    assert grey_cast == pytest.approx(grey, abs=1e-6)  # grey world + CAT16 undo it exactly

    photo = astronaut / 255.0
    grey, xy_photo = tone.cat_greyscale(photo)
    photo_cast = colour.cctf_encoding(colour.cctf_decoding(photo) * gains)
    grey_cast, xy_cast = tone.cat_greyscale(photo_cast)
    assert xy_cast[0] > xy_photo[0]
    assert np.abs(grey_cast - grey).mean() < 0.03


def test_grey_is_lightness_in_unit_range() -> None:
    ramp = np.linspace(0, 1, 32)
    rgb = np.stack([*np.meshgrid(ramp, ramp), np.zeros((32, 32))], -1)
    grey, _ = tone.cat_greyscale(rgb)
    assert grey.min() >= 0 and grey.max() <= 1
    white, _ = tone.cat_greyscale(np.ones((8, 8, 3)))
    assert white == pytest.approx(1.0, abs=1e-3)
    mid, _ = tone.cat_greyscale(np.full((8, 8, 3), 0.5))
    assert mid == pytest.approx(0.5339, abs=2e-3)  # L* of sRGB 50 % grey is 53.39


def test_enhance_add_sharpens_an_edge() -> None:
    grey = np.full((20, 20), 0.8)
    grey[:, 10:] = 0.3
    out, log = tone.enhance(grey, mode="add")
    assert log.shape == grey.shape
    assert out[10, 9] > 0.8 and out[10, 10] < 0.3  # overshoot on both sides of the step
    assert out[10, 2] == pytest.approx(0.8) and out[10, 17] == pytest.approx(0.3)


def test_enhance_multiply_only_darkens() -> None:
    grey = np.full((20, 20), 0.8)
    grey[:, 10:] = 0.3
    out, _ = tone.enhance(grey, mode="multiply")
    assert (out <= grey + 1e-12).all()
    assert out[10, 10] < 0.3


def test_tone_background_is_white() -> None:
    rgb = np.full((30, 30, 3), 0.2)
    alpha = np.zeros((30, 30))
    alpha[5:25, 5:25] = 1.0
    t = tone.tone_image(rgb, alpha)
    assert (t.tone[alpha == 0] == 1.0).all()
    assert t.tone[15, 15] < 0.4


def test_bad_parameters() -> None:
    with pytest.raises(ParameterError):
        tone.enhance(np.zeros((5, 5)), mode="divide")
    with pytest.raises(ParameterError):
        tone.cat_greyscale(np.zeros((5, 5, 3)), cat="CAT99")


@pytest.mark.slow
@pytest.mark.parametrize("cat", ["CAT16", "CAT02"])
def test_numpy_cat_matches_colour_science(cat: str, astronaut: np.ndarray) -> None:
    import colour

    rgb = astronaut / 255.0
    assert tone.srgb_to_linear(rgb) == pytest.approx(colour.cctf_decoding(rgb, "sRGB"), abs=1e-12)
    assert np.array_equal(tone.SRGB_TO_XYZ, colour.RGB_COLOURSPACES["sRGB"].matrix_RGB_to_XYZ)
    d65 = colour.xy_to_XYZ(colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"])
    assert tone.D65_XYZ == pytest.approx(d65, abs=1e-15)
    warm = np.array([1.1, 1.0, 0.6])
    ours = tone.von_kries_matrix(warm, d65, cat)
    theirs = colour.adaptation.matrix_chromatic_adaptation_VonKries(warm, d65, transform=cat)
    assert ours == pytest.approx(theirs, abs=1e-12)
    y = np.linspace(0, 1, 1001)
    assert tone.lightness(y) == pytest.approx(colour.lightness(y * 100) / 100, abs=1e-12)
    # and the whole stage, against a colour-science pipeline
    linear = colour.cctf_decoding(rgb, "sRGB")
    xyz = colour.RGB_to_XYZ(linear, "sRGB", apply_cctf_decoding=False)
    xyz_w = xyz.reshape(-1, 3).mean(axis=0)
    adapted = colour.adaptation.chromatic_adaptation_VonKries(xyz, xyz_w / xyz_w[1], d65, cat)
    expected = colour.lightness(np.clip(adapted[..., 1], 0, 1) * 100) / 100
    grey, _ = tone.cat_greyscale(rgb, cat=cat)
    assert grey == pytest.approx(np.clip(expected, 0, 1), abs=1e-9)


def test_adjust_levels() -> None:
    ramp = np.linspace(0, 1, 11)
    assert tone.adjust_levels(ramp) == pytest.approx(ramp)
    lv = tone.adjust_levels(ramp, black=0.2, white=0.8)
    assert lv[:3] == pytest.approx([0, 0, 0]) and lv[-3:] == pytest.approx([1, 1, 1])
    assert lv[5] == pytest.approx(0.5)
    c = tone.adjust_levels(ramp, contrast=2.0)
    assert c[5] == pytest.approx(0.5) and c[3] == pytest.approx(0.1) and c[0] == 0
    assert tone.adjust_levels(ramp, invert=True) == pytest.approx(1 - ramp)
    with pytest.raises(ParameterError):
        tone.adjust_levels(ramp, black=0.9, white=0.1)


@pytest.mark.subprocess
def test_cat_greyscale_is_the_same_bits_whatever_blas_threads_it_has() -> None:
    # BLAS splits a long dot product by its thread count: the illuminant's weighted mean was
    # one (w @ flat), so the tone's last bits, and with them the curve of a seed, followed the
    # machine's cores (OPENBLAS_NUM_THREADS 1 and 2 gave different 30,000-point curves)
    import os
    import subprocess
    import sys

    code = (
        "import hashlib, numpy as np; from chitrakar.tone import cat_greyscale; "
        "rng = np.random.default_rng(0); rgb = rng.random((1000, 1000, 3)); "
        "grey, xy = cat_greyscale(rgb, weights=rng.random((1000, 1000))); "
        "print(hashlib.sha256(grey.tobytes()).hexdigest(), xy)"
    )
    outputs = set()
    for threads in ("1", "2"):
        env = {**os.environ, "OPENBLAS_NUM_THREADS": threads, "OMP_NUM_THREADS": threads}
        run = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
        )
        outputs.add(run.stdout)
    assert len(outputs) == 1, outputs
