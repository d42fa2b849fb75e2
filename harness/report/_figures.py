"""The report's figures, written as inline SVG by :mod:`harness.report._svg` (the trajectory
panels, the histograms, each rule's worst rollout and the detailed rollouts), in matplotlib's
layout and look, for a small part of its cost (docs/performance.md); and the helpers for the
figures matplotlib still draws (the comparison page's satisfaction bars) and for the tests
that hold the layout to matplotlib's.

matplotlib figures are built on ``matplotlib.figure.Figure`` directly (no pyplot, no global
figure state) and written with ``svg.fonttype = none`` (text stays text) and no date, so the
same run gives the same bytes. Each figure gets its own ``svg.hashsalt`` (an SVG figure its
own clip-path ids): the ids must not collide between the SVGs of one page.
"""

from __future__ import annotations

import dataclasses
import io
import math
import re
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from harness._lazy import require

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from harness.report._arena import Arena
    from harness.report._load import RolloutView
    from harness.report._svg import Axes as SvgAxes
    from harness.report._svg import SvgFigure
    from harness.rules import Rule
    from harness.traces import Trace

__all__ = [
    "histogram",
    "rollout_detail",
    "signals_of_worst",
    "thresholds_of",
    "trajectories",
]

#: Colours: paths, violating segments, goals, the zero line.
PATH = "#8a8f98"
VIOLATION = "#d62728"
GOAL = "#2ca02c"
OBSTACLE = "#4a4a4a"
SECOND = "#1f77b4"  # the second run's paths in a comparison


def _mpl() -> Any:
    return require("matplotlib", "report", "the HTML report")


def _figure(width: float, height: float) -> Figure:
    """A matplotlib figure of ``width`` x ``height`` inches, laid out by its constrained layout
    (the comparison page's satisfaction figure)."""
    _mpl()
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=72, layout="constrained")


_XML_HEAD = re.compile(r"^.*?(?=<svg)", re.DOTALL)
_PATH_DATA = re.compile(r' d="([^"]*)"')
_LONG_DECIMAL = re.compile(r"(?<=\.\d)\d+")  # the digits after the first decimal


def _short_paths(svg: str) -> str:
    """Path coordinates to 0.1 px (matplotlib writes 6 decimals): a third of the bytes of a
    large trajectory panel, invisible at any zoom a reader uses.

    >>> _short_paths('<path d="M 12.345678 9.87 L 1 2"/>')
    '<path d="M 12.3 9.8 L 1 2"/>'
    """
    return _PATH_DATA.sub(lambda m: ' d="' + _LONG_DECIMAL.sub("", m.group(1)) + '"', svg)


def to_svg(fig: Figure, salt: str) -> str:
    """The figure as an inline ``<svg>`` element (no XML prolog or doctype)."""
    import matplotlib

    buf = io.StringIO()
    with matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": salt}):
        fig.savefig(buf, format="svg", metadata={"Date": None})
    return _short_paths(_XML_HEAD.sub("", buf.getvalue(), count=1))


def _segments(
    path: npt.NDArray[np.float64], mask: npt.NDArray[np.bool_]
) -> list[npt.NDArray[np.float64]]:
    """The violating runs of a decimated path, each as one polyline (segment j joins points
    j and j+1)."""
    return [path[a : b + 2] for a, b in _intervals(mask)]


def _limits(
    arena: Arena | None, paths: Sequence[npt.NDArray[np.float64]]
) -> tuple[tuple[float, float], tuple[float, float]]:
    """A top-down panel's data limits: the arena's bounds, else the paths' box and 0.2 m."""
    if arena is not None:
        xmin, xmax, ymin, ymax = arena.bounds
    elif paths:
        both = np.concatenate(paths)
        (xmin, ymin), (xmax, ymax) = both.min(axis=0) - 0.2, both.max(axis=0) + 0.2
    else:
        xmin, xmax, ymin, ymax = -1.0, 1.0, -1.0, 1.0
    return (float(xmin), float(xmax)), (float(ymin), float(ymax))


