"""What every command shares: option types, progress, verbosity, signals, small file helpers."""

from __future__ import annotations

import io
import os
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from ..errors import ChitrakarError

if TYPE_CHECKING:
    from ..output.export import CurveFile
    from ..warm import Choices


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


class _Duration(click.ParamType):
    """A duration with its unit, in seconds: ``5min``, ``300s``, ``1.5h`` (a bare number is
    seconds, as :class:`_Seconds` takes it)."""

    name = "duration"

    def convert(
        self, value: Any, param: click.Parameter | None, ctx: click.Context | None
    ) -> float:
        from ..drawtime import parse_duration
        from ..errors import ParameterError

        if isinstance(value, float):
            return value
        try:
            return parse_duration(value)
        except ParameterError as error:
            self.fail(str(error), param, ctx)


DURATION = _Duration()


class _Path(click.Path):
    """``click.Path`` that refuses an empty value (``Path("")`` would be the current folder)."""

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        if isinstance(value, str) and not value.strip():
            self.fail("must not be empty", param, ctx)
        return super().convert(value, param, ctx)


class _OutputPath(_Path):
    """``_Path`` for what a command writes: an existing file target must be a regular file, an
    existing folder target a folder (:func:`chitrakar._fileio.check_output_file`), refused when
    the options are read, before any work; ``-`` (standard output, with ``allow_dash``) must be
    open."""

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        from .._fileio import check_output_dir, check_output_file

        path = super().convert(value, param, ctx)
        if str(path) == "-" and self.allow_dash:
            if sys.stdout is None:
                self.fail("standard output is closed; give a file", param, ctx)
            return path
        try:
            (check_output_dir if not self.file_okay else check_output_file)(Path(path))
        except ChitrakarError as error:
            self.fail(str(error), param, ctx)
        return path


def _not_empty(ctx: click.Context, param: click.Parameter, value: str | None) -> str | None:
    if value is not None and not value.strip():
        raise click.BadParameter("must not be empty", ctx=ctx, param=param)
    return value


def _config_option(help: str) -> Callable[[Any], Any]:
    """``-c/--config FILE``: the drawing configuration (a TOML file), as ``config_path``."""
    return click.option(
        "-c", "--config", "config_path", type=_Path(dir_okay=False, path_type=Path), help=help
    )


def _out_option(
    help: str,
    *,
    dest: str = "out_path",
    folder: bool = False,
    allow_dash: bool = False,
    **settings: Any,
) -> Callable[[Any], Any]:
    """``-o/--out``: the file (or with ``folder``, the folder) a command writes, as ``dest``;
    ``settings`` are click's (``default``, ``show_default``)."""
    kind = (
        _OutputPath(file_okay=False, path_type=Path)
        if folder
        else _OutputPath(dir_okay=False, allow_dash=allow_dash, path_type=Path)
    )
    return click.option("-o", "--out", dest, type=kind, help=help, **settings)


#: Where a portrait folder keeps the curve it stands for: the chosen variant's (``pick``),
#: else its own; ``plan``, ``animate`` and ``score`` take a folder for that curve.
FOLDER_CURVES = ("chosen/curve.json", "curve.json")


def _folder_curve(folder: Path) -> Path | None:
    """The curve.json a portrait folder stands for (:data:`FOLDER_CURVES`); None if it holds
    none (a variants folder with no variant chosen, or another folder). Whatever is there by
    that name is the one: the reader refuses a link, a pipe or a folder, saying so."""
    for name in FOLDER_CURVES:
        if os.path.lexists(folder / name):
            return folder / name
    return None


def _device_option(help: str) -> Callable[[Any], Any]:
    """``-d/--device NAME``: a device preset (``chitrakar/data/devices.toml``)."""
    return click.option("-d", "--device", default=None, metavar="NAME", help=help)


def _device_default(more: str = "") -> str:
    """``--device``'s default in a help text's words: the device a ``--config`` file names,
    else the packaged configuration's; ``more`` follows inside the brackets."""
    from ..machine.config import default_document

    packaged = default_document()["device"]["name"]
    return f"[default: the device the --config file names ([device] name), else {packaged}{more}]"


def _gcode_options(profile_help: str, config_help: str) -> Callable[[Any], Any]:
    """``--gcode-profile NAME`` and ``--gcode-config FILE`` (more profiles), in that order."""

    def add(command: Any) -> Any:
        command = click.option(
            "--gcode-config", type=_Path(dir_okay=False, path_type=Path), help=config_help
        )(command)
        return click.option("--gcode-profile", default=None, help=profile_help)(command)

    return add


def _timeout_option(help: str) -> Callable[[Any], Any]:
    """``--timeout SECONDS``, 5 s unless given."""
    return click.option("--timeout", type=SECONDS, default=5.0, show_default=True, help=help)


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


def _length_mm(value: str, flag: str) -> float:
    """A length option with a unit (``150mm``, ``6in``) in millimetres."""
    from ..errors import ConfigError
    from ..machine.units import parse_length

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


