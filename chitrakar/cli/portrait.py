"""``chitrakar portrait``, ``pick`` and ``score``: photo to curve; choosing, rescoring variants."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from ..errors import ChitrakarError
from ..params import OPTIONS, Option, PortraitParams, flag, replay_command
from ._common import (
    _VERBOSITY,
    DURATION,
    SECONDS,
    _device_default,
    _folder_curve,
    _interrupt_on_termination,
    _length_mm,
    _load_curve,
    _OutputPath,
    _Path,
    _say,
    _StageProgress,
    _verbosity,
    _warm_kernels,
)

if TYPE_CHECKING:
    from ..curve.records import ScratchReport
    from ..machine.config import DrawingConfig
    from ..output.portrait import Portrait
    from ..output.score import FaceLikeness
    from ..photo.capture import Photo
    from ..worker import CurveWorker


#: ``--no-stages`` and ``--allow-no-face``, shared by ``portrait`` and ``batch``
no_stages_option = click.option(
    "--no-stages", is_flag=True, help="Skip the stages.png overview (faster)."
)
allow_no_face_option = click.option(
    "--allow-no-face",
    is_flag=True,
    help="Draw a photo on which no face is found (refused by default: it is not a portrait).",
)


def portrait_options(command: Any) -> Any:
    """Add a click option for every parameter of :data:`chitrakar.params.OPTIONS` that has a
    flag, in the table's order, with its flag, type, default, choices and help; each one's
    value comes under the field's name (:func:`portrait_params` reads them back)."""
    for row in reversed([r for r in OPTIONS.values() if r.flag is not None]):
        command = click.option(*_declarations(row), **_settings(row))(command)
    return command


def _declarations(row: Option) -> list[str]:
    assert row.flag is not None
    return [*([row.short] if row.short else []), row.flag, row.name]


def _settings(row: Option) -> dict[str, Any]:
    settings: dict[str, Any] = {"help": row.help}
    if row.type is bool:
        return {**settings, "is_flag": True}
    if row.choices is not None:
        settings["type"] = click.Choice(list(row.choices))
    elif row.length:
        settings["type"] = _Length()
    else:
        settings["type"] = row.type
    settings["default"] = row.cli_default()
    settings["show_default"] = row.default is not None
    if row.metavar:
        settings["metavar"] = row.metavar
    return settings


class _Length(click.ParamType):
    """A length with its unit (``150mm``, ``6in``), in millimetres (:func:`_length_mm`)."""

    name = "text"

    def convert(
        self, value: Any, param: click.Parameter | None, ctx: click.Context | None
    ) -> float:
        if isinstance(value, float):
            return value
        return _length_mm(value, param.opts[-1] if param is not None else "length")


def portrait_params(values: dict[str, Any]) -> PortraitParams:
    """The :class:`PortraitParams` of parsed command-line ``values``, taken out of them (the
    parameters the command line does not set keep their defaults); not yet validated."""
    return PortraitParams(**{name: values.pop(name) for name in OPTIONS if name in values})


