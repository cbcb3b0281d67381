"""Benchmark: is the sitter recognised in the drawing, as the pen draws it?

Every portrait is rendered as drawn (the line at the pen's width, 0.5 mm on 150 mm, upscaled
so the face is at least 256 px wide) and judged by stock face models that no one here wrote:

* **identity**: dlib's ResNet face descriptor (99.4 % on LFW) of the drawing, with the
  68 landmarks found on the photo, against a gallery of every sitter's photo; the table gives
  the mean descriptor distance to the sitter (< 0.6: the same person) and how often the
  sitter is ranked first among all the gallery's people;
* **detection**: does a face detector find the face on the drawing: dlib's HOG detector and
  OpenCV's Haar cascade (neither is the BlazeFace the pipeline uses);
* our own :func:`chitrakar.output.score.face_likeness` (FaceMesh's landmarks found again on the
  drawing: their error in inter-ocular distances).

Baseline in the same run: ``paper``, the paper's mapping (density = darkness, no face
importance, no feature emphasis) with the previous, wider framing. Needs OpenCV
(``pip install -e '.[bench]'``; dlib is a default dependency).

Usage::

    python benchmarks/likeness.py                        # the bundled samples
    python benchmarks/likeness.py --manifest faces/MANIFEST.tsv --ceiling   # where it is lost
    python benchmarks/likeness.py --manifest faces/MANIFEST.tsv --points 3000 10000 30000
    python benchmarks/likeness.py --manifest faces/MANIFEST.tsv --variants 8   # "most alike"
    # a trial: a setting changed on the photos the report set leaves out, the page left alone
    CHITRAKAR_BENCH_REPORT=0 python benchmarks/likeness.py --manifest faces/MANIFEST.tsv \
        --subset 6 --rest --seeds 4 --configs default --set contrast=1.5

A manifest is a TSV with ``file`` and ``person`` columns (rows whose person starts with
``GROUP`` are skipped; photos of one person share a gallery identity).
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import csv
import dataclasses
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from chitrakar import pipeline
from chitrakar.output.render import render_drawing
from chitrakar.output.score import FACE_SIDE, FaceLikeness, face_likeness
from chitrakar.output.skin import skin_measures
from chitrakar.params import DEFAULT_PEN_MM, DEFAULT_SIZE_MM
from chitrakar.person import framing as frames

#: The configurations compared: name -> (PortraitParams overrides, framing constants or None).
CONFIGS: dict[str, tuple[dict[str, object], tuple[float, float, float, float] | None]] = {
    "default": ({}, None),
    # issue 29's looks (--style): the skin as light as its tone, or with a floor of line
    "open": ({"style": "open"}, None),
    "engraved": ({"style": "engraved"}, None),
    # open, with the person's outline against the blank background drawn
    "outlined": ({"style": "outlined"}, None),
    # the engraved floor at half the default spacing (a darker skin): its straight pieces
    "engraved-s2": ({"style": "engraved", "skin_spacing": 0.02}, None),
    # issue 12's defaults before the head framing: head and shoulders at every point count
    "shoulders": ({"frame": "shoulders"}, None),
    # the defaults before the tour's lift and refinement and the outline strokes (issue 12)
    "plain-tour": ({"features": 2.0, "lift": 0.0, "refine": 0, "outlines": 0.0}, None),
    "no-outlines": ({"outlines": 0.0}, None),
    # a finer pen (0.3 mm on 150 mm, as 0.5 mm on 250 mm): is the pen or the point budget the limit?
    "fine-pen": ({"pen_mm": 0.3}, None),
    "probabilistic": ({"stippler": "probabilistic"}, None),
    "no-face-map": ({"importance": "none", "features": 0.0}, None),
    "paper": (
        {
            "tone_map": "linear",
            "contrast": 1.0,
            "importance": "none",
            "features": 0.0,
            "lift": 0.0,
            "refine": 0,
        },
        (3.2, 4.0, 0.9, 0.7),
    ),
}


def setting(text: str) -> tuple[str, object]:
    """``FIELD=VALUE`` (a :class:`~chitrakar.params.PortraitParams` field, a Python literal or
    a bare word) as ``(field, value)``."""
    field, sep, value = text.partition("=")
    names = {f.name for f in dataclasses.fields(pipeline.PortraitParams)}
    if not sep or field not in names:
        raise argparse.ArgumentTypeError(f"expected FIELD=VALUE, a PortraitParams field: {text}")
    try:
        return field, ast.literal_eval(value)
    except (ValueError, SyntaxError):
        return field, value  # a word: a style, a stippler, ...


@contextlib.contextmanager
def framing(frame: tuple[float, float, float, float] | None) -> Iterator[None]:
    """Temporarily crop every face this way: (width, height, above, max share), at every N."""
    saved, share = dict(frames.FRAMINGS), frames.FRAME_MAX_SHARE
    if frame is not None:
        frames.FRAMINGS.update(portrait=frame[:3], shoulders=frame[:3])
        frames.FRAME_MAX_SHARE = frame[3]
    try:
        yield
    finally:
        frames.FRAMINGS.update(saved)
        frames.FRAME_MAX_SHARE = share


@dataclasses.dataclass
class Judges:
    """dlib's detector, 68-point predictor and ResNet recogniser; OpenCV's Haar cascade."""

    def __post_init__(self) -> None:
        import cv2
        import dlib
        import face_recognition_models as frm

        self.hog = dlib.get_frontal_face_detector()
        self.shape = dlib.shape_predictor(frm.pose_predictor_model_location())
        self.recogniser = dlib.face_recognition_model_v1(frm.face_recognition_model_location())
        self.cv2 = cv2
        self.haar = cv2.CascadeClassifier(
            cv2.data.haarcascades + "haarcascade_frontalface_default.xml"
        )

    def landmarks(self, rgb: np.ndarray):  # type: ignore[no-untyped-def]
        faces = self.hog(rgb, 1)
        if not faces:
            return None
        return self.shape(rgb, max(faces, key=lambda r: r.width() * r.height()))

    def descriptor(self, rgb: np.ndarray, shape) -> np.ndarray:  # type: ignore[no-untyped-def]
        return np.asarray(self.recogniser.compute_face_descriptor(rgb, shape, 1))

    def finds(self, rgb: np.ndarray, box: tuple[float, float, float, float]) -> tuple[bool, bool]:
        hog = any(
            _iou((r.left(), r.top(), r.right(), r.bottom()), box) > 0.3 for r in self.hog(rgb, 1)
        )
        grey = self.cv2.cvtColor(rgb, self.cv2.COLOR_RGB2GRAY)
        haar = any(
            _iou((x, y, x + w, y + h), box) > 0.3
            for x, y, w, h in self.haar.detectMultiScale(grey, 1.1, 5)
        )
        return hog, haar


def _iou(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    w = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    h = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - w * h
    return w * h / union if union > 0 else 0.0


def _u8(rgb: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.round(np.clip(rgb, 0, 1) * 255).astype(np.uint8))


def _upscaled(rgb: np.ndarray, k: float) -> np.ndarray:
    from PIL import Image

    h, w = rgb.shape[:2]
    image = Image.fromarray(_u8(rgb)).resize((round(w * k), round(h * k)), Image.Resampling.BICUBIC)
    return np.asarray(image)


def _as_rgb(grey_u8: np.ndarray) -> np.ndarray:
    """A grey uint8 picture as the three-channel array dlib and OpenCV take."""
    return np.ascontiguousarray(np.repeat(np.asarray(grey_u8)[..., None], 3, axis=2))


def face_view(judges: Judges, photo: np.ndarray):  # type: ignore[no-untyped-def]
    """``(k, big, shape)``: the photo upscaled by ``k`` so that its face is at least
    :data:`FACE_SIDE` px wide, and dlib's landmarks on it; None when dlib finds no face."""
    shape = judges.landmarks(_u8(photo))
    if shape is None:
        return None
    k = max(1.0, FACE_SIDE / max(shape.rect.width(), 1))
    big = _upscaled(photo, k)
    big_shape = judges.landmarks(big)
    return None if big_shape is None else (k, big, big_shape)


