"""Shared fixtures: small real photos from installed packages, written in several formats."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import skimage.data
from PIL import Image


@pytest.fixture(scope="session")
def astronaut() -> np.ndarray:
    return np.asarray(skimage.data.astronaut())


@pytest.fixture(scope="session")
def astronaut_png(tmp_path_factory: pytest.TempPathFactory, astronaut: np.ndarray) -> Path:
    path = tmp_path_factory.mktemp("photos") / "astronaut.png"
    Image.fromarray(astronaut).save(path)
    return path


@pytest.fixture(scope="session")
def rocket_png(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A photo with no person in it."""
    path = tmp_path_factory.mktemp("photos") / "rocket.png"
    Image.fromarray(skimage.data.rocket()).save(path)
    return path


def _save(image: Image.Image, path: Path) -> Path:
    image.save(path)
    return path


def compose_hard_photos(folder: Path, astronaut: np.ndarray) -> dict[str, Path]:
    """Photos of the kinds users bring, composed from the sample photos (issue 13).

    ``face64`` / ``face112``: face thumbnails; ``scene``: a 548 x 342 scene whose sitter's face
    is 37 px; ``lectern``: greyscale, a speaker (Grace Hopper, face ~100 px) behind a lectern
    in a 900 x 700 hall with a second person seated behind, where the selfie model sees no
    person on the whole photo. Also used by ``benchmarks/photos.py``.
    """
    from PIL import ImageDraw

    from chitrakar.photo import capture

    ast = Image.fromarray(astronaut)
    head = ast.crop((120, 30, 330, 240))
    scene = Image.fromarray(skimage.data.rocket()).resize((548, 342))
    scene.paste(ast.resize((200, 200), Image.Resampling.LANCZOS), (300, 120))
    hall = Image.new("RGB", (900, 700), (200, 200, 195))
    hall.paste(ast.resize((180, 180), Image.Resampling.LANCZOS), (120, 260))
    with Image.open(str(capture.sample_path("grace_hopper"))) as gh:
        hall.paste(gh.resize((256, 300), Image.Resampling.LANCZOS), (400, 150))
    draw = ImageDraw.Draw(hall)
    draw.rectangle((330, 390, 730, 700), fill=(70, 55, 40))  # the lectern hides the body
    draw.rectangle((300, 370, 760, 395), fill=(50, 40, 30))
    return {
        "face64": _save(head.resize((64, 64), Image.Resampling.LANCZOS), folder / "face64.png"),
        "face112": _save(head.resize((112, 112), Image.Resampling.LANCZOS), folder / "face112.jpg"),
        "scene": _save(scene, folder / "scene.png"),
        "lectern": _save(hall.convert("L"), folder / "lectern.png"),
    }


@pytest.fixture(scope="session")
def hard_photos(tmp_path_factory: pytest.TempPathFactory, astronaut: np.ndarray) -> dict[str, Path]:
    """:func:`compose_hard_photos`, once per session."""
    return compose_hard_photos(tmp_path_factory.mktemp("hard"), astronaut)