@click.command()
@click.argument("photo", metavar="PHOTO", required=False)
@click.option(
    "-o",
    "--out",
    "outdir",
    type=_OutputPath(file_okay=False, path_type=Path),
    help="Output directory [default: out/<photo stem>].",
)
@click.option(
    "--camera",
    default=None,
    metavar="CAMERA",
    help="Take the photo from a camera (snapshot/MJPEG/RTSP URL or device index) "
    "instead of PHOTO; PHOTO is then the name of the output.",
)
@portrait_options
@click.option(
    "--variants",
    type=int,
    default=1,
    show_default=True,
    help="Make K curves from seeds S, S+1, ... (in parallel) to choose from.",
)
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=None,
    help="Worker processes for --variants [default: one per core].",
)
@no_stages_option
@allow_no_face_option
@click.option(
    "--draw-time",
    type=DURATION,
    default=None,
    help="Choose the points so that the drawing plans to this time on the device "
    "(5min, 300s; within 10 % under it) instead of --points.",
)
@click.option(
    "-d",
    "--device",
    default=None,
    metavar="NAME",
    help=f"The device --draw-time plans for, as plan's -d {_device_default()}.",
)
@click.option(
    "-c",
    "--config",
    "config_path",
    type=_Path(dir_okay=False, path_type=Path),
    help="Drawing configuration (TOML) --draw-time plans with, as plan's -c.",
)
@_verbosity
def portrait(
    photo: str,
    outdir: Path | None,
    variants: int,
    workers: int | None,
    no_stages: bool,
    camera: str | None,
    allow_no_face: bool,
    draw_time: float | None,
    device: str | None,
    config_path: Path | None,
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
    sizing = _draw_time_choice(draw_time, device, config_path, options)
    from ..output.outdir import check_output_folder

    outdir = _outdir_for(photo, camera, outdir)
    check_output_folder(outdir)  # before the work (a first run compiles kernels for minutes)
    quiet = _VERBOSITY["level"] == 0  # no progress display, no summary
    from .. import warm

    choices = warm.Choices(options["stippler"], options["solver"], options["uncross"])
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
                stippler=options["stippler"], solver=options["solver"], uncross=options["uncross"]
            )
        try:
            params = portrait_params(options).with_seed()
            params.validate()
            if cold and variants != 1:
                # compiled here once, before the variant workers fork (they inherit the kernels)
                _warm_kernels(choices, quiet)
            _portrait_run(
                photo,
                params,
                outdir,
                variants,
                workers,
                no_stages,
                quiet,
                camera,
                helper,
                require_face=not allow_no_face,
                sizing=sizing,
            )
        finally:
            if helper is not None:
                helper.close()


def _draw_time_choice(
    draw_time: float | None,
    device: str | None,
    config_path: Path | None,
    options: dict[str, Any],
) -> tuple[float, DrawingConfig] | None:
    """``--draw-time``'s seconds and the configuration it plans with (the portrait's own long
    side, as ``plan`` would draw it), checked before any work; None without it."""
    if draw_time is None:
        if device is not None or config_path is not None:
            raise click.UsageError("--device and --config are for --draw-time")
        return None
    source = click.get_current_context().get_parameter_source("points")
    if source is not None and source.name not in ("DEFAULT", "DEFAULT_MAP"):
        raise click.UsageError(
            "--draw-time chooses the number of points; give it or --points, not both"
        )
    from ..machine.request import DrawingRequest, request_config

    size = f"{options['size_mm']:g}mm"
    return draw_time, request_config(DrawingRequest(device=device, size=size), config_path)


def _outdir_for(photo: str | None, camera: str | None, outdir: Path | None) -> Path:
    """The output folder: ``outdir`` if given, else ``out/<photo stem>`` (``out/camera``)."""
    if outdir is not None:
        return outdir
    if camera is not None:
        return Path("out") / (Path(photo).stem if photo else "camera")
    assert photo is not None
    stem = photo.removeprefix("sample:") if photo.startswith("sample:") else Path(photo).stem
    return Path("out") / (stem or "portrait")


def _portrait_run(
    photo: str | None,
    params: PortraitParams,
    outdir: Path,
    variants: int,
    workers: int | None,
    no_stages: bool,
    quiet: bool,
    camera: str | None,
    helper: CurveWorker | None,
    *,
    require_face: bool,
    sizing: tuple[float, DrawingConfig] | None = None,
) -> None:
    assert photo is not None or camera is not None
    start = time.perf_counter()
    replaced_pick = _chosen_before(outdir)
    try:
        doc, result, written = _portrait_into(
            outdir,
            photo,
            camera,
            params,
            variants,
            workers,
            no_stages,
            quiet,
            helper,
            require_face=require_face,
            sizing=sizing,
        )
    except BaseException:
        if replaced_pick is not None and replaced_pick[1] is not None:
            replaced_pick[1].unlink(missing_ok=True)  # the pick was not replaced after all
        raise
    elapsed = time.perf_counter() - start
    if replaced_pick is not None:
        # the pick was ours to replace (chosen/ is an output), but it was the person's choice
        click.echo(f"note: this run replaced the variant chosen before; {replaced_pick[0]}")
    if variants != 1:
        _report_variants(doc, params, variants, outdir, elapsed)
        return
    if result.draw_time is not None:
        from ..drawtime import describe

        _say(describe(result.draw_time))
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


