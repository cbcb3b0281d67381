"""Stage 1: load a photo (any common format) as an RGB float image at a working size.

EXIF orientation is honoured, transparency is composited onto white, grey / 16-bit / CMYK /
palette images are normalised to RGB in ``[0, 1]``. Decoding stays within bounded memory: the
size is read from the header and a photo above :data:`MAX_PIXELS` is refused before any pixel
is decoded; large JPEGs decode at 1/2 - 1/8 scale, other formats are reduced in their own
8/16-bit mode, and only the working-size image becomes floats. By default the image is shrunk
(never enlarged) so that its long side is at most ``max_size`` pixels; ``size`` resamples it to
an exact long side, up as well as down (the pipeline's resolution rule). Bundled public-domain
sample photos are addressed as ``sample:NAME``.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import io
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np
from PIL import Image, UnidentifiedImageError

from .._fileio import open_input
from ..errors import InputImageError
from ..params import DEFAULT_MAX_SIZE, MIN_SIDE

#: Photos declaring more pixels than this are refused before decoding: a 61 Mpx camera's full
#: frame passes, and a decode's memory stays bounded (docs/decisions.md).
MAX_PIXELS = 80_000_000

#: Public-domain photos that ship inside installed packages.
SAMPLES = {
    "grace_hopper": "matplotlib's photo of Rear Admiral Grace Hopper (US Navy, public domain)",
    "astronaut": "scikit-image's photo of astronaut Eileen Collins (NASA, public domain)",
    "camera": "scikit-image's 'cameraman' photo (grey, public domain per scikit-image)",
}


@dataclass(frozen=True)
class Photo:
    """A photo at working size.

    Attributes
    ----------
    rgb : (H, W, 3) float64 ndarray in [0, 1]
    source : str
        File name (or ``sample:NAME``) it came from.
    source_size : (int, int)
        Width and height of the source photo after EXIF rotation.
    source_box : (float, float, float, float)
        ``(x0, y0, x1, y1)``: the region of the (EXIF-rotated) source that this image covers.
    path : str, optional
        The file (or ``sample:NAME``) to read again, e.g. at full resolution for a crop.
    """

    rgb: np.ndarray
    source: str
    source_size: tuple[int, int]
    source_box: tuple[float, float, float, float]
    path: str | None = None  # where to read it again (a file or sample:NAME), if anywhere

    @property
    def height(self) -> int:
        return int(self.rgb.shape[0])

    @property
    def width(self) -> int:
        return int(self.rgb.shape[1])


def sample_path(name: str) -> Path | np.ndarray:
    """Where a bundled sample lives: a file path, or the array for scikit-image's samples."""
    if name == "grace_hopper":
        # located without importing matplotlib (0.1 s): mpl-data/sample_data inside the package
        spec = importlib.util.find_spec("matplotlib")
        if spec is None or not spec.submodule_search_locations:
            raise InputImageError("sample:grace_hopper needs matplotlib, which is not installed")
        folder = Path(next(iter(spec.submodule_search_locations)))
        return folder / "mpl-data" / "sample_data" / "grace_hopper.jpg"
    if name in ("astronaut", "camera"):
        import skimage.data

        return np.asarray(getattr(skimage.data, name)())
    raise InputImageError(f"unknown sample {name!r}; choose from {', '.join(sorted(SAMPLES))}")


def load_image(
    source: str | os.PathLike[str],
    *,
    max_size: int = DEFAULT_MAX_SIZE,
    crop: tuple[float, float, float, float] | None = None,
    size: int | None = None,
    max_pixels: int = MAX_PIXELS,
) -> Photo:
    """Read a photo and bring it to working size.

    Parameters
    ----------
    source : str or path
        An image file (PNG, JPEG, TIFF, WebP, PPM, BMP, GIF, ...) or ``sample:NAME`` for a
        bundled sample (:data:`SAMPLES`).
    max_size : int
        Longest side of the working image in pixels; larger photos are shrunk.
    crop : (x0, y0, x1, y1), optional
        Keep only this region of the (EXIF-rotated) source, read at full resolution before
        shrinking (a small face in a large photo keeps its detail); recorded in ``source_box``.
    size : int, optional
        Resample the (cropped) photo so that its long side is exactly this, enlarging too;
        overrides ``max_size``. This is how the pipeline gives N points enough pixels.
    max_pixels : int
        Photos declaring more pixels than this are refused before any pixel is decoded.

    Returns
    -------
    Photo

    Raises
    ------
    InputImageError
        Missing, unreadable, truncated, too small or too large.
    """
    if max_size < MIN_SIDE:
        raise InputImageError(
            f"max size must be at least {MIN_SIDE} px, got {max_size}", param="max_size"
        )
    text = os.fspath(source)
    if text.startswith("sample:"):
        name = text.removeprefix("sample:")
        found = sample_path(name)
        if isinstance(found, np.ndarray):
            image = Image.fromarray(found)
            photo = _decode(image, text, text, max_size, crop, size, max_pixels)
            return dataclasses.replace(photo, path=text)
        photo = _load_file(found, text, max_size, crop, size, max_pixels)
        return dataclasses.replace(photo, path=text)
    photo = _load_file(Path(text), Path(text).name, max_size, crop, size, max_pixels)
    return dataclasses.replace(photo, path=str(Path(text).resolve()))