def _top_down(
    fig: SvgFigure,
    cell: tuple[float, float, float, float],
    arena: Arena | None,
    paths: Sequence[npt.NDArray[np.float64]],
) -> SvgAxes:
    """An equal-scaled axes in ``cell`` with the arena drawn (walls, obstacles) and ticked."""

    xlim, ylim = _limits(arena, paths)
    ax = fig.add_axes(_equal(cell, xlim, ylim), xlim, ylim)
    if arena is not None:
        for x, y, hx, hy in arena.boxes:
            ax.rect(x - hx, y - hy, x + hx, y + hy, OBSTACLE)
        for x, y, r, moving in arena.circles:
            ax.circle(x, y, r, OBSTACLE, filled=not moving, dashed=moving)
    ax.xticks(7)
    ax.yticks(7)
    return ax


def _ends(ax: SvgAxes, rollouts: Sequence[RolloutView]) -> None:
    """Each rollout's goal (a green star, where its parameters name one) and start (a dot)."""
    goals = [r.params["goal"] for r in rollouts if isinstance(r.params.get("goal"), list)]
    if goals:
        g = np.asarray(goals, dtype=np.float64).reshape(-1, 2)
        ax.markers(g[:, 0], g[:, 1], "star", math.sqrt(10.0), GOAL)
    starts = np.asarray([r.path[0] for r in rollouts if r.path is not None]).reshape(-1, 2)
    ax.markers(starts[:, 0], starts[:, 1], "dot", math.sqrt(8.0), "black")


def trajectories(
    rollouts: Sequence[RolloutView],
    rules: Sequence[Rule],
    arena: Arena | None,
    *,
    salt: str,
    colour: str = PATH,
) -> tuple[str, dict[str, int]]:
    """One top-down panel per rule: every path, the rule's violating segments in red.

    Returns the SVG and, per rule, the number of red segments drawn. Written by
    :mod:`harness.report._svg` (every path of the run, in every panel: the report's largest
    figure).
    """
    from harness.report._svg import SvgFigure

    n = max(1, len(rules))
    cols = min(3, n)
    rows = math.ceil(n / cols)
    size = (3.6 * cols, 3.6 * rows)
    cells = _cells(
        size, (1.0,) * cols, left=0.4, bottom=0.3, top=0.25, wgap=0.45, rows=rows, hgap=0.45
    )
    drawn = [r for r in rollouts if r.path is not None and len(r.path) > 1]
    paths = [r.path for r in drawn if r.path is not None]
    fig = SvgFigure(*size, salt=salt)
    counts: dict[str, int] = {}
    grey: tuple[object, str] | None = None  # every panel draws the same paths to the same box
    for cell, rule in zip(cells, rules, strict=False):
        ax = _top_down(fig, cell, arena, paths)
        if grey is not None and grey[0] == ax.box:
            ax.add(grey[1])
        else:
            grey = ax.box, ax.lines(paths, colour, 0.6, opacity=0.55)
        red: list[npt.NDArray[np.float64]] = []
        for r in drawn:
            assert r.path is not None
            red += _segments(r.path, r.violating[rule.id])
        ax.lines(red, VIOLATION, 1.1)
        counts[rule.id] = len(red)
        _ends(ax, drawn)
        ax.title(rule.name, 9)
    return fig.svg(), counts


