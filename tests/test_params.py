"""The one option table (chitrakar.params): the dataclass, the command line, the replay
command and the Studio's form all made from it; errors naming their parameter."""

from __future__ import annotations

import ast
import dataclasses
import math
import pickle
import subprocess
import sys
import typing
from pathlib import Path

import click
import pytest
from _harness import SMALL_PORTRAIT, run_cli, usage_error_line

from chitrakar import params
from chitrakar.cli import main
from chitrakar.cli.portrait import portrait, portrait_params
from chitrakar.errors import ParameterError, SegmentationError
from chitrakar.params import OPTIONS, PortraitParams, replay_command

#: Parameters with a value the check refuses (and the words the refusal starts with).
BAD = {
    "points": (2, "points must be between 3 and 1,000,000, got 2"),
    "seed": (-1, "seed must be between 0 and 2**63 - 1"),
    "max_size": (10, "max size must be at least 32, got 10"),
    "segmenter": ("sam", "segmenter must be one of mediapipe, maskrcnn, none, got 'sam'"),
    "frame": ("square", "frame must be one of portrait, shoulders, full, got 'square'"),
    "person": (0, "person counts from 1, got 0"),
    "mask_threshold": (math.nan, "mask threshold must be a finite number, got nan"),
    "feather_px": (math.inf, "feather px must be a finite number, got inf"),
    "sigma": (-math.inf, "sigma must be a finite number, got -inf"),
    "laplace_radius": (2, "laplace radius must be 1"),
    "enhance": ("sub", "enhance must be one of add, multiply"),
    "enhance_weight": (-1.0, "enhance weight must not be negative, got -1.0"),
    "stippler": ("grid", "stippler must be one of voronoi, probabilistic"),
    "gamma": (0.0, "gamma must be positive"),
    "black": (-0.1, "black must be in [0, 1)"),
    "white": (1.5, "white must be in (0, 1]"),
    "contrast": (math.inf, "contrast must be a finite number"),
    "white_cutoff": (0.0, "white cutoff must be in (0, 1]"),
    "features": (21.0, "features must be in [0, 20]"),
    "tone_map": ("log", "tone map must be one of line, linear"),
    "importance": ("all", "importance must be one of face, none"),
    "body": (2.0, "body must be in [0, 1]"),
    "size_mm": (3.0, "size must be between 10 mm and 5 m, got 3.0 mm"),
    "pen_mm": (0.01, "pen must be between 0.05 mm and a tenth of the size, got 0.01 mm"),
    "solver": ("2opt", "solver must be one of ils, lk, greedy-2opt, got '2opt'"),
    "effort": (1e12, "effort must be between 0 and 100 kicks per point"),
    "time_budget": (0.0, "time budget must be in (0, 3600] s"),
    "uncross": ("none", "uncross must be one of exact, raster"),
    "raster_connectivity": (6, "raster connectivity must be 4 or 8"),
    "lift": (-0.1, "lift must be in [0, 10], got -0.1"),
    "refine": (101, "refine must be between 0 and 100 rounds, got 101"),
    "outlines": (1.5, "outlines must be in [0, 1], got 1.5"),
    "style": ("etched", "style must be one of auto, open, engraved, outlined, got 'etched'"),
    "skin_spacing": (0.0, "skin spacing must be in (0, 1] face widths, got 0.0"),
}

#: Every parameter the command line sets away from its default.
ODD = PortraitParams(
    points=1234,
    seed=2**63 - 1,
    max_size=640,
    segmenter="none",
    frame="full",
    person=2,
    weights="coco.pth",
    enhance="multiply",
    enhance_weight=0.3,
    stippler="probabilistic",
    gamma=1.7,
    black=0.05,
    white=0.9,
    contrast=1.25,
    invert=True,
    white_cutoff=0.95,
    features=0.5,
    tone_map="linear",
    importance="none",
    body=0.2,
    style="open",
    skin_spacing=0.05,
    size_mm=152.4,
    pen_mm=0.3,
    solver="lk",
    effort=1.0 / 3.0,
    uncross="raster",
)


def parsed(argv: list[str]) -> PortraitParams:
    """The parameters the ``portrait`` command makes of ``argv`` (parsed, not run)."""
    assert argv[:2] == ["chitrakar", "portrait"]
    with portrait.make_context("portrait", argv[2:]) as ctx:
        return portrait_params(dict(ctx.params))


