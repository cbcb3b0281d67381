"""``chitrakar serve`` (Chitrakar Studio) and ``warm`` (compile the kernels once)."""

from __future__ import annotations

import gc
from pathlib import Path
from typing import Any

import click

from ._common import _config_option, _not_empty, _Path, _verbosity, _warm_kernels


@click.command()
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
@_config_option("Drawing configuration; its [robot] host enables 'Send to robot'.")
@click.option(
    "--token",
    envvar="CHITRAKAR_TOKEN",
    default=None,
    callback=_not_empty,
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
@click.option(
    "--keep-days",
    type=click.IntRange(min=1),
    default=None,
    metavar="D",
    help=(
        "Delete jobs (photo and curves) older than D days, at start and hourly; never one "
        "being drawn or waiting for the robot [default: keep every job]."
    ),
)
@click.option(
    "--ssl-certfile",
    type=_Path(dir_okay=False, path_type=Path),
    default=None,
    metavar="CERT",
    help="Serve https with this certificate (PEM); needs --ssl-keyfile. A tablet's browser "
    "lets the page use its camera only over https.",
)
@click.option(
    "--ssl-keyfile",
    type=_Path(dir_okay=False, path_type=Path),
    default=None,
    metavar="KEY",
    help="The certificate's private key (PEM, no passphrase); needs --ssl-certfile.",
)
@_verbosity
def serve(**options: Any) -> None:
    """Run Chitrakar Studio, the web app.

    Photo in, choose a curve, preview, download or draw. Prints the address to open (with the
    access token in it for a non-local --host) and serves until Ctrl-C, which also stops any
    drawing under way. What the options need is checked first: the certificate and key load, and
    OpenCV is installed for a --camera that is a device index or RTSP (exit 2 otherwise).
    """
    from ..web import StudioOptions
    from ..web import serve as serve_studio

    gc.enable()  # a long-running server (see main)
    # the options are named as StudioOptions' fields
    serve_studio(StudioOptions(**options), echo=click.echo)


@click.command("warm")
@click.option(
    "-a",
    "--all",
    "every",
    is_flag=True,
    help="Also the kernels of --solver lk and --uncross raster (about 20 s more).",
)
@click.option("-q", "--quiet", is_flag=True, help="Print nothing unless something fails.")
def warm_command(every: bool, quiet: bool) -> None:
    """Compile the curve stages' kernels now.

    Then the first portrait starts at once. It is needed once per install (make install
    runs it; an upgrade of chitrakar, numba or Python compiles again); later runs load the
    kernels from the cache, $XDG_CACHE_HOME/chitrakar/numba/KEY
    (~/.cache/chitrakar/numba/KEY, one folder per version of the kernels) unless
    NUMBA_CACHE_DIR is set.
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
