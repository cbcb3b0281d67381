"""The picture shown beside a job's curves: its photo cropped as they frame it (``framed.jpg``)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from PIL import Image

from ..output.export import read_curve
from ..photo import capture

#: Long side of the framed photo shown beside the curves, px.
FRAMED_SIZE = 1200


def framed_jpeg(photo: Path, curve_json: Path) -> bytes:
    """``photo`` cropped to the curve's ``source_box``, as a JPEG (the store writes it as
    ``framed.jpg``, unless the job was deleted meanwhile).

    The photo is read with :func:`chitrakar.photo.capture.load_image` (EXIF, transparency and
    all), as the portrait read it, at most :data:`FRAMED_SIZE` px on its long side.
    """
    box = read_curve(curve_json).doc["source_box"]
    framed = capture.load_image(
        str(photo), max_size=FRAMED_SIZE, crop=(box[0], box[1], box[2], box[3])
    )
    image = Image.fromarray(np.round(framed.rgb * 255).astype(np.uint8))
    out = io.BytesIO()
    image.save(out, format="JPEG", quality=88)
    return out.getvalue()