def load_photos(manifest: Path | None) -> list[tuple[str, str]]:
    """``(photo, person)`` pairs: the bundled samples, or a manifest's single-person photos."""
    if manifest is None:
        return [("sample:grace_hopper", "Grace Hopper"), ("sample:astronaut", "Eileen Collins")]
    with open(manifest, newline="") as handle:
        rows = list(csv.DictReader(handle, delimiter="\t"))
    return [
        (str(manifest.parent / r["file"]), r["person"])
        for r in rows
        if not r["person"].startswith("GROUP")
    ]


def _halftone(grey: np.ndarray, cell: int) -> np.ndarray:
    """Floyd-Steinberg dots one pen wide (``cell`` px): the best a binary pen could do."""
    from PIL import Image

    h, w = grey.shape
    small = Image.fromarray(_u8(grey)).resize((max(1, w // cell), max(1, h // cell)), Image.BOX)
    dots = small.convert("1")  # Pillow's conversion to 1 bit is Floyd-Steinberg dithering
    return np.asarray(dots.resize((w, h), Image.Resampling.NEAREST), np.float64)


def ceiling(judges: Judges, kept: list[tuple[str, str]], points: int) -> None:
    """Where is the likeness lost? Each photo's default drawing (seed 0) against pictures the
    line aims at or could not draw: the tone, the density's target as grey, a pen-dot halftone
    of the tone, and the drawing with the halftone pasted into its features or face oval."""
    from PIL import Image

    from chitrakar.curve.stipple import LINE_PER_POINT
    from chitrakar.person import face_geometry, importance

    rows: dict[str, list[float]] = {}
    for photo, _person in kept:
        params = pipeline.PortraitParams(points=points, seed=0)
        prepared = pipeline.prepare_portrait(photo, params)
        if prepared.landmarks is None:
            continue
        portrait = pipeline.finish_portrait(prepared, params, score=False)
        h, w = prepared.photo.rgb.shape[:2]
        pen = params.pen_px(w, h)
        view = face_view(judges, prepared.photo.rgb)
        if view is None:
            continue
        k, big, big_shape = view
        own = judges.descriptor(big, big_shape)
        size = big.shape[1], big.shape[0]

        def up(a: np.ndarray, size: tuple[int, int] = size) -> np.ndarray:
            return np.asarray(Image.fromarray(np.float32(a)).resize(size, Image.BILINEAR), float)

        def distance(grey: np.ndarray, shape=big_shape, own=own) -> float:  # type: ignore[no-untyped-def]
            return float(np.linalg.norm(judges.descriptor(_as_rgb(_u8(grey)), shape) - own))

        drawing = render_drawing(portrait.curve.vertices, w, h, pen_px=pen, scale=k)
        line = np.asarray(drawing, np.float64) / 255.0
        tone = np.clip(up(prepared.tone.tone), 0, 1)
        coverage = 1 - np.exp(-pen * LINE_PER_POINT[params.stippler] * np.sqrt(prepared.density))
        dots = _halftone(tone, max(1, round(pen * k)))
        marks = prepared.landmarks
        features = up(face_geometry.feature_mask((h, w), marks)) > 0.3
        oval = up(importance.face_oval_mask((h, w), marks).astype(float)) > 0.5
        for name, value in {
            "the drawing": distance(line),
            "the tone image": distance(tone),
            "the target (the density's coverage as grey)": distance(
                np.clip(up(1 - coverage), 0, 1)
            ),
            "a halftone of the tone, dots one pen wide": distance(dots),
            "the drawing, its features from the halftone": distance(np.where(features, dots, line)),
            "the drawing, its face oval from the halftone": distance(np.where(oval, dots, line)),
        }.items():
            rows.setdefault(name, []).append(value)
    judged = len(next(iter(rows.values())))
    print(f"| {points:,} points, seed 0, {judged} photos | identity distance (mean) |")
    print("|---|---:|")
    for name, values in rows.items():
        print(f"| {name} | {np.mean(values):.3f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--manifest", type=Path, default=None)
    parser.add_argument("--points", type=int, nargs="+", default=[10_000])
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    parser.add_argument("--per-photo", action="store_true", help="a row per photo too")
    parser.add_argument(
        "--subset",
        type=int,
        default=0,
        metavar="K",
        help="draw K of the photos, spread over the manifest (the gallery keeps them all)",
    )
    parser.add_argument(
        "--ceiling", action="store_true", help="where the likeness is lost (halftone comparison)"
    )
    parser.add_argument(
        "--variants",
        type=int,
        default=0,
        metavar="K",
        help='K seeds a photo: the drawing "most alike" picks, by landmarks and by dlib',
    )
    parser.add_argument(
        "--rest",
        action="store_true",
        help="draw the photos --subset leaves out instead (tune on these, report on the subset)",
    )
    parser.add_argument(
        "--set",
        dest="settings",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        type=setting,
        help="a PortraitParams field set in every configuration (e.g. contrast=1.5); repeatable",
    )
    args = parser.parse_args()
    for name, overrides_frame in CONFIGS.items():
        CONFIGS[name] = ({**overrides_frame[0], **dict(args.settings)}, overrides_frame[1])
    judges = Judges()
    photos = load_photos(args.manifest)

    # the gallery: each photo's working image (as the default pipeline frames it) and its
    # descriptor; the drawing is judged against every person in it
    gallery: list[tuple[str, np.ndarray]] = []
    kept: list[tuple[str, str]] = []
    for photo, person in photos:
        try:
            prepared = pipeline.prepare_portrait(photo, pipeline.PortraitParams(points=1000))
        except Exception as error:  # a photo the pipeline refuses is reported, not judged
            print(f"# skipped {photo}: {error}", file=sys.stderr)
            continue
        rgb = _u8(prepared.photo.rgb)
        shape = judges.landmarks(rgb)
        if shape is None:
            print(f"# skipped {photo}: dlib finds no face on the framed photo", file=sys.stderr)
            continue
        gallery.append((person, judges.descriptor(rgb, shape)))
        kept.append((photo, person))
    people = sorted({p for p, _ in gallery})
    if 0 < args.subset < len(kept):
        picked = {int(i) for i in np.linspace(0, len(kept) - 1, args.subset).round()}
        kept = [p for i, p in enumerate(kept) if (i in picked) != args.rest]
    changed = "".join(f"; {k}={v!r}" for k, v in args.settings)
    print(
        f"# {time.strftime('%Y-%m-%d')}, {len(kept)} photos of {len(people)} people; "
        f"{args.seeds} seed(s); pen {DEFAULT_PEN_MM} mm on {DEFAULT_SIZE_MM:g} mm{changed}"
    )
    if args.ceiling:
        for n in args.points:
            ceiling(judges, kept, n)
        return
    header = (
        "| config | points | identity distance (mean) | ranked first | HOG finds | Haar finds "
        "| landmark error | skin gap p99 (face widths, mean) | longest straight (face widths, "
        "mean) | seconds |"
    )
    print(header)
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    if args.variants:
        for n in args.points:
            for name in args.configs:
                most_alike(judges, kept, gallery, name, n, args.variants)
        return
    for n in args.points:
        for name in args.configs:
            overrides, frame = CONFIGS[name]
            rows = []
            for photo, person in kept:
                with framing(frame):
                    base = pipeline.PortraitParams(points=n, **overrides)  # type: ignore[arg-type]
                    t0 = time.perf_counter()
                    prepared = pipeline.prepare_portrait(photo, base)
                    prep_s = time.perf_counter() - t0
                for seed in range(args.seeds):
                    params = dataclasses.replace(base, seed=seed)
                    t1 = time.perf_counter()
                    try:
                        portrait = pipeline.finish_portrait(prepared, params, score=False)
                    except Exception as error:  # counted as a drawing not recognised
                        print(f"# {photo} failed: {error}", file=sys.stderr)
                        rows.append((np.nan, 0.0, False, False, np.nan, np.nan, np.nan, np.nan))
                        continue
                    seconds = prep_s + time.perf_counter() - t1
                    rows.append((*judge(judges, portrait, prepared, person, gallery), seconds))
                    if args.per_photo:
                        r = rows[-1]
                        cells = " | ".join(
                            f"{x:.3f}" if isinstance(x, float) else str(x) for x in r
                        )
                        print(f"|  {Path(photo).name} | {n:,} | {cells} |")
            print(table_row(name, n, rows), flush=True)


def table_row(label: str, n: int, rows: list[tuple[float, ...]]) -> str:
    """One row of the table: ``rows`` are :func:`judge`'s tuples, a time in seconds after
    them when they were timed."""
    a = np.array(rows, float)
    seconds = f"{np.nanmean(a[:, 7]):.1f}" if a.shape[1] > 7 else "-"
    return (
        f"| {label} | {n:,} | {np.nanmean(a[:, 0]):.3f} | {int(np.nansum(a[:, 1]))}/{len(a)} "
        f"| {int(a[:, 2].sum())}/{len(a)} | {int(a[:, 3].sum())}/{len(a)} "
        f"| {np.nanmedian(a[:, 4]):.3f} | {np.nanmean(a[:, 5]):.3f} | {np.nanmean(a[:, 6]):.3f} "
        f"| {seconds} |"
    )


def most_alike(
    judges: Judges,
    kept: list[tuple[str, str]],
    gallery: list[tuple[str, np.ndarray]],
    name: str,
    n: int,
    count: int,
) -> None:
    """K variants (seeds 0..K-1) a photo, judged: all of them, and the one "most alike" picks
    (:attr:`chitrakar.output.score.FaceLikeness.value`) without dlib (the least FaceMesh
    landmark error, which :func:`judge` measures) and with it (the library's own identity
    distance with dlib's 5-point landmarks, computed apart from the judge's, which uses the
    68-point ones), and by the judge's own distance: the best a pick by this recogniser can
    do, and what the 68-point predictor would have picked."""
    overrides, frame = CONFIGS[name]
    every: list[tuple[float, ...]] = []
    by_marks: list[tuple[float, ...]] = []
    by_dlib: list[tuple[float, ...]] = []
    by_judge: list[tuple[float, ...]] = []
    for photo, person in kept:
        with framing(frame):
            base = pipeline.PortraitParams(points=n, **overrides)  # type: ignore[arg-type]
            prepared = pipeline.prepare_portrait(photo, base)
        if prepared.landmarks is None:
            continue
        rows, dlib = [], []
        for seed in range(count):
            params = dataclasses.replace(base, seed=seed)
            portrait = pipeline.finish_portrait(prepared, params, score=False)
            w, h = portrait.photo.width, portrait.photo.height
            # the library's own score, landmarks and identity: judge's landmark error too
            face = face_likeness(
                portrait.curve.vertices,
                portrait.photo.rgb,
                prepared.landmarks,
                pen_px=params.pen_px(w, h),
            )
            rows.append(judge(judges, portrait, prepared, person, gallery, face=face))
            dlib.append(face.value if face.identity is not None else np.nan)
        every.extend(rows)
        errors = np.array([r[4] for r in rows], float)
        by_marks.append(rows[int(np.nanargmin(errors))] if np.isfinite(errors).any() else rows[0])
        by_dlib.append(rows[int(np.nanargmax(dlib))] if np.isfinite(dlib).any() else rows[0])
        judged = np.array([r[0] for r in rows], float)
        by_judge.append(rows[int(np.nanargmin(judged))] if np.isfinite(judged).any() else rows[0])
    for label, picked in (
        (f"{name}, every variant", every),
        (f"{name}, most alike by landmarks (the fallback without dlib)", by_marks),
        (f"{name}, most alike by dlib, 5 landmarks (the default install)", by_dlib),
        (f"{name}, most alike by the judge itself (dlib, 68 landmarks: a bound)", by_judge),
    ):
        print(table_row(label, n, picked), flush=True)


def judge(
    judges: Judges,
    portrait: pipeline.Portrait,
    prepared: pipeline.Prepared,
    person: str,
    gallery: list[tuple[str, np.ndarray]],
    *,
    face: FaceLikeness | None = None,
) -> tuple[float, float, bool, bool, float, float, float]:
    """(distance, ranked first, HOG finds, Haar finds, landmark error, skin gap p99, longest
    straight piece), the last two in face widths (:mod:`chitrakar.output.skin`); the landmark
    error from ``face`` when the caller has scored the drawing already (FaceMesh runs once)."""
    photo = portrait.photo.rgb
    h, w = photo.shape[:2]
    pen = portrait.params.pen_px(w, h)
    view = face_view(judges, photo)
    if view is None:
        return (np.nan, np.nan, False, False, np.nan, np.nan, np.nan)
    k, big_photo, big_shape = view
    drawing = _as_rgb(render_drawing(portrait.curve.vertices, w, h, pen_px=pen, scale=k))
    mine = judges.descriptor(drawing, big_shape)
    own = np.linalg.norm(judges.descriptor(big_photo, big_shape) - mine)
    best: dict[str, float] = {}
    for who, descriptor in gallery:
        best[who] = min(best.get(who, np.inf), float(np.linalg.norm(descriptor - mine)))
    first = min(best, key=lambda p: best[p]) == person
    r = big_shape.rect
    hog, haar = judges.finds(drawing, (r.left(), r.top(), r.right(), r.bottom()))
    error = np.nan if face is None else face.landmark_error
    if face is None and prepared.landmarks is not None:
        ours = face_likeness(
            portrait.curve.vertices, photo, prepared.landmarks, pen_px=pen, identity=False
        )
        error = ours.landmark_error
    gap = straight = np.nan
    if prepared.landmarks is not None:
        skin = skin_measures(np.asarray(portrait.curve.vertices), prepared.landmarks, photo.shape)
        gap, straight = skin.gap_p99, skin.straight_max
    return (float(own), float(first), hog, haar, error, gap, straight)


if __name__ == "__main__":
    from _report import section  # this script's section of docs/benchmarks.md

    with section("likeness", __doc__):
        main()
