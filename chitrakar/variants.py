"""The human choice: n different curves of one photo, side by side, and the one a person picks.

Segmentation and tone are computed once; each variant is the rest of the pipeline with its own
seed (``seed``, ``seed + 1``, ...), so that ``chitrakar portrait PHOTO --seed S_k`` with the same
options regenerates variant k exactly. Variants run in parallel worker processes (one per
core), each writing its own ``variant-NN/`` directory; the parent writes ``variants.json``
and ``contact-sheet.png`` (numbered thumbnails with their likeness scores).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from ._fileio import atomic_write
from ._version import __version__
from .errors import ParameterError
from .output.export import write_outputs
from .output.render import render_curve
from .output.score import identity_available, prepare_identity
from .params import MAX_VARIANTS, PortraitParams
from .pipeline import Prepared, finish_portrait, prepare_portrait
from .worker import die_with_parent, prepare_die_with_parent

if TYPE_CHECKING:
    from .photo.capture import Photo

VARIANTS_FORMAT = "chitrakar-variants"

# set in each worker process by _init_worker: the shared, seed-independent inputs
_PREPARED: Prepared | None = None


def _init_worker(prepared: Prepared, parent_pid: int | None = None) -> None:
    global _PREPARED
    if parent_pid is not None:
        die_with_parent(parent_pid)  # a pool worker must not outlive a killed run
    _PREPARED = prepared


def _run_variant(
    job: tuple[int, PortraitParams, str, list[str], bool, bool],
) -> dict[str, Any]:
    index, params, outdir, command, stages, identity = job
    assert _PREPARED is not None
    portrait = finish_portrait(_PREPARED, params, identity=identity)
    folder = Path(outdir) / f"variant-{index:02d}"
    written = write_outputs(portrait, folder, command=command, stages=stages)
    return {
        "index": index,
        "seed": portrait.seed,
        "score": None if portrait.tone_ssim is None else portrait.tone_ssim.as_dict(),
        "likeness": None if portrait.face_likeness is None else portrait.face_likeness.as_dict(),
        "length_px": portrait.curve.length_px,
        "scratch": None if portrait.curve.scratch is None else portrait.curve.scratch.as_dict(),
        "points": len(portrait.curve.vertices),
        "dir": folder.name,
        "files": [str(p.relative_to(outdir)) for p in written],
        "timings_s": portrait.timings_s,
        "vertices": portrait.curve.vertices,
    }


def make_variants(
    source: str | Photo,
    params: PortraitParams,
    count: int,
    outdir: Path,
    *,
    command_for: Callable[[PortraitParams, Path], list[str]],
    workers: int | None = None,
    stages: bool = False,
    on_done: Callable[[int, int], None] | None = None,
    identity: bool | None = None,
) -> dict[str, Any]:
    """Generate ``count`` variants into ``outdir``; returns the ``variants.json`` document.

    Parameters
    ----------
    command_for : callable
        ``(params, variant_dir) -> argv`` recorded in each ``curve.json`` (the single-run
        command that regenerates that variant).
    workers : int, optional
        Worker processes (default: the number of cores).
    identity : bool, optional
        Score each variant with dlib's identity distance, which then ranks them ("most
        alike"); default: when the ``likeness`` extra is installed. FaceMesh's landmark error,
        the ranking without it, does not tell the seeds of one photo apart
        (:attr:`chitrakar.output.score.FaceLikeness.value`).
    """
    if not 1 <= count <= MAX_VARIANTS:
        raise ParameterError(
            f"variants must be between 1 and {MAX_VARIANTS}, got {count}", param="variants"
        )
    if workers is not None and workers < 1:
        raise ParameterError(f"workers must be at least 1, got {workers}", param="workers")
    params = params.with_seed()
    assert params.seed is not None
    prepared = prepare_portrait(source, params)
    if identity is None:
        identity = identity_available()
    if identity and prepared.landmarks is not None:
        # dlib's models and the photo's face, once here: forked workers inherit them
        prepare_identity(prepared.photo.rgb, prepared.landmarks)
    jobs = []
    for k in range(count):
        vparams = dataclasses.replace(params, seed=params.seed + k)
        folder = outdir / f"variant-{k + 1:02d}"
        jobs.append((k + 1, vparams, str(outdir), command_for(vparams, folder), stages, identity))
    workers = max(1, min(count, workers or os.cpu_count() or 1))
    results: list[dict[str, Any]] = []
    if workers == 1:
        _init_worker(prepared)
        for job in jobs:
            results.append(_run_variant(job))
            if on_done:
                on_done(len(results), count)
    else:
        prepare_die_with_parent()  # in this process, before the workers are forked
        with ProcessPoolExecutor(
            workers, initializer=_init_worker, initargs=(prepared, os.getpid())
        ) as pool:
            for result in pool.map(_run_variant, jobs):
                results.append(result)
                if on_done:
                    on_done(len(results), count)
    sheet = contact_sheet(
        [r["vertices"] for r in results],
        prepared.photo.width,
        prepared.photo.height,
        [r["likeness"] or r["score"] for r in results],
        pen_px=params.pen_px(prepared.photo.width, prepared.photo.height),
        label=f"drawn as a {params.pen_mm:g} mm pen draws it, {params.size_mm:g} mm long side"
        + _likeness_legend(results),
    )
    atomic_write(outdir / "contact-sheet.png", lambda f: sheet.save(f, format="PNG"))
    doc = {
        "format": VARIANTS_FORMAT,
        "version": 1,
        "generator": f"chitrakar {__version__}",
        "source": prepared.photo.source,
        "params": {k: v for k, v in dataclasses.asdict(params).items() if k != "seed"},
        "base_seed": params.seed,
        "framing": None if prepared.framing is None else prepared.framing.as_dict(),
        "note": None if prepared.framing is None else prepared.framing.note,
        "chosen": None,
        "contact_sheet": "contact-sheet.png",
        "variants": [{k: v for k, v in r.items() if k != "vertices"} for r in results],
    }
    write_variants_json(outdir, doc)
    return doc


def _likeness_legend(results: list[dict[str, Any]]) -> str:
    """What the contact sheet's likeness numbers are: dlib's verdict or FaceMesh's landmarks."""
    from .output.score import likeness_meaning

    meaning = likeness_meaning(variant_ranked_by(r) for r in results)
    return "" if meaning is None else f"; likeness: {meaning}"


