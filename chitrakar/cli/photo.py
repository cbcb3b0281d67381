"""``chitrakar capture`` and ``people``: a frame from a camera, the people found on a photo."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from ..errors import ChitrakarError
from ..params import DEFAULT_MAX_SIZE, OPTIONS
from ._common import (
    _check_writable,
    _out_option,
    _say,
    _timeout_option,
    _verbosity,
)


@click.command()
@click.argument("camera_spec", metavar="CAMERA")
@_out_option("Where to save the frame.", default=Path("photo.jpg"), show_default=True)
@_timeout_option("Seconds to wait.")
@click.option(
    "--warmup",
    type=int,
    default=0,
    show_default=True,
    help="Frames to skip first (auto-exposure of streams and webcams).",
)
@_verbosity
def capture(camera_spec: str, out_path: Path, timeout: float, warmup: int) -> None:
    """Save one frame from a camera.

    CAMERA is an HTTP(S) snapshot URL (e.g. a Foscam CGI snapPicture2), an MJPEG or RTSP
    stream URL, or a local device index (0, 1, ...).

    Credentials: in the URL, or CHITRAKAR_CAMERA_USER / CHITRAKAR_CAMERA_PASSWORD; they are
    never printed.
    """
    from ..photo.camera import redact, save_frame

    _check_writable(out_path)
    saved = save_frame(camera_spec, out_path, timeout=timeout, warmup_frames=warmup)
    _say(f"frame from {redact(camera_spec)} -> {saved}")


@click.command()
@click.argument("photo", metavar="PHOTO")
@_out_option("Annotated picture [default: <photo stem>-people.png].")
@click.option(
    "--max-size",
    type=int,
    default=DEFAULT_MAX_SIZE,
    show_default=True,
    metavar="PX",
    # the portrait's --max-size, in its words: the default finds them on the portrait's image
    help=f"{OPTIONS['max_size'].help} The boxes are printed in the photo's own pixels.",
)
@_verbosity
def people(photo: str, out_path: Path | None, max_size: int) -> None:
    """List the people in PHOTO and mark them on a picture.

    They are numbered from the left. A person is a region the segmentation model finds, or a
    face the face detectors find outside every region (the model often misses a person in a
    scene; the portrait then grows a head-and-shoulders region from the face). The number is
    what `portrait --person K` takes; the default choice is marked.
    """
    from .._fileio import atomic_write
    from ..person.face import find_all_faces
    from ..person.segment import choose_person, find_sitters, get_segmenter
    from ..photo.capture import load_image

    target = out_path or Path(f"{Path(photo.removeprefix('sample:')).stem}-people.png")
    picture_format = _PICTURE_FORMATS.get(target.suffix.lower())
    if picture_format is None:
        raise ChitrakarError(
            f"{target}: the picture is written as PNG, JPEG or WebP; name it .png, .jpg or .webp"
        )
    _check_writable(target)  # before the work: the models take a while
    image = load_image(photo, max_size=max_size)
    # boxes are found on the working image; they are printed in the photo's own pixels
    sx0, sy0, sx1, sy1 = image.source_box
    kx, ky = (sx1 - sx0) / image.width, (sy1 - sy0) / image.height

    def shown(box: Any) -> str:
        x0, y0, x1, y1 = box
        return (
            f"({sx0 + x0 * kx:.0f}, {sy0 + y0 * ky:.0f}, {sx0 + x1 * kx:.0f}, {sy0 + y1 * ky:.0f})"
        )

    faces = [f.box for f in find_all_faces(image.rgb)]
    found, _ = find_sitters(get_segmenter("mediapipe")(image.rgb), faces=faces)
    if not found:
        raise ChitrakarError(f"{photo}: no person and no face found")
    default = choose_person(found, image.rgb.shape[:2], None)
    for p in found:
        mark = "  (default)" if p is default else ""
        if p.has_region:
            face_text = "a face" if p.face else "no face found"
            _say(f"  {p.index}: box {shown(p.box)}, {p.area:.0%} of the photo, {face_text}{mark}")
        else:
            _say(f"  {p.index}: a face at {shown(p.box)}, no person region found{mark}")
    picture = _annotate_people(image.rgb, found, default.index)
    atomic_write(target, lambda f: picture.save(f, format=picture_format))
    regions = sum(p.has_region for p in found)
    _say(
        f"{len(found)} person(s) ({regions} region(s), {len(found) - regions} face(s) only, "
        f"{len(faces)} face(s) in all) -> {target} ({picture.width} x {picture.height} px; "
        f"the boxes above are in the photo's {image.source_size[0]} x {image.source_size[1]} px)"
    )


#: The picture ``people`` writes, by the suffix of its name.
_PICTURE_FORMATS = {".png": "PNG", ".jpg": "JPEG", ".jpeg": "JPEG", ".webp": "WEBP"}


def _annotate_people(rgb: Any, found: Any, default: int) -> Any:
    import numpy as np
    from PIL import Image, ImageDraw, ImageFont

    picture = Image.fromarray(np.round(rgb * 255).astype("uint8"))
    draw = ImageDraw.Draw(picture)
    font = ImageFont.load_default(size=max(14, picture.height // 25))
    for p in found:
        colour = (220, 30, 30) if p.index == default else (30, 90, 220)
        if p.has_region:
            draw.rectangle(p.box, outline=colour, width=3)
        if p.face:
            draw.rectangle(p.face, outline=colour if not p.has_region else (250, 200, 0), width=2)
        draw.text((p.box[0] + 6, p.box[1] + 4), str(p.index), fill=colour, font=font)
    return picture
