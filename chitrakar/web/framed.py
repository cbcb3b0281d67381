"""The picture shown beside a job's curves: its photo cropped as they frame it (``framed.jpg``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from .._fileio import atomic_write
from ..output.export import read_curve
from ..photo import capture

#: Long side of the framed photo shown beside the curves, px.
FRAMED_SIZE = 1200


def write_framed_photo(photo: Path, curve_json: Path, target: Path) -> None:
    """Write ``photo`` cropped to the curve's ``source_box`` as the JPEG ``target``.

    The photo is read with :func:`chitrakar.photo.capture.load_image` (EXIF, transparency and
    all), as the portrait read it, at most :data:`FRAMED_SIZE` px on its long side.
    """
    box = read_curve(curve_json).doc["source_box"]
    framed = capture.load_image(
        str(photo), max_size=FRAMED_SIZE, crop=(box[0], box[1], box[2], box[3])
    )
    image = Image.fromarray(np.round(framed.rgb * 255).astype(np.uint8))
    atomic_write(target, lambda f: image.save(f, format="JPEG", quality=88))