def variant_likeness(variant: dict[str, Any]) -> float | None:
    """What "most alike" ranks a variant by: its face as drawn (``likeness.value``), or for
    a curve with no face found (and files from before 0.2) its tone SSIM."""
    face = variant.get("likeness")
    if isinstance(face, dict) and isinstance(face.get("value"), int | float):
        return float(face["value"])
    score = variant.get("score")
    value = score.get("ssim") if isinstance(score, dict) else None
    return float(value) if isinstance(value, int | float) else None


def variant_ranked_by(variant: dict[str, Any]) -> str | None:
    """What :func:`variant_likeness` of ``variant`` follows, a key of
    :data:`chitrakar.output.score.RANKED_BY`: ``"identity"``, ``"landmarks"`` or, with no face
    found, ``"tone"``; None when there is no number."""
    face = variant.get("likeness")
    if isinstance(face, dict) and isinstance(face.get("value"), int | float):
        # files from before ranked_by was recorded were ranked by the landmarks
        return str(face.get("ranked_by") or "landmarks")
    score = variant.get("score")
    tone = isinstance(score, dict) and isinstance(score.get("ssim"), int | float)
    return "tone" if tone else None


def write_variants_json(outdir: Path, doc: dict[str, Any]) -> None:
    text = json.dumps(doc, indent=1)
    atomic_write(outdir / "variants.json", lambda f: f.write(text.encode()))


def read_variants(outdir: Path) -> dict[str, Any]:
    """Load and check ``OUTDIR/variants.json`` (:func:`check_variants`)."""
    path = Path(outdir) / "variants.json"
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise ParameterError(
            f"{path}: no such file", param="variants", advice="make variants with {variants} K"
        ) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ParameterError(f"{path}: cannot read ({exc})") from None
    check_variants(doc, str(path))
    return dict(doc)


def check_variants(doc: Any, label: str) -> None:
    """Check a ``variants.json`` document: every field a reader uses, with its type.

    Each variant's ``dir`` is a ``variant-NN`` folder name and each of its ``files`` a plain
    name inside that folder, so nothing read from the file can point outside the folder
    that holds it.

    Raises
    ------
    ParameterError
        Naming the first field that is missing or wrong.
    """

    def bad(what: str) -> ParameterError:
        return ParameterError(f"{label}: damaged variants file ({what})")

    if not isinstance(doc, dict) or doc.get("format") != VARIANTS_FORMAT:
        raise ParameterError(f"{label}: not a chitrakar variants file")
    variants = doc.get("variants")
    if not isinstance(variants, list) or not variants:
        raise bad("'variants' is not a list of variants")
    seen: set[int] = set()
    for k, v in enumerate(variants):
        if not isinstance(v, dict):
            raise bad(f"variant {k + 1} is not an object")
        index = v.get("index")
        if not isinstance(index, int) or isinstance(index, bool) or index < 1 or index in seen:
            raise bad(f"variant {k + 1}: 'index' {index!r} is not a new whole number >= 1")
        seen.add(index)
        if not _is_int(v.get("seed")):
            raise bad(f"variant {index}: 'seed' is missing or not a whole number")
        if not _is_number(v.get("length_px")):
            raise bad(f"variant {index}: 'length_px' is missing or not a number")
        if not _is_int(v.get("points")):
            raise bad(f"variant {index}: 'points' is missing or not a whole number")
        score = v.get("score")
        if score is not None and not (
            isinstance(score, dict)
            # None: a number that is undefined for this drawing (a flat photo's correlation)
            and all(
                x is None or (isinstance(x, int | float) and not isinstance(x, bool))
                for x in score.values()
            )
        ):
            raise bad(f"variant {index}: 'score' is not an object of numbers")
        folder = v.get("dir")
        if not isinstance(folder, str) or not VARIANT_DIR.fullmatch(folder):
            raise bad(f"variant {index}: 'dir' {str(folder)[:40]!r} is not a variant-NN folder")
        files = v.get("files")
        if not isinstance(files, list) or not all(
            isinstance(f, str) and _inside(f, folder) for f in files
        ):
            raise bad(f"variant {index}: 'files' must name files inside {folder}/")
    chosen = doc.get("chosen")
    if chosen is not None and chosen not in seen:
        raise bad(f"'chosen' {chosen!r} is not one of the variants")


