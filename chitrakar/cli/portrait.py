"""``chitrakar portrait``, ``pick`` and ``score``: photo to curve; choosing, rescoring variants."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from ..curve.records import DEFAULT_EFFORT
from ..errors import ChitrakarError
from ..person.importance import DEFAULT_BODY, DEFAULT_FEATURES
from ._common import (
    _VERBOSITY,
    SECONDS,
    _interrupt_on_termination,
    _length_mm,
    _load_curve,
    _Path,
    _say,
    _StageProgress,
    _verbosity,
    _warm_kernels,
)

if TYPE_CHECKING:
    from ..curve.records import ScratchReport
    from ..output.portrait import Portrait
    from ..params import PortraitParams
    from ..photo.capture import Photo
    from ..worker import CurveWorker


@click.command()
@click.argument("photo", metavar="PHOTO", required=False)
@click.option(
    "-o",
    "--out",
    "outdir",
    type=_Path(file_okay=False, path_type=Path),
    help="Output directory [default: out/<photo stem>].",
)
@click.option(
    "-n",
    "--points",
    type=int,
    default=10_000,
    show_default=True,
    help="Number of stipple points (vertices of the curve), 3 to 1,000,000.",
)
@click.option(
    "-s",
    "--seed",
    type=int,
    default=None,
    help="Random seed; the same seed and options give the same curve. [default: fresh]",
)
@click.option(
    "--variants",
    type=int,
    default=1,
    show_default=True,
    help="Make K curves from seeds S, S+1, ... (in parallel) to choose from.",
)
@click.option(
    "--segmenter",
    type=click.Choice(["mediapipe", "maskrcnn", "none"]),
    default="mediapipe",
    show_default=True,
    help="Person segmentation: mediapipe; maskrcnn (the paper's; needs the maskrcnn extra and "
    "COCO weights); none keeps the whole photo.",
)
@click.option(
    "--weights",
    default=None,
    metavar="FILE",
    help="Mask R-CNN weights (.pth state dict) [default: torchvision's cache].",
)
@click.option(
    "--stippler",
    type=click.Choice(["voronoi", "probabilistic"]),
    default="voronoi",
    show_default=True,
    help="Weighted Voronoi (even, the best likeness) or the paper's probabilistic stippling.",
)
@click.option(
    "--enhance",
    type=click.Choice(["add", "multiply"]),
    default="add",
    show_default=True,
    help="How the Laplacian of Gaussian is combined with the grey image.",
)
@click.option(
    "--enhance-weight",
    type=float,
    default=1.0,
    show_default=True,
    help="Strength of the LoG (edge-emphasis) term (0: no enhancement).",
)
@click.option(
    "--gamma",
    type=float,
    default=1.0,
    show_default=True,
    help="Darkness exponent for stippling (>1: more points in the darkest areas).",
)
@click.option(
    "--black",
    type=float,
    default=0.0,
    show_default=True,
    help="Tone level that becomes full black (0..1).",
)
@click.option(
    "--white",
    type=float,
    default=1.0,
    show_default=True,
    help="Tone level that becomes full white (0..1).",
)
@click.option(
    "--contrast",
    type=float,
    default=1.0,
    show_default=True,
    help="Contrast around mid grey (1: unchanged).",
)
@click.option(
    "--white-cutoff",
    type=float,
    default=1.0,
    show_default=True,
    help="No points where the tone is at least this light (e.g. 0.95).",
)
@click.option("--invert", is_flag=True, help="Swap dark and light (for light ink on dark paper).")
@click.option(
    "--frame",
    type=click.Choice(["portrait", "full"]),
    default="portrait",
    show_default=True,
    help="portrait: crop to head and shoulders around the chosen face; full: whole photo.",
)
@click.option(
    "--person",
    type=int,
    default=None,
    help="Draw person K (numbered from the left; see chitrakar people PHOTO).",
)
@click.option(
    "--camera",
    default=None,
    metavar="CAMERA",
    help="Take the photo from a camera (snapshot/MJPEG/RTSP URL or device index) "
    "instead of PHOTO; PHOTO is then the name of the output.",
)
@click.option(
    "--features",
    type=float,
    default=DEFAULT_FEATURES,
    show_default=True,
    help="Eyes, brows, nose and lips drawn up to 1+W times darker, so they stay crisp "
    "(MediaPipe face landmarks; 0 = off).",
)
@click.option(
    "--importance",
    type=click.Choice(["face", "none"]),
    default="face",
    show_default=True,
    help="face: spend the points on the head (face tones stretched, dark hair capped, "
    "clothes drawn lighter); none: follow the tone alone.",
)
@click.option(
    "--body",
    type=float,
    default=DEFAULT_BODY,
    show_default=True,
    help="With --importance face: how dark the clothes are drawn (0..1 of their tone).",
)
@click.option(
    "--tone-map",
    type=click.Choice(["line", "linear"]),
    default="line",
    show_default=True,
    help="line: the drawn ink follows the tone at the pen's width; linear: the paper's "
    "density = darkness.",
)
@click.option(
    "--size",
    "size",
    default="150mm",
    show_default=True,
    help="Long side of the drawing on paper (e.g. 150mm, 6in).",
)
@click.option(
    "--pen",
    "pen",
    default="0.5mm",
    show_default=True,
    help="Width of the pen's line on paper (e.g. 0.5mm); the pictures draw it to scale.",
)
@click.option(
    "--max-size",
    type=int,
    default=1000,
    show_default=True,
    help="Long side of the working image in pixels (larger photos are shrunk).",
)
@click.option(
    "--solver",
    type=click.Choice(["ils", "lk", "greedy-2opt"]),
    default="ils",
    show_default=True,
    help="Tour heuristic: ils (default), lk (shorter, slower), greedy-2opt (fastest).",
)
@click.option(
    "--effort",
    type=float,
    default=DEFAULT_EFFORT,
    show_default=True,
    help="Perturbation kicks per point for ils / lk (more: shorter tour, slower).",
)
@click.option(
    "--time-budget",
    type=float,
    default=None,
    metavar="SECONDS",
    help="Quality mode: improve the tour for this long instead of --effort. The kicks "
    "done are recorded, so the run replays exactly.",
)
@click.option(
    "--uncross",
    "uncross_method",
    type=click.Choice(["exact", "raster"]),
    default="exact",
    show_default=True,
    help="Crossing removal: exact grid search, or the paper's raster method (Bresenham "
    "+ 2-opt) finished by the exact pass.",
)
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=None,
    help="Worker processes for --variants [default: one per core].",
)
@click.option("--no-stages", is_flag=True, help="Skip the stages.png overview (faster).")
@_verbosity
def portrait(
    photo: str,
    outdir: Path | None,
    variants: int,
    workers: int | None,
    no_stages: bool,
    uncross_method: str,
    camera: str | None,
    **options: Any,
) -> None:
    """Turn PHOTO into a verified Jordan-curve portrait.

    PHOTO is an image file (PNG, JPEG, TIFF, WebP, PPM, ...) or one of the bundled
    public-domain samples: sample:grace_hopper, sample:astronaut, sample:camera.

    Writes curve.json, curve.svg, curve.png, tone.png and stages.png into the output
    directory; with --variants K, one variant-NN/ directory per curve, variants.json and
    contact-sheet.png (then `chitrakar pick OUTDIR N` marks the one to draw).
    """
    if camera is None and photo is None:
        raise ChitrakarError("give a PHOTO file (or sample:NAME), or --camera CAMERA")
    quiet = _VERBOSITY["level"] == 0  # no progress display, no summary
    from .. import warm

    choices = warm.Choices(options["stippler"], options["solver"], uncross_method)
    missing = warm.cold_components(choices)
    cold = bool(missing)
    if missing and not quiet:
        click.echo(f"chitrakar: {warm.announcement(missing)}", err=True)
    with _interrupt_on_termination():
        helper = None
        if variants == 1:
            # first numpy and scipy.spatial (the helper's cKDTree), imported once for both
            # processes, then the helper starts numba while this process goes on (chitrakar.worker)
            import scipy.spatial  # noqa: F401

            from .. import worker

            helper = worker.start(
                stippler=options["stippler"], solver=options["solver"], uncross=uncross_method
            )
        try:
            from ..params import PortraitParams

            size_mm = _length_mm(options.pop("size"), "--size")
            pen_mm = _length_mm(options.pop("pen"), "--pen")
            params = PortraitParams(
                uncross=uncross_method, size_mm=size_mm, pen_mm=pen_mm, **options
            ).with_seed()
            params.validate()
            if cold and variants != 1:
                # compiled here once, before the variant workers fork (they inherit the kernels)
                _warm_kernels(choices, quiet)
            _portrait_run(
                photo, params, outdir, variants, workers, no_stages, quiet, camera, helper
            )
        finally:
            if helper is not None:
                helper.close()


def _portrait_run(
    photo: str | None,
    params: PortraitParams,
    outdir: Path | None,
    variants: int,
    workers: int | None,
    no_stages: bool,
    quiet: bool,
    camera: str | None,
    helper: CurveWorker | None,
) -> None:
    from ..output.outdir import staged_folder

    if camera is not None:
        outdir = outdir or Path("out") / (Path(photo).stem if photo else "camera")
    assert photo is not None or camera is not None
    if outdir is None:
        assert photo is not None
        stem = photo.removeprefix("sample:") if photo.startswith("sample:") else Path(photo).stem
        outdir = Path("out") / (stem or "portrait")
    start = time.perf_counter()
    # every output goes into a sibling folder that replaces outdir only once all are written
    with staged_folder(outdir) as staging:
        source: str | Photo
        if camera is not None:
            source, photo = _camera_photo(camera, staging, outdir, params)
        else:
            assert photo is not None
            source = photo
        if variants != 1:
            doc = _portrait_variants(
                photo, source, params, variants, outdir, staging, workers, not no_stages, quiet
            )
        else:
            result, written = _portrait_single(
                photo, source, params, outdir, staging, no_stages, quiet, helper
            )
    elapsed = time.perf_counter() - start
    if variants != 1:
        _report_variants(doc, params, variants, outdir, elapsed)
        return
    names = ", ".join(p.name for p in written)
    for stage, seconds in result.timings_s.items():
        _say(f"  {stage}: {seconds:.2f} s", err=True, level=2)
    _say(
        f"{len(result.curve.vertices):,} vertices, length {result.curve.length_px:,.0f} px, "
        f"simple: yes, {_scratch_text(result.curve.scratch, ', ')}{_likeness_text(result)}, "
        f"seed {result.seed}, {elapsed:.1f} s -> {outdir}/ ({names})"
    )
    if result.framing is not None and result.framing.note:
        click.echo(f"note: {result.framing.note}")


def _scratch_text(report: ScratchReport | dict[str, Any] | None, end: str) -> str:
    """``longest edge 21 px, over background 0 px (0.0 %)`` and ``end``, for a summary line."""
    if report is None:
        return ""
    doc = report.as_dict() if not isinstance(report, dict) else report
    share = 100 * doc["longest_background_share"]
    return (
        f"longest edge {doc['longest_edge_px']:.0f} px, over background "
        f"{doc['longest_background_px']:.0f} px ({share:.1f} %){end}"
    )


def _camera_photo(
    camera: str, staging: Path, outdir: Path, params: PortraitParams
) -> tuple[Photo, str]:
    """A camera frame, saved with the outputs, and its name in the finished folder."""
    from ..photo.camera import save_frame
    from ..photo.capture import load_image

    # the frame is kept next to the curve: the photo is part of what the user made
    shot = save_frame(camera, staging / "photo.jpg")
    # loaded here, from where it is until the swap; it is recorded by its name, as any photo
    return load_image(shot, max_size=params.max_size), str(outdir / shot.name)


def _portrait_single(
    photo: str,
    source: str | Photo,
    params: PortraitParams,
    outdir: Path,
    staging: Path,
    no_stages: bool,
    quiet: bool,
    helper: CurveWorker | None,
) -> tuple[Portrait, list[Path]]:
    from concurrent.futures import ThreadPoolExecutor

    from ..curve import draw_curve
    from ..output import export
    from ..pipeline import STAGES, make_portrait, score_portrait

    progress = _StageProgress(not quiet, len(STAGES) + 1)
    if helper is not None:
        helper.on_warm = lambda name: progress.note(f"compiling kernels: {name}")
    try:
        result = make_portrait(
            source, params, on_stage=progress, drawer=helper or draw_curve, score=False
        )
        # the pictures do not show the score: write them while it is computed
        with ThreadPoolExecutor(max_workers=1) as pool:
            pictures = pool.submit(export.write_pictures, result, staging, stages=not no_stages)
            try:
                result = score_portrait(result, on_stage=progress)
            finally:
                pictures.exception()  # wait for the pictures, also after a failure
        progress("write")
        from ..params import replay_command

        command = replay_command(photo, result.params, outdir, result.curve.tour_info.kicks)
        written = [export.write_curve_json(result, staging, command), *pictures.result()]
    finally:
        progress.close()
    return result, [outdir / p.name for p in written]


def _likeness_text(result: Portrait) -> str:
    """The summary's likeness: the face as drawn (and dlib's identity distance if installed)."""
    face = result.likeness
    if face is None:
        score = result.score.ssim if result.score else float("nan")
        return f"no face found (tone likeness {score:.3f})"
    text = f"face likeness {face.value:.3f} (landmarks {face.landmark_error:.3f} eye distances"
    if face.identity is not None:
        text += f", identity distance {face.identity:.3f}"
    return text + f", {result.params.pen_mm:g} mm pen)"


def _portrait_variants(
    photo: str,
    source: str | Photo,
    params: PortraitParams,
    count: int,
    outdir: Path,
    staging: Path,
    workers: int | None,
    stages: bool,
    quiet: bool,
) -> dict[str, Any]:
    from ..variants import make_variants

    bar = None
    if not quiet:
        from tqdm import tqdm

        bar = tqdm(total=count, unit="variant", leave=False, file=sys.stderr, disable=None)

    def done(finished: int, total: int) -> None:
        if bar is not None:
            bar.update(1)

    try:
        return make_variants(
            source,
            params,
            count,
            staging,
            workers=workers,
            stages=stages,
            on_done=done,
            # each variant's command names the folder it will be in once the run is done
            command_for=lambda p, folder: _replay(photo, p, outdir / folder.name),
        )
    finally:
        if bar is not None:
            bar.close()


def _report_variants(
    doc: dict[str, Any], params: PortraitParams, count: int, outdir: Path, elapsed: float
) -> None:
    from ..variants import variant_likeness

    for v in doc["variants"]:
        _say(
            f"  {v['index']:2d}  seed {v['seed']}  likeness {variant_likeness(v) or 0.0:.3f}  "
            f"length {v['length_px']:,.0f} px  {_scratch_text(v.get('scratch'), '  ')}"
            f"-> {outdir}/{v['dir']}/"
        )
    best = max(doc["variants"], key=lambda v: variant_likeness(v) or 0.0)
    _say(
        f"{count} variants, {params.points:,} vertices each, all simple, "
        f"{elapsed:.1f} s -> {outdir}/contact-sheet.png, variants.json "
        f"(highest likeness: {best['index']}; choose with: chitrakar pick {outdir} N)"
    )
    if doc.get("note"):
        click.echo(f"note: {doc['note']}")


@click.command()
@click.argument("outdir", type=_Path(file_okay=False, path_type=Path))
@click.argument("number", type=int)
@_verbosity
def pick(outdir: Path, number: int) -> None:
    """Choose variant NUMBER of OUTDIR (made with --variants) as the one to draw.

    Copies its files to OUTDIR/chosen/ and records the choice in OUTDIR/variants.json.
    """
    from ..variants import pick_variant

    chosen = pick_variant(outdir, number)
    _say(f"variant {number} chosen -> {chosen}/ (plan it: chitrakar plan {chosen}/curve.json)")


@click.command()
@click.argument("curve_dir", type=_Path(file_okay=False, path_type=Path))
@click.option(
    "--sigma",
    type=SECONDS,
    default=None,
    help="Blur scale in pixels [default: 1 % of the image's long side].",
)
@_verbosity
def score(curve_dir: Path, sigma: float | None) -> None:
    """Likeness of the curve in CURVE_DIR: its face as the pen draws it, and its tone.

    Reads CURVE_DIR/curve.json and CURVE_DIR/tone.png (both written by `portrait`). The face
    score renders the line at the pen's width and finds the photo's FaceMesh landmarks again
    on it (needs the photo the curve was made from); the tone score is the SSIM of the
    blurred line against the blurred tone.
    """

    from ..errors import InputImageError, ParameterError
    from ..output.render import read_tone_png
    from ..output.score import likeness

    read = _load_curve(curve_dir / "curve.json")
    doc, vertices, width, height = read.doc, read.vertices, read.width, read.height
    tone_path = curve_dir / "tone.png"
    if not tone_path.exists():
        raise InputImageError(f"{tone_path}: no such file (made by chitrakar portrait)")
    try:
        tone_img, alpha = read_tone_png(tone_path)
    except (OSError, ValueError) as exc:
        raise InputImageError(f"{tone_path}: not a readable tone image ({exc})") from None
    if tone_img.shape != (height, width):
        raise InputImageError(
            f"{tone_path}: {tone_img.shape[1]} x {tone_img.shape[0]} px, but the curve was made "
            f"on a {width} x {height} px tone: not this curve's tone.png"
        )
    if sigma is not None and not 0 < sigma <= max(width, height):
        raise ParameterError(f"--sigma must be in (0, {max(width, height)}] px, got {sigma}")
    result = likeness(vertices, tone_img, alpha, sigma_px=sigma)
    _say(
        f"{curve_dir}: likeness (SSIM) {result.ssim:.4f}, correlation {result.correlation:.4f} "
        f"at blur sigma {result.sigma_px:.1f} px"
    )
    _say(f"{curve_dir}: {_face_score_text(doc, vertices)}")


def _face_score_text(doc: dict[str, Any], vertices: Any) -> str:
    """The face as drawn, scored again from the photo the curve was made from."""
    from ..errors import ChitrakarError
    from ..output.score import photo_face_likeness
    from ..params import PortraitParams
    from ..photo import capture

    width, height = int(doc["width"]), int(doc["height"])
    params = doc.get("params") or {}
    drawn = PortraitParams(
        size_mm=float(params.get("size_mm", PortraitParams.size_mm)),
        pen_mm=float(params.get("pen_mm", PortraitParams.pen_mm)),
    )
    size_mm, pen_mm = drawn.size_mm, drawn.pen_mm
    box = doc.get("source_box")
    try:
        # the working image at its own size: the resolution rule may have enlarged it
        photo = capture.load_image(
            doc["source"], size=max(width, height), crop=None if box is None else tuple(box)
        )
    except ChitrakarError as error:
        return f"face likeness: not scored ({error})"
    if (photo.width, photo.height) != (width, height):
        return "face likeness: not scored (the photo is not the one this curve was made from)"
    face = photo_face_likeness(vertices, photo.rgb, pen_px=drawn.pen_px(width, height))
    if face is None:
        return "face likeness: no face found on the photo"
    identity = "" if face.identity is None else f", identity distance {face.identity:.4f}"
    return (
        f"face likeness {face.value:.4f} (landmark error {face.landmark_error:.4f} eye "
        f"distances{identity}) with a {pen_mm:g} mm pen on {size_mm:g} mm"
    )


def _replay(photo: str, params: PortraitParams, outdir: Path) -> list[str]:
    from ..params import replay_command

    return replay_command(photo, params, outdir, 0)
