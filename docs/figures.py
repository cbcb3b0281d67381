"""Regenerate the README's pictures from the bundled public-domain photos: python docs/figures.py

Writes docs/curve.png, stages.jpg, contact-sheet.jpg, stipplers.jpg, two-people.jpg and
small-face.jpg. The two composites are made here from the installed sample photos (no
multi-person or small-face photo ships in an installed package).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import skimage.data
from PIL import Image

from chitrakar import export
from chitrakar.capture import load_image
from chitrakar.pipeline import PortraitParams, make_portrait
from chitrakar.variants import make_variants

DOCS = Path(__file__).parent


def jpeg(png: bytes | Image.Image, name: str, width: int = 1200) -> None:
    image = png if isinstance(png, Image.Image) else Image.open(__import__("io").BytesIO(png))
    image = image.convert("RGB")
    image.thumbnail((width, 10_000))
    image.save(DOCS / name, quality=85)


def main() -> None:
    demo = make_portrait("sample:grace_hopper", PortraitParams(seed=2026))
    curve = export.render_curve(demo.curve.vertices, demo.photo.width, demo.photo.height, scale=1.6)
    curve.thumbnail((800, 800))
    curve.save(DOCS / "curve.png", optimize=True)
    jpeg(export.stages_figure(demo), "stages.jpg")

    with tempfile.TemporaryDirectory() as tmp:
        make_variants(
            "sample:grace_hopper",
            PortraitParams(seed=2026),
            8,
            Path(tmp),
            command_for=lambda p, d: [],
        )
        jpeg(Image.open(Path(tmp) / "contact-sheet.png"), "contact-sheet.jpg")

        tiles = []
        for stippler in ("probabilistic", "voronoi"):
            p = make_portrait(
                "sample:astronaut", PortraitParams(points=4000, seed=1, stippler=stippler)
            )
            tiles.append(
                export.render_curve(p.curve.vertices, p.photo.width, p.photo.height, scale=1.2)
            )
        sheet = Image.new(
            "L", (sum(t.width for t in tiles) + 20, max(t.height for t in tiles)), 255
        )
        sheet.paste(tiles[0], (0, 0))
        sheet.paste(tiles[1], (tiles[0].width + 20, 0))
        jpeg(sheet, "stipplers.jpg")

        gh = np.round(load_image("sample:grace_hopper").rgb * 255).astype(np.uint8)
        two = np.full((600, 1200, 3), 255, np.uint8)
        two[:, :512] = gh[:, :512]
        two[44:556, 640:1152] = skimage.data.astronaut()
        Image.fromarray(two).save(Path(tmp) / "two-people.png")
        p = make_portrait(str(Path(tmp) / "two-people.png"), PortraitParams(seed=1))
        jpeg(export.stages_figure(p), "two-people.jpg")

        wide = np.full((1200, 1800, 3), 215, np.uint8)
        wide[500:1012, 1100:1612] = skimage.data.astronaut()
        Image.fromarray(wide).save(Path(tmp) / "small-face.png")
        p = make_portrait(str(Path(tmp) / "small-face.png"), PortraitParams(seed=1))
        jpeg(export.stages_figure(p), "small-face.jpg")


if __name__ == "__main__":
    main()