def _load_file(
    path: Path,
    label: str,
    max_size: int,
    crop: tuple[float, float, float, float] | None,
    size: int | None,
    max_pixels: int,
) -> Photo:
    # a regular file only (reading a FIFO would wait for a writer; a device has no end), opened
    # without blocking and of at most READ_LIMITS["photo"] bytes
    with open_input(path, "photo", error=InputImageError) as handle:
        if os.fstat(handle.fileno()).st_size == 0:
            raise InputImageError(f"{path}: file is empty (0 bytes)")
        return decode_image(
            handle,
            label,
            max_size,
            crop=crop,
            size=size,
            max_pixels=max_pixels,
            shown=str(path),
            what="image file",
        )


#: The most memory one decode may take (bytes, above what the process holds already): a photo
#: whose decode would take more is refused from its header (docs/decisions.md). With the
#: ~80 MB a portrait run holds when it decodes, a run stays under 0.6 GB for any photo.
MAX_DECODE_BYTES = 450 * 2**20

#: Bytes a decode holds at its peak per pixel of the photo, for the formats that decode into
#: buffers of their own beside Pillow's image (measured; docs/decisions.md): WebP's decoder
#: keeps an RGBA canvas and a copy of the frame (and decodes no smaller), JPEG 2000's and
#: AVIF's their planes, QOI and SGI the whole file.
DECODE_BYTES_PER_PIXEL = {"WEBP": 16.5, "JPEG2000": 20.0, "AVIF": 10.0, "QOI": 7.5, "SGI": 6.5}
#: The formats that decode straight into Pillow's image (1, 2 or 4 bytes a pixel by mode) with
#: the reduction's strips beside it: at most 1.5 bytes a pixel more, measured. JPEG is counted
#: at full size (a crop is read at full resolution); shrunk, it decodes at 1/2-1/8 scale.
_DIRECT_FORMATS = frozenset(
    {"JPEG", "MPO", "PNG", "TIFF", "BMP", "DIB", "PPM", "GIF", "TGA", "PCX"}
)
_STRIP_BYTES_PER_PIXEL = 1.5
#: Any other format: counted as the costliest measured.
_OTHER_BYTES_PER_PIXEL = max(DECODE_BYTES_PER_PIXEL.values())


def _bytes_per_pixel(image: Image.Image) -> float:
    """Peak bytes a decode of ``image`` (opened, not loaded) holds per pixel of it."""
    fmt = image.format or ""
    if fmt in DECODE_BYTES_PER_PIXEL:
        return DECODE_BYTES_PER_PIXEL[fmt]
    if fmt not in _DIRECT_FORMATS:
        return _OTHER_BYTES_PER_PIXEL
    mode = image.mode
    stored = 1 if mode in ("1", "L", "P") else 2 if mode.startswith("I;16") else 4
    return stored + _STRIP_BYTES_PER_PIXEL


def decode_bytes(image: Image.Image) -> int:
    """The memory decoding ``image`` (opened with :func:`PIL.Image.open`, not yet loaded) takes
    at its peak, in bytes, as :func:`decode_image` decodes it at the most (a crop at full
    resolution): its pixels times the bytes a pixel of its format and mode costs (measured,
    docs/decisions.md). What a memory budget counts for a photo (the Studio's upload check);
    :func:`decode_image` refuses a photo above :data:`MAX_DECODE_BYTES`.

    Examples
    --------
    >>> decode_bytes(Image.new("L", (1000, 1000)))  # not from a file: counted as the costliest
    20000000
    """
    width, height = image.size
    return round(width * height * _bytes_per_pixel(image))


