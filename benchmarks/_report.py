"""Each benchmark writes its own section of docs/benchmarks.md: ``with section(NAME, __doc__)``.

What the script prints to standard output inside the block (its markdown tables and ``#``
comment lines) is shown as usual and, when the block ends without an error, replaces the
script's section of ``docs/benchmarks.md`` (between ``<!-- benchmark: NAME -->`` and
``<!-- /benchmark: NAME -->``; appended when there is none), under a line that says the date,
the machine and the command. ``CHITRAKAR_BENCH_REPORT=0`` leaves the page alone (a trial run).
"""

from __future__ import annotations

import contextlib
import io
import os
import platform
import shlex
import sys
import time
from collections.abc import Iterator
from pathlib import Path

PAGE = Path(__file__).resolve().parent.parent / "docs" / "benchmarks.md"


class _Tee(io.TextIOBase):
    """Standard output that also keeps what was written."""

    def __init__(self, stream: io.TextIOBase) -> None:
        self.stream = stream
        self.kept = io.StringIO()

    def write(self, text: str) -> int:
        self.kept.write(text)
        return self.stream.write(text)

    def flush(self) -> None:
        self.stream.flush()


def machine() -> str:
    """The CPU model, cores, load average, OS and Python, e.g. for a table's caption."""
    model = platform.processor() or platform.machine()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    load = f", load average {os.getloadavg()[0]:.1f}" if hasattr(os, "getloadavg") else ""
    python = platform.python_version()
    return f"{model}, {os.cpu_count()} cores{load}, {platform.system()}, Python {python}"


def as_markdown(printed: str) -> str:
    """The printed text as markdown: ``# `` lines become paragraphs, tables get blank lines."""
    out: list[str] = []
    for line in printed.splitlines():
        is_table = line.startswith("|")
        text = line[2:] if line.startswith("# ") else line
        comment = line.startswith("# ")
        if out and out[-1] and (comment or is_table != out[-1].startswith("|")):
            out.append("")
        if text or (out and out[-1]):
            out.append(text)
    return "\n".join(out).strip() + "\n"


def replace_section(page: str, name: str, body: str) -> str:
    """``page`` with the section ``name`` replaced by ``body`` (appended when it has none,
    after an anchor ``#NAME`` that other pages link to: the heading's own is long)."""
    begin, end = f"<!-- benchmark: {name} -->", f"<!-- /benchmark: {name} -->"
    block = f"{begin}\n{body.rstrip()}\n{end}"
    if begin in page and end in page:
        head, rest = page.split(begin, 1)
        return head + block + rest.split(end, 1)[1]
    return page.rstrip() + f'\n\n<a id="{name}"></a>\n\n' + block + "\n"


@contextlib.contextmanager
def section(name: str, doc: str | None) -> Iterator[None]:
    """Show what the block prints and write it into ``name``'s section of the page."""
    tee = _Tee(sys.stdout)  # type: ignore[arg-type]
    stdout, sys.stdout = sys.stdout, tee  # type: ignore[assignment]
    try:
        yield
    finally:
        sys.stdout = stdout
    if os.environ.get("CHITRAKAR_BENCH_REPORT", "1") == "0":
        return
    summary = " ".join((doc or name).strip().split("\n\n")[0].split())  # the first paragraph
    title = summary.removeprefix("Benchmark: ").rstrip(".")
    command = shlex.join(["python", f"benchmarks/{name}.py", *sys.argv[1:]])
    body = (
        f"## {name}: {title}\n\n"
        f"Measured {time.strftime('%Y-%m-%d')} on {machine()}: `{command}`\n\n"
        + as_markdown(tee.kept.getvalue())
    )
    page = PAGE.read_text(encoding="utf-8") if PAGE.exists() else "# Benchmarks\n"
    PAGE.write_text(replace_section(page, name, body), encoding="utf-8")
    print(f"wrote the {name} section of {PAGE}", file=sys.stderr)
