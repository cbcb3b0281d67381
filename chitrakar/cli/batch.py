"""``chitrakar batch``: many photos, one portrait folder each, on all cores or a Dask cluster."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from ..errors import ChitrakarError
from ._common import (
    _VERBOSITY,
    _interrupt_on_termination,
    _OutputPath,
    _say,
    _verbosity,
)
from .portrait import allow_no_face_option, no_stages_option, portrait_options, portrait_params

if TYPE_CHECKING:
    from ..batch import PhotoOutcome


@click.command()
@click.argument("photos", nargs=-1, required=True, metavar="PHOTO|DIR...")
@click.option(
    "-o",
    "--out",
    "out",
    required=True,
    type=_OutputPath(file_okay=False, path_type=Path),
    help="Output folder: one folder per photo (OUT/<photo stem>/) and the summary.",
)
@portrait_options
@click.option(
    "--variants",
    type=int,
    default=1,
    show_default=True,
    help="Make K curves of each photo from seeds S, S+1, ... to choose from.",
)
@click.option(
    "-j",
    "--jobs",
    type=click.IntRange(min=1),
    default=None,
    help="Worker processes on this machine [default: one per core].",
)
@click.option(
    "--scheduler",
    default=None,
    metavar="tcp://HOST:PORT",
    help="Run the photos on the workers of this Dask scheduler (needs the cluster extra).",
)
@no_stages_option
@allow_no_face_option
@_verbosity
def batch(
    photos: tuple[str, ...],
    out: Path,
    variants: int,
    jobs: int | None,
    scheduler: str | None,
    no_stages: bool,
    allow_no_face: bool,
    **options: Any,
) -> None:
    """Turn many photos into portraits, one folder each in OUT.

    Each PHOTO, and each photo in each DIR, gets OUT/<photo stem>/: it holds what `chitrakar
    portrait PHOTO -o OUT/<photo stem>` writes (with --variants K, what `portrait --variants K`
    writes), each curve the one `portrait` makes with the same seed; OUT/summary.csv and
    OUT/summary.json list every photo: status (done, skipped, failed), seconds, points, likeness
    (as `score` finds it) and the measure it follows (likeness_by: identity, landmarks or tone),
    and error. Without --seed each photo gets a seed of its own (recorded in its curve.json).

    A photo that fails (no face, unreadable) is listed and the batch goes on. Run again, a
    batch skips each photo whose folder is finished with the same options (and --seed, if
    given). It runs on every core here (--jobs N), or on a Dask cluster's workers with
    --scheduler tcp://HOST:PORT.

    \b
    Exit status: 0 when every photo is done or skipped; 2 when any photo failed (after
    all the others are made) or on a usage error; 3 when the scheduler cannot be reached.
    """
    from .. import batch as batching
    from .. import warm

    quiet = _VERBOSITY["level"] == 0
    params = portrait_params(options)
    seed_given = params.seed is not None
    found = batching.find_photos(photos)
    planned = batching.plan_jobs(
        found,
        params,
        out,
        variants=variants,
        stages=not no_stages,
        require_face=not allow_no_face,
    )
    if scheduler is None:
        missing = warm.cold_components(warm.Choices(params.stippler, params.solver, params.uncross))
        if missing and not quiet:
            click.echo(f"chitrakar: {warm.announcement(missing)}", err=True)
    bar = None
    if not quiet:
        from tqdm import tqdm

        bar = tqdm(total=len(planned), unit="photo", leave=False, file=sys.stderr, disable=None)

    def done(outcome: PhotoOutcome) -> None:
        if outcome.status == "failed":
            line = f"chitrakar: {outcome.photo}: failed: {outcome.error}"
            if bar is not None:
                bar.write(line, file=sys.stderr)
            else:
                click.echo(line, err=True)
        if bar is not None:
            bar.update(1)

    with _interrupt_on_termination():
        try:
            report = batching.run_batch(
                planned,
                out,
                seed_given=seed_given,
                jobs_at_once=jobs,
                scheduler=scheduler,
                on_done=done,
            )
        finally:
            if bar is not None:
                bar.close()
    failed = report.count("failed")
    _say(
        f"{len(planned)} photos: {report.count('done')} done, {report.count('skipped')} "
        f"skipped, {failed} failed, {report.seconds:.1f} s -> {out}/ (summary.csv, summary.json)"
    )
    if failed:
        raise ChitrakarError(
            f"{failed} of {len(planned)} photos failed (listed above and in {out}/summary.csv)"
        )