def _portrait_into(
    outdir: Path,
    photo: str | None,
    camera: str | None,
    params: PortraitParams,
    variants: int,
    workers: int | None,
    no_stages: bool,
    quiet: bool,
    helper: CurveWorker | None,
    *,
    require_face: bool,
    sizing: tuple[float, DrawingConfig] | None = None,
) -> tuple[Any, Any, Any]:
    """The run itself, into a staged folder swapped in for ``outdir``: the variants'
    document, or the portrait and the files written."""
    from ..output.outdir import staged_folder

    doc = result = written = None
    # every output goes into a sibling folder that replaces outdir only once all are written
    with staged_folder(outdir) as staging:
        source: str | Photo
        if camera is not None:
            source, photo = _camera_photo(camera, staging, outdir, params)
        else:
            assert photo is not None
            source = photo
            if not photo.startswith("sample:"):
                # the replay command in curve.json works from any folder
                photo = str(Path(photo).resolve())
        if variants != 1:
            doc = _portrait_variants(
                photo,
                source,
                params,
                variants,
                outdir,
                staging,
                workers,
                not no_stages,
                quiet,
                require_face=require_face,
                sizing=sizing,
            )
        else:
            result, written = _portrait_single(
                photo,
                source,
                params,
                outdir,
                staging,
                no_stages,
                quiet,
                helper,
                require_face=require_face,
                sizing=sizing,
            )
    return doc, result, written


def _chosen_before(outdir: Path) -> tuple[str, Path | None] | None:
    """How to make again the variant chosen in ``outdir`` (``pick``), which a run into it
    replaces: its recorded command, writing to a folder beside ``outdir`` (and the copy of
    its camera frame made for it, which the run replaces too); None if nothing was chosen."""
    import shlex

    from .._fileio import atomic_write, load_json, read_input

    chosen = outdir / "chosen" / "curve.json"
    try:
        if not chosen.exists():
            return None
        command = load_json(read_input(chosen, "curve"), str(chosen), what="curve.json")["command"]
    except (ChitrakarError, KeyError, TypeError):
        return None
    if not isinstance(command, list) or "-o" not in command[:-1] or len(command) < 3:
        return None
    again = [str(a) for a in command]
    again[again.index("-o") + 1] = str(outdir.parent / f"{outdir.name}-chosen-before")
    frame, kept = Path(again[2]), None
    if frame.is_file() and outdir.resolve() in frame.resolve().parents:
        # a camera frame kept in the folder: the new run writes its own over it
        kept = outdir.parent / f"{outdir.name}-chosen-before{frame.suffix}"
        data = read_input(frame, "photo")
        atomic_write(kept, lambda f: f.write(data))
        again[2] = str(kept.resolve())
    return f"it is made again, vertex for vertex, by: {shlex.join(again)}", kept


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
    # loaded here, from where it is until the swap (curve.json records where it will be)
    return load_image(shot, max_size=params.max_size), str((outdir / shot.name).resolve())


def _portrait_single(
    photo: str,
    source: str | Photo,
    params: PortraitParams,
    outdir: Path,
    staging: Path,
    no_stages: bool,
    quiet: bool,
    helper: CurveWorker | None,
    *,
    require_face: bool,
    sizing: tuple[float, DrawingConfig] | None = None,
) -> tuple[Portrait, list[Path]]:
    from ..curve import draw_curve
    from ..pipeline import STAGES, portrait_into_folder, prepare_portrait

    progress = _StageProgress(not quiet, len(STAGES) + 1)
    if helper is not None:
        helper.on_warm = lambda name: progress.note(f"compiling kernels: {name}")
    drawer: Any = helper or draw_curve
    draw_time = None
    try:
        if sizing is not None:
            from ..drawtime import minutes, size_to_time

            def tried(points: int, planned: float) -> None:
                progress.note(f"sizing: {points:,} points plan to {minutes(planned)}")

            sized = size_to_time(source, params, *sizing, require_face=require_face, on_try=tried)
            prepared, draw_time = sized.prepared, sized.as_dict()
            params = sized.portrait.params
            drawer = lambda *_: sized.portrait.curve  # noqa: E731  (drawn and planned already)
        else:
            prepared = prepare_portrait(
                source, params, on_stage=progress, require_face=require_face
            )
        result, written = portrait_into_folder(
            prepared,
            params,
            staging,
            command=lambda p: _replay(
                photo, p.params, outdir, p.curve.tour_info.kicks, require_face
            ),
            stages=not no_stages,
            drawer=drawer,
            on_stage=progress,
            draw_time=draw_time,
        )
    finally:
        progress.close()
    return result, [outdir / p.name for p in written]