#: A variant's folder name, as :func:`make_variants` makes it.
VARIANT_DIR = re.compile(r"variant-[0-9]{2,3}")
_FILE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return _is_int(value) or (isinstance(value, float) and math.isfinite(value))


def _inside(rel: str, folder: str) -> bool:
    head, sep, name = rel.partition("/")
    return head == folder and bool(sep) and _FILE_NAME.fullmatch(name) is not None


def pick_variant(outdir: Path, index: int) -> Path:
    """Mark variant ``index`` (1-based) as chosen: copy its files to ``OUTDIR/chosen/``.

    ``chosen/`` is replaced as a whole (:func:`chitrakar.output.outdir.staged_folder`), and under
    ``OUTDIR``'s lock, so a pick during a run into the same folder is refused.

    Raises
    ------
    ParameterError
        No such variant, or a damaged ``variants.json``; or a file it names is missing or is
        not a regular file inside ``OUTDIR`` (a link pointing elsewhere).
    """
    from .output.outdir import folder_lock, staged_folder

    outdir = Path(outdir)
    with folder_lock(outdir):
        doc = read_variants(outdir)
        by_index = {v["index"]: v for v in doc["variants"]}
        if index not in by_index:
            raise ParameterError(f"no variant {index}; {outdir} has 1..{len(by_index)}")
        root = outdir.resolve()
        sources = []
        for rel in by_index[index]["files"]:
            src = outdir / rel
            real = src.resolve()
            if root not in real.parents or src.is_symlink() or not src.is_file():
                raise ParameterError(f"{src}: missing, or not a file of {outdir}")
            sources.append(src)
        with staged_folder(outdir / "chosen") as staging:
            for src in sources:
                atomic_write(staging / src.name, _copier(src))
        doc["chosen"] = index
        write_variants_json(outdir, doc)
    return outdir / "chosen"


def _copier(src: Path) -> Callable[[Any], object]:
    data = src.read_bytes()
    return lambda handle: handle.write(data)


def contact_sheet(
    curves: list[np.ndarray],
    width: int,
    height: int,
    scores: list[dict[str, float] | None],
    *,
    thumb_height: int = 360,
    pen_px: float = 1.0,
    label: str | None = None,
) -> Image.Image:
    """Numbered thumbnails of the curves with their likeness scores, in a grid.

    ``pen_px`` is the pen's width in working-image pixels: the thumbnails draw the line to
    scale, so the choice is made on what the pen will draw; ``label`` is said under the grid.
    """
    n = len(curves)
    columns = min(n, 4 if n > 6 else max(1, n))
    rows = -(-n // columns)
    scale = thumb_height / height
    tw, th = max(1, round(width * scale)), thumb_height
    label_h, gap = 34, 12
    font = ImageFont.load_default(size=20)
    width = columns * (tw + gap) + gap
    lines = [] if not label else [label]
    if label and font.getlength(label) > width:
        lines = [part.strip() for part in label.split(";")]  # too wide: a line a clause
    footer = label_h * len(lines)
    sheet = Image.new("RGB", (width, rows * (th + label_h + gap) + gap + footer), "white")
    draw = ImageDraw.Draw(sheet)
    for k, line in enumerate(lines):
        draw.text((gap, sheet.height - footer + k * label_h), line, fill=(90, 90, 90), font=font)
    for k, (vertices, score) in enumerate(zip(curves, scores, strict=True)):
        x = gap + (k % columns) * (tw + gap)
        y = gap + (k // columns) * (th + label_h + gap)
        thumb = render_curve(vertices, width, height, scale=scale, line_px=pen_px * scale)
        thumb = thumb.convert("RGB")
        sheet.paste(thumb, (x, y + label_h))
        value = None if score is None else score.get("value", score.get("ssim"))
        text = f"{k + 1}" + (f"   likeness {value:.3f}" if value is not None else "")
        draw.text((x, y + 6), text, fill="black", font=font)
        draw.rectangle([x - 1, y + label_h - 1, x + tw, y + label_h + th], outline=(200, 200, 200))
    return sheet
