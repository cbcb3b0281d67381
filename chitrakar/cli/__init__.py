"""The ``chitrakar`` command line: a thin layer that parses options and calls the library.

One module per command group: :mod:`.portrait` (portrait, pick, score), :mod:`.photo`
(capture, people), :mod:`.plan` (plan, check, timing-study), :mod:`.animate` (animate),
:mod:`.machine` (send, plot),
:mod:`.serve` (serve, warm); :mod:`._common` holds what they share.
"""

from __future__ import annotations

import gc
import os
import sys

import click

from .._version import __version__
from ..errors import EXIT_USAGE, ChitrakarError
from ..params import flag
from . import animate, batch, machine, photo, plan, portrait, serve
from ._common import _VERBOSITY


@click.group(context_settings={"help_option_names": ["-h", "--help"]}, invoke_without_command=True)
@click.version_option(__version__, "-V", "--version", prog_name="chitrakar")
@click.pass_context
def cli(ctx: click.Context) -> None:
    """Chitrakar: a face photo becomes a portrait drawn as one closed, non-crossing line.

    \b
    Exit status:
      0  done
      2  usage or input error (bad option, file, curve, script or configuration);
         nothing was sent to a robot
      3  robot, camera or network failure (unreachable, connection lost, protective
         or emergency stop, program aborted by the controller; a plotter's too)
      4  drawing interrupted by Ctrl-C, SIGTERM or SIGHUP, or stopped because its
         state file could not be written (the robot or plotter was stopped, the pen
         lifted; --resume goes on)
      130  other commands interrupted by Ctrl-C
      1  internal error (a bug: please report it)
    """
    _VERBOSITY["level"] = 1  # each command starts at the default (tests run many in a process)
    if ctx.invoked_subcommand is None:
        # bare `chitrakar`: the command list, as asked for (click's no_args_is_help would be
        # a usage error, exit status 2)
        click.echo(ctx.get_help())
        ctx.exit(0)


def main(argv: list[str] | None = None) -> None:
    """Entry point: runs the CLI, turning every user error into one line and exit status 2.

    ``argv=None`` means this is the process's command (the console script). A command is
    short-lived and makes little cyclic garbage (a portrait run: about a thousand objects),
    while numba and scipy create some 120,000 long-lived objects at import that every pass
    of the cyclic garbage collector walks again, in automatic passes and in the interpreter's
    final one. So the collector is off for the command (``serve``, which runs for long, turns
    it back on) and frozen at exit; reference counting still frees everything else as usual.
    The cost: more peak memory on the first run after an install, while numba compiles (the
    figures: docs/decisions.md).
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

    :mod:`chitrakar.photo.capture` refuses every photo above its own per-call limit, which is below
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
        # the library names parameters as fields (size_mm): here they are flags (--size)
        _error_line(f"chitrakar: error: {exc.render(flag)}")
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


for command in (
    portrait.portrait,
    portrait.pick,
    portrait.score,
    batch.batch,
    photo.capture,
    photo.people,
    plan.plan,
    plan.check,
    animate.animate,
    machine.send,
    machine.plot,
    plan.timing_study,
    serve.serve,
    serve.warm_command,
):
    cli.add_command(command)

if __name__ == "__main__":  # pragma: no cover
    main()