def photo_decode_bytes(data: bytes | BinaryIO) -> int:
    """:func:`decode_bytes` of the encoded photo ``data`` (its header alone is read).

    Raises
    ------
    InputImageError
        ``data`` is not an image Pillow recognises.
    """
    stream = io.BytesIO(data) if isinstance(data, bytes) else data
    try:
        with Image.open(stream) as image:
            return decode_bytes(image)
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        raise InputImageError(f"not an image ({exc})") from None


def decode_image(
    source: Path | BinaryIO,
    label: str,
    max_size: int,
    *,
    crop: tuple[float, float, float, float] | None = None,
    size: int | None = None,
    max_pixels: int = MAX_PIXELS,
    shown: str | None = None,
    what: str = "image",
) -> Photo:
    """Decode an image file or stream into a :class:`Photo` within bounded memory.

    The size is read from the header and checked against ``max_pixels`` (this call's own
    limit) before any pixel is decoded; large JPEGs are decoded at 1/2, 1/4 or 1/8 scale
    (``draft``), other formats are reduced in their own 8/16-bit mode (Pillow's ``reduce``
    and antialiased resampling) before the one conversion to floats, at working size.
    ``label`` names the photo, ``shown`` (default ``label``) begins each error message,
    ``what`` says what was expected there. See :func:`load_image` for the other parameters.
    """
    shown = label if shown is None else shown
    try:
        with Image.open(source) as image:
            return _decode(image, label, shown, max_size, crop, size, max_pixels)
    except (Image.DecompressionBombError, Image.DecompressionBombWarning) as exc:
        # Pillow's own (process-wide) check fires above ~89 Mpx, only ever above our limit;
        # it is an exception where warnings are errors (the tests), else a warning the
        # command line silences
        found = re.search(r"\((\d+) pixels\)", str(exc))
        pixels = f"{int(found.group(1)) / 1e6:.1f} Mpx" if found else "too many pixels"
        raise InputImageError(_too_large(shown, pixels, max_pixels)) from None
    except UnidentifiedImageError:
        raise InputImageError(f"{shown}: not an {what} (format not recognised)") from None
    except (OSError, SyntaxError, ValueError) as exc:
        raise InputImageError(f"{shown}: cannot read image ({exc})") from None


def _too_large(shown: str, pixels: str, max_pixels: int) -> str:
    return (
        f"{shown}: image is {pixels}, more than the {max_pixels / 1e6:g} Mpx this reads; "
        "shrink it first"
    )


def _span(box: tuple[float, float, float, float]) -> float:
    return max(box[2] - box[0], box[3] - box[1])


# EXIF orientation -> the transpose that displays the stored image upright (ImageOps')
_TRANSPOSE = {
    2: Image.Transpose.FLIP_LEFT_RIGHT,
    3: Image.Transpose.ROTATE_180,
    4: Image.Transpose.FLIP_TOP_BOTTOM,
    5: Image.Transpose.TRANSPOSE,
    6: Image.Transpose.ROTATE_270,
    7: Image.Transpose.TRANSVERSE,
    8: Image.Transpose.ROTATE_90,
}


def _stored_box(
    box: tuple[float, float, float, float], orientation: int, width: int, height: int
) -> tuple[float, float, float, float]:
    """A box in displayed (EXIF-rotated) pixels -> the same region in stored pixels."""
    x0, y0, x1, y1 = box
    w, h = width, height  # stored
    return {
        1: (x0, y0, x1, y1),
        2: (w - x1, y0, w - x0, y1),
        3: (w - x1, h - y1, w - x0, h - y0),
        4: (x0, h - y1, x1, h - y0),
        5: (y0, x0, y1, x1),
        6: (y0, h - x1, y1, h - x0),
        7: (w - y1, h - x1, w - y0, h - x0),
        8: (w - y1, x0, w - y0, x1),
    }[orientation]