# -- the table and the dataclass ----------------------------------------------------------------


def test_the_table_is_the_dataclass() -> None:
    fields = dataclasses.fields(PortraitParams)
    assert list(OPTIONS) == [f.name for f in fields]
    hints = typing.get_type_hints(PortraitParams)
    defaults = PortraitParams()
    for row in OPTIONS.values():
        assert row.default == getattr(defaults, row.name)
        assert hints[row.name] == (row.type | None if row.optional else row.type), row.name
        assert row.choices is None or row.default in row.choices, row.name
        if row.flag is not None:
            assert row.flag.startswith("--") and row.help, row.name
        assert row.choice_labels is None or len(row.choice_labels) == len(row.choices or ())
    defaults.validate()


def test_the_record_in_curve_json_keeps_its_fields_and_defaults() -> None:
    # curve.json's "params" is dataclasses.asdict(PortraitParams): its keys, order and
    # defaults are the table's, and were these before the table existed
    assert dataclasses.asdict(PortraitParams()) == {
        "points": 10_000, "seed": None, "max_size": 1000, "segmenter": "mediapipe",
        "frame": "portrait", "person": None, "weights": None, "mask_threshold": 0.5,
        "feather_px": 4.0, "cat": "CAT16", "sigma": 1.0, "laplace_radius": 1, "enhance": "add",
        "enhance_weight": 1.0, "stippler": "voronoi", "gamma": 1.0, "black": 0.0, "white": 1.0,
        "contrast": 1.3, "invert": False, "white_cutoff": 1.0, "features": 0.75,
        "outlines": 1.0, "tone_map": "line", "importance": "face", "body": 0.35, "style": "auto",
        "skin_spacing": 0.04, "size_mm": 150.0,
        "pen_mm": 0.5, "solver": "ils", "effort": 0.6, "time_budget": None,
        "uncross": "exact", "raster_connectivity": 8, "lift": 0.1, "refine": 2,
    }  # fmt: skip
    assert list(dataclasses.asdict(PortraitParams())) == list(OPTIONS)


@pytest.mark.parametrize("name", list(BAD))
def test_every_check_names_its_parameter(name: str) -> None:
    value, says = BAD[name]
    with pytest.raises(ParameterError) as error:
        dataclasses.replace(PortraitParams(), **{name: value}).validate()
    assert error.value.param == name
    assert str(error.value).startswith(says), str(error.value)


def test_every_checked_parameter_is_tried() -> None:
    checked = {n for n, row in OPTIONS.items() if row.rule or row.choices or row.type is float}
    assert checked == set(BAD)


def test_the_checks_across_parameters() -> None:
    with pytest.raises(ParameterError, match="black must be below white") as error:
        PortraitParams(black=0.6, white=0.5).validate()
    assert error.value.param == "black"
    with pytest.raises(ParameterError, match=r"a tenth of the size, got 2\.0 mm") as error:
        PortraitParams(size_mm=10.0, pen_mm=2.0).validate()
    assert error.value.param == "pen_mm"
    PortraitParams(size_mm=20.0, pen_mm=2.0, black=0.5, white=0.6).validate()


def test_the_style_auto_is_engraved_from_its_point_count_and_resolves_before_drawing() -> None:
    below = PortraitParams(points=params.ENGRAVED_FROM_POINTS - 1)
    at = PortraitParams(points=params.ENGRAVED_FROM_POINTS)
    assert below.style == at.style == "auto"
    assert (below.resolved_style(), at.resolved_style()) == ("open", "engraved")
    assert at.with_style().style == "engraved" and below.with_style().style == "open"
    # the floor needs the line tone map: auto draws the paper's linear map open
    assert dataclasses.replace(at, tone_map="linear").resolved_style() == "open"
    for style in ("open", "engraved"):  # an explicit style is kept at any count
        assert PortraitParams(points=3_000, style=style).with_style().style == style
    with pytest.raises(ParameterError, match="style engraved needs the line tone map") as error:
        PortraitParams(style="engraved", tone_map="linear").validate()
    assert error.value.param == "style"