def _padded(lo: float, hi: float, margin: float = 0.05) -> tuple[float, float]:
    """Data limits with matplotlib's 5 % margins, a single value widened (its ``nonsingular``)."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return -1.0, 1.0
    if hi <= lo:
        spread = 0.05 * abs(lo) if lo != 0.0 else 0.055
        return lo - spread, hi + spread
    pad = margin * (hi - lo)
    if not math.isfinite(pad):  # wider than the largest float: no margins
        return lo, hi
    return lo - pad, hi + pad


def _one_value(lo: float, hi: float) -> bool:
    """Whether ``lo`` and ``hi`` differ by rounding at most (relative 1e-9, or 1e-9 absolute).

    >>> _one_value(-0.9875, -0.9874999999999989), _one_value(0.0, 0.1)
    (True, False)
    """
    return hi - lo <= 1e-9 * max(1.0, abs(lo), abs(hi))


def histogram(
    values: Sequence[float], rule: Rule, *, salt: str, second: Sequence[float] | None = None
) -> str:
    """The distribution of a rule's robustness over rollouts, zero marked; ±inf counted.

    20 bins over the finite values (shared by ``second``, a run compared with it; a single
    value, or values equal but for rounding, over it and zero: a bar a twentieth of the axes
    wide, not a bin too thin to see).
    Written by :mod:`harness.report._svg`."""
    from harness.report._svg import SvgFigure

    size = (3.4, 2.3)
    (cell,) = _cells(size, (1.0,), left=0.55, bottom=0.42, top=0.25, wgap=0.0)
    arr = np.asarray(values, dtype=np.float64)
    sets = [("run", arr, PATH)]
    if second is not None:
        sets = [("A", arr, PATH), ("B", np.asarray(second, dtype=np.float64), SECOND)]
    finite = np.concatenate([data[np.isfinite(data)] for _, data, _ in sets])
    if finite.size:
        lo, hi = float(finite.min()), float(finite.max())
        if _one_value(lo, hi):  # one value (but for rounding): bins over it and zero
            lo, hi = min(lo, 0.0), max(hi, 0.0)
            if _one_value(lo, hi):  # zero itself
                lo, hi = lo - 0.05, hi + 0.05
        if math.isfinite(hi - lo):
            edges = np.linspace(lo, hi, 21)
        else:  # wider than the largest float: the ends weighted, so no span overflows
            share = np.linspace(0.0, 1.0, 21)
            edges = lo * (1.0 - share) + hi * share
    else:
        edges = np.linspace(-1.0, 1.0, 21)
    counts = [np.histogram(data[np.isfinite(data)], bins=edges)[0] for _, data, _ in sets]
    tallest = max((int(c.max()) for c in counts), default=0)
    xlim = _padded(min(float(edges[0]), 0.0), max(float(edges[-1]), 0.0))
    if not finite.size:
        xlim = (-1.0, 1.0)
    ylim = (0.0, 1.05 * tallest if tallest else 1.0)
    fig = SvgFigure(*size, salt=salt)
    ax = fig.add_axes(cell, xlim, ylim)
    notes = []
    for (label, data, colour), count in zip(sets, counts, strict=True):
        ax.bars(edges, count, colour, 0.7)
        pos, neg = int(np.sum(data == np.inf)), int(np.sum(data == -np.inf))
        if pos or neg:
            notes.append(f"{label + ': ' if second is not None else ''}+inf {pos}, \u2212inf {neg}")
    ax.vline(0.0, VIOLATION, 1.2)
    ax.xticks(7)
    widest = ax.yticks(7, integer=True)
    ax.xlabel("robustness", 8, 7)
    ax.ylabel("rollouts", 8, widest)
    ax.title(rule.name, 9)
    if notes:
        ax.note("; ".join(notes), 7)
    if second is not None:
        ax.legend([(label, colour) for label, _, colour in sets], 7)
    return fig.svg()


def thresholds_of(rule: Rule) -> dict[str, list[float]]:
    """Signal -> the constants the rule compares it (or its absolute value) with.

    >>> from harness.rules import load_rules
    >>> rs = load_rules("specs/turtlebot3.yaml")
    >>> thresholds_of(rs["no_sharp_turns"])
    {'yaw_rate': [-0.2, 0.2]}
    """
    from harness.stl import _ast as A

    found: dict[str, set[float]] = {}

    def term_signal(t: Any) -> tuple[str, bool] | None:
        if isinstance(t, A.Signal):
            return t.name, False
        if isinstance(t, A.Abs) and isinstance(t.arg, A.Signal):
            return t.arg.name, True
        return None

    def walk(node: Any) -> None:
        if isinstance(node, A.Compare):
            for sig, const in ((node.left, node.right), (node.right, node.left)):
                hit = term_signal(sig)
                if hit is not None and isinstance(const, A.Const):
                    name, absolute = hit
                    c = float(const.value)
                    found.setdefault(name, set()).update({c, -c} if absolute else {c})
            return
        if dataclasses.is_dataclass(node):
            for f in dataclasses.fields(node):
                child = getattr(node, f.name)
                if dataclasses.is_dataclass(child):
                    walk(child)

    walk(rule.formula.node)
    return {k: sorted(v) for k, v in sorted(found.items())}


def _intervals(mask: npt.NDArray[np.bool_]) -> list[tuple[int, int]]:
    """Runs of True as (first, last) sample indices."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(idx) > 1)
    starts = np.concatenate([[idx[0]], idx[breaks + 1]])
    ends = np.concatenate([idx[breaks], [idx[-1]]])
    return [(int(a), int(b)) for a, b in zip(starts, ends, strict=True)]


