"""The ``chitrakar`` command line: a thin layer that parses options and calls the pipeline."""

from __future__ import annotations

import gc
import os
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from .._version import __version__
from ..curve.records import DEFAULT_EFFORT
from ..errors import EXIT_USAGE, ChitrakarError
from ..params import replay_command
from ..person.importance import DEFAULT_BODY, DEFAULT_FEATURES

if TYPE_CHECKING:
    from ..curve.records import ScratchReport
    from ..output.portrait import Portrait
    from ..params import PortraitParams
    from ..photo.capture import Photo
    from ..warm import Choices
    from ..worker import CurveWorker


class _Seconds(click.ParamType):
    """A positive, finite number (click's FLOAT lets NaN and infinity through any range)."""

    name = "float"

    def convert(
        self, value: Any, param: click.Parameter | None, ctx: click.Context | None
    ) -> float:
        import math

        number = float(click.FLOAT.convert(value, param, ctx))
        if not (math.isfinite(number) and number > 0):
            self.fail(f"must be a positive finite number, got {value!r}", param, ctx)
        return number


SECONDS = _Seconds()


class _Path(click.Path):
    """``click.Path`` that refuses an empty value (``Path("")`` would be the current folder)."""

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        if isinstance(value, str) and not value.strip():
            self.fail("must not be empty", param, ctx)
        return super().convert(value, param, ctx)


def _not_empty(ctx: click.Context, param: click.Parameter, value: str | None) -> str | None:
    if value is not None and not value.strip():
        raise click.BadParameter("must not be empty", ctx=ctx, param=param)
    return value


class _StageProgress:
    """A tqdm bar over the pipeline stages, shown only on a terminal.

    While kernels compile (:meth:`note`, or a ``compiling ...`` stage) the bar is redrawn
    every second, so its clock shows that the long step is alive.
    """

    def __init__(self, enabled: bool, total: int) -> None:
        self._bar = None
        if enabled:
            from tqdm import tqdm

            self._bar = tqdm(total=total, unit="stage", leave=False, file=sys.stderr, disable=None)
        self._started = False
        self._closed = threading.Event()
        self._ticker: threading.Thread | None = None

    def _tick(self) -> None:
        while not self._closed.wait(1.0):
            if self._bar is not None:
                self._bar.refresh()

    def _keep_ticking(self) -> None:
        if self._bar is not None and self._ticker is None:
            self._ticker = threading.Thread(target=self._tick, name="progress", daemon=True)
            self._ticker.start()

    def __call__(self, name: str) -> None:
        if self._bar is None:
            return
        if self._started:
            self._bar.update(1)
        self._started = True
        self._bar.set_description(name)
        if name.startswith("compiling"):
            self._keep_ticking()

    def note(self, text: str) -> None:
        """Show ``text`` as the description without counting a stage."""
        if self._bar is not None:
            self._bar.set_description(text)
            self._keep_ticking()

    def close(self) -> None:
        self._closed.set()
        if self._ticker is not None:
            self._ticker.join()
        if self._bar is not None:
            self._bar.close()


#: How much the commands say: 0 with -q (only errors and the requested output), 1 by
#: default, 2 and more with -v.
_VERBOSITY = {"level": 1}


def _say(message: str, *, err: bool = False, level: int = 1) -> None:
    """Print ``message`` if the verbosity is at least ``level``."""
    if _VERBOSITY["level"] >= level:
        click.echo(message, err=err)


def _set_quiet(ctx: click.Context, param: click.Parameter, value: bool) -> None:
    if value:
        _VERBOSITY["level"] = 0


def _set_verbose(ctx: click.Context, param: click.Parameter, value: int) -> None:
    if value and _VERBOSITY["level"] > 0:
        _VERBOSITY["level"] = 1 + value


def _verbosity(command: Any) -> Any:
    """Add ``-q/--quiet`` and ``-v/--verbose`` to a command."""
    command = click.option(
        "-v",
        "--verbose",
        count=True,
        expose_value=False,
        callback=_set_verbose,
        help="Say more (details of what was done).",
    )(command)
    return click.option(
        "-q",
        "--quiet",
        is_flag=True,
        expose_value=False,
        is_eager=True,
        callback=_set_quiet,
        help="Print only errors (and the requested output).",
    )(command)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "-V", "--version", prog_name="chitrakar")
def cli() -> None:
    """Chitrakar: a face photo becomes a portrait drawn as one closed, non-crossing line.

    \b
    Exit status:
      0  done
      2  usage or input error (bad option, file, curve, script or configuration);
         nothing was sent to a robot
      3  robot, camera or network failure (unreachable, connection lost, protective
         or emergency stop, program aborted by the controller; a plotter's too)
      4  drawing interrupted by Ctrl-C, SIGTERM or SIGHUP (the robot or plotter was
         stopped, the pen lifted)
      130  other commands interrupted by Ctrl-C
      1  internal error (a bug: please report it)
    """
    _VERBOSITY["level"] = 1  # each command starts at the default (tests run many in a process)


@cli.command()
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


_TERMINATION = ("SIGTERM", "SIGHUP")


def _raise_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _ours() -> set[int]:
    """The termination signals that :func:`_interrupt_on_termination` handles now."""
    import signal

    return {
        getattr(signal, name)
        for name in _TERMINATION
        if hasattr(signal, name) and signal.getsignal(getattr(signal, name)) is _raise_interrupt
    }


def _block_before_fork() -> None:
    # a child forked with the handler would swallow a SIGTERM that arrives before it can
    # reset it (the handler only sets a flag): block them across the fork instead
    import signal

    if ours := _ours():
        signal.pthread_sigmask(signal.SIG_BLOCK, ours)


