"""Regenerate the README's pictures from the bundled public-domain photos: python docs/figures.py

Writes docs/curve.png, stages.jpg, contact-sheet.jpg, stipplers.jpg, two-people.jpg,
small-face.jpg, likeness.jpg (the paper's mapping beside the default) and tone-curve.png (the
drawn ink per tone band, measured on rendered drawings). The two composites are made here
from the installed sample photos (no multi-person or small-face photo ships in an installed
package).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import skimage.data
from PIL import Image

from chitrakar.output import pictures, render
from chitrakar.params import PortraitParams
from chitrakar.photo.capture import load_image
from chitrakar.pipeline import make_portrait
from chitrakar.variants import make_variants

DOCS = Path(__file__).parent


def jpeg(png: bytes | Image.Image, name: str, width: int = 1200) -> None:
    image = png if isinstance(png, Image.Image) else Image.open(__import__("io").BytesIO(png))
    image = image.convert("RGB")
    image.thumbnail((width, 10_000))
    image.save(DOCS / name, quality=85)


PAPER = {"tone_map": "linear", "contrast": 1.0, "importance": "none", "features": 0.0}


def drawn(portrait: object, scale: float) -> Image.Image:
    """The curve as the pen draws it (0.5 mm on 150 mm), labelled."""
    p = portrait  # a chitrakar.pipeline.Portrait
    w, h = p.photo.width, p.photo.height  # type: ignore[attr-defined]
    return render.render_drawing(
        p.curve.vertices,  # type: ignore[attr-defined]
        w,
        h,
        pen_px=p.params.pen_px(w, h),  # type: ignore[attr-defined]
        scale=scale,
        label=pictures.pen_label(p),
    )


def tone_curve() -> None:
    """Ink per tone band on rendered drawings: the line mapping vs the paper's."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from chitrakar.curve import draw_curve, stipple
    from chitrakar.curve.records import CurveParams

    height, width, pen, n = 240, 960, 2.0, 12_000
    bands = np.linspace(0.05, 0.9, 12)
    dark = np.repeat(np.repeat(bands, width // len(bands))[None, :], height, axis=0)
    step = width // len(bands)
    fig, ax = plt.subplots(figsize=(5, 4), dpi=120)
    for mode, label in (("line", "line (default)"), ("linear", "linear (the paper's)")):
        density = stipple.line_density(dark, n, pen)[0] if mode == "line" else dark
        curve = draw_curve(1.0 - dark, density, CurveParams(points=n, seed=1))
        ink = (
            1.0 - np.asarray(render.render_curve(curve.vertices, width, height, line_px=pen)) / 255
        )
        coverage = [
            ink[20:-20, k * step + 8 : (k + 1) * step - 8].mean() for k in range(len(bands))
        ]
        scale = np.dot(coverage, bands) / np.dot(bands, bands)  # the budget sets the ink level
        ax.plot(bands, np.array(coverage) / scale, "o-", label=label)
    ax.plot([0, 1], [0, 1], "k--", lw=0.8, label="ideal")
    ax.set_xlabel("target darkness of the band")
    ax.set_ylabel("drawn ink coverage (scaled to the budget)")
    ax.set_title(f"{n:,} points, 2 px pen", fontsize=10)
    ax.legend()
    fig.tight_layout()
    fig.savefig(DOCS / "tone-curve.png")


def main() -> None:
    tone_curve()
    demo = make_portrait("sample:grace_hopper", PortraitParams(seed=2026))
    paper = make_portrait("sample:grace_hopper", PortraitParams(seed=2026, **PAPER))  # type: ignore[arg-type]
    pair = [drawn(paper, 800 / paper.photo.height), drawn(demo, 800 / demo.photo.height)]
    both = Image.new("L", (pair[0].width + pair[1].width + 20, 800), 255)
    both.paste(pair[0], (0, 0))
    both.paste(pair[1], (pair[0].width + 20, 0))
    jpeg(both, "likeness.jpg")
    curve = drawn(demo, 800 / demo.photo.height)
    curve.thumbnail((800, 800))
    curve.save(DOCS / "curve.png", optimize=True)
    jpeg(pictures.stages_figure(demo), "stages.jpg")
    # the three looks of one photo and seed, as the variants offer them
    made = [
        make_portrait("sample:astronaut", PortraitParams(seed=2026, style=style))
        for style in ("open", "engraved", "outlined")
    ]
    looks = [drawn(p, 700 / p.photo.height) for p in made]
    height = max(t.height for t in looks)
    row = Image.new("L", (sum(t.width for t in looks) + 40, height), 255)
    for k, tile in enumerate(looks):
        row.paste(tile, (sum(t.width for t in looks[:k]) + 20 * k, 0))
    jpeg(row, "looks.jpg", width=1500)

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
                render.render_curve(p.curve.vertices, p.photo.width, p.photo.height, scale=1.2)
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
        jpeg(pictures.stages_figure(p), "two-people.jpg")

        wide = np.full((1200, 1800, 3), 215, np.uint8)
        wide[500:1012, 1100:1612] = skimage.data.astronaut()
        Image.fromarray(wide).save(Path(tmp) / "small-face.png")
        p = make_portrait(str(Path(tmp) / "small-face.png"), PortraitParams(seed=1))
        jpeg(pictures.stages_figure(p), "small-face.jpg")


if __name__ == "__main__":
    main()