def _time(trace: Trace) -> npt.NDArray[np.float64]:
    if "t" in trace.signals:
        return np.asarray(trace.signals["t"], dtype=np.float64)
    dt = trace.dt or 1.0
    return np.arange(len(trace), dtype=np.float64) * dt


def _finite_runs(
    t: npt.NDArray[np.float64], v: npt.NDArray[np.float64]
) -> list[npt.NDArray[np.float64]]:
    """The polylines of a signal over time, broken where it is not finite (as matplotlib
    breaks a line at NaN)."""
    ok = np.isfinite(v) & np.isfinite(t)
    return [np.column_stack([t[a : b + 1], v[a : b + 1]]) for a, b in _intervals(ok)]


def signals_of_worst(
    rule: Rule, trace: Trace, mask: npt.NDArray[np.bool_], *, salt: str
) -> tuple[str, int]:
    """A rule's signals over time in one rollout, violating intervals shaded, thresholds drawn.

    Returns the SVG and the number of shaded intervals. Written by :mod:`harness.report._svg`.
    """
    from harness.report._svg import SvgFigure

    names = sorted(rule.formula.signals)
    limits = thresholds_of(rule)
    size = (6.8, 1.5 + 1.2 * len(names))
    cells = _cells(
        size, (1.0,), left=0.75, bottom=0.45, top=0.25, wgap=0.0, rows=len(names), hgap=0.1
    )
    t = _time(trace)
    spans = _intervals(mask)
    step = max(1, len(t) // 4000)
    t0, t1 = (float(t[0]), float(t[-1])) if len(t) else (0.0, 1.0)
    xlim = _padded(t0, t1)
    bands = [(float(t[a]), float(t[min(b + 1, len(t) - 1)])) for a, b in spans]
    fig = SvgFigure(*size, salt=salt)
    last = len(names) - 1
    for row, (cell, name) in enumerate(zip(cells, names, strict=True)):
        values = np.asarray(trace.signals[name], dtype=np.float64)
        shown = values[np.isfinite(values)]
        marks = [float(c) for c in limits.get(name, [])]
        both = np.concatenate([shown, np.asarray(marks, dtype=np.float64)])
        ylim = _padded(float(both.min()), float(both.max())) if both.size else (-1.0, 1.0)
        ax = fig.add_axes(cell, xlim, ylim)
        ax.vspans(bands, VIOLATION, 0.25)
        ax.lines(_finite_runs(t[::step], values[::step]), "#000000", 0.8)
        for c in marks:
            ax.hline(c, SECOND, 0.8, dashed=True)
        ax.xticks(7, labelled=row == last)
        widest = ax.yticks(7)
        unit = rule.signals.get(name, "")
        ax.ylabel(f"{name} ({unit})" if unit else name, 8, widest)
        if row == 0:
            ax.title(f"{rule.name}: {trace.trace_id}", 9)
        if row == last:
            ax.xlabel("time (s)" if trace.dt else "sample", 8, 7)
    return fig.svg(), len(spans)


def _cells(
    size: tuple[float, float],
    ratios: Sequence[float],
    *,
    left: float,
    bottom: float,
    top: float,
    wgap: float,
    right: float = 0.12,
    rows: int = 1,
    hgap: float = 0.0,
) -> list[tuple[float, float, float, float]]:
    """The boxes (left, top, width, height; points), row by row, of a grid of axes: margins and
    gaps in inches, each axes at least an inch wide (a gap too wide for that is narrowed), the
    widths in ``ratios``, as matplotlib's ``subplots_adjust`` and width ratios laid out the
    figures it drew (tests/harness/report/test_svg.py holds the two together)."""
    w, h = size
    cols = len(ratios)
    if cols > 1:
        wgap = min(wgap, (w - left - right - cols * 1.0) / (cols - 1))
    mean = (w - left - right - (cols - 1) * wgap) / cols
    height = (h - top - bottom - (rows - 1) * hgap) / rows
    out = []
    for row in range(rows):
        x, y = left, top + row * (height + hgap)
        for r in ratios:
            width = mean * cols * r / sum(ratios)
            out.append((x * 72, y * 72, width * 72, height * 72))
            x += width + wgap
    return out


def _equal(
    box: tuple[float, float, float, float], xlim: tuple[float, float], ylim: tuple[float, float]
) -> tuple[float, float, float, float]:
    """``box`` shrunk to equal scales on both axes, centred (matplotlib's ``set_aspect("equal")``
    with an adjustable box)."""
    left, top, width, height = box
    dx, dy = xlim[1] - xlim[0], ylim[1] - ylim[0]
    if dx <= 0 or dy <= 0:
        return box
    if height / width > dy / dx:
        shrunk = width * dy / dx
        return left, top + (height - shrunk) / 2, width, shrunk
    shrunk = height * dx / dy
    return left + (width - shrunk) / 2, top, shrunk, height


def rollout_detail(
    rollout: RolloutView,
    trace: Trace,
    rules: Sequence[Rule],
    masks: Mapping[str, npt.NDArray[np.bool_]],
    arena: Arena | None,
    *,
    salt: str,
) -> str:
    """One rollout: its path (violations of any rule in red) and each rule's violations.

    Written by :mod:`harness.report._svg` (not matplotlib: the report draws one per detailed
    rollout), in the layout and style of the other figures."""
    from harness.report._svg import SvgFigure, text_width

    size = (7.0, 2.8)
    labels = max((text_width(r.id, 7) for r in rules), default=0.0) / 72  # inches
    path_cell, time_cell = _cells(
        size, (1.0, 1.6), left=0.4, bottom=0.45, top=0.25, wgap=labels + 0.35
    )
    fig = SvgFigure(*size, salt=salt)
    path = rollout.path if rollout.path is not None and len(rollout.path) > 1 else None
    ax = _top_down(fig, path_cell, arena, [] if path is None else [path])
    if path is not None:
        ax.lines([path], PATH, 0.6, opacity=0.55)
        if rollout.violating:
            any_bad = np.logical_or.reduce(list(rollout.violating.values()))
            ax.lines(_segments(path, any_bad), VIOLATION, 1.2)
        _ends(ax, [rollout])
    ax.title(f"{rollout.trace_id} ({rollout.outcome})", 9)

    t = _time(trace)
    t0, t1 = (float(t[0]), float(t[-1])) if len(t) else (0.0, 1.0)
    pad = 0.05 * (t1 - t0) if t1 > t0 else 0.5
    axt = fig.add_axes(time_cell, (t0 - pad, t1 + pad), (-0.6, len(rules) - 0.4))
    bars = [
        np.array([(t[a], j), (t[b], j)], dtype=np.float64)
        for j, rule in enumerate(rules)
        for a, b in _intervals(masks[rule.id])
    ]
    axt.lines(bars, VIOLATION, 6.0, butt=True)
    for j in range(len(rules)):  # over the bars, as matplotlib drew them
        axt.line([t0, t1], [j, j], PATH, 0.5)
    axt.xticks(7)
    axt.yticks(7, at=range(len(rules)), labels=[r.id for r in rules])
    axt.xlabel("time (s)" if trace.dt else "sample", 8, 7)
    axt.title("violating intervals per rule", 9)
    return fig.svg()