def _unblock_in_parent() -> None:
    import signal

    if ours := _ours():
        signal.pthread_sigmask(signal.SIG_UNBLOCK, ours)


def _default_termination_in_child() -> None:
    """After a fork: a child (the curve helper, a variant worker) told to stop just stops, at
    once, even inside C code, as it did before the parent turned the signals into Ctrl-C."""
    import signal

    if ours := _ours():
        for signum in ours:
            signal.signal(signum, signal.SIG_DFL)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, ours)  # one that came meanwhile: now


if hasattr(os, "register_at_fork"):
    os.register_at_fork(
        before=_block_before_fork,
        after_in_parent=_unblock_in_parent,
        after_in_child=_default_termination_in_child,
    )


@contextmanager
def _interrupt_on_termination() -> Iterator[None]:
    """SIGTERM and SIGHUP (``kill``, a closed terminal) end the block as Ctrl-C does, so that
    a run's staging folder and helpers are cleaned up and its output folder keeps what it
    had; the previous handlers are back afterwards."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield  # signals reach the main thread only
        return
    names = [name for name in _TERMINATION if hasattr(signal, name)]
    previous = {name: signal.signal(getattr(signal, name), _raise_interrupt) for name in names}
    try:
        yield
    finally:
        for name, handler in previous.items():
            signal.signal(getattr(signal, name), handler)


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
            command_for=lambda p, folder: replay_command(photo, p, outdir / folder.name, 0),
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


def _length_mm(value: str, flag: str) -> float:
    """A length option with a unit (``150mm``, ``6in``) in millimetres."""
    from ..drawing.config import ConfigError, parse_length

    text = str(value).strip()
    if text and (text[-1].isdigit() or text[-1] == "."):
        raise ChitrakarError(f"{flag} needs a unit, e.g. {text}mm")
    try:
        return parse_length(text, name=flag) * 1000.0
    except ConfigError as error:
        raise ChitrakarError(str(error)) from None


def _warm_kernels(choices: Choices, quiet: bool) -> float:
    """Compile (or load) the kernels of ``choices`` here, with a progress line; seconds taken."""
    from .. import warm

    progress = _StageProgress(not quiet, 4)
    try:
        report = warm.warm(choices, on_stage=lambda name: progress(f"compiling kernels: {name}"))
    finally:
        progress.close()
    return report.seconds


@cli.command()
@click.option(
    "--host",
    default="127.0.0.1",
    show_default=True,
    callback=_not_empty,
    help="Address to listen on; any other than loopback needs the access token.",
)
@click.option(
    "--port",
    type=click.IntRange(0, 65535),
    default=8000,
    show_default=True,
    help="Port; 0: a free one (the address printed names it).",
)
@click.option(
    "--data",
    "data_dir",
    type=_Path(file_okay=False, path_type=Path),
    default=None,
    help="Where jobs are kept [default: ~/.local/share/chitrakar].",
)
@click.option(
    "-c",
    "--config",
    "config_path",
    type=_Path(dir_okay=False, path_type=Path),
    help="Drawing configuration; its [robot] host enables 'Send to robot'.",
)
@click.option(
    "--token",
    envvar="CHITRAKAR_TOKEN",
    default=None,
    help="Access token for /api [default: made up and printed for a non-local --host].",
)
@click.option(
    "--camera",
    default=None,
    metavar="CAMERA",
    help="Camera for 'Take photo': snapshot/MJPEG/RTSP URL or device index.",
)
@click.option(
    "--max-jobs",
    type=click.IntRange(min=1),
    default=None,
    help="Portraits made at once [default: one per core].",
)
@_verbosity
def serve(
    host: str,
    port: int,
    data_dir: Path | None,
    config_path: Path | None,
    token: str | None,
    camera: str | None,
    max_jobs: int | None,
) -> None:
    """Run Chitrakar Studio, the web app: photo in, choose a curve, preview, download or draw.

    Prints the address to open (with the access token in it for a non-local --host) and
    serves until Ctrl-C, which also stops any drawing under way.
    """
    from ..web import serve as serve_studio

    gc.enable()  # a long-running server (see main)
    serve_studio(
        host,
        port,
        data_dir,
        config_path=config_path,
        token=token,
        camera=camera,
        max_jobs=max_jobs,
        echo=click.echo,
    )


@cli.command("warm")
@click.option(
    "-a",
    "--all",
    "every",
    is_flag=True,
    help="Also the kernels of --solver lk and --uncross raster (about 20 s more).",
)
@click.option("-q", "--quiet", is_flag=True, help="Print nothing unless something fails.")
def warm_command(every: bool, quiet: bool) -> None:
    """Compile the curve stages' kernels now, so that the first portrait starts at once.

    Once per install (make install runs it; an upgrade of chitrakar, numba or Python
    compiles again); later runs load the kernels from the cache,
    $XDG_CACHE_HOME/chitrakar/numba (~/.cache/chitrakar/numba) unless NUMBA_CACHE_DIR is set.
    """
    from .. import warm

    kinds = warm.ALL_CHOICES if every else (warm.Choices(),)
    stamps = warm.stamp_dir()
    cache = f"cache: {stamps.parent}" if stamps is not None else "no writable cache directory"
    # without a stamp directory nothing can be told: all of it may compile
    missing = {k: warm.cold_components(k) for k in kinds}
    cold = sorted({c for k, m in missing.items() for c in (k.components() if m is None else m)})
    if not cold:
        if not quiet:
            click.echo(f"kernels already compiled ({cache})")
        return
    if not quiet:
        click.echo(warm.announcement(tuple(cold)), err=True)
    seconds = sum(_warm_kernels(k, quiet) for k in kinds)
    if not quiet:
        click.echo(f"kernels compiled in {seconds:.1f} s ({cache})")


@cli.command()
@click.argument("camera_spec", metavar="CAMERA")
@click.option(
    "-o",
    "--out",
    "out_path",
    type=_Path(dir_okay=False, path_type=Path),
    default=Path("photo.jpg"),
    show_default=True,
    help="Where to save the frame.",
)
@click.option("--timeout", type=SECONDS, default=5.0, show_default=True, help="Seconds to wait.")
@click.option(
    "--warmup",
    type=int,
    default=0,
    show_default=True,
    help="Frames to skip first (auto-exposure of streams and webcams).",
)
@_verbosity
def capture(camera_spec: str, out_path: Path, timeout: float, warmup: int) -> None:
    """Save one frame from CAMERA: an HTTP(S) snapshot URL (e.g. a Foscam CGI snapPicture2),
    an MJPEG or RTSP stream URL, or a local device index (0, 1, ...).

    Credentials: in the URL, or CHITRAKAR_CAMERA_USER / CHITRAKAR_CAMERA_PASSWORD; they are
    never printed.
    """
    from ..photo.camera import redact, save_frame

    saved = save_frame(camera_spec, out_path, timeout=timeout, warmup_frames=warmup)
    _say(f"frame from {redact(camera_spec)} -> {saved}")


@cli.command()
@click.argument("photo", metavar="PHOTO")
@click.option(
    "-o",
    "--out",
    "out_path",
    type=_Path(dir_okay=False, path_type=Path),
    default=None,
    help="Annotated picture [default: <photo stem>-people.png].",
)
@click.option("--max-size", type=int, default=1000, show_default=True)
@_verbosity
def people(photo: str, out_path: Path | None, max_size: int) -> None:
    """List the people in PHOTO, numbered from the left, and mark them on a picture.

    A person is a region the segmentation model finds, or a face the face detectors find
    outside every region (the model often misses a person in a scene; the portrait then
    grows a head-and-shoulders region from the face). The number is what
    `portrait --person K` takes; the default choice is marked.
    """
    from .._fileio import atomic_write
    from ..person.face import find_all_faces
    from ..person.segment import choose_person, find_sitters, get_segmenter
    from ..photo.capture import load_image

    image = load_image(photo, max_size=max_size)
    faces = [f.box for f in find_all_faces(image.rgb)]
    found, _ = find_sitters(get_segmenter("mediapipe")(image.rgb), faces=faces)
    if not found:
        raise ChitrakarError(f"{photo}: no person and no face found")
    default = choose_person(found, image.rgb.shape[:2], None)
    for p in found:
        mark = "  (default)" if p is default else ""
        if p.has_region:
            face_text = "a face" if p.face else "no face found"
            _say(f"  {p.index}: box {p.box}, {p.area:.0%} of the photo, {face_text}{mark}")
        else:
            _say(f"  {p.index}: a face at {p.box}, no person region found{mark}")
    target = out_path or Path(f"{Path(photo.removeprefix('sample:')).stem}-people.png")
    picture = _annotate_people(image.rgb, found, default.index)
    atomic_write(target, lambda f: picture.save(f, format="PNG"))
    regions = sum(p.has_region for p in found)
    _say(
        f"{len(found)} person(s) ({regions} region(s), {len(found) - regions} face(s) only, "
        f"{len(faces)} face(s) in all) -> {target}"
    )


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


@cli.command()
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


@cli.command()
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
    from ..output.export import curve_geometry
    from ..output.render import read_tone_png
    from ..output.score import likeness

    doc = _load_curve(curve_dir / "curve.json")
    vertices, width, height = curve_geometry(doc, str(curve_dir / "curve.json"))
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


def _load_curve(path: Path) -> dict[str, Any]:
    import json

    from ..errors import InputImageError

    label = _curve_label(path)
    try:
        text = sys.stdin.read() if str(path) == "-" else Path(path).read_text()
        doc = json.loads(text)
    except FileNotFoundError:
        raise InputImageError(f"{label}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputImageError(f"{label}: not a readable curve.json ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != "chitrakar-curve":
        raise InputImageError(f"{label}: not a chitrakar curve file (format chitrakar-curve)")
    return doc


def _curve_label(path: Path) -> str:
    """How messages name a curve file (``-``: standard input)."""
    return "standard input" if str(path) == "-" else str(path)


def _check_writable(target: Path) -> None:
    """Before the work: ``target`` (a file) can be written, or a one-line error."""
    from .._fileio import check_writable_dir

    if target.is_dir():
        raise ChitrakarError(f"{target}: is a folder; give a file name")
    check_writable_dir(target.parent)


def _write_text(path: Path, text: str) -> None:
    from .._fileio import atomic_write

    atomic_write(path, lambda f: f.write(text.encode("ascii", errors="strict")))


def _minutes(seconds: float) -> str:
    return f"{seconds / 60:.1f} min" if seconds >= 60 else f"{seconds:.1f} s"


#: The device a plotter format is drawn with when no --device is given (the packaged UR5
#: draws URScript): A4 portrait on the machine people use that format with.
FORMAT_DEVICES = {"urscript": "ur5", "svg": "axidraw-v3", "gcode": "grbl-servo", "hpgl": "hp7475a"}
SUFFIXES = {"urscript": ".script", "svg": ".svg", "gcode": ".gcode", "hpgl": ".hpgl"}


@cli.command()
@click.argument("curve", type=_Path(dir_okay=False, allow_dash=True, path_type=Path))
@click.option(
    "-c",
    "--config",
    "config_path",
    type=_Path(dir_okay=False, path_type=Path),
    help="TOML file overriding the packaged device / paper / sheet / motion defaults.",
)
@click.option(
    "-o",
    "--out",
    "out_path",
    type=_Path(dir_okay=False, allow_dash=True, path_type=Path),
    help="Output file, '-' for standard output [default: draw.script, draw.svg, ...].",
)
@click.option(
    "-f",
    "--format",
    "fmt",
    type=click.Choice(list(SUFFIXES)),
    default=None,
    help="Robot program or plotter format [default: the device's first].",
)
@click.option(
    "-d",
    "--device",
    default=None,
    metavar="NAME",
    help="The machine that draws: ur5, axidraw-v3, axidraw-v3-a3, axidraw-se-a3, grbl-servo, "
    "grbl-z, hp7475a [default: [device] name; for svg / gcode / hpgl: axidraw-v3 / "
    "grbl-servo / hp7475a].",
)
@click.option(
    "-p",
    "--paper",
    default=None,
    help="Paper: a4, a3, letter, ... or WxH with a unit (300x200mm) [default: A4 for a "
    "plotter, the robot's sheet].",
)
@click.option(
    "--orientation",
    type=click.Choice(["portrait", "landscape"]),
    default=None,
    help="Paper orientation [default: portrait; WxH as written].",
)
@click.option("-m", "--margin", default=None, help="Margin inside the paper, e.g. 20mm.")
@click.option(
    "--gcode-profile",
    default=None,
    help="G-code dialect (grbl_servo, grbl_z, or one from --gcode-config) [default: the device's].",
)
@click.option(
    "--gcode-config",
    type=_Path(dir_okay=False, path_type=Path),
    help="G-code profile file with more dialects (vpype-gcode's format).",
)
@click.option("-s", "--size", default=None, help="Long side of the drawing, with a unit: 150mm.")
@click.option("--dry-run", is_flag=True, help="URScript that draws with the pen lifted by pen_up.")
@_verbosity
def plan(
    curve: Path,
    config_path: Path | None,
    out_path: Path | None,
    fmt: str | None,
    device: str | None,
    paper: str | None,
    orientation: str | None,
    margin: str | None,
    gcode_profile: str | None,
    gcode_config: Path | None,
    size: str | None,
    dry_run: bool,
) -> None:
    """Plan how to draw CURVE (a curve.json, '-' for standard input): robot program or plotter
    file, and the time the device takes.

    Places the curve on the sheet or paper (never cropping: a drawing that does not fit is
    an error), simplifies it without creating a crossing, plans trapezoidal motion with
    look-ahead at the device's own limits, and writes URScript for the UR5 (every pose
    checked reachable, split into programs the controller accepts) or an SVG (mm) / G-code
    (each segment's feed from the plan) / HPGL file.
    """

    from ..drawing.config import load_config
    from ..drawing.job import plan_drawing
    from ..output.export import curve_geometry

    doc = _load_curve(curve)
    vertices, width, height = curve_geometry(doc, _curve_label(curve))
    overrides: dict[str, dict[str, str]] = {
        "drawing": {k: v for k, v in (("size", size), ("margin", margin)) if v},
        "paper": {k: v for k, v in (("size", paper), ("orientation", orientation)) if v},
    }
    configured = load_config(config_path).device.name
    if device is None and configured == "ur5" and fmt not in (None, "urscript"):
        device = FORMAT_DEVICES[fmt]  # the packaged robot does not draw a plotter file
    config = load_config(config_path, device={"name": device or configured}, **overrides)
    fmt = fmt or config.device.formats[0]
    if fmt not in config.device.formats:
        raise ChitrakarError(
            f"the {config.device.label} takes {', '.join(config.device.formats)}, not {fmt}"
        )
    if dry_run and fmt != "urscript":
        raise ChitrakarError("--dry-run plans a URScript with the pen lifted; it is for the robot")
    # before the work: the output file ('-': standard output) and the G-code profile
    target = out_path or Path(f"draw{SUFFIXES[fmt]}")
    to_stdout = str(target) == "-"
    if not to_stdout:
        _check_writable(target)
    if gcode_config is not None:
        _check_gcode_config(gcode_config)
    if fmt == "gcode":
        from ..drawing.plotter import gcode_profile_table

        gcode_profile_table(gcode_profile or config.device.gcode_profile, gcode_config)
    job = plan_drawing(
        vertices,
        width,
        height,
        config,
        dry_run=dry_run,
        check_reach=fmt == "urscript",
    )
    from ..drawing.plotter import drawing_file

    text = drawing_file(job, config, fmt, gcode_profile=gcode_profile, gcode_config=gcode_config)
    if to_stdout:
        sys.stdout.write(text)
        sys.stdout.flush()
        where = "standard output"
    else:
        _write_text(target, text)
        where = str(target)
    info = job.summary()
    if config.device.is_plotter:
        d = config.device
        _say(
            f"{d.label}, {config.paper.label}: path {info['path_length_m']:.2f} m, "
            f"{info['moves']:,} moves, planned {_minutes(info['planned_s'])} "
            f"(look-ahead at {d.speed * 1000:g} mm/s, {d.acceleration * 1000:g} mm/s^2, "
            f"junction deviation {d.cornering * 1000:g} mm, with pen lifts and travel"
            f"{'; G-code feed per segment from this plan' if fmt == 'gcode' else ''}; "
            f"stop-and-go would take {_minutes(info['stop_and_go_s'])}) -> {where}",
            err=to_stdout,
        )
    else:
        _say(
            f"path {info['path_length_m']:.2f} m, {info['moves']:,} moves"
            f"{f' in {len(job.programs)} programs' if fmt == 'urscript' else ''}, "
            f"planned {_minutes(info['planned_s'])} (stop-and-go would take "
            f"{_minutes(info['stop_and_go_s'])}, {info['drawing_s'] / info['stop_and_go_s']:.0%}; "
            f"no motion that follows the line is faster than {_minutes(info['line_bound_s'])}); "
            f"IK: {info['ik_branch']} -> {where}",
            err=to_stdout,
        )
    _say(
        f"drawing {job.placement.scale * 1000:.4f} mm per px, centred at "
        f"({job.placement.centre[0] * 1000:.1f}, {job.placement.centre[1] * 1000:.1f}) mm; "
        f"{info['merged_vertices']} vertices merged, {info['simplified_vertices']} simplified",
        err=True,
        level=2,
    )


@cli.command()
@click.argument("script", type=_Path(dir_okay=False, path_type=Path))
@click.option(
    "-c",
    "--config",
    "config_path",
    type=_Path(dir_okay=False, path_type=Path),
    help="The configuration the script was planned with.",
)
@_verbosity
def check(script: Path, config_path: Path | None) -> None:
    """Statically check a URScript file against the configuration it will be sent with.

    \b
    The checks `send` also applies before anything moves:
    - structure: def ... end programs of only the statements we emit, ASCII, finite numbers;
    - set_tcp equal to [tool] tcp, every pose with the configured orientation;
    - the first program starts with movej, at most motion.joint_speed (a UR5 joint's
      180 deg/s at most) and 1.4 rad/s^2, to the joints that put the pen tip on the
      approach pose (forward kinematics);
    - every program starts pen_up above the paper, touches down straight, draws on the
      paper (or all pen_up above it: a dry run) and ends by lifting the pen straight up;
      a session's resume program may first lift the pen by pen_up where the arm stands
      (no movej), and its lift-only program is accepted only on its own;
    - tool speeds and accelerations within motion.speed / travel_speed / approach_speed /
      acceleration (+0.1 %), blends within motion.blend and 0.45 x the shorter segment,
      never overlapping; every pose inside the sheet box; at most robot.max_moves moves;
    - every pose reachable by the UR5 on the movej's IK branch, away from singularities,
      joints below 180 deg/s at the commanded speeds.
    """
    from ..drawing.config import load_config
    from ..drawing.urscript import inspect_script

    text = _read_script(script)
    report = inspect_script(text, load_config(config_path))
    problems = report.problems
    if problems:
        for problem in problems[:20]:
            click.echo(f"{script}: {problem}", err=True)
        more = " (first 20 shown)" if len(problems) > 20 else ""
        raise ChitrakarError(f"{script}: {len(problems)} problem(s){more}")
    _say(f"{script}: ok ({report.programs} programs)")


def _regular_file(path: Path) -> None:
    """Refuse what is not a regular file (reading a FIFO would wait for a writer)."""
    from ..errors import InputImageError

    if not path.exists():
        raise InputImageError(f"{path}: no such file")
    if not path.is_file():
        raise InputImageError(f"{path}: not a regular file (a folder, pipe or device)")


def _read_script(path: Path) -> str:
    """A URScript file's text (non-ASCII bytes as U+FFFD, for the check to report), refusing
    what is not a regular file (reading a FIFO would wait for a writer)."""
    from ..errors import InputImageError

    _regular_file(path)
    try:
        return path.read_bytes().decode("ascii", errors="replace")
    except OSError as exc:
        raise InputImageError(f"{path}: cannot read ({exc.strerror or exc})") from None


#: The keys of a ``[gwrite.NAME]`` G-code profile that must be text.
_GCODE_TEXT_KEYS = frozenset(
    ("document_start", "segment_first", "segment", "line_end", "document_end", "unit", "info")
)


def _check_gcode_config(path: Path) -> None:
    """Before the work: ``--gcode-config`` is a readable TOML file of ``[gwrite.NAME]`` tables."""
    from ..drawing.config import read_toml
    from ..errors import ConfigError

    data = read_toml(path, f"--gcode-config {path}")
    profiles = data.get("gwrite")
    if not isinstance(profiles, dict) or not profiles:
        raise ConfigError(f"--gcode-config {path}: holds no [gwrite.NAME] profile")
    for name, profile in profiles.items():
        # the templates (and unit, info) are text; vpype-gcode's other settings, such as the
        # packaged profiles' vertical_flip, may be true/false or numbers
        if not isinstance(profile, dict) or not all(
            isinstance(v, str) if k in _GCODE_TEXT_KEYS else isinstance(v, (str, bool, int, float))
            for k, v in profile.items()
        ):
            raise ConfigError(
                f"--gcode-config {path}: [gwrite.{name}] must be a table of text templates"
            )


def split_programs(text: str) -> list[str]:
    """The ``def ... end`` programs of a script file, in order."""
    programs: list[str] = []
    current: list[str] = []
    for line in text.splitlines():
        if line.startswith("def "):
            current = [line]
        elif current:
            current.append(line)
            if line.strip() == "end":
                programs.append("\n".join(current) + "\n")
                current = []
    return programs


@cli.command()
@click.argument("script", type=_Path(dir_okay=False, path_type=Path))
@click.option("--host", default=None, help="Robot controller address [default: robot.host].")
@click.option(
    "--port",
    type=click.IntRange(1, 65535),
    default=None,
    help="Secondary interface port [default: robot.port, 30002].",
)
@click.option(
    "--dashboard-port",
    type=click.IntRange(1, 65535),
    default=None,
    help="Dashboard server port [default: robot.dashboard_port, 29999].",
)
@click.option(
    "-c",
    "--config",
    "config_path",
    type=_Path(dir_okay=False, path_type=Path),
    help="The configuration the script was planned with.",
)
@click.option(
    "--dry-run",
    is_flag=True,
    help="Refuse unless every pose of the script is at least pen_up above the paper.",
)
@click.option(
    "--poll-interval",
    type=SECONDS,
    default=0.2,
    show_default=True,
    help="Seconds between dashboard status polls.",
)
@click.option(
    "--resume",
    is_flag=True,
    help="Continue the drawing from its last acknowledged vertex (see --state): the pen is "
    "lifted, moved above that vertex and lowered there.",
)
@click.option(
    "--state",
    "state_file",
    type=_Path(dir_okay=False, path_type=Path),
    default=None,
    help="The session's state file [default: SCRIPT.session.json beside the script].",
)
@_verbosity
def send(
    script: Path,
    host: str | None,
    port: int | None,
    dashboard_port: int | None,
    config_path: Path | None,
    dry_run: bool,
    poll_interval: float,
    resume: bool,
    state_file: Path | None,
) -> None:
    """Send a planned URScript file to the robot and wait until it has drawn it.

    Before anything moves, the script must pass every check of `chitrakar check` against
    the configuration given (the one it was planned with), and the robot must be in a
    normal safety state with no program running; --dry-run also requires every pose to be
    at least pen_up above the paper (decided from the poses, not from comments). Each
    program is sent over the secondary interface (port 30002) and watched on the dashboard
    server (port 29999). The drawing is a session: after every program (and as the arm is
    seen to reach them) its last acknowledged vertex is recorded in the state file. Ctrl-Z
    pauses the program (dashboard pause) and plays it again; Ctrl-C, SIGTERM and SIGHUP stop
    the robot and lift the pen where it stands (exit status 4); then `send --resume`
    continues from the last acknowledged vertex (its programs checked as well). A lost
    connection reconnects to stop it, and says so if that failed. After a protective stop
    nothing is resumed automatically.
    """
    from ..drawing.config import load_config
    from ..drawing.urscript import inspect_script

    config = load_config(config_path)
    text = _read_script(script)
    checked = inspect_script(text, config)
    if checked.problems:
        raise ChitrakarError(
            f"{script}: fails its check ({checked.problems[0]}); run chitrakar check"
        )
    if dry_run and not checked.pen_up_only(config):
        raise ChitrakarError(
            f"{script}: not a dry run: line {checked.lowest_line} puts the pen "
            f"{checked.lowest * 1000:.1f} mm above the paper (a dry run stays "
            f"{config.motion.pen_up * 1000:g} mm above it); plan it with --dry-run"
        )
    programs = split_programs(text)
    host = host or config.robot.host
    if not host:
        raise ChitrakarError("no robot host: give --host or set [robot] host in the config")
    if resume and checked.pen_up_only(config):
        raise ChitrakarError("a dry run is not resumed: send it again from the start")
    expected = [_planned_seconds(p) for p in programs]
    _say(
        f"{'resuming' if resume else 'sending'} {len(programs)} programs to {host} "
        f"(planned {_minutes(sum(expected))})"
    )
    report, state = _send_session(
        script, text, programs, host, config, expected, resume, state_file,
        port=config.robot.port if port is None else port,
        dashboard_port=config.robot.dashboard_port if dashboard_port is None else dashboard_port,
        poll_interval=poll_interval,
    )  # fmt: skip
    where = f"vertex {state.acknowledged:,} of {state.vertices:,}"
    try:
        _say(
            f"done: {report.completed}/{report.programs} programs in "
            f"{_minutes(report.seconds)} ({where})"
        )
    except OSError:
        pass  # the terminal has gone; the drawing is done


#: Signals that stop a drawing: Ctrl-C, ``kill``, and a closed terminal or SSH session.
STOP_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")


def _catch_ctrl_z(callback: Any) -> Any:
    """Make Ctrl-Z (SIGTSTP) call ``callback()`` instead of suspending the process; returns
    what :func:`_restore_ctrl_z` needs (nothing to do where there is no SIGTSTP: Windows)."""
    import signal

    if not hasattr(signal, "SIGTSTP"):
        return None
    return signal.signal(signal.SIGTSTP, lambda signum, frame: callback())


def _restore_ctrl_z(previous: Any) -> None:
    import signal

    if hasattr(signal, "SIGTSTP"):
        signal.signal(signal.SIGTSTP, signal.SIG_DFL if previous is None else previous)


def _send_session(
    script: Path,
    text: str,
    programs: list[str],
    host: str,
    config: Any,
    expected: list[float],
    resume: bool,
    state_file: Path | None,
    **ports: Any,
) -> Any:
    """Run :func:`chitrakar.session.draw_session` with a progress bar over the moves,
    Ctrl-Z as pause / play, and any of STOP_SIGNALS as stop (the robot first, then the pen
    lifted where it stands).

    Raises
    ------
    DrawingInterrupted
        After a signal, once the robot was stopped (exit status 4).
    """
    import signal
    import threading

    from ..errors import DrawingInterrupted
    from ..robot import session

    control = session.SessionControl()
    caught: list[str] = []

    def on_signal(signum: int, frame: object) -> None:
        caught.append(signal.Signals(signum).name)
        control.stop()  # send_programs notices within 50 ms and sends stop

    bar = None
    if _VERBOSITY["level"] > 0:
        from tqdm import tqdm

        bar = tqdm(unit="move", file=sys.stderr, disable=None, leave=False)

    def progress(p: Any) -> None:
        if bar is None:
            return
        try:
            bar.total, bar.n = p.moves, p.move
            paused = " (paused: Ctrl-Z plays)" if control.paused else ""
            bar.set_description(
                f"program {p.program + 1}/{p.programs}, ~{_minutes(p.left)} left{paused}"
            )
            bar.refresh()
        except OSError:
            pass  # no terminal any more (SIGHUP): keep drawing until the signal stops it

    previous: dict[int, Any] = {}
    ctrl_z = None
    if threading.current_thread() is threading.main_thread():
        for name in STOP_SIGNALS:
            number = getattr(signal, name, None)
            if number is not None:
                previous[number] = signal.signal(number, on_signal)
        ctrl_z = _catch_ctrl_z(control.toggle)
    try:
        report, state = session.draw_session(
            programs,
            text,
            host,
            config,
            state_file=state_file or session.state_path(script),
            resume=resume,
            expected_seconds=expected,
            control=control,
            on_progress=progress,
            **ports,
        )
    finally:
        if threading.current_thread() is threading.main_thread():
            _restore_ctrl_z(ctrl_z)
        for number, handler in previous.items():
            signal.signal(number, handler)
        if bar is not None:
            try:
                bar.close()
            except OSError:
                pass
    if report.stopped:
        what = caught[0] if caught else "a stop request"
        if report.programs:
            sent = (
                f"at program {report.programs}/{len(programs)}, {report.completed} completed; "
                f"the robot was stopped and the pen lifted at vertex {state.acknowledged:,} of "
                f"{state.vertices:,}; continue with: chitrakar send {script} --resume"
            )
        else:
            sent = "before any program was sent"
        raise DrawingInterrupted(f"drawing interrupted by {what} {sent}")
    return report, state


def _planned_seconds(program: str) -> float:
    """Planned time of a program: the emitter's ``# planned N s`` line, else a rough upper
    bound from the per-move speeds (scripts from elsewhere or older versions)."""
    import re

    import numpy as np

    stated = re.search(r"^\s*# planned ([0-9.]+) s$", program, re.MULTILINE)
    if stated:
        return float(stated.group(1))
    moves = re.findall(r"move[pl]\(p\[([^\]]+)\][^v]*v=([0-9.eE+-]+)", program)
    if len(moves) < 2:
        return 0.0
    pts = np.array([[float(x) for x in m[0].split(",")[:3]] for m in moves])
    speeds = np.array([float(m[1]) for m in moves[1:]])
    return float((np.linalg.norm(np.diff(pts, axis=0), axis=1) / np.maximum(speeds, 1e-3)).sum())


@cli.command()
@click.argument("gcode", type=_Path(dir_okay=False, allow_dash=True, path_type=Path))
@click.option(
    "--port",
    "serial_port",
    required=True,
    help="The plotter's serial port: /dev/ttyUSB0, /dev/ttyACM0, COM3...",
)
@click.option("--baud", type=int, default=115_200, show_default=True, help="Baud rate.")
@click.option(
    "--gcode-profile",
    default="grbl_servo",
    show_default=True,
    help="The dialect the file was written in: its pen-up command is sent after a stop.",
)
@click.option(
    "--gcode-config",
    type=_Path(dir_okay=False, path_type=Path),
    help="G-code profile file with more dialects.",
)
@click.option(
    "--timeout", type=SECONDS, default=5.0, show_default=True, help="Seconds to wait for answers."
)
@_verbosity
def plot(
    gcode: Path,
    serial_port: str,
    baud: int,
    gcode_profile: str,
    gcode_config: Path | None,
    timeout: float,
) -> None:
    """Draw a G-code file (from `plan -f gcode`; '-' for standard input) on a GRBL plotter.

    Streams it over the serial port with GRBL's character-counting protocol and shows the
    progress. Ctrl-Z holds the feed (and resumes it); Ctrl-C, SIGTERM and SIGHUP (exit
    status 4), or an error answer or alarm from GRBL (exit status 3), stop: feed hold, soft
    reset once the machine is at rest, and the pen lifted.
    """

    from ..drawing import plotter
    from ..robot.grbl import GrblPort, PlotControl, gcode_lines, stream_gcode

    from_stdin = str(gcode) == "-"
    if not from_stdin:
        _regular_file(gcode)
    try:
        text = sys.stdin.read() if from_stdin else gcode.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ChitrakarError(f"{gcode}: cannot read ({exc})") from None
    lines = gcode_lines(text)
    if not lines:
        raise ChitrakarError(f"{gcode}: no G-code in it")
    if gcode_config is not None:
        _check_gcode_config(gcode_config)
    pen_up = plotter.pen_up_lines(gcode_profile, gcode_config)
    control = PlotControl()
    port = GrblPort(serial_port, baudrate=baud, timeout=timeout)
    bar = None
    if _VERBOSITY["level"] > 0:
        from tqdm import tqdm

        bar = tqdm(total=len(lines), unit="line", file=sys.stderr, disable=None, leave=False)

    def progress(done: int, total: int, status: Any) -> None:
        if bar is not None:
            try:
                bar.n = done
                bar.set_description("held (Ctrl-Z resumes)" if control.paused else "drawing")
                bar.refresh()
            except OSError:
                pass  # no terminal any more (SIGHUP): the signal stops the drawing

    import signal
    import threading

    from ..errors import DrawingInterrupted

    caught: list[str] = []

    def on_signal(signum: int, frame: object) -> None:
        caught.append(signal.Signals(signum).name)
        control.stop()  # feed hold, reset at rest, pen up: then stream_gcode returns

    previous: dict[int, Any] = {}
    ctrl_z = None
    if threading.current_thread() is threading.main_thread():
        for name in STOP_SIGNALS:
            number = getattr(signal, name, None)
            if number is not None:
                previous[number] = signal.signal(number, on_signal)
        ctrl_z = _catch_ctrl_z(control.toggle)
    try:
        report = stream_gcode(port, lines, pen_up=pen_up, control=control, on_progress=progress)
    finally:
        if threading.current_thread() is threading.main_thread():
            _restore_ctrl_z(ctrl_z)
        for number, handler in previous.items():
            signal.signal(number, handler)
        port.close()
        if bar is not None:
            try:
                bar.close()
            except OSError:
                pass
    if report.stopped:
        raise DrawingInterrupted(
            f"drawing interrupted by {caught[0] if caught else 'a stop request'} after "
            f"{report.acknowledged:,} of {report.lines:,} lines; the plotter was stopped and "
            "the pen lifted"
        )
    try:
        _say(f"done: {report.acknowledged:,} lines in {_minutes(report.seconds)} on {serial_port}")
    except OSError:
        pass  # the terminal has gone; the drawing is done


@cli.command("timing-study")
@click.option(
    "-o",
    "--out",
    "outdir",
    type=_Path(file_okay=False, path_type=Path),
    default=Path("out/timing-study"),
    show_default=True,
    help="Output directory.",
)
@click.option(
    "-c",
    "--config",
    "config_path",
    type=_Path(dir_okay=False, path_type=Path),
    help="Motion limits to study [default: the packaged ones].",
)
@click.option(
    "-d",
    "--device",
    default=None,
    metavar="NAME",
    help="Study this device's limits (ur5, axidraw-v3, grbl-servo, hp7475a, ...) "
    "[default: [device] name].",
)
@_verbosity
def timing_study(outdir: Path, config_path: Path | None, device: str | None) -> None:
    """Reproduce the paper's drawing-time analysis with our planner (plot + JSON), for the
    UR5 or a plotter's own limits."""
    import json

    from .._fileio import atomic_write
    from ..drawing.config import load_config
    from ..study import run_study, study_figure

    config = load_config(config_path, device={"name": device} if device else {})
    result = run_study(
        config, on_step=lambda n: _say(f"portrait with {n:,} points", err=True, level=2)
    )
    png = study_figure(result)
    atomic_write(outdir / "timing-study.png", lambda f: f.write(png))
    doc = json.dumps(result.to_json(), indent=1)
    atomic_write(outdir / "timing-study.json", lambda f: f.write(doc.encode()))
    m, c = result.point_fits["planned"]
    ms, cs = result.point_fits["stop_and_go"]
    _say(
        f"{result.device}: 10,000 points at <= 10 mm strokes: planned {m * 10000 + c:.1f} min, "
        "stop-and-go "
        f"{ms * 10000 + cs:.1f} min (paper: 27 min, UR5) -> {outdir}/timing-study.png, "
        "timing-study.json"
    )


def main(argv: list[str] | None = None) -> None:
    """Entry point: runs the CLI, turning every user error into one line and exit status 2.

    ``argv=None`` means this is the process's command (the console script). A command is
    short-lived and makes little cyclic garbage (a portrait run: about a thousand objects),
    while numba and scipy create some 120,000 long-lived objects at import that every pass
    of the cyclic garbage collector walks again: 0.1 s of a 1.5 s portrait run in automatic
    passes, and 0.15-0.2 s more for the interpreter's final one. So the collector is off for
    the command (``serve``, which runs for long, turns it back on) and frozen at exit;
    reference counting still frees everything else as usual. The cost: about 100 MB more
    peak memory on the first run after an install, while numba compiles.
    """
    if argv is None:
        gc.disable()
        quiet_pillow_bomb_warning()
    try:
        _run(argv)
    finally:
        if argv is None:
            gc.freeze()


def quiet_pillow_bomb_warning() -> None:
    """Silence Pillow's process-wide decompression-bomb warning (for an application's start).

    :mod:`chitrakar.capture` refuses every photo above its own per-call limit, which is below
    Pillow's, so the warning would only add two lines of noise above that one-line error.
    """
    import warnings

    warnings.filterwarnings("ignore", message=r"Image size \(\d+ pixels\) exceeds limit")


def _run(argv: list[str] | None) -> None:
    debug = bool(os.environ.get("CHITRAKAR_DEBUG"))
    try:
        cli.main(args=argv, prog_name="chitrakar", standalone_mode=False)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except click.Abort:
        click.echo("chitrakar: aborted", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        _error_line(f"chitrakar: error: {exc.format_message()}")
        sys.exit(EXIT_USAGE)
    except ChitrakarError as exc:
        if debug:
            raise
        _error_line(f"chitrakar: error: {exc}")
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        _error_line("chitrakar: interrupted")
        sys.exit(130)
    except Exception as exc:
        if debug:
            raise
        _error_line(
            f"chitrakar: internal error: {type(exc).__name__}: {exc} "
            "(set CHITRAKAR_DEBUG=1 for a traceback; please report it)"
        )
        sys.exit(1)


def _error_line(line: str) -> None:
    """One line on stderr; a terminal that has gone (SIGHUP) must not change the exit status."""
    try:
        click.echo(line, err=True)
    except OSError:
        pass


if __name__ == "__main__":  # pragma: no cover
    main()