def _replay(
    photo: str, params: PortraitParams, outdir: Path, kicks: int, require_face: bool
) -> list[str]:
    """The recorded command (:func:`chitrakar.params.replay_command`), which must also draw
    a photo without a face if this run did."""
    argv = replay_command(photo, params, outdir, kicks)
    return argv if require_face else [*argv, "--allow-no-face"]


def _face_text(face: FaceLikeness, digits: int, more: str) -> str:
    """``face likeness 0.591 by dlib's identity distance 0.456 (landmarks 0.047 eye
    distances, ...)``: the number and the measure it follows, as ``portrait`` and ``score``
    say it (``more`` ends the brackets)."""
    from ..output.score import RANKED_BY

    text = f"face likeness {face.value:.{digits}f} by {RANKED_BY[face.ranked_by][0]}"
    if face.identity is not None:
        text += f" {face.identity:.{digits}f}"
    return f"{text} (landmark error {face.landmark_error:.{digits}f} eye distances{more})"


def _likeness_text(result: Portrait) -> str:
    """The summary's likeness: the face as drawn, by dlib's identity distance (FaceMesh's
    landmarks where it cannot be measured), as ``score`` and the variants measure it."""
    face = result.face_likeness
    if face is None:
        score = result.tone_ssim.ssim if result.tone_ssim else float("nan")
        return f"no face found (tone likeness {score:.3f})"
    text = _face_text(face, 3, f", {result.params.pen_mm:g} mm pen")
    if result.skin is not None:
        text += (
            f", skin: 99 % within {result.skin.gap_p99:.3f}, longest straight "
            f"{result.skin.straight_max:.3f} face widths"
        )
    return text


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
    *,
    require_face: bool,
    sizing: tuple[float, DrawingConfig] | None = None,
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
            command_for=lambda p, folder: _replay(photo, p, outdir / folder.name, 0, require_face),
            require_face=require_face,
            draw_time=sizing,
        )
    finally:
        if bar is not None:
            bar.close()


def _report_variants(
    doc: dict[str, Any], params: PortraitParams, count: int, outdir: Path, elapsed: float
) -> None:
    from ..output.score import RANKED_BY
    from ..output.variants_file import variant_likeness, variant_ranked_by

    width = max((len(str(v.get("style") or "")) for v in doc["variants"]), default=0)
    for v in doc["variants"]:
        look = f"{v['style']:<{width}}  " if v.get("style") else ""  # files before the styles
        likeness = variant_likeness(v) or 0.0
        _say(
            f"  {v['index']:2d}  seed {v['seed']}  {look}likeness {likeness:.3f}  "
            f"length {v['length_px']:,.0f} px  {_scratch_text(v.get('scratch'), '  ')}"
            f"-> {outdir}/{v['dir']}/"
        )
    best = max(doc["variants"], key=lambda v: variant_likeness(v) or 0.0)
    by = RANKED_BY.get(str(variant_ranked_by(best)))
    points = doc["params"]["points"]
    if doc.get("draw_time"):
        from ..drawtime import describe

        _say(f"{describe(doc['draw_time'])}, for seed {doc['draw_time']['seed']}")
    _say(
        f"{count} variants, {points:,} vertices each, all simple, "
        f"{elapsed:.1f} s -> {outdir}/contact-sheet.png, variants.json "
        f"(highest likeness{'' if by is None else ' by ' + by[0]}: {best['index']}; "
        f"choose with: chitrakar pick {outdir} N)"
    )
    if doc.get("note"):
        click.echo(f"note: {doc['note']}")