def _load_curve(path: Path) -> CurveFile:
    """Read a curve.json given on the command line (``-``: standard input)."""
    from ..errors import InputImageError
    from ..output.export import read_curve

    label = _curve_label(path)
    text = _stdin_bytes("curve", label, InputImageError) if str(path) == "-" else None
    return read_curve(path, text=text, label=label)


def _curve_label(path: Path) -> str:
    """How messages name a curve file (``-``: standard input)."""
    return "standard input" if str(path) == "-" else str(path)


def _stdin_bytes(kind: str, label: str, error: type[ChitrakarError]) -> bytes:
    """Standard input's bytes, at most ``READ_LIMITS[kind]``
    (:func:`chitrakar._fileio.read_bounded`)."""
    from .._fileio import read_bounded

    stream = sys.stdin
    if stream is None:
        raise error(f"{label}: closed, nothing to read")
    raw = getattr(stream, "buffer", None)
    if raw is None:  # a text stream (a test's StringIO)
        raw = io.BytesIO(stream.read().encode("utf-8", "surrogateescape"))
    return read_bounded(raw, kind, error=error, label=label)


def _read_input_text(path: Path, kind: str) -> str:
    """A text file given on the command line (``-``: standard input), read as
    :func:`_read_script` reads a script, for a command that reads one (``plot``)."""
    from ..errors import InputImageError

    if str(path) == "-":
        return _ascii(_stdin_bytes(kind, "standard input", InputImageError))
    return _read_script(path, kind)


#: What a file ``check`` or ``send`` is given instead of a URScript program is for
#: (:func:`chitrakar.machine.urscript_reader.not_a_script`'s kinds).
_INSTEAD = {
    "G-code": "chitrakar plot draws G-code on a GRBL plotter",
    "a chitrakar curve.json": "plan it first: chitrakar plan {path} -o draw.script",
}


def _refuse_other_files(path: Path, text: str) -> None:
    """One line, before any check, for a file that is no URScript program at all (G-code, an
    SVG, a photo...): its line-by-line problems would only list every line of it."""
    from ..machine.urscript_reader import not_a_script

    kind = not_a_script(text)
    if kind is not None:
        instead = _INSTEAD.get(kind)
        raise ChitrakarError(
            f"{path}: not a URScript program: it looks like {kind}"
            + ("" if instead is None else f" ({instead.format(path=path)})")
        )


def _ascii(data: bytes) -> str:
    """The text of ``data``, every byte that is not ASCII as U+FFFD: for the checks to report,
    and never a raw byte of the input in a message."""
    return data.decode("ascii", errors="replace")


def _file_size(size: int) -> str:
    """A file's size as a summary line says it: ``39 kB`` under a megabyte (``0.0 MB`` said
    nothing), ``1.2 MB`` from one; decimal units.

    >>> _file_size(39_412), _file_size(1_234_567), _file_size(512)
    ('39 kB', '1.2 MB', '512 bytes')
    """
    if size < 1000:
        return f"{size} bytes"
    if size < 999_500:  # would round to 1000 kB
        return f"{size / 1e3:.0f} kB"
    return f"{size / 1e6:.1f} MB"


def _check_writable(target: Path) -> None:
    """Before the work: ``target`` (a file) can be written, or a one-line error: it is a
    regular file or new (:func:`chitrakar._fileio.check_output_file`), in a folder that takes
    files."""
    from .._fileio import check_output_file, check_writable_dir

    if target.is_dir() and not target.is_symlink():
        raise ChitrakarError(f"{target}: is a folder; give a file name")
    check_output_file(target)
    check_writable_dir(target.parent)


def _write_text(path: Path, text: str) -> None:
    from .._fileio import atomic_write

    atomic_write(path, lambda f: f.write(text.encode("ascii", errors="strict")))


def _write_stdout(text: str) -> None:
    """``text`` on standard output, or a one-line error if it is closed or gone (a pipe whose
    reader has ended): a closed standard output is not a bug."""
    from ..errors import OutputError

    stream = sys.stdout
    if stream is None:
        raise OutputError("cannot write to standard output: it is closed")
    try:
        stream.write(text)
        stream.flush()
    except (OSError, ValueError) as exc:  # ValueError: a closed file object
        _discard_stdout()
        reason = getattr(exc, "strerror", None) or str(exc)
        raise OutputError(f"cannot write to standard output: {reason}") from None


def _discard_stdout() -> None:
    """Point standard output at /dev/null, so that the interpreter's own flush at exit does
    not fail again (and print a traceback) on what could not be written."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


def _minutes(seconds: float) -> str:
    return f"{seconds / 60:.1f} min" if seconds >= 60 else f"{seconds:.1f} s"


def _read_script(path: Path, kind: str = "script") -> str:
    """A URScript (or G-code) file's text, non-ASCII bytes as U+FFFD (for the check to report):
    a regular file of at most ``READ_LIMITS[kind]`` bytes, never waiting on a pipe
    (:func:`chitrakar._fileio.read_input`)."""
    from .._fileio import read_input
    from ..errors import InputImageError

    return _ascii(read_input(path, kind, error=InputImageError))