def test_the_stages_take_their_vocabularies_from_the_table() -> None:
    from chitrakar import tone
    from chitrakar.curve import records, stipple, tour
    from chitrakar.person import importance, segment
    from chitrakar.photo import capture

    assert tuple(segment.SEGMENTERS) == params.SEGMENTERS == OPTIONS["segmenter"].choices
    assert tuple(stipple.STIPPLERS) == params.STIPPLERS == OPTIONS["stippler"].choices
    assert tour.SOLVERS is params.SOLVERS and tuple(params.SOLVERS) == OPTIONS["solver"].choices
    assert tone.ENHANCE_MODES is params.ENHANCE_MODES
    assert stipple.MAX_POINTS == OPTIONS["points"].high == params.MAX_POINTS
    assert capture.MIN_SIDE == OPTIONS["max_size"].low == params.MIN_SIDE
    darkness = importance.portrait_darkness.__kwdefaults__ or {}
    assert (darkness["body"], darkness["features"]) == (
        params.DEFAULT_BODY,
        params.DEFAULT_FEATURES,
    )
    for stage in (records, stipple, segment, capture, importance):
        for name in ("DEFAULT_EFFORT", "SOLVERS", "UNCROSS_METHODS", "DEFAULT_MAX_SIZE"):
            # moved: defined in params only (a stage may import a name it uses)
            assert getattr(stage, name, None) in (None, getattr(params, name))
    curve = records.CurveParams.of(ODD)
    assert (curve.points, curve.solver, curve.uncross) == (1234, "lk", "raster")
    # a portrait's curve takes the table's defaults (a bare CurveParams has no lift, no refine)
    made = records.CurveParams.of(PortraitParams(seed=1))
    for spec in dataclasses.fields(records.CurveParams):
        if spec.name not in ("seed", "repair_scratches"):
            assert getattr(made, spec.name) == OPTIONS[spec.name].default, spec.name
    assert records.CurveParams(points=3, seed=1) == dataclasses.replace(
        records.CurveParams.of(PortraitParams(points=3, seed=1)), lift=0.0, refine=0
    )


