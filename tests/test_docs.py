"""The docs: the CLI page is current, every relative link resolves, the README is short."""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest
from _harness import names_something

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
# [text](target) or ![alt](target); the target ends at whitespace or ')'
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
FENCE = re.compile(r"^```.*?^```", re.MULTILINE | re.DOTALL)


def _make_cli() -> ModuleType:
    spec = importlib.util.spec_from_file_location("make_cli", DOCS / "make_cli.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _pages() -> list[Path]:
    return [ROOT / "README.md", *sorted(DOCS.glob("*.md")), *sorted(DOCS.glob("notes/*.md"))]


def _links(page: Path) -> list[str]:
    text = FENCE.sub("", page.read_text(encoding="utf-8"))  # code blocks hold no links
    return LINK.findall(text)


def test_cli_page_is_current() -> None:
    make_cli = _make_cli()
    committed = (DOCS / "cli.md").read_text(encoding="utf-8")
    # a fresh process, as `make docs` runs it: click caches a command's help option when it is
    # first used, so the commands other tests ran in this process may render it differently
    rendered = subprocess.run(
        [sys.executable, str(DOCS / "make_cli.py"), "--stdout"],
        capture_output=True,
        text=True,
        check=True,
        env={
            **os.environ,
            "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
        },
    ).stdout
    assert committed == rendered, (
        f"docs/cli.md is stale (a command's --help changed); regenerate it: {make_cli.REGENERATE}"
    )


@pytest.mark.parametrize("page", _pages(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_point_at_files(page: Path) -> None:
    missing = []
    for target in _links(page):
        if re.match(r"[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
            continue  # a URL (https:, mailto:) or an anchor in the same page
        path = target.split("#", 1)[0]
        if not (page.parent / path).exists():
            missing.append(target)
    assert not missing, f"{page.relative_to(ROOT)} links to files that do not exist: {missing}"


# a heading (ATX), and an explicit anchor; a heading's anchor is GitHub's: lower case, its
# punctuation dropped but for hyphens, spaces as hyphens, a repeated one numbered
HEADING = re.compile(r"^#{1,6}\s+(.*?)\s*#*\s*$", re.MULTILINE)
ANCHOR = re.compile(r"<a\s+(?:id|name)=\"([^\"]+)\"")


def _anchors(page: Path) -> set[str]:
    text = FENCE.sub("", page.read_text(encoding="utf-8"))
    found, seen = set(ANCHOR.findall(text)), dict[str, int]()
    for heading in HEADING.findall(text):
        words = re.sub(r"<[^>]+>", "", re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading))
        slug = re.sub(r"[^\w\- ]", "", words.lower()).replace(" ", "-")
        found.add(f"{slug}-{seen[slug]}" if slug in seen else slug)
        seen[slug] = seen.get(slug, 0) + 1
    return found


@pytest.mark.parametrize("page", _pages(), ids=lambda p: str(p.relative_to(ROOT)))
def test_links_to_a_place_in_a_page_find_it(page: Path) -> None:
    # a renamed heading leaves its links landing at the top of the page, silently
    lost = []
    for target in _links(page):
        if re.match(r"[a-z][a-z0-9+.-]*:", target) or "#" not in target:
            continue
        path, anchor = target.split("#", 1)
        linked = page if not path else page.parent / path
        if linked.suffix == ".md" and linked.exists() and anchor not in _anchors(linked):
            lost.append(target)
    assert not lost, f"{page.relative_to(ROOT)} links to places its pages do not have: {lost}"


def test_readme_is_short_and_links_every_docs_page() -> None:
    readme = ROOT / "README.md"
    lines = readme.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= 160, f"README.md has {len(lines)} lines; move detail into docs/"
    linked = {(ROOT / t.split("#", 1)[0]).resolve() for t in _links(readme)}
    unlinked = [p.name for p in sorted(DOCS.glob("*.md")) if p.resolve() not in linked]
    assert not unlinked, f"docs pages the README does not link: {unlinked}"
    assert (DOCS / "notes").resolve() in linked or any(
        p.resolve() in linked for p in DOCS.glob("notes/*")
    ), "the README does not link docs/notes/"


# the package's own modules: a `name.attr` in the docs whose first part is one of these is code
_CODE = re.compile(r"`((?:chitrakar\.)?[a-z_]+(?:\.[A-Za-z_][A-Za-z0-9_]*)+)(?:\(\))?`")
_FILE_SUFFIXES = (
    ".json",
    ".png",
    ".svg",
    ".jpg",
    ".py",
    ".toml",
    ".md",
    ".script",
    ".gcode",
    ".js",
)


def _code_names(page: Path) -> list[str]:
    import pkgutil

    import chitrakar

    tops = {info.name for info in pkgutil.iter_modules(chitrakar.__path__)}
    names = []
    for name in _CODE.findall(page.read_text(encoding="utf-8")):
        bare = name.removeprefix("chitrakar.")
        if bare.split(".")[0] in tops and not name.endswith(_FILE_SUFFIXES):
            names.append(bare)
    return names


# the notes are dated logs: they name the code as it was then
@pytest.mark.parametrize(
    "page", [ROOT / "README.md", *sorted(DOCS.glob("*.md"))], ids=lambda p: p.name
)
def test_code_the_docs_name_exists(page: Path) -> None:
    missing = sorted(
        {name for name in _code_names(page) if not names_something(f"chitrakar.{name}")}
    )
    assert not missing, f"{page.name} names code that is not there (moved?): {missing}"


def _documented_routes(page: Path) -> set[tuple[str, str]]:
    """``(METHOD, path)`` of each row of the page's route table (``| GET, POST | `/api/x` |``),
    its placeholders (``ID``, ``N``, ``FORMAT``) as ``{}``; ``/pause`` after ``/api/robot/send``
    is ``/api/robot/pause``, ``.mp4`` after ``.../timelapse.gif`` is ``.../timelapse.mp4``."""
    found = set()
    for methods, paths in re.findall(
        r"^\| ([A-Z, ]+) \| ((?:`[^`]+`(?:, )?)+) \|", page.read_text(), re.M
    ):
        first = None
        for path in re.findall(r"`([^`]+)`", paths):
            if first is not None and path.startswith("/") and path.count("/") == 1:
                path = first.rsplit("/", 1)[0] + path  # a sibling of the first
            elif first is not None and path.startswith("."):
                path = first.rsplit(".", 1)[0] + path  # another suffix of the first
            first = first or path
            path = re.sub(r"\b(ID|N|FORMAT)\b", "{}", path)
            found |= {(m.strip(), path) for m in methods.split(",")}
    return found


def test_the_studio_page_lists_every_route_of_the_api_and_no_other(tmp_path: Path) -> None:
    # the route table was written by hand: a route added (or gone) left it behind silently
    from chitrakar.web import create_app

    app = create_app(tmp_path / "data", robot_probe_interval=None)
    served = set()
    for path, operations in app.openapi()["paths"].items():
        path = re.sub(r"\{[^}]+\}", "{}", path)
        path = path.replace("timelapse.{}", "timelapse.gif")  # documented as .gif, .mp4
        served |= {(method.upper(), path) for method in operations}
    served.add(("GET", "/api/jobs/{}/variants/{}/timelapse.mp4"))
    served |= {("GET", "/"), ("GET", "/display")}  # the pages, outside the API's schema
    documented = _documented_routes(DOCS / "studio.md")
    assert documented - served == set(), "docs/studio.md lists routes the Studio has not"
    assert served - documented == set(), "docs/studio.md does not list these routes"
