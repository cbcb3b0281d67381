"""The paper's drawing-time analysis, reproduced with our planner (``chitrakar timing-study``).

Part (a): three objects of 10 points (a straight line, a decagon, random points) drawn with
strokes of 1-100 mm; time against stroke length, fitted with the paper's model
``f(x) = b * x**a + c`` (x in mm, f in seconds). Part (b): portraits of 10 to 10,000 points
drawn 15 x 15 cm with strokes of at most 10 mm, as the paper did; time (minutes)
against the number of points, fitted with a straight line. Both parts are computed for our
look-ahead plan and for the stop-and-go baseline (one blocking move per point), and drawn
beside the paper's published fits, for the configured device (the UR5 by default; a plotter
is planned with its own speed, acceleration and junction deviation).
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from typing import Any

import numpy as np

from .machine.config import DrawingConfig
from .machine.plan import plan_motion

#: The paper's fitted parameters (Eq. 3 and the line of its Fig. 10b).
PAPER_STROKE_FITS = {
    "decagon": (0.715, 0.654, 0.396),
    "random points": (0.626, 1.36, -0.044),
    "straight line": (0.643, 0.945, 0.195),
}
PAPER_POINTS_FIT = (0.00243, 3.875)  # minutes = m * points + c
STROKES_MM = np.array([1, 2, 5, 10, 20, 30, 50, 75, 100], float)
POINT_COUNTS = np.array([10, 100, 500, 1000, 2000, 5000, 10000])


def power_law(x: np.ndarray, a: float, b: float, c: float) -> np.ndarray:
    return b * np.power(x, a) + c


def stroke_objects(stroke: float, rng: np.random.Generator) -> dict[str, tuple[np.ndarray, bool]]:
    """The three test objects of 10 points with the given stroke (metres): (path, closed)."""
    line = np.column_stack([np.arange(10) * stroke, np.zeros(10)])
    angle = 2 * np.pi * np.arange(10) / 10
    radius = stroke / (2 * np.sin(np.pi / 10))  # side length = stroke
    decagon = np.column_stack([np.cos(angle), np.sin(angle)]) * radius
    steps = rng.uniform(0, 2 * np.pi, 9)
    walk = np.vstack(
        [[0, 0], np.cumsum(np.column_stack([np.cos(steps), np.sin(steps)]) * stroke, 0)]
    )
    return {
        "straight line": (line, False),
        "decagon": (decagon, True),
        "random points": (walk, False),
    }


@dataclass(frozen=True)
class StudyResult:
    strokes_mm: np.ndarray
    stroke_times: dict[str, dict[str, np.ndarray]]  # object -> {"planned", "stop_and_go"}
    stroke_fits: dict[str, dict[str, tuple[float, float, float]]]
    points: np.ndarray
    point_times_min: dict[str, np.ndarray]
    point_fits: dict[str, tuple[float, float]]
    device: str = "Universal Robots UR5"

    def to_json(self) -> dict[str, Any]:
        return {
            "device": self.device,
            "strokes_mm": self.strokes_mm.tolist(),
            "stroke_times_s": {
                k: {m: v.tolist() for m, v in d.items()} for k, d in self.stroke_times.items()
            },
            "stroke_fits_abc": self.stroke_fits,
            "paper_stroke_fits_abc": PAPER_STROKE_FITS,
            "points": self.points.tolist(),
            "point_times_min": {k: v.tolist() for k, v in self.point_times_min.items()},
            "point_fits_mc": self.point_fits,
            "paper_point_fit_mc": PAPER_POINTS_FIT,
        }


def _time(path: np.ndarray, closed: bool, config: DrawingConfig) -> tuple[float, float]:
    m, device = config.motion, config.device
    if device.is_plotter:  # the plotter's own limits; it has no blends (GRBL's rule alone)
        plan = plan_motion(
            path,
            speed=device.speed,
            acceleration=device.acceleration,
            cornering=device.cornering,
            closed=closed,
        )
    else:
        plan = plan_motion(
            path,
            speed=m.speed,
            acceleration=m.acceleration,
            cornering=m.cornering,
            blend=m.blend,
            closed=closed,
        )
    return plan.total_time, plan.stop_and_go_time


def portrait_path(points: int, seed: int = 0) -> np.ndarray:
    """A real portrait curve of ``points`` vertices (sample photo), in pixels."""
    from .params import PortraitParams
    from .pipeline import make_portrait

    params = PortraitParams(points=points, seed=seed, max_size=600)
    return make_portrait("sample:grace_hopper", params).curve.vertices


def run_study(config: DrawingConfig, *, seed: int = 0, on_step: Any = None) -> StudyResult:
    """Compute both parts of the study (about a minute; most of it making the portraits)."""
    from scipy.optimize import curve_fit

    rng = np.random.default_rng(seed)
    times: dict[str, dict[str, list[float]]] = {}
    for stroke in STROKES_MM:
        for name, (path, closed) in stroke_objects(stroke / 1000, rng).items():
            planned, stop = _time(path, closed, config)
            times.setdefault(name, {"planned": [], "stop_and_go": []})
            times[name]["planned"].append(planned)
            times[name]["stop_and_go"].append(stop)
    stroke_times = {k: {m: np.array(v) for m, v in d.items()} for k, d in times.items()}
    fits: dict[str, dict[str, tuple[float, float, float]]] = {}
    for name, d in stroke_times.items():
        fits[name] = {}
        for mode, t in d.items():
            params, _ = curve_fit(power_law, STROKES_MM, t, p0=(0.5, 0.5, 0.1), maxfev=20000)
            fits[name][mode] = (float(params[0]), float(params[1]), float(params[2]))
    point_times: dict[str, list[float]] = {"planned": [], "stop_and_go": []}
    for n in POINT_COUNTS:
        if on_step is not None:
            on_step(int(n))
        path = portrait_path(int(n), seed)
        # the paper's set-up: a 15 x 15 cm drawing, strokes of at most 10 mm
        span = np.ptp(path, axis=0).max()
        scaled = (path - path.min(axis=0)) * (0.15 / span)
        longest = np.linalg.norm(np.diff(np.vstack([scaled, scaled[:1]]), axis=0), axis=1).max()
        if longest > 0.01:
            scaled *= 0.01 / longest
        planned, stop = _time(scaled, True, config)
        point_times["planned"].append(planned / 60)
        point_times["stop_and_go"].append(stop / 60)
    point_arr = {k: np.array(v) for k, v in point_times.items()}
    point_fits = {
        k: tuple(float(x) for x in np.polyfit(POINT_COUNTS, v, 1)) for k, v in point_arr.items()
    }
    return StudyResult(
        STROKES_MM,
        stroke_times,
        fits,
        POINT_COUNTS,
        point_arr,
        point_fits,  # type: ignore[arg-type]
        config.device.label,
    )


def study_figure(result: StudyResult) -> bytes:
    """The two plots as a PNG: ours (planned, stop-and-go) beside the paper's fits."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 5), dpi=100)
    ax1, ax2 = fig.subplots(1, 2)
    x = np.linspace(1, 100, 200)
    colours = {"decagon": "tab:red", "random points": "tab:green", "straight line": "tab:blue"}
    for name, colour in colours.items():
        t = result.stroke_times[name]
        ax1.plot(
            result.strokes_mm, t["planned"], "o-", color=colour, label=f"{name}: ours, planned"
        )
        ax1.plot(
            result.strokes_mm,
            t["stop_and_go"],
            "s:",
            color=colour,
            alpha=0.6,
            label=f"{name}: ours, stop-and-go",
        )
        a, b, c = PAPER_STROKE_FITS[name]
        ax1.plot(
            x,
            power_law(x, a, b, c),
            "--",
            color=colour,
            alpha=0.9,
            label=f"{name}: paper fit {b:.3g}x^{a:.3g}{c:+.3g}",
        )
    ax1.set_xlabel("stroke length (mm), 10 points")
    ax1.set_ylabel("drawing time (s)")
    ax1.set_title(f"(a) time vs stroke length, {result.device}")
    ax1.legend(fontsize=7)
    ax1.grid(alpha=0.3)
    n = np.linspace(0, result.points.max(), 100)
    for mode, style in (("planned", "o-"), ("stop_and_go", "s:")):
        m, c = result.point_fits[mode]
        ax2.plot(
            result.points,
            result.point_times_min[mode],
            style,
            label=f"ours, {mode.replace('_', '-')}: {m:.3g} min/pt x n {c:+.3g}",
        )
    m, c = PAPER_POINTS_FIT
    ax2.plot(n, m * n + c, "k--", label=f"paper fit: {m} n + {c}")
    ax2.set_xlabel("points in the portrait (15 cm, strokes <= 10 mm)")
    ax2.set_ylabel("drawing time (min)")
    ax2.set_title(f"(b) time vs number of points, {result.device}")
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    out = io.BytesIO()
    fig.savefig(out, format="png")
    return out.getvalue()
