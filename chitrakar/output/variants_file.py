"""The variants.json record: its document, writer and checked reader, ranking, and the pick.

:func:`chitrakar.variants.make_variants` makes the variants and writes this record beside
them; ``chitrakar pick`` and the Studio read it back (:func:`read_variants`) and mark the one
chosen (:func:`pick_variant`). The choice is ``variants.json``'s ``chosen``, the one source of
truth; ``chosen/`` (a copy of that variant's files) follows it, and a reader that finds the
two apart (a pick cut short between its two steps) makes ``chosen/`` follow it again
(:func:`repair_choice`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .._fileio import atomic_write, load_json, read_input
from .._version import __version__
from ..errors import ChitrakarError, ParameterError

if TYPE_CHECKING:
    from ..params import PortraitParams
    from ..person.framing import Framing

VARIANTS_FORMAT = "chitrakar-variants"


def variants_document(
    source: str,
    params: PortraitParams,
    framing: Framing | None,
    results: list[dict[str, Any]],
) -> dict[str, Any]:
    """The ``variants.json`` document of a run: ``params`` (the base seed apart), how the
    photo was framed, and one record a variant (``results``, without their vertices)."""
    assert params.seed is not None
    return {
        "format": VARIANTS_FORMAT,
        "version": 1,
        "generator": f"chitrakar {__version__}",
        "source": source,
        "params": {k: v for k, v in dataclasses.asdict(params).items() if k != "seed"},
        "base_seed": params.seed,
        "framing": None if framing is None else framing.as_dict(),
        "note": None if framing is None else framing.note,
        "chosen": None,
        "contact_sheet": "contact-sheet.png",
        "variants": [{k: v for k, v in r.items() if k != "vertices"} for r in results],
    }


def variant_likeness(variant: dict[str, Any]) -> float | None:
    """What "most alike" ranks a variant by: its face as drawn (``likeness.value``), or for
    a curve with no face found (and files from before 0.2) its tone SSIM."""
    face = variant.get("likeness")
    if isinstance(face, dict) and isinstance(face.get("value"), int | float):
        return float(face["value"])
    score = variant.get("score")
    value = score.get("ssim") if isinstance(score, dict) else None
    return float(value) if isinstance(value, int | float) else None


def variant_ranked_by(variant: dict[str, Any]) -> str | None:
    """What :func:`variant_likeness` of ``variant`` follows, a key of
    :data:`chitrakar.output.score.RANKED_BY`: ``"identity"``, ``"landmarks"`` or, with no face
    found, ``"tone"``; None when there is no number."""
    face = variant.get("likeness")
    if isinstance(face, dict) and isinstance(face.get("value"), int | float):
        # files from before ranked_by was recorded were ranked by the landmarks
        return str(face.get("ranked_by") or "landmarks")
    score = variant.get("score")
    tone = isinstance(score, dict) and isinstance(score.get("ssim"), int | float)
    return "tone" if tone else None


def write_variants_json(outdir: Path, doc: dict[str, Any]) -> None:
    text = json.dumps(doc, indent=1)
    atomic_write(outdir / "variants.json", lambda f: f.write(text.encode()))


def read_variants(outdir: Path) -> dict[str, Any]:
    """Load and check ``OUTDIR/variants.json`` (:func:`check_variants`)."""
    path = Path(outdir) / "variants.json"
    if not os.path.lexists(path):
        raise ParameterError(
            f"{path}: no such file", param="variants", advice="make variants with {variants} K"
        )
    # a regular file of bounded size only: a pipe planted there must not hang pick
    data = read_input(path, "state", error=ParameterError)
    doc = load_json(data, str(path), error=ParameterError, what="variants.json")
    check_variants(doc, str(path))
    return dict(doc)


def check_variants(doc: Any, label: str) -> None:
    """Check a ``variants.json`` document: every field a reader uses, with its type.

    Each variant's ``dir`` is a ``variant-NN`` folder name and each of its ``files`` a plain
    name inside that folder, so nothing read from the file can point outside the folder
    that holds it.

    Raises
    ------
    ParameterError
        Naming the first field that is missing or wrong.
    """

    def bad(what: str) -> ParameterError:
        return ParameterError(f"{label}: damaged variants file ({what})")

    if not isinstance(doc, dict) or doc.get("format") != VARIANTS_FORMAT:
        raise ParameterError(f"{label}: not a chitrakar variants file")
    variants = doc.get("variants")
    if not isinstance(variants, list) or not variants:
        raise bad("'variants' is not a list of variants")
    seen: set[int] = set()
    for k, v in enumerate(variants):
        if not isinstance(v, dict):
            raise bad(f"variant {k + 1} is not an object")
        index = v.get("index")
        if not isinstance(index, int) or isinstance(index, bool) or index < 1 or index in seen:
            raise bad(f"variant {k + 1}: 'index' {index!r} is not a new whole number >= 1")
        seen.add(index)
        if not _is_int(v.get("seed")):
            raise bad(f"variant {index}: 'seed' is missing or not a whole number")
        if not _is_number(v.get("length_px")):
            raise bad(f"variant {index}: 'length_px' is missing or not a number")
        if not _is_int(v.get("points")):
            raise bad(f"variant {index}: 'points' is missing or not a whole number")
        score = v.get("score")
        if score is not None and not (
            isinstance(score, dict)
            # None: a number that is undefined for this drawing (a flat photo's correlation)
            and all(
                x is None or (isinstance(x, int | float) and not isinstance(x, bool))
                for x in score.values()
            )
        ):
            raise bad(f"variant {index}: 'score' is not an object of numbers")
        folder = v.get("dir")
        if not isinstance(folder, str) or not VARIANT_DIR.fullmatch(folder):
            raise bad(f"variant {index}: 'dir' {str(folder)[:40]!r} is not a variant-NN folder")
        files = v.get("files")
        if not isinstance(files, list) or not all(
            isinstance(f, str) and _inside(f, folder) for f in files
        ):
            raise bad(f"variant {index}: 'files' must name files inside {folder}/")
    chosen = doc.get("chosen")
    if chosen is not None and chosen not in seen:
        raise bad(f"'chosen' {chosen!r} is not one of the variants")


#: A variant's folder name, as :func:`chitrakar.variants.make_variants` makes it.
VARIANT_DIR = re.compile(r"variant-[0-9]{2,3}")
_FILE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return _is_int(value) or (isinstance(value, float) and math.isfinite(value))


def _inside(rel: str, folder: str) -> bool:
    head, sep, name = rel.partition("/")
    return head == folder and bool(sep) and _FILE_NAME.fullmatch(name) is not None


def pick_variant(outdir: Path, index: int) -> Path:
    """Mark variant ``index`` (1-based) as chosen: record it in ``variants.json``, then copy its
    files to ``OUTDIR/chosen/``.

    The record is written first (atomically): it is the choice. ``chosen/`` is then replaced as
    a whole (made under a temporary name, then renamed:
    :func:`chitrakar.output.outdir.staged_folder`); a pick killed between the two leaves the
    new record and the old ``chosen/``, which :func:`repair_choice` (and the next pick) put
    right. All of it under ``OUTDIR``'s lock, so a pick during a run into the same folder is
    refused.

    Raises
    ------
    ParameterError
        No such variant, or a damaged ``variants.json``; or a file it names is missing or is
        not a regular file inside ``OUTDIR`` (a link pointing elsewhere).
    """
    from .outdir import folder_lock

    outdir = Path(outdir)
    with folder_lock(outdir):
        doc = read_variants(outdir)
        sources = _variant_files(outdir, doc, index)  # refused before anything is written
        doc["chosen"] = index
        write_variants_json(outdir, doc)
        _copy_chosen(outdir, sources)
    return outdir / "chosen"


def repair_choice(outdir: Path, doc: dict[str, Any] | None = None) -> None:
    """Make ``chosen/`` hold the variant ``variants.json`` chose (``doc``: that file, read
    already), as a reader of both must see one choice.

    A pick cut short between its two steps left ``chosen/`` holding another variant (or
    none): it is copied again from the one the record names; a ``chosen/`` that no record
    names (a first pick cut short by a version that copied first) is removed. Nothing is
    written when the two agree, nor through a ``chosen`` that is a link.

    Raises
    ------
    ParameterError
        As :func:`read_variants`; or the chosen variant's files are missing (as
        :func:`pick_variant`).
    OutputError
        ``chosen/`` needs repair and another run holds ``OUTDIR``'s lock, or it cannot be
        written.
    """
    from .outdir import folder_lock

    outdir = Path(outdir)
    if _choice_kept(outdir, read_variants(outdir) if doc is None else doc):
        return
    with folder_lock(outdir):
        doc = read_variants(outdir)  # again, now that no pick can change it
        if not _choice_kept(outdir, doc):
            if doc.get("chosen") is None:
                _remove_chosen(outdir)
            else:
                _copy_chosen(outdir, _variant_files(outdir, doc, int(doc["chosen"])))


def _variant_files(outdir: Path, doc: dict[str, Any], index: int) -> list[Path]:
    """The files of variant ``index``, each a regular file inside ``outdir``."""
    by_index = {v["index"]: v for v in doc["variants"]}
    if index not in by_index:
        raise ParameterError(f"no variant {index}; {outdir} has 1..{len(by_index)}")
    root = outdir.resolve()
    sources = []
    for rel in by_index[index]["files"]:
        src = outdir / rel
        real = src.resolve()
        if root not in real.parents or src.is_symlink() or not src.is_file():
            raise ParameterError(f"{src}: missing, or not a file of {outdir}")
        sources.append(src)
    return sources


def _copy_chosen(outdir: Path, sources: list[Path]) -> None:
    """``chosen/`` replaced as a whole by copies of ``sources``."""
    from .outdir import staged_folder

    with staged_folder(outdir / "chosen") as staging:
        for src in sources:
            atomic_write(staging / src.name, _copier(src))


def _remove_chosen(outdir: Path) -> None:
    """``chosen/`` gone in one step (renamed aside, then removed)."""
    from .._fileio import fresh_folder

    aside = fresh_folder(outdir, prefix=".chosen.", suffix=".unchosen")
    (outdir / "chosen").rename(aside / "chosen")
    shutil.rmtree(aside, ignore_errors=True)


def _choice_kept(outdir: Path, doc: dict[str, Any]) -> bool:
    """``chosen/`` holds what the record chose: the chosen variant's files, byte for byte, or
    nothing when none is chosen (a ``chosen`` that is a link is left alone: not ours)."""
    folder = outdir / "chosen"
    if folder.is_symlink():
        return True
    chosen = doc.get("chosen")
    if chosen is None:
        return not folder.exists()
    variant = next(v for v in doc["variants"] if v["index"] == chosen)
    for rel in variant["files"]:
        src, copy = outdir / rel, folder / Path(rel).name
        try:
            if copy.is_symlink() or read_input(copy, "curve") != read_input(src, "curve"):
                return False
        except (OSError, ChitrakarError):
            return False
    return True


def _copier(src: Path) -> Callable[[Any], object]:
    data = read_input(src, "curve")  # a variant's file, never a pipe or a device planted there
    return lambda handle: handle.write(data)