def _decode(
    image: Image.Image,
    label: str,
    shown: str,
    max_size: int,
    crop: tuple[float, float, float, float] | None,
    size: int | None,
    max_pixels: int,
) -> Photo:
    width, height = image.size  # as stored, before any rotation; nothing decoded yet
    if width * height > max_pixels:
        raise InputImageError(
            _too_large(shown, f"{width * height / 1e6:.1f} Mpx ({width} x {height} px)", max_pixels)
        )
    if image.format is not None and (cost := decode_bytes(image)) > MAX_DECODE_BYTES:
        most = math.floor(MAX_DECODE_BYTES / _bytes_per_pixel(image) / 1e5) / 10  # Mpx
        raise InputImageError(
            f"{shown}: a {width * height / 1e6:.1f} Mpx {image.format} image takes about "
            f"{math.ceil(cost / 2**20):,} MB to decode, more than the "
            f"{MAX_DECODE_BYTES / 2**20:g} MB this allows ({image.format} {image.mode} up to "
            f"{most:g} Mpx); shrink it first"
        )
    if image.format == "PNG":
        # Pillow reads a PNG's EXIF from the chunks after its pixels, decoding them: a damaged
        # or cut-off file fails there, and is reported as what it is
        _load(image, shown)
    try:
        orientation = int(image.getexif().get(0x0112, 1))
    except Exception as exc:  # Pillow raises assorted errors on malformed EXIF
        raise InputImageError(f"{label}: malformed EXIF orientation ({exc})") from None
    orientation = orientation if orientation in _TRANSPOSE else 1
    shown_w, shown_h = (height, width) if orientation in (5, 6, 7, 8) else (width, height)
    if min(shown_w, shown_h) < MIN_SIDE:
        raise InputImageError(
            f"{label}: image is {shown_w}x{shown_h} px; it must be at least {MIN_SIDE} px on "
            "each side"
        )
    box = (0.0, 0.0, float(shown_w), float(shown_h))
    if crop is not None:
        x0, y0 = max(0.0, crop[0]), max(0.0, crop[1])
        x1, y1 = min(float(shown_w), crop[2]), min(float(shown_h), crop[3])
        if x1 - x0 < MIN_SIDE or y1 - y0 < MIN_SIDE:
            raise InputImageError(f"{label}: crop {crop} is outside or too small for the photo")
        box = (x0, y0, x1, y1)
    # the working size of the region: `size` exactly, else at most max_size (never enlarged)
    span = _span(box)
    long_side = size if size is not None else min(max_size, round(span))
    scale = long_side / span
    out_w = max(1, round((box[2] - box[0]) * scale))
    out_h = max(1, round((box[3] - box[1]) * scale))
    if orientation in (5, 6, 7, 8):
        out_w, out_h = out_h, out_w  # in stored orientation until the final transpose
    # JPEG can decode at 1/2, 1/4, 1/8 scale directly: far less memory and time
    if image.format == "JPEG" and scale < 0.5:
        image.draft("RGB", (max(1, int(width * scale) + 1), max(1, int(height * scale) + 1)))
    _load(image, shown)
    region = _stored_box(box, orientation, width, height)
    if region != (0.0, 0.0, float(width), float(height)):
        # the decoded image may be smaller than the source (JPEG draft): scale the box to it
        sx, sy = image.size[0] / width, image.size[1] / height
        image = image.crop(
            (
                round(region[0] * sx),
                round(region[1] * sy),
                round(region[2] * sx),
                round(region[3] * sy),
            )
        )
    image = _resample(image, out_w, out_h)
    if orientation != 1:
        image = image.transpose(_TRANSPOSE[orientation])
    rgb = _to_rgb_float(image)
    return Photo(rgb=rgb, source=label, source_size=(shown_w, shown_h), source_box=box)


def _load(image: Image.Image, shown: str) -> None:
    """Decode ``image``'s pixels; a file cut short or damaged is one line saying so."""
    try:
        image.load()
    except (OSError, SyntaxError, ValueError, EOFError) as exc:
        raise InputImageError(f"{shown}: cannot read image: truncated or corrupt ({exc})") from None


def _working_mode(image: Image.Image) -> str:
    """The mode a decoded image is resampled in: its own where Pillow resamples it as it is."""
    if image.mode in ("P", "PA"):
        return "RGBA" if image.mode == "PA" or "transparency" in image.info else "RGB"
    if image.mode == "1":
        return "L"
    if image.mode.startswith("I;16"):
        return "I"  # Pillow's reduce does not take 16-bit planes; 32-bit ones, strip by strip
    return image.mode if image.mode in _RESAMPLED_MODES else "RGB"


