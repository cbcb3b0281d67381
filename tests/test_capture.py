from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from _harness import run_cli, usage_error_line
from PIL import Image

from chitrakar.errors import InputImageError
from chitrakar.photo import capture


@pytest.mark.parametrize("ext", ["png", "jpg", "tiff", "webp", "ppm", "bmp"])
def test_common_formats(tmp_path: Path, astronaut: np.ndarray, ext: str) -> None:
    path = tmp_path / f"a.{ext}"
    Image.fromarray(astronaut).save(path)
    photo = capture.load_image(path)
    assert photo.rgb.shape == (512, 512, 3)
    assert photo.rgb.dtype == np.float64
    assert 0.0 <= photo.rgb.min() and photo.rgb.max() <= 1.0
    # lossy formats stay close to the pixels
    assert np.abs(photo.rgb - astronaut / 255.0).mean() < 0.03
    assert photo.source == f"a.{ext}"
    assert photo.source_box == (0.0, 0.0, 512.0, 512.0)


def test_exif_orientation_is_honoured(tmp_path: Path) -> None:
    img = np.zeros((40, 80, 3), np.uint8)
    img[:, :40] = 255  # left half white as stored
    exif = Image.Exif()
    exif[0x0112] = 6  # "rotate 90 CW to display"
    path = tmp_path / "rotated.jpg"
    Image.fromarray(img).save(path, exif=exif, quality=95)
    photo = capture.load_image(path)
    assert photo.rgb.shape[:2] == (80, 40)
    assert photo.source_size == (40, 80)
    assert photo.rgb[:40].mean() > 0.9 and photo.rgb[40:].mean() < 0.1  # white half now on top


def test_alpha_becomes_white_and_grey_16bit_is_normalised(tmp_path: Path) -> None:
    rgba = np.zeros((40, 40, 4), np.uint8)
    rgba[..., 3] = 0
    rgba[:20, :, 3] = 255  # top opaque black, bottom transparent
    Image.fromarray(rgba, "RGBA").save(tmp_path / "t.png")
    photo = capture.load_image(tmp_path / "t.png")
    assert photo.rgb[:20].max() == 0.0 and photo.rgb[20:].min() == 1.0

    grey16 = (np.linspace(0, 65535, 64 * 64).reshape(64, 64)).astype(np.uint16)
    Image.fromarray(grey16).save(tmp_path / "g16.png")
    photo = capture.load_image(tmp_path / "g16.png")
    assert photo.rgb.shape == (64, 64, 3)
    assert photo.rgb.max() == pytest.approx(1.0) and photo.rgb.min() == 0.0


def test_large_photo_is_shrunk_not_small_one_enlarged(tmp_path: Path) -> None:
    Image.new("RGB", (3000, 1500), (90, 90, 90)).save(tmp_path / "big.jpg")
    photo = capture.load_image(tmp_path / "big.jpg", max_size=600)
    assert photo.rgb.shape == (300, 600, 3)
    assert photo.source_size == (3000, 1500)
    assert photo.source_box == (0.0, 0.0, 3000.0, 1500.0)
    small = capture.load_image(tmp_path / "big.jpg", max_size=5000)
    assert small.rgb.shape == (1500, 3000, 3)


@pytest.mark.parametrize("name", sorted(capture.SAMPLES))
def test_samples(name: str) -> None:
    photo = capture.load_image(f"sample:{name}")
    assert photo.rgb.ndim == 3 and min(photo.rgb.shape[:2]) >= 500


