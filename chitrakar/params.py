"""Every parameter of a portrait in one table: :class:`PortraitParams`, read as :data:`OPTIONS`.

Each field of :class:`PortraitParams` is declared with :func:`option`: its type and default,
what it may be (choices, or a range and how the check words it), the command line's help text
and flag, the Studio's label if the page offers it, whether the replay command gives it.
:data:`OPTIONS` is that table, one :class:`Option` a field, in the fields' order (the order of
``curve.json``'s ``params`` record, of ``chitrakar portrait --help`` and of the replay
command). Everything else is made from it: the checks (:meth:`PortraitParams.validate`), the
``portrait`` command's options (:func:`chitrakar.cli.portrait.portrait_options`), the replay
command (:func:`replay_command`) and the Studio's form (:class:`chitrakar.web.jobs.JobParams`).

The vocabularies of the stages live here too (stipplers, solvers, segmenters, tone maps, ...,
with their limits and defaults), and the stage modules take them from here. This module is a
leaf: of Chitrakar it imports only :mod:`chitrakar.errors` (numpy only to draw a seed).
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from .errors import ParameterError, param_word

# -- the vocabularies of the stages -------------------------------------------------------------

#: The fewest and most stipple points (vertices of the curve).
MIN_POINTS = 3
MAX_POINTS = 1_000_000
#: The most variants of one run (``--variants``, :func:`chitrakar.variants.make_variants`).
MAX_VARIANTS = 64
#: The Studio's tighter limits (a request from the page should never tie the machine up for an
#: hour): the most points and variants of one of its jobs.
STUDIO_MAX_POINTS = 100_000
STUDIO_MAX_VARIANTS = 24
#: The smallest photo side accepted, in pixels, and the working image's default long side.
MIN_SIDE = 32
DEFAULT_MAX_SIZE = 1000
#: Person segmenters by name (:data:`chitrakar.person.segment.SEGMENTERS` builds them).
SEGMENTERS = ("mediapipe", "maskrcnn", "none")
#: How the portrait is framed: the head around the chosen face, its head and shoulders, or the
#: whole photo (:data:`chitrakar.person.framing.FRAMINGS` holds the crops' sizes).
FRAMES = ("portrait", "shoulders", "full")
#: How the Laplacian of Gaussian is combined with the grey image (:func:`chitrakar.tone.enhance`).
ENHANCE_MODES = ("add", "multiply")
#: Stipplers by name (:data:`chitrakar.curve.stipple.STIPPLERS` holds them).
STIPPLERS = ("voronoi", "probabilistic")
#: How tone becomes stipple density: ``line`` inks the drawing to the tone at the pen's width
#: (:func:`chitrakar.curve.stipple.line_density`); ``linear`` is the paper's density = darkness.
TONE_MAPS = ("line", "linear")
#: Where the points go: ``face`` spends them on the head (:mod:`chitrakar.person.importance`),
#: ``none`` follows the tone alone.
IMPORTANCE_MAPS = ("face", "none")
#: Defaults of :func:`chitrakar.person.importance.portrait_darkness`: how dark the clothes are
#: drawn ...
DEFAULT_BODY = 0.35
#: ... and how much darker the features (both chosen on the likeness benchmark:
#: docs/decisions.md).
DEFAULT_FEATURES = 0.75
#: The portrait's looks (``--style``): ``open`` draws the skin as light as its tone (long
#: strokes cross it), ``engraved`` keeps a floor of line on the face oval's skin (its stipples
#: at most :data:`DEFAULT_SKIN_SPACING` face widths apart), ``outlined`` is open with the
#: person's outline against the blank background drawn as a stroke (a light cheek keeps its
#: edge), ``auto`` is open below :data:`ENGRAVED_FROM_POINTS` points and engraved from there
#: (:meth:`PortraitParams.resolved_style`; the benchmark behind it: docs/benchmarks.md).
STYLES = ("auto", "open", "engraved", "outlined")
#: The styles a resolved portrait has (``auto`` is resolved before anything is drawn).
DRAWN_STYLES = ("open", "engraved", "outlined")
#: ``auto`` is engraved from this many points on.
ENGRAVED_FROM_POINTS = 30_000
#: The engraved style's floor: the skin's stipple spacing at most this many face widths.
DEFAULT_SKIN_SPACING = 0.04
#: The drawing's long side and the pen's width on paper, in mm (as ``[drawing] size`` and
#: ``[pen] width`` of the drawing configuration).
DEFAULT_SIZE_MM = 150.0
DEFAULT_PEN_MM = 0.5
#: Tour heuristics by name, with a one-line description.
SOLVERS: dict[str, str] = {
    "ils": "greedy edge; 2-opt, Or-opt and 3-opt; double-bridge kicks (effort x n); chained 3-opt",
    "lk": (
        "alpha-nearness candidates (LKH's), a chained sequential 4-opt descent, then kicks "
        "repaired with Lin-Kernighan flip chains: slower, shorter (quality mode)"
    ),
    "greedy-2opt": "greedy edge, then 2-opt + Or-opt only; no kicks (fastest)",
}
#: Default kicks per point of the iterated local search, and the most a run takes: 100 x the
#: default's length gain is long gone by then, and beyond it a run takes hours (a time budget
#: bounds a run by time instead).
DEFAULT_EFFORT = 0.6
MAX_EFFORT = 100.0
#: Crossing removal methods: the exact grid search, or the paper's raster method.
UNCROSS_METHODS = ("exact", "raster")
#: The darkness of the eyes' and lips' outline strokes (:func:`chitrakar.person.importance.
#: contour_strokes`): they help most where points are few (docs/decisions.md).
DEFAULT_OUTLINES = 1.0
#: The default lift of the tour (:attr:`chitrakar.curve.records.CurveParams.lift`; chosen on
#: the likeness benchmark: docs/decisions.md).
DEFAULT_LIFT = 0.1
#: The default rounds of vertex moves after the tour
#: (:attr:`chitrakar.curve.records.CurveParams.refine`; chosen on the likeness benchmark:
#: docs/decisions.md).
DEFAULT_REFINE = 2


# -- the table ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Option:
    """One parameter of a portrait: a row of the table (:data:`OPTIONS`).

    Attributes
    ----------
    name : str
        The field of :class:`PortraitParams` (and the key of ``curve.json``'s ``params``).
    type : type
        ``int``, ``float``, ``str`` or ``bool``: the value's type.
    default : object
        The default value.
    optional : bool
        None is a value too (then: a fresh seed, the clearest person, ...).
    choices : tuple, optional
        The values it may take; else ``low`` and ``high`` bound it (each included unless
        ``low_open`` / ``high_open``), and a float must be finite.
    rule : str
        What the check says after the parameter's name (``"must be at least 32"``).
    unit : str, optional
        The value's unit, in messages (``"mm"``).
    flag, short : str, optional
        The ``portrait`` command's long and short flag; ``flag`` None: not on the command line.
    help, metavar : str
        The command line's help text and value name.
    length : bool
        On the command line a length with its unit (``150mm``, ``6in``), converted to ``unit``.
    label : str, optional
        The Studio's label, where the page offers the parameter.
    choice_labels : tuple of str, optional
        The Studio's words for each of ``choices``.
    replay : bool
        The replay command (:func:`replay_command`) gives it, when it is not None.
    """

    name: str
    type: type
    default: Any
    optional: bool = False
    choices: tuple[Any, ...] | None = None
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    rule: str = ""
    unit: str | None = None
    flag: str | None = None
    short: str | None = None
    help: str = ""
    metavar: str | None = None
    length: bool = False
    label: str | None = None
    choice_labels: tuple[str, ...] | None = None
    replay: bool = True

    def error(self, value: Any) -> ParameterError:
        """The error for ``value``, which breaks :attr:`rule`."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            shown = repr(value)
        elif isinstance(value, int):
            shown = f"{value:,}"
        else:
            shown = str(value) + (f" {self.unit}" if self.unit else "")
        return ParameterError(f"{param_word(self.name)} {self.rule}, got {shown}", param=self.name)

    def check(self, value: Any) -> None:
        """Raise :class:`ParameterError` unless ``value`` is one this parameter takes."""
        if value is None and self.optional:
            return
        if self.type is float and not math.isfinite(value):
            raise ParameterError(
                f"{param_word(self.name)} must be a finite number, got {value}", param=self.name
            )
        if self.choices is not None:
            if value not in self.choices:
                raise self.error(value)
            return
        low_ok = self.low is None or (value > self.low if self.low_open else value >= self.low)
        high_ok = self.high is None or (value < self.high if self.high_open else value <= self.high)
        if not (low_ok and high_ok):
            raise self.error(value)

    def cli_default(self) -> Any:
        """The default as the command line writes it (a length with its unit)."""
        return f"{self.default:g}{self.unit}" if self.length else self.default

    def cli_value(self, value: Any) -> str:
        """``value`` as the command line takes it back exactly (for the replay command)."""
        if self.length:
            short = f"{value:g}"
            return (short if float(short) == value else repr(float(value))) + str(self.unit)
        return repr(value) if isinstance(value, float) else str(value)


T = TypeVar("T")


def option(default: T, **row: Any) -> T:
    """A field of :class:`PortraitParams` with its row of the table (:class:`Option`'s
    attributes but name, type and default, which the field gives)."""
    return typing.cast(T, dataclasses.field(default=default, metadata={"option": row}))


def _choices_rule(choices: tuple[Any, ...]) -> str:
    return "must be one of " + ", ".join(map(str, choices))


@dataclass(frozen=True)
class PortraitParams:
    """Every parameter of a portrait; all of them are recorded in ``curve.json``.

    Each field is a row of the table (:func:`option`, :data:`OPTIONS`).
    """

    points: int = option(
        10_000,
        low=MIN_POINTS,
        high=MAX_POINTS,
        rule=f"must be between {MIN_POINTS} and {MAX_POINTS:,}",
        flag="--points",
        short="-n",
        help="Number of stipple points (vertices of the curve), 3 to 1,000,000.",
        label="Points",
    )
    seed: int | None = option(
        None,
        low=0,
        high=2**63,
        high_open=True,
        rule="must be between 0 and 2**63 - 1",
        flag="--seed",
        short="-s",
        help="Random seed; the same seed and options give the same curve. [default: fresh]",
        label="Seed",
    )
    max_size: int = option(
        DEFAULT_MAX_SIZE,
        low=MIN_SIDE,
        rule=f"must be at least {MIN_SIDE}",
        flag="--max-size",
        help="Long side of the working image in pixels (larger photos are shrunk).",
        label="Working size (px)",
    )
    segmenter: str = option(
        "mediapipe",
        choices=SEGMENTERS,
        flag="--segmenter",
        help="Person segmentation: mediapipe; maskrcnn (the paper's; needs the maskrcnn extra "
        "and COCO weights); none keeps the whole photo.",
        label="Segmenter",
    )
    frame: str = option(
        "portrait",
        choices=FRAMES,
        flag="--frame",
        help="portrait: crop to the head around the chosen face; shoulders: its head and "
        "shoulders; full: the whole photo.",
        label="Framing",
        choice_labels=("Head", "Head and shoulders", "Whole photo"),
    )
    person: int | None = option(
        None,
        low=1,
        rule="counts from 1",
        flag="--person",
        help="Draw person K (numbered from the left; see chitrakar people PHOTO).",
        label="Person",
    )
    weights: str | None = option(
        None,
        flag="--weights",
        metavar="FILE",
        help="Mask R-CNN weights (.pth state dict) [default: torchvision's cache].",
    )
    mask_threshold: float = option(0.5)
    feather_px: float = option(4.0)
    cat: str = option("CAT16")
    sigma: float = option(1.0)
    laplace_radius: int = option(
        1, choices=(1,), rule="must be 1 (only the paper's 3 x 3 Laplacian is implemented)"
    )
    enhance: str = option(
        "add",
        choices=ENHANCE_MODES,
        flag="--enhance",
        help="How the Laplacian of Gaussian is combined with the grey image.",
    )
    enhance_weight: float = option(
        1.0,
        low=0.0,
        rule="must not be negative",
        flag="--enhance-weight",
        help="Strength of the LoG (edge-emphasis) term (0: no enhancement).",
    )
    stippler: str = option(
        "voronoi",
        choices=STIPPLERS,
        flag="--stippler",
        help="Weighted Voronoi (even, the best likeness) or the paper's probabilistic stippling.",
        label="Stippler",
        choice_labels=("Weighted Voronoi (even)", "Probabilistic (the paper's)"),
    )
    gamma: float = option(
        1.0,
        low=0.0,
        low_open=True,
        rule="must be positive",
        flag="--gamma",
        help="Darkness exponent for stippling (>1: more points in the darkest areas).",
    )
    black: float = option(
        0.0,
        low=0.0,
        high=1.0,
        high_open=True,
        rule="must be in [0, 1)",
        flag="--black",
        help="Tone level that becomes full black (0..1).",
    )
    white: float = option(
        1.0,
        low=0.0,
        low_open=True,
        high=1.0,
        rule="must be in (0, 1]",
        flag="--white",
        help="Tone level that becomes full white (0..1).",
    )
    contrast: float = option(
        1.3,
        low=0.0,
        low_open=True,
        rule="must be positive",
        flag="--contrast",
        help="Contrast around mid grey (1: unchanged).",
        label="Contrast",
    )
    invert: bool = option(
        False, flag="--invert", help="Swap dark and light (for light ink on dark paper)."
    )
    white_cutoff: float = option(
        1.0,
        low=0.0,
        low_open=True,
        high=1.0,
        rule="must be in (0, 1]",
        flag="--white-cutoff",
        help="No points where the tone is at least this light (e.g. 0.95).",
        label="White cut-off",
    )
    features: float = option(
        DEFAULT_FEATURES,
        low=0.0,
        high=20.0,
        rule="must be in [0, 20]",
        flag="--features",
        help="Eyes, brows, nose and lips drawn up to 1+W times darker, so they stay crisp "
        "(MediaPipe face landmarks; 0 = off).",
    )
    outlines: float = option(
        DEFAULT_OUTLINES,
        low=0.0,
        high=1.0,
        rule="must be in [0, 1]",
        flag="--outlines",
        help="Darkness of the eyes' and lips' outlines, drawn as strokes one pen wide so the "
        "line traces the lids and the mouth (0: none; needs --features > 0).",
    )
    tone_map: str = option(
        "line",
        choices=TONE_MAPS,
        flag="--tone-map",
        help="line: the drawn ink follows the tone at the pen's width; linear: the paper's "
        "density = darkness.",
    )
    importance: str = option(
        "face",
        choices=IMPORTANCE_MAPS,
        flag="--importance",
        help="face: spend the points on the head (face tones stretched, dark hair capped, "
        "clothes drawn lighter); none: follow the tone alone.",
        label="Importance",
        choice_labels=("The face first", "The tone alone"),
    )
    body: float = option(
        DEFAULT_BODY,
        low=0.0,
        high=1.0,
        rule="must be in [0, 1]",
        flag="--body",
        help="With --importance face: how dark the clothes are drawn (0..1 of their tone).",
    )
    #: The portrait's looks (:data:`STYLES`; :meth:`resolved_style`).
    style: str = option(
        "auto",
        choices=STYLES,
        flag="--style",
        help="open: the skin as light as its tone; engraved: a floor of line on the face's "
        "skin (no long bare strokes); outlined: open, with the person's outline against the "
        f"blank background drawn; auto: open below {ENGRAVED_FROM_POINTS:,} points, "
        "engraved from there.",
        label="Style",
        choice_labels=("By the points", "Open skin", "Engraved skin", "Outlined"),
    )
    skin_spacing: float = option(
        DEFAULT_SKIN_SPACING,
        low=0.0,
        low_open=True,
        high=1.0,
        rule="must be in (0, 1] face widths",
        flag="--skin-spacing",
        metavar="FACE_WIDTHS",
        help="With --style engraved: the skin's stipples at most this far apart, in face "
        "widths (smaller: a darker skin).",
    )
    size_mm: float = option(
        DEFAULT_SIZE_MM,
        low=10.0,
        high=5000.0,
        rule="must be between 10 mm and 5 m",
        unit="mm",
        flag="--size",
        length=True,
        help="Long side of the drawing on paper (e.g. 150mm, 6in).",
        label="Size (mm)",
    )
    pen_mm: float = option(
        DEFAULT_PEN_MM,
        low=0.05,  # and at most a tenth of the size (PortraitParams.validate)
        rule="must be between 0.05 mm and a tenth of the size",
        unit="mm",
        flag="--pen",
        length=True,
        help="Width of the pen's line on paper (e.g. 0.5mm); the pictures draw it to scale.",
        label="Pen (mm)",
    )
    solver: str = option(
        "ils",
        choices=tuple(SOLVERS),
        flag="--solver",
        help="Tour heuristic: ils (default), lk (shorter, slower), greedy-2opt (fastest).",
    )
    effort: float = option(
        DEFAULT_EFFORT,
        low=0.0,
        high=MAX_EFFORT,
        rule=f"must be between 0 and {MAX_EFFORT:g} kicks per point",
        flag="--effort",
        help="Perturbation kicks per point for ils / lk (more: shorter tour, slower).",
    )
    time_budget: float | None = option(
        None,
        low=0.0,
        low_open=True,
        high=3600.0,
        rule="must be in (0, 3600] s",
        flag="--time-budget",
        metavar="SECONDS",
        help="Quality mode: improve the tour for this long instead of --effort. The kicks "
        "done are recorded, so the run replays exactly.",
        replay=False,  # the replay gives the kicks it did as --effort
    )
    uncross: str = option(
        "exact",
        choices=UNCROSS_METHODS,
        flag="--uncross",
        help="Crossing removal: exact grid search, or the paper's raster method (Bresenham "
        "+ 2-opt) finished by the exact pass.",
    )
    raster_connectivity: int = option(8, choices=(4, 8), rule="must be 4 or 8")
    #: The tour runs along the tone's level lines (:attr:`chitrakar.curve.CurveParams.lift`;
    #: 0: a plain tour).
    lift: float = option(
        DEFAULT_LIFT,
        low=0.0,
        high=10.0,
        rule="must be in [0, 10]",
        flag="--lift",
        help="How strongly the tour follows the tone's level lines, so strokes run along the "
        "face's shapes (0: the plain shortest tour).",
    )
    #: Rounds of vertex moves after the tour, so the line's ink follows the density
    #: (:func:`chitrakar.curve.refine.refine_vertices`; 0: none).
    refine: int = option(
        DEFAULT_REFINE,
        low=0,
        high=100,
        rule="must be between 0 and 100 rounds",
        flag="--refine",
        metavar="ROUNDS",
        help="Rounds of small vertex moves after the tour, so the line's ink follows the tone "
        "(0: none).",
    )

    def validate(self) -> None:
        """Raise :class:`ParameterError` for any impossible value (NaN and infinity too);
        its ``param`` names the field."""
        for row in OPTIONS.values():
            row.check(getattr(self, row.name))
        if not self.black < self.white:
            raise ParameterError(
                f"black must be below white, got {self.black} and {self.white}", param="black"
            )
        if self.style == "engraved" and self.tone_map != "line":
            raise ParameterError(
                "style engraved needs the line tone map (tone_map line)", param="style"
            )
        if self.pen_mm > 0.1 * self.size_mm:
            raise OPTIONS["pen_mm"].error(self.pen_mm)

    def resolved_style(self) -> str:
        """The style drawn (:data:`DRAWN_STYLES`): ``auto`` is engraved from
        :data:`ENGRAVED_FROM_POINTS` points on (with the line tone map, which the floor
        needs), open below."""
        if self.style != "auto":
            return self.style
        engraved = self.points >= ENGRAVED_FROM_POINTS and self.tone_map == "line"
        return "engraved" if engraved else "open"

    def with_style(self) -> PortraitParams:
        """The same parameters with the style resolved (``auto`` replaced by the style drawn),
        so that ``curve.json`` and the replay command say what was drawn."""
        style = self.resolved_style()
        return self if style == self.style else dataclasses.replace(self, style=style)

    def pen_px(self, width: int, height: int) -> float:
        """The pen's width in pixels of a ``width`` x ``height`` working image."""
        return self.pen_mm / self.size_mm * max(width, height)

    def with_seed(self) -> PortraitParams:
        """The same parameters with a concrete seed (drawn fresh if none was given)."""
        if self.seed is not None:
            return self
        import numpy as np

        fresh = int(np.random.SeedSequence().generate_state(1, np.uint32)[0])
        return dataclasses.replace(self, seed=fresh)


def _table() -> dict[str, Option]:
    hints = typing.get_type_hints(PortraitParams)
    table = {}
    for spec in dataclasses.fields(PortraitParams):
        hint = hints[spec.name]
        kinds = [t for t in typing.get_args(hint) if t is not type(None)]
        optional = isinstance(hint, types.UnionType)
        row = dict(spec.metadata["option"])
        if "choices" in row and "rule" not in row:
            row["rule"] = _choices_rule(row["choices"])
        table[spec.name] = Option(
            spec.name, kinds[0] if optional else hint, spec.default, optional, **row
        )
    return table


#: The table: every parameter of a portrait, in the order of :class:`PortraitParams`' fields.
OPTIONS: dict[str, Option] = _table()


def flag(name: str) -> str:
    """How the command line names parameter ``name``: its flag (``size_mm`` -> ``--size``);
    a command's own option (``variants``) by its name; a parameter the command line does
    not set by its plain name (:func:`chitrakar.errors.param_word`)."""
    row = OPTIONS.get(name)
    if row is None:
        return "--" + name.replace("_", "-")
    return row.flag or param_word(name)


def label(name: str) -> str:
    """How the Studio names parameter ``name``: its label, else its plain name."""
    row = OPTIONS.get(name)
    return (row.label if row is not None else None) or param_word(name)


def replay_command(photo: str, params: PortraitParams, outdir: Path, kicks: int) -> list[str]:
    """The command line that regenerates this exact curve (seed and kicks included): every
    parameter the command line sets, in the table's order; a time budget is replaced by the
    kicks it did, as ``--effort``."""
    argv = ["chitrakar", "portrait", photo, "-o", str(outdir)]
    for row in OPTIONS.values():
        value = getattr(params, row.name)
        if row.name == "effort" and params.time_budget is not None:
            value = kicks / params.points
        if row.flag is None or not row.replay or value is None:
            continue
        if row.type is bool:
            argv += [row.flag] if value else []
        else:
            argv += [row.flag, row.cli_value(value)]
    return argv
