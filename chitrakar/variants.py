"""The human choice: n different curves of one photo, side by side, and the one a person picks.

Segmentation and tone are computed once; each variant is the rest of the pipeline with its own
seed (``seed``, ``seed + 1``, ...), so that ``chitrakar portrait PHOTO --seed S_k`` with the same
options regenerates variant k exactly. With the style ``auto`` (the default) the variants are
spread over the looks (:func:`variant_styles`: the first in the style ``auto`` draws at this
point count, then the others in turn), so the sitter chooses between looks, not only seeds;
an explicit ``--style`` keeps every variant in it. Variants run in parallel worker processes
(one per core), each writing its own ``variant-NN/`` directory; the parent writes ``variants.json``
and ``contact-sheet.png`` (numbered thumbnails with their likeness scores).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ._fileio import atomic_write
from .errors import ParameterError
from .output.pictures import contact_sheet
from .output.score import prepare_identity, resolve_identity
from .output.variants_file import variant_ranked_by, variants_document, write_variants_json
from .params import DRAWN_STYLES, MAX_VARIANTS, PortraitParams
from .pipeline import Prepared, portrait_into_folder, prepare_portrait, restyle_portrait
from .worker import die_with_parent, prepare_die_with_parent

if TYPE_CHECKING:
    from .machine.config import DrawingConfig
    from .photo.capture import Photo


# set in each worker process by _init_worker: the shared, seed-independent inputs, by style
_PREPARED: dict[str, Prepared] | None = None


def variant_styles(params: PortraitParams, count: int) -> list[str]:
    """The style of each of ``count`` variants: all in ``params.style`` when it is explicit;
    for ``auto``, the style it resolves to first, then the others in turn.

    Examples
    --------
    >>> variant_styles(PortraitParams(), 4)
    ['open', 'engraved', 'outlined', 'open']
    >>> variant_styles(PortraitParams(style="engraved"), 2)
    ['engraved', 'engraved']
    """
    if params.style != "auto" or params.tone_map != "line":  # the floor needs the line tone map
        return [params.resolved_style()] * count
    first = params.resolved_style()
    order = [first, *(s for s in DRAWN_STYLES if s != first)]
    return [order[k % len(order)] for k in range(count)]


def _init_worker(prepared: dict[str, Prepared], parent_pid: int | None = None) -> None:
    global _PREPARED
    if parent_pid is not None:
        die_with_parent(parent_pid)  # a pool worker must not outlive a killed run
    _PREPARED = prepared


def _run_variant(
    job: tuple[int, PortraitParams, str, list[str], bool, bool, dict[str, Any] | None],
) -> dict[str, Any]:
    index, params, outdir, command, stages, identity, draw_time = job
    assert _PREPARED is not None
    folder = Path(outdir) / f"variant-{index:02d}"
    portrait, written = portrait_into_folder(
        _PREPARED[params.style],
        params,
        folder,
        command=lambda _: command,
        stages=stages,
        identity=identity,
        draw_time=draw_time,
    )
    return {
        "index": index,
        "seed": portrait.seed,
        "style": portrait.params.style,
        "score": None if portrait.tone_ssim is None else portrait.tone_ssim.as_dict(),
        "likeness": None if portrait.face_likeness is None else portrait.face_likeness.as_dict(),
        "skin": None if portrait.skin is None else portrait.skin.as_dict(),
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
    require_face: bool = False,
    draw_time: tuple[float, DrawingConfig] | None = None,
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
        alike"); default: when dlib imports (a default dependency). FaceMesh's landmark error,
        the ranking without it, does not tell the seeds of one photo apart
        (:attr:`chitrakar.output.score.FaceLikeness.value`).
    require_face : bool
        Refuse a photo with no face (:func:`chitrakar.pipeline.prepare_portrait`).
    draw_time : (float, DrawingConfig), optional
        Seconds and the device: the points are chosen so that the first variant's curve plans
        to that time (:func:`chitrakar.drawtime.size_to_time`), instead of ``params.points``;
        ``variants.json`` and each ``curve.json`` record it (``draw_time``).
    """
    if not 1 <= count <= MAX_VARIANTS:
        raise ParameterError(
            f"variants must be between 1 and {MAX_VARIANTS}, got {count}", param="variants"
        )
    if workers is not None and workers < 1:
        raise ParameterError(f"workers must be at least 1, got {workers}", param="workers")
    params = params.with_seed()
    assert params.seed is not None
    sized: dict[str, Any] | None = None
    if draw_time is not None:
        from .drawtime import size_to_time

        sizing = size_to_time(source, params, *draw_time, require_face=require_face)
        params = dataclasses.replace(params, points=sizing.points, seed=sizing.seed)
        prepared, sized = sizing.prepared, sizing.as_dict()
    else:
        prepared = prepare_portrait(source, params, require_face=require_face)
    assert params.seed is not None
    identity = resolve_identity(identity)
    if identity and prepared.landmarks is not None:
        # dlib's models and the photo's face, once here: forked workers inherit them
        prepare_identity(prepared.photo.rgb, prepared.landmarks)
    jobs = []
    styles = variant_styles(params, count)
    by_style = {
        style: restyle_portrait(prepared, dataclasses.replace(params, style=style))
        for style in dict.fromkeys(styles)
    }
    for k in range(count):
        vparams = dataclasses.replace(params, seed=params.seed + k, style=styles[k])
        folder = outdir / f"variant-{k + 1:02d}"
        command = command_for(vparams, folder)
        jobs.append((k + 1, vparams, str(outdir), command, stages, identity, sized))
    workers = max(1, min(count, workers or os.cpu_count() or 1))
    results: list[dict[str, Any]] = []
    if workers == 1:
        _init_worker(by_style)
        for job in jobs:
            results.append(_run_variant(job))
            if on_done:
                on_done(len(results), count)
    else:
        prepare_die_with_parent()  # in this process, before the workers are forked
        with ProcessPoolExecutor(
            workers, initializer=_init_worker, initargs=(by_style, os.getpid())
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
        styles=[r["style"] for r in results],
        label=f"drawn as a {params.pen_mm:g} mm pen draws it, {params.size_mm:g} mm long side"
        + _likeness_legend(results),
    )
    atomic_write(outdir / "contact-sheet.png", lambda f: sheet.save(f, format="PNG"))
    doc = variants_document(prepared.photo.source, params, prepared.framing, results)
    if sized is not None:
        doc["draw_time"] = sized
    # what "most alike" followed: dlib's identity distance, or its stated fallbacks
    ranked = {variant_ranked_by(r) for r in results}
    doc["ranked_by"] = ranked.pop() if len(ranked) == 1 else None
    write_variants_json(outdir, doc)
    return doc


def _likeness_legend(results: list[dict[str, Any]]) -> str:
    """What the contact sheet's likeness numbers are: dlib's verdict or FaceMesh's landmarks."""
    from .output.score import likeness_meaning

    meaning = likeness_meaning(variant_ranked_by(r) for r in results)
    return "" if meaning is None else f"; likeness: {meaning}"