#: Pixels converted and reduced at a time (a strip of the decoded photo): the only copies
#: made at full resolution are this small.
STRIP_PIXELS = 4_000_000


def _resample(image: Image.Image, width: int, height: int) -> Image.Image:
    """Resize in the image's own mode (uint8 / int32 / float32 planes), in bounded memory.

    Shrinking: an integer box reduction (``Image.reduce``) done strip by strip, each strip
    converted to the working mode on its own (so an RGBA or palette photo is never copied
    whole), leaving at least 3 pixels a step for the final antialiased bilinear resize.
    Strips are a multiple of the factor tall, so the result is that of one whole ``reduce``.
    """
    mode = _working_mode(image)
    factor = min(image.size[0] // (3 * width), image.size[1] // (3 * height))
    if factor >= 2 and width <= image.size[0] and height <= image.size[1]:
        w, h = image.size
        reduced = Image.new(mode, (-(-w // factor), -(-h // factor)))
        rows = max(factor, STRIP_PIXELS // w // factor * factor)
        for top in range(0, h, rows):
            strip = image.crop((0, top, w, min(h, top + rows)))
            if strip.mode != mode:
                strip = strip.convert(mode)
            reduced.paste(strip.reduce(factor), (0, top // factor))
        image = reduced
    elif image.mode != mode:
        image = image.convert(mode)
    if image.size == (width, height):
        return image
    if width <= image.size[0] and height <= image.size[1]:
        return image.resize((width, height), Image.Resampling.BILINEAR, reducing_gap=3.0)
    return image.resize((width, height), Image.Resampling.BICUBIC)


#: Modes Pillow resamples as they are (others are converted to RGB first).
_RESAMPLED_MODES = frozenset(
    {"L", "LA", "RGB", "RGBA", "RGBX", "CMYK", "I", "F", "I;16", "I;16L", "I;16B", "I;16N"}
)


def _to_rgb_float(image: Image.Image) -> np.ndarray:
    """Any PIL mode to (H, W, 3) float64 in [0, 1]; transparency becomes white."""
    mode = image.mode
    if mode in ("I;16", "I;16B", "I;16L", "I;16N", "I"):
        grey = np.asarray(image, dtype=np.float64)
        top = 65535.0 if grey.max() > 255 or mode.startswith("I;16") else 255.0
        grey = np.clip(grey / top, 0.0, 1.0)
        return np.repeat(grey[..., None], 3, axis=2)
    if mode == "F":
        grey = np.asarray(image, dtype=np.float64)
        top = float(grey.max()) if grey.max() > 1.0 else 1.0
        grey = np.clip(grey / top, 0.0, 1.0)
        return np.repeat(grey[..., None], 3, axis=2)
    if mode == "P" or "A" in mode or "transparency" in image.info:
        rgba = np.asarray(image.convert("RGBA"), dtype=np.float64) / 255.0
        alpha = rgba[..., 3:4]
        return rgba[..., :3] * alpha + (1.0 - alpha)
    return np.asarray(image.convert("RGB"), dtype=np.float64) / 255.0


def as_rgb(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) float in [0, 1] from RGB or grey, float or uint8."""
    image = np.asarray(rgb)
    if image.dtype == np.uint8:
        image = image / 255.0
    if image.ndim == 2:
        image = np.repeat(image[..., None], 3, axis=2)
    if image.ndim != 3 or image.shape[2] != 3 or min(image.shape[:2]) < 1:
        raise ValueError(f"expected an (H, W, 3) RGB or (H, W) grey image, got {image.shape}")
    return image


def resize_float(image: np.ndarray, width: int, height: int) -> np.ndarray:
    """Resize a float image (H, W) or (H, W, C) with Pillow's antialiased bilinear filter.

    Pillow resamples 32-bit float planes exactly like 8-bit ones, shrinking with a filter as
    wide as the scale (so no aliasing), and is several times faster than scikit-image here.
    """
    planes = image[..., None] if image.ndim == 2 else image
    out = np.empty((height, width, planes.shape[2]), np.float64)
    for c in range(planes.shape[2]):
        plane = Image.fromarray(np.ascontiguousarray(planes[..., c], dtype=np.float32), "F")
        out[..., c] = np.asarray(plane.resize((width, height), Image.Resampling.BILINEAR))
    return out[..., 0] if image.ndim == 2 else out