def test_bad_inputs(tmp_path: Path, astronaut: np.ndarray) -> None:
    cases = {}
    cases["no such file"] = tmp_path / "missing.png"
    cases["is a folder"] = tmp_path
    (tmp_path / "notes.png").write_text("this is not an image\n")
    cases["not an image"] = tmp_path / "notes.png"
    (tmp_path / "empty.jpg").write_bytes(b"")
    cases["empty"] = tmp_path / "empty.jpg"
    Image.fromarray(astronaut).save(tmp_path / "full.jpg")
    data = (tmp_path / "full.jpg").read_bytes()
    (tmp_path / "cut.jpg").write_bytes(data[: len(data) // 2])
    cases["cannot read"] = tmp_path / "cut.jpg"
    Image.new("RGB", (20, 100)).save(tmp_path / "tiny.png")
    cases["at least 32"] = tmp_path / "tiny.png"
    for message, path in cases.items():
        with pytest.raises(InputImageError, match=message):
            capture.load_image(path)
    with pytest.raises(InputImageError, match="unknown sample"):
        capture.load_image("sample:nobody")


@pytest.mark.parametrize("orientation", range(1, 9))
def test_crop_in_every_exif_orientation(tmp_path: Path, orientation: int) -> None:
    from PIL import ImageOps

    pixels = (np.random.default_rng(0).random((60, 100, 3)) * 255).astype(np.uint8)
    exif = Image.Exif()
    exif[0x0112] = orientation
    path = tmp_path / f"o{orientation}.png"
    Image.fromarray(pixels).save(path, exif=exif)
    with Image.open(path) as image:
        upright = np.asarray(ImageOps.exif_transpose(image).convert("RGB")) / 255.0
    photo = capture.load_image(path, crop=(7, 11, 47, 51))
    # cropped in stored pixels before the rotation, exactly the upright photo's region
    assert np.array_equal(photo.rgb, upright[11:51, 7:47])
    assert photo.source_size == upright.shape[1::-1]


def test_size_resamples_up_as_well_as_down(tmp_path: Path, astronaut: np.ndarray) -> None:
    Image.fromarray(astronaut).resize((64, 64)).save(tmp_path / "small.png")
    up = capture.load_image(tmp_path / "small.png", size=400)
    assert up.rgb.shape == (400, 400, 3) and up.source_box == (0.0, 0.0, 64.0, 64.0)
    Image.fromarray(astronaut).save(tmp_path / "a.png")
    crop = capture.load_image(tmp_path / "a.png", crop=(100, 50, 300, 300), size=1000)
    assert crop.rgb.shape == (1000, 800, 3)
    down = capture.load_image(tmp_path / "a.png", size=128)
    assert down.rgb.shape == (128, 128, 3)
    assert np.abs(down.rgb.mean(axis=(0, 1)) - astronaut.mean(axis=(0, 1)) / 255).max() < 0.01


@pytest.mark.subprocess
def test_modes_are_reduced_before_floats(tmp_path: Path) -> None:
    grey16 = (np.linspace(0, 65535, 400 * 300).reshape(300, 400)).astype(np.uint16)
    Image.fromarray(grey16).save(tmp_path / "g16.png")
    photo = capture.load_image(tmp_path / "g16.png", max_size=100)
    assert photo.rgb.shape == (75, 100, 3) and photo.rgb.max() > 0.95 and photo.rgb.min() < 0.05
    palette = Image.new("P", (400, 400), 0)
    palette.putpalette([255, 0, 0, 0, 0, 255] + [0] * 762)
    palette.paste(1, (0, 200, 400, 400))
    palette.info["transparency"] = 0  # the red top is transparent: white
    palette.save(tmp_path / "p.png", transparency=0)
    photo = capture.load_image(tmp_path / "p.png", max_size=100)
    assert photo.rgb[:40].min() > 0.99 and np.allclose(photo.rgb[60:], [0, 0, 1], atol=0.01)
    cmyk = Image.new("CMYK", (400, 200), (0, 255, 255, 0))  # red
    cmyk.save(tmp_path / "c.jpg")
    photo = capture.load_image(tmp_path / "c.jpg", max_size=100)
    assert photo.rgb.shape == (50, 100, 3) and photo.rgb[..., 0].mean() > 0.9


def _peak_mib(code: str, tmp: Path) -> tuple[int, float, str]:
    """Run ``code`` in a fresh interpreter: exit status, peak resident MiB, stderr.

    The peak is the new process's own VmHWM, written at exit: the rusage of a child counts
    the memory of the (large) pytest process it was forked from.
    """
    import subprocess
    import sys

    report = tmp / "vmhwm.txt"
    hook = (
        "import atexit, pathlib\n"
        "def _hwm():\n"
        "    for line in pathlib.Path('/proc/self/status').read_text().splitlines():\n"
        "        if line.startswith('VmHWM:'):\n"
        f"            pathlib.Path({str(report)!r}).write_text(line.split()[1])\n"
        "atexit.register(_hwm)\n"
    )
    done = subprocess.run([sys.executable, "-c", hook + code], capture_output=True, check=False)
    return done.returncode, int(report.read_text()) / 1024, done.stderr.decode()


@pytest.fixture(scope="module")
def bomb(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 96 KB PNG declaring 10,000 x 10,100 px (101 Mpx)."""
    path = tmp_path_factory.mktemp("bomb") / "bomb.png"
    Image.new("L", (10_000, 10_100), 0).save(path)
    return path


@pytest.mark.slow
def test_a_100_mpx_bomb_is_refused_before_decoding(bomb: Path) -> None:
    assert bomb.stat().st_size < 200_000
    with pytest.raises(InputImageError, match=r"image is 101.0 Mpx.*more than the 80 Mpx"):
        capture.load_image(bomb)
    # in a fresh process, as a user runs it: one line, exit 2, and no more memory than the
    # interpreter with numpy and Pillow loaded (decoding it would take 101 MB, 808 MB as floats)
    code, peak, err = _peak_mib(
        "from chitrakar.cli import main; import sys\n"
        f"sys.argv = ['chitrakar', 'portrait', {str(bomb)!r}, '-o', {str(bomb.parent / 'out')!r}]; "
        "main()",
        bomb.parent,
    )
    assert code == 2 and err.strip().splitlines() == [
        f"chitrakar: error: {bomb}: image is 101.0 Mpx (10000 x 10100 px), more than the "
        "80 Mpx this reads; shrink it first"
    ]
    assert peak < 150, f"peak {peak:.0f} MiB"
    assert not (bomb.parent / "out").exists()


@pytest.mark.slow
def test_a_large_jpeg_is_decoded_small(tmp_path: Path, astronaut: np.ndarray) -> None:
    path = tmp_path / "big.jpg"
    Image.fromarray(astronaut).resize((6000, 4000)).save(path, quality=85)  # 24 Mpx
    code, peak, err = _peak_mib(
        f"from chitrakar.photo import capture; p = capture.load_image({str(path)!r}); "
        "assert p.rgb.shape == (667, 1000, 3), p.rgb.shape",
        tmp_path,
    )
    # decoded at 1/4 scale (draft): 1.5 Mpx in uint8, then floats at 1000 x 667
    assert code == 0, err
    assert peak < 120, f"peak {peak:.0f} MiB"


@pytest.mark.parametrize("mode", ["RGBA", "I;16", "P", "RGB"])
def test_strips_reduce_as_the_whole_photo_does(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, mode: str
) -> None:
    rng = np.random.default_rng(5)
    if mode == "I;16":
        image = Image.fromarray(rng.integers(0, 65535, (403, 611), dtype=np.uint16))
    else:
        image = Image.fromarray(rng.integers(0, 255, (403, 611, 4), dtype=np.uint8), "RGBA")
        image = image.convert(mode) if mode != "P" else image.convert("RGB").quantize(64)
    image.save(tmp_path / "x.png")
    whole = capture.load_image(tmp_path / "x.png", max_size=100)  # factor 2, one strip
    monkeypatch.setattr(capture, "STRIP_PIXELS", 611 * 7)  # strips of 6 rows
    strips = capture.load_image(tmp_path / "x.png", max_size=100)
    assert whole.rgb.shape == (66, 100, 3)
    assert np.array_equal(strips.rgb, whole.rgb)


# hostile inputs (from the hostile passes)


def test_a_fifo_is_not_called_empty(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    fifo = tmp_path / "photo.png"
    os.mkfifo(fifo)
    for args in (["portrait", str(fifo), "-q", "-o", str(tmp_path / "o")], ["check", str(fifo)]):
        code, _, err = run_cli(args, capsys)
        line = usage_error_line(code, err)
        assert "not a regular file" in line and "empty" not in line


#: A 38-byte lossless WebP of 10,000 x 8,000 px of one colour (written by Pillow 13, method 0).
WEBP_80_MPX = (
    b'RIFF\x1e\x00\x00\x00WEBPVP8L\x11\x00\x00\x00/\x0f\xe7\xcf\x07\x07P\xbc"W\xab\xff'
    b"\x81\x88\xe8\x7f\x00\x00"
)


@pytest.mark.subprocess
def test_an_80_mpx_webp_is_refused_from_its_header(tmp_path: Path) -> None:
    path = tmp_path / "flat.webp"
    path.write_bytes(WEBP_80_MPX)
    with Image.open(path) as image:
        assert (image.format, image.size) == ("WEBP", (10_000, 8_000))
    # WebP decodes whole, into buffers of its own beside Pillow's image: 1.3 GB here before
    code, peak, err = _peak_mib(
        "from chitrakar.cli import main; import sys\n"
        f"sys.argv = ['chitrakar', 'portrait', {str(path)!r}, '-o', {str(tmp_path / 'out')!r}]; "
        "main()",
        tmp_path,
    )
    assert code == 2 and err.strip().splitlines() == [
        f"chitrakar: error: {path}: a 80.0 Mpx WEBP image takes about 1,259 MB to decode, more "
        "than the 450 MB this allows (WEBP RGB up to 28.5 Mpx); shrink it first"
    ]
    assert peak < 150, f"peak {peak:.0f} MiB"
    assert not (tmp_path / "out").exists()


def _png_header(mode: int, width: int = 10_000, height: int = 8_000) -> bytes:
    """A PNG that declares ``width`` x ``height`` px of colour type ``mode`` and holds no
    pixels: Pillow opens it (the header alone) as it opens the real photo."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        crc = zlib.crc32(kind + data) & 0xFFFFFFFF
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc)

    header = struct.pack(">IIBBBBB", width, height, 8, mode, 0, 0, 0)
    palette = chunk(b"PLTE", bytes(768)) if mode == 3 else b""
    return (
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + palette + chunk(b"IDAT", b"")
        + chunk(b"IEND", b"")
    )  # fmt: skip


def test_the_decode_estimate_passes_what_decodes_in_place_and_caps_the_rest() -> None:
    import io

    # 80 Mpx of the formats decoded straight into Pillow's image, in every mode, pass (the
    # measured peaks: 5.1 bytes a pixel at most, docs/decisions.md) ...
    for mode in (6, 2, 0, 3):  # RGBA, RGB, L, P
        with Image.open(io.BytesIO(_png_header(mode))) as image:
            assert capture.decode_bytes(image) <= capture.MAX_DECODE_BYTES, image.mode
    assert capture.photo_decode_bytes(_png_header(2)) == round(80e6 * 5.5)
    # ... while a WebP is counted at its own cost, and refused beyond what fits
    assert capture.photo_decode_bytes(WEBP_80_MPX) == round(80e6 * 16.5)
    with pytest.raises(InputImageError, match="not an image"):
        capture.photo_decode_bytes(b"not an image at all")


def test_a_truncated_png_is_called_truncated(tmp_path: Path, astronaut: np.ndarray) -> None:
    Image.fromarray(astronaut).save(tmp_path / "whole.png")
    data = (tmp_path / "whole.png").read_bytes()
    (tmp_path / "cut.png").write_bytes(data[: len(data) // 2])
    with pytest.raises(InputImageError) as info:
        capture.load_image(tmp_path / "cut.png")
    assert "truncated or corrupt" in str(info.value) and "EXIF" not in str(info.value)
