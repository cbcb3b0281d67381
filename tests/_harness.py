"""What the tests share that is not a fixture: running the CLI in-process, and waiting on
what happened (never on the clock).

``conftest.py`` re-exports both as fixtures (``cli``, ``wait_until``); a helper function of a
test module that has no fixture at hand imports them from here.
"""

from __future__ import annotations

import subprocess
import time
from collections.abc import Callable, Sequence
from typing import Any

import pytest

from chitrakar.cli import main

#: how often :func:`wait_until` looks again: short against any timeout given, long against a
#: thread switch
POLL_SECONDS = 0.005


def run_cli(args: Sequence[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """Run ``chitrakar *args`` in this process: its exit status, stdout and stderr."""
    with pytest.raises(SystemExit) as exit_info:
        main(list(args))
        raise SystemExit(0)
    out, err = capsys.readouterr()
    return int(exit_info.value.code or 0), out, err


def wait_until(
    predicate: Callable[[], object],
    timeout: float,
    what: str,
    *,
    unless: Callable[[], str | None] | None = None,
) -> None:
    """Return as soon as ``predicate()`` is true; fail naming ``what`` after ``timeout`` s.

    Parameters
    ----------
    predicate : callable
        What happened, e.g. ``lambda: fake.programs`` (a fake records what it saw).
    timeout : float
        Seconds allowed: generous (a loaded 2-core machine), since a pass returns at once.
    what : str
        What is waited for, as the failure says it: ``"timed out after 10 s waiting for
        {what}"``.
    unless : callable, optional
        Returns a reason to stop waiting (e.g. a process that ended first, with its stderr),
        or None; the test then fails with that reason.
    """
    deadline = time.monotonic() + timeout
    while not predicate():
        if unless is not None and (reason := unless()) is not None:
            pytest.fail(f"{reason} before {what}")
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(POLL_SECONDS)  # the poll of the one waiting helper, not a wait of its own


def process_ended(proc: subprocess.Popen[Any]) -> Callable[[], str | None]:
    """For ``unless``: the reason a subprocess gives by having ended (its status and stderr)."""

    def ended() -> str | None:
        if proc.poll() is None:
            return None
        _, err = proc.communicate()
        text = err.decode() if isinstance(err, bytes) else str(err)
        return f"the process ended (exit status {proc.returncode}: {text.strip()[-2000:]})"

    return ended