@click.command()
@click.argument("outdir", type=_Path(file_okay=False, path_type=Path))
@click.argument("number", type=int)
@_verbosity
def pick(outdir: Path, number: int) -> None:
    """Choose variant NUMBER of OUTDIR as the one to draw.

    OUTDIR is made with --variants; the variant's files are copied to OUTDIR/chosen/ and
    the choice is recorded in OUTDIR/variants.json.
    """
    from .._fileio import open_input
    from ..errors import ParameterError
    from ..output.variants_file import pick_variant

    listed = outdir / "variants.json"
    if listed.exists() or listed.is_symlink():  # a pipe or device would hold the read
        open_input(listed, "state", error=ParameterError).close()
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
    """Score a curve's likeness: its face as drawn, and its tone.

    Reads CURVE_DIR/curve.json and CURVE_DIR/tone.png (both written by `portrait`); a
    folder made with --variants stands for its chosen variant, CURVE_DIR/chosen/ (as for
    plan and animate). The face score renders the line at the pen's width and finds the
    photo's FaceMesh landmarks again on it (needs the photo the curve was made from); the
    tone score is the SSIM of the blurred line against the blurred tone.
    """

    from PIL import Image

    from .._fileio import open_input
    from ..errors import InputImageError, ParameterError
    from ..output.render import read_tone_png
    from ..output.score import tone_ssim

    curve_dir = _scored_folder(curve_dir)
    read = _load_curve(curve_dir / "curve.json")
    doc, vertices, width, height = read.doc, read.vertices, read.width, read.height
    tone_path = curve_dir / "tone.png"
    made = "no such file (made by chitrakar portrait)"
    with open_input(tone_path, "photo", error=InputImageError, missing=made) as handle:
        try:
            with Image.open(handle) as header:  # the size, before any pixel is decoded
                size = header.size
            if size != (width, height):
                raise InputImageError(
                    f"{tone_path}: {size[0]} x {size[1]} px, but the curve was made on a "
                    f"{width} x {height} px tone: not this curve's tone.png"
                )
            handle.seek(0)
            tone_img, alpha = read_tone_png(handle)
        except (OSError, ValueError, SyntaxError) as exc:
            raise InputImageError(f"{tone_path}: not a readable tone image ({exc})") from None
    if sigma is not None and not 0 < sigma <= max(width, height):
        raise ParameterError(f"--sigma must be in (0, {max(width, height)}] px, got {sigma}")
    result = tone_ssim(vertices, tone_img, alpha, sigma_px=sigma)
    _say(
        f"{curve_dir}: tone SSIM {result.ssim:.4f}, correlation {result.correlation:.4f} "
        f"at blur sigma {result.sigma_px:.1f} px"
    )
    _say(f"{curve_dir}: {_face_score_text(doc, vertices, curve_dir)}")


def _scored_folder(folder: Path) -> Path:
    """The folder ``score`` reads for ``folder``: the one holding the curve.json it stands for
    (a variants folder's chosen/), or ``folder`` itself (whose reader says what is missing)."""
    from ..errors import InputImageError

    found = _folder_curve(folder)
    if found is not None:
        return found.parent
    if os.path.lexists(folder / "variants.json"):
        raise InputImageError(
            f"{folder} holds variants and none is chosen: choose one (chitrakar pick {folder} "
            f"N), or score one: chitrakar score {folder / 'variant-01'}"
        )
    return folder


def _source_of(doc: dict[str, Any], curve_dir: Path) -> str:
    """The photo a curve was made from: its recorded absolute path (or sample:NAME); for
    files from before that was recorded, its name beside the curve, else as written."""
    recorded = doc.get("source_path")
    if isinstance(recorded, str) and (recorded.startswith("sample:") or Path(recorded).is_file()):
        return recorded
    name = str(doc.get("source", ""))
    if name.startswith("sample:"):
        return name
    # moved with its folder (a camera frame kept beside the curve), or an older file
    beside = Path(curve_dir) / name
    if beside.is_file():
        return str(beside)
    return recorded if isinstance(recorded, str) and recorded else name


def _face_score_text(doc: dict[str, Any], vertices: Any, curve_dir: Path) -> str:
    """The face as drawn, scored again from the photo the curve was made from."""
    from ..errors import ChitrakarError
    from ..output.score import photo_face_likeness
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
            _source_of(doc, curve_dir),
            size=max(width, height),
            crop=None if box is None else tuple(box),
        )
    except ChitrakarError as error:
        return f"face likeness: not scored ({error.render(flag)})"
    if (photo.width, photo.height) != (width, height):
        return "face likeness: not scored (the photo is not the one this curve was made from)"
    face = photo_face_likeness(vertices, photo.rgb, pen_px=drawn.pen_px(width, height))
    if face is None:
        return "face likeness: no face found on the photo"
    return f"{_face_text(face, 4, '')} with a {pen_mm:g} mm pen on {size_mm:g} mm"