@pytest.mark.subprocess
def test_params_is_a_leaf() -> None:
    tree = ast.parse(Path(params.__file__).read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            imported.add("." * node.level + (node.module or ""))
        elif isinstance(node, ast.Import):
            imported.update(alias.name for alias in node.names)
    ours = {name for name in imported if name.startswith(".") or name.startswith("chitrakar")}
    assert ours == {".errors"}, ours
    # what importing it loads beyond the package root: errors, and no numpy
    code = (
        "import sys, chitrakar; before = set(sys.modules); import chitrakar.params; "
        "print(sorted(m for m in set(sys.modules) - before if 'chitrakar' in m or 'numpy' in m))"
    )
    loaded = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert loaded.stdout.strip() == "['chitrakar.errors', 'chitrakar.params']"


# -- the command line ----------------------------------------------------------------------------


def test_the_portrait_command_has_an_option_for_every_flag_of_the_table() -> None:
    options = {p.name: p for p in portrait.params if isinstance(p, click.Option)}
    for row in OPTIONS.values():
        if row.flag is None:
            assert row.name not in options
            continue
        option = options[row.name]
        assert row.flag in option.opts and (row.short is None or row.short in option.opts)
        assert option.help == row.help
        if row.choices is not None:
            assert isinstance(option.type, click.Choice)
            assert tuple(option.type.choices) == row.choices
        if row.type is not bool:
            assert option.default == row.cli_default()
    help_text = portrait.get_help(click.Context(portrait, info_name="portrait"))
    for row in OPTIONS.values():
        if row.flag is not None:
            assert row.flag in help_text
    assert "--size TEXT" in help_text and "[default: 150mm]" in help_text


def test_the_command_line_makes_the_defaults_and_parses_lengths() -> None:
    assert parsed(["chitrakar", "portrait", "x.png"]) == PortraitParams()
    made = parsed(["chitrakar", "portrait", "x.png", "--size", "6in", "--pen", "0.5mm"])
    assert made.size_mm == pytest.approx(152.4) and made.pen_mm == 0.5


# -- the replay command --------------------------------------------------------------------------


def test_the_replay_command_parses_back_to_the_same_parameters() -> None:
    argv = replay_command("x.png", ODD, Path("out/x"), kicks=0)
    assert parsed(argv) == ODD
    assert argv[:5] == ["chitrakar", "portrait", "x.png", "-o", "out/x"]
    assert parsed(replay_command("x.png", PortraitParams(seed=3), Path("o"), 0)) == PortraitParams(
        seed=3
    )


def test_a_time_budget_replays_as_the_kicks_it_did() -> None:
    timed = dataclasses.replace(ODD, time_budget=5.0)
    argv = replay_command("x.png", timed, Path("o"), kicks=617)
    assert "--time-budget" not in argv
    again = parsed(argv)
    assert again.effort == 617 / 1234 and again.time_budget is None
    assert again == dataclasses.replace(ODD, effort=617 / 1234)


def test_the_replay_command_gives_what_it_gave_before_the_table() -> None:
    # the same flags and values as the hand-written command had (the order is the table's),
    # and --lift, --refine, --outlines, --style and --skin-spacing, which came later
    def pairs(argv: list[str]) -> set[tuple[str, ...]]:
        out, k = set(), 5
        while k < len(argv):
            if argv[k] == "--invert":
                out.add((argv[k],))
                k += 1
            else:
                out.add((argv[k], argv[k + 1]))
                k += 2
        return out

    before = (
        "--points 10000 --seed 5 --segmenter mediapipe --frame portrait --stippler voronoi "
        "--enhance add --enhance-weight 1.0 --gamma 1.0 --black 0.0 --white 1.0 --contrast 1.3 "
        "--white-cutoff 1.0 --features 0.75 --importance face --body 0.35 --tone-map line "
        "--size 200mm --pen 0.3mm --max-size 1000 --solver ils --effort 0.6 --uncross exact "
        "--person 2 --weights w.pth --invert --lift 0.1 --refine 2 --outlines 1.0 "
        "--style auto --skin-spacing 0.04"
    ).split()
    odd = PortraitParams(seed=5, person=2, weights="w.pth", invert=True, size_mm=200, pen_mm=0.3)
    argv = replay_command("x.png", odd, Path("out/x"), 0)
    assert pairs(argv) == pairs(["chitrakar", "portrait", "x.png", "-o", "out/x", *before])
    assert len(argv) == 5 + len(before)


# -- the Studio's form ---------------------------------------------------------------------------


def test_the_form_takes_the_tables_names_defaults_choices_and_labels() -> None:
    from chitrakar.web import jobs

    form = jobs.form_fields()
    # the Studio's own fields: how many variants, and the sitting time that chooses the points
    portrait_fields = [name for name in form if name not in ("variants", "draw_time_min")]
    assert set(portrait_fields) == {name for name, row in OPTIONS.items() if row.label}
    defaults = jobs.JobParams()
    for name in portrait_fields:
        row = OPTIONS[name]
        if name == "size_mm":  # none given: the server's drawing size (its [drawing] size)
            assert defaults.size_mm is None is form[name]["default"]
            continue
        assert getattr(defaults, name) == row.default == form[name]["default"]
        assert form[name]["label"] == row.label
        if row.choices is not None:
            assert tuple(form[name]["choices"]) == row.choices
    assert form["frame"]["choice_labels"] == ["Head", "Head and shoulders", "Whole photo"]
    # the web's own limits are tighter; its own field is its own
    assert form["points"]["max"] == params.STUDIO_MAX_POINTS < params.MAX_POINTS
    assert form["max_size"]["max"] == jobs.MAX_WORKING_SIZE
    assert form["seed"]["max"] == 2**63 - 1 and form["person"] == {
        "label": "Person",
        "default": None,
        "min": 1,
        "max": None,
    }
    assert form["variants"]["default"] == jobs.DEFAULT_VARIANTS
    assert defaults.portrait_params() == PortraitParams()


# -- errors that name their parameter ------------------------------------------------------------


def test_an_error_is_named_by_flag_on_the_command_line_and_by_label_in_the_studio(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from chitrakar.web import jobs

    error = ParameterError("max size must be at least 32, got 10", param="max_size")
    assert error.render(params.flag) == "--max-size must be at least 32, got 10"
    assert jobs.message(error) == "Working size (px) must be at least 32, got 10"
    with pytest.raises(SystemExit) as exit_info:
        main(["portrait", "x.png", "--size", "3mm", "-q"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err == "chitrakar: error: --size must be between 10 mm and 5 m, got 3.0 mm\n"


def test_the_command_line_keeps_its_error_lines(capsys: pytest.CaptureFixture[str]) -> None:
    cases = {
        ("--points", "2"): "--points must be between 3 and 1,000,000, got 2",
        ("--person", "0"): "--person counts from 1, got 0",
        ("--max-size", "10"): "--max-size must be at least 32, got 10",
        ("--pen", "40mm"): "--pen must be between 0.05 mm and a tenth of the size, got 40.0 mm",
        ("--size", "150"): "--size needs a unit, e.g. 150mm",
        ("--black", "0.6", "--white", "0.5"): "--black must be below white, got 0.6 and 0.5",
    }
    for extra, line in cases.items():
        with pytest.raises(SystemExit):
            main(["portrait", "x.png", "-q", *extra])
        assert capsys.readouterr().err == f"chitrakar: error: {line}\n", extra


def test_advice_is_for_the_command_line_only() -> None:
    from chitrakar.web import jobs

    error = SegmentationError("no person found", advice="use {segmenter} none to keep all")
    assert str(error) == "no person found; use segmenter none to keep all"
    assert error.render(params.flag) == "no person found; use --segmenter none to keep all"
    assert jobs.message(error) == "no person found"
    # a command's own option is its flag; a parameter without one is its plain name
    assert params.flag("variants") == "--variants" and params.flag("feather_px") == "feather px"
    assert params.flag("size_mm") == "--size" and params.label("frame") == "Framing"


def test_an_error_keeps_its_parameter_across_processes() -> None:
    error = ParameterError("pen must be ...", param="pen_mm")
    again = pickle.loads(pickle.dumps(error))
    assert again.param == "pen_mm" and again.render(params.flag) == "--pen must be ..."
    advised = pickle.loads(pickle.dumps(SegmentationError("x", advice="see {person}")))
    assert str(advised) == "x; see person"


def test_the_library_names_no_flag() -> None:
    # the messages (what is raised, and the constants messages are made of) name parameters
    # by field; the front ends put in their flags or labels
    root = Path(params.__file__).parent
    stages = ["params.py", "curve/stipple.py", "person/segment.py", "person/maskrcnn.py"]
    others = ["photo/capture.py", "photo/camera.py", "person/_litert.py", "tone.py", "variants.py"]
    for name in [*stages, *others, "machine/job.py", "machine/plotter.py", "machine/request.py"]:
        tree = ast.parse((root / name).read_text())
        messages: list[ast.AST] = [n for n in ast.walk(tree) if isinstance(n, ast.Raise)]
        messages += [
            n
            for n in ast.walk(tree)
            if isinstance(n, ast.Call) and ast.unparse(n.func).endswith(("Error", "Unavailable"))
        ]
        messages += [
            n.value
            for n in tree.body
            if isinstance(n, ast.Assign)
            and all(isinstance(t, ast.Name) for t in n.targets)
            and all(t.id.isupper() for t in n.targets if isinstance(t, ast.Name))
        ]
        for node in messages:
            for part in ast.walk(node):
                if isinstance(part, ast.Constant) and isinstance(part.value, str):
                    assert "--" not in part.value, (name, part.value)


# hostile inputs (from the hostile passes)


@pytest.mark.parametrize(
    ("option", "says"),
    [
        (["--gamma", "nan"], "--gamma must be a finite number"),
        (["--contrast", "inf"], "--contrast must be a finite number"),
        (["--enhance-weight", "inf"], "--enhance-weight must be a finite number"),
        (["--enhance-weight", "-1"], "--enhance-weight must not be negative"),
        (["--effort", "nan"], "--effort must be a finite number"),
        (["--effort", "inf"], "--effort must be a finite number"),
        (["--effort", "1e12"], "--effort must be between 0 and 100"),
        (["--variants", "2", "--workers", "-4"], "'--workers': -4 is not in the range"),
        (["-o", ""], "must not be empty"),
    ],
)
def test_numeric_options_are_checked(
    option: list[str], says: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["portrait", *SMALL_PORTRAIT, "-o", str(tmp_path / "o"), *option]
    code, _, err = run_cli(args, capsys)
    assert says in usage_error_line(code, err)
    assert not (tmp_path / "o").exists()
