"""The report's figures, drawn by matplotlib and inlined as SVG.

Every figure is a ``matplotlib.figure.Figure`` built by :func:`_figure` (fixed margins, no
layout engine, no pyplot and so no global figure state) and written by :func:`to_svg` through
the SVG backend's canvas with ``svg.fonttype = none`` (text stays text a reader can select and
a test can find), no date and a fixed ``svg.hashsalt``: the same run gives the same bytes.
Each figure has its own salt, so the clip-path ids of the SVGs of one page never collide.
Many paths are drawn as one line broken by NaN (one ``<path>``, a move per path).
"""

from __future__ import annotations

import io
import math
import re
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from harness._lazy import require
from harness._text import printable
from harness.report._load import intervals, sample_times

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from harness.report._arena import Arena
    from harness.report._load import RolloutView
    from harness.rules import Rule
    from harness.traces import Trace

__all__ = [
    "histogram",
    "rollout_details",
    "satisfaction",
    "signals_of_worst",
    "trajectories",
]

#: Colours: paths, violating segments, goals, obstacles, the second run of a comparison.
PATH = "#8a8f98"
VIOLATION = "#d62728"
GOAL = "#2ca02c"
OBSTACLE = "#4a4a4a"
SECOND = "#1f77b4"

#: Font sizes (pt): titles, axis labels, tick labels and notes.
TITLE, LABEL, TICK = 9, 8, 7

FloatArray = npt.NDArray[np.float64]


def _figure(
    width: float,
    height: float,
    *,
    left: float = 0.6,
    right: float = 0.15,
    bottom: float = 0.5,
    top: float = 0.3,
    wspace: float = 0.0,
    hspace: float = 0.0,
) -> Figure:
    """A figure of ``width`` x ``height`` inches whose subplots leave these margins (inches;
    ``wspace``/``hspace``: the gaps between subplots, as fractions of their mean size)."""
    require("matplotlib", "report", "the HTML report")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=72)
    fig.subplots_adjust(
        left=left / width,
        right=1 - right / width,
        bottom=bottom / height,
        top=1 - top / height,
        wspace=wspace,
        hspace=hspace,
    )
    return fig


def _style(ax: Axes, title: str | None = None, xlabel: str | None = None) -> None:
    ax.tick_params(labelsize=TICK, length=3, pad=2)
    ax.locator_params(nbins=4)
    if title is not None:
        ax.set_title(printable(title), fontsize=TITLE, pad=4, y=1.0)  # a rule's name
    if xlabel is not None:
        ax.set_xlabel(xlabel, fontsize=LABEL, labelpad=2)


_PROLOG = re.compile(r"^.*?(?=<svg)|<metadata>.*?</metadata>\s*", re.DOTALL)
_PATH_DATA = re.compile(r' d="([^"]*)"')
_LONG_DECIMAL = re.compile(r"(?<=\.\d)\d+")  # the digits after the first decimal


def to_svg(fig: Figure, salt: str) -> str:
    """The figure as an inline ``<svg>`` element (no XML prolog, doctype or metadata), its
    path coordinates to 0.1 pt (a third of the bytes of a trajectory panel, invisible at any
    zoom a reader uses).

    ``salt``: the seed of its element ids, unique on the page.
    """
    import matplotlib
    from matplotlib.backends.backend_svg import FigureCanvasSVG

    FigureCanvasSVG(fig)
    buf = io.StringIO()
    # text as text, in the font matplotlib measured it with (else one the reader has)
    fonts = ["DejaVu Sans", "Arial", "Helvetica"]
    with matplotlib.rc_context(
        {"svg.fonttype": "none", "svg.hashsalt": salt, "font.sans-serif": fonts}
    ):
        fig.savefig(buf, format="svg", metadata={"Date": None})
    svg = _PROLOG.sub("", buf.getvalue())
    return _PATH_DATA.sub(lambda m: ' d="' + _LONG_DECIMAL.sub("", m.group(1)) + '"', svg)


def _joined(paths: Sequence[FloatArray]) -> FloatArray:
    """``paths`` as one polyline, each pair separated by a NaN point (a break in the line)."""
    if not paths:
        return np.empty((0, 2))
    gap = np.full((1, 2), np.nan)
    return np.concatenate([part for p in paths for part in (p, gap)][:-1])


def _lines(ax: Axes, paths: Sequence[FloatArray], colour: str, width: float, **kw: Any) -> None:
    """Draw ``paths`` (each ``(n, 2)``) as one line element: one move per path."""
    if paths:
        xy = _joined(paths)
        ax.plot(xy[:, 0], xy[:, 1], color=colour, linewidth=width, **kw)


def segments(path: FloatArray, mask: npt.NDArray[np.bool_]) -> list[FloatArray]:
    """The violating runs of a decimated path, each a polyline (segment j joins points j and
    j+1, and is violating where ``mask[j]`` is)."""
    return [path[a : b + 2] for a, b in intervals(mask)]


def _top_down(
    ax: Axes, arena: Arena | None, paths: Sequence[FloatArray], title: str | None
) -> None:
    """An equal-scaled top-down panel over the arena (walls, obstacles: dashed if moving), or
    over the paths' box and 0.2 m."""
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle, Patch, Rectangle

    if arena is not None:
        xmin, xmax, ymin, ymax = arena.bounds
        shapes: list[Patch] = [
            Rectangle((x - hx, y - hy), 2 * hx, 2 * hy, color=OBSTACLE, lw=0)
            for x, y, hx, hy in arena.boxes
        ]
        shapes += [
            Circle((x, y), r, color=OBSTACLE, fill=not moving, ls="--" if moving else "-")
            for x, y, r, moving in arena.circles
        ]
        ax.add_collection(PatchCollection(shapes, match_original=True), autolim=False)
    elif paths:
        every = np.concatenate(paths)
        (xmin, ymin), (xmax, ymax) = every.min(axis=0) - 0.2, every.max(axis=0) + 0.2
    else:
        xmin, xmax, ymin, ymax = -1.0, 1.0, -1.0, 1.0
    ax.set_xlim(float(xmin), float(xmax))
    ax.set_ylim(float(ymin), float(ymax))
    ax.set_aspect("equal", adjustable="box")
    _style(ax, title)


def _ends(ax: Axes, rollouts: Sequence[RolloutView]) -> None:
    """Each rollout's goal (a green cross 0.2 m wide, above the paths, where its parameters
    name one) and start (a dot), each place drawn once: the crosses as one line, the dots as
    one marker each."""
    goals = [r.params["goal"] for r in rollouts if isinstance(r.params.get("goal"), list)]
    if goals:
        g = np.unique(np.asarray(goals, dtype=np.float64).reshape(-1, 2), axis=0)
        nan = [np.nan, np.nan]  # a break: no line joins one stroke or cross to the next
        arm = np.array([[-1.0, -1.0], [1.0, 1.0], nan, [-1.0, 1.0], [1.0, -1.0], nan])
        crosses = (g[:, None, :] + 0.1 * arm[None, :, :]).reshape(-1, 2)
        _lines(ax, [crosses], GOAL, 1.8, gid="goals", zorder=5)  # above every path
    starts = [r.path[0] for r in rollouts if r.path is not None]
    s = np.unique(np.asarray(starts, dtype=np.float64).reshape(-1, 2), axis=0)
    ax.plot(s[:, 0], s[:, 1], "o", color="black", markersize=2.5, linestyle="none")


def trajectories(
    rollouts: Sequence[RolloutView],
    rules: Sequence[Rule],
    arena: Arena | None,
    *,
    salt: str,
    colour: str = PATH,
) -> tuple[str, dict[str, int]]:
    """One top-down panel per rule: every path, the rule's violating segments in red.

    Returns the SVG and, per rule, the number of red segments drawn.
    """
    cols = min(3, max(1, len(rules)))
    rows = math.ceil(max(1, len(rules)) / cols)
    fig = _figure(3.4 * cols, 3.4 * rows, left=0.45, bottom=0.3, wspace=0.25, hspace=0.25)
    drawn = [r for r in rollouts if r.path is not None and len(r.path) > 1]
    paths = [r.path for r in drawn if r.path is not None]
    counts: dict[str, int] = {}
    for k, rule in enumerate(rules):
        ax = fig.add_subplot(rows, cols, k + 1)
        _top_down(ax, arena, paths, rule.name)
        _lines(ax, paths, colour, 0.6, alpha=0.55, gid=f"paths-{rule.id}")
        red = [
            s for r in drawn if r.path is not None for s in segments(r.path, r.violating[rule.id])
        ]
        _lines(ax, red, VIOLATION, 1.1, gid=f"violations-{rule.id}")
        counts[rule.id] = len(red)
        _ends(ax, drawn)
        # a rollout that ends violating (a collision): a red ring where it ended
        last = [r.path[-1] for r in drawn if r.path is not None and r.violating[rule.id][-1:].any()]
        if last:
            xy = np.asarray(last)
            ax.plot(xy[:, 0], xy[:, 1], "o", mfc="none", mec=VIOLATION, ms=5, ls="none", zorder=6)
    return to_svg(fig, salt), counts


def _one_value(lo: float, hi: float) -> bool:
    """Whether ``lo`` and ``hi`` differ by rounding at most (relative 1e-9, or 1e-9 absolute).

    >>> _one_value(-0.9875, -0.9874999999999989), _one_value(0.0, 0.1)
    (True, False)
    """
    return hi - lo <= 1e-9 * max(1.0, abs(lo), abs(hi))


def _bin_edges(finite: FloatArray) -> FloatArray:
    """20 bins over the finite values; a single value (or values equal but for rounding) gets
    bins over it and zero, so its bar is a twentieth of the axes wide, not too thin to see."""
    if not finite.size:
        return np.linspace(-1.0, 1.0, 21)
    lo, hi = float(finite.min()), float(finite.max())
    if _one_value(lo, hi):
        lo, hi = min(lo, 0.0), max(hi, 0.0)
        if _one_value(lo, hi):  # zero itself
            lo, hi = lo - 0.05, hi + 0.05
    share = np.linspace(0.0, 1.0, 21)
    return lo * (1.0 - share) + hi * share  # no span that overflows, however wide


def histogram(
    values: Sequence[float], rule: Rule, *, salt: str, second: Sequence[float] | None = None
) -> str:
    """The distribution of a rule's robustness over rollouts, zero marked, ±inf counted
    (``second``: a run compared with it, overlaid on the same bins)."""
    from matplotlib.ticker import MaxNLocator

    runs = [("run", np.asarray(values, dtype=np.float64), PATH)]
    if second is not None:
        runs = [("A", runs[0][1], PATH), ("B", np.asarray(second, dtype=np.float64), SECOND)]
    edges = _bin_edges(np.concatenate([data[np.isfinite(data)] for _, data, _ in runs]))
    fig = _figure(3.4, 2.3)
    ax = fig.add_subplot()
    notes = []
    for label, data, colour in runs:
        counts = np.histogram(data[np.isfinite(data)], bins=edges)[0]
        ax.stairs(counts, edges, fill=True, color=colour, alpha=0.7, label=printable(label))
        pos, neg = int(np.sum(data == np.inf)), int(np.sum(data == -np.inf))
        if pos or neg:
            notes.append(f"{label + ': ' if second is not None else ''}+inf {pos}, \u2212inf {neg}")
    ax.axvline(0.0, color=VIOLATION, linewidth=1.2)
    _style(ax, rule.name, "robustness")
    ax.yaxis.set_major_locator(MaxNLocator(nbins=5, integer=True))
    ax.set_ylabel("rollouts", fontsize=LABEL, labelpad=2)
    if notes:
        ax.text(0.02, 0.97, "; ".join(notes), transform=ax.transAxes, fontsize=TICK, va="top")
    if second is not None:
        ax.legend(fontsize=TICK, loc="upper right", frameon=False)
    return to_svg(fig, salt)


def signals_of_worst(
    rule: Rule,
    trace: Trace,
    spans: Sequence[tuple[float, float]],
    limits: Mapping[str, Sequence[float]],
    *,
    salt: str,
) -> str:
    """A rule's signals over time in one rollout, its violating intervals (``spans``, times)
    shaded, the constants the rule compares them with (``limits``) dashed."""
    names = sorted(rule.formula.signals)
    fig = _figure(6.8, 1.2 + 1.1 * len(names), left=0.8, hspace=0.15)
    t = sample_times(trace)
    axes = fig.subplots(len(names), 1, sharex=True, squeeze=False)[:, 0]
    for ax, name in zip(axes, names, strict=True):
        for start, end in spans:
            ax.axvspan(start, end, color=VIOLATION, alpha=0.25, lw=0)
        ax.plot(t, np.asarray(trace.signals[name], dtype=np.float64), color="black", lw=0.8)
        for c in limits.get(name, []):
            ax.axhline(c, color=SECOND, linewidth=0.8, linestyle="--")
        unit = rule.signals.get(name, "")
        _style(ax)
        ax.set_ylabel(f"{name} ({unit})" if unit else name, fontsize=LABEL, labelpad=2)
    axes[0].set_title(f"{printable(rule.name)}: {trace.trace_id}", fontsize=TITLE, pad=4, y=1.0)
    axes[-1].set_xlabel("time (s)" if trace.dt else "sample", fontsize=LABEL, labelpad=2)
    return to_svg(fig, salt)


def rollout_details(
    rollouts: Sequence[RolloutView], arena: Arena | None, *, salt: str
) -> dict[int, str]:
    """Plan index -> one rollout's path over the arena, red where any rule is violated (no
    ticks: the trajectory panels give the scale). One figure, its arena drawn once, each
    rollout's lines drawn, written and removed in turn."""
    fig = _figure(3.0, 3.0, left=0.1, right=0.1, bottom=0.1, top=0.3)
    ax = fig.add_subplot()
    paths = [r.path for r in rollouts if r.path is not None and len(r.path) > 1]
    _top_down(ax, arena, paths, None)
    ax.set_xticks([])
    ax.set_yticks([])
    out = {}
    for rollout in rollouts:
        ax.set_title(f"{rollout.trace_id} ({rollout.outcome})", fontsize=TITLE, pad=4, y=1.0)
        path = rollout.path if rollout.path is not None and len(rollout.path) > 1 else None
        if path is not None:
            _lines(ax, [path], PATH, 0.6, alpha=0.55)
            if rollout.violating:
                bad = np.logical_or.reduce(list(rollout.violating.values()))
                _lines(ax, segments(path, bad), VIOLATION, 1.2)
            _ends(ax, [rollout])
        out[rollout.index] = to_svg(fig, f"{salt}-{rollout.index}")
        for line in list(ax.lines):
            line.remove()
    return out


def fmt_pct(x: float | None) -> str:
    """A rate as a percentage with one decimal.

    >>> fmt_pct(0.5), fmt_pct(None)
    ('50.0 %', '—')
    """
    return "—" if x is None else f"{100 * x:.1f} %"


def satisfaction(
    rules: Sequence[str],
    runs: Sequence[tuple[str, Mapping[str, Any], str]],
    *,
    salt: str,
    thresholds: Sequence[tuple[str, Mapping[str, float], str]] = (),
) -> str:
    """Each rule's satisfaction in each run (label, rule id -> ``RuleMetrics``, colour), with
    its confidence interval and its value written beside it; ``thresholds`` (label, rule id ->
    the θ that run required, colour) marks each requirement with a dashed bar and "θ"."""
    fig = _figure(9.0, 1.1 + 0.75 * max(1, len(rules)), left=2.2, right=0.9)
    ax = fig.add_subplot()
    for j, rid in enumerate(rules):
        marks = [(required[rid], colour) for _, required, colour in thresholds if rid in required]
        if len({theta for theta, _ in marks}) == 1:  # one threshold for both: one black mark
            marks = [(marks[0][0], "black")]
        for k, (theta, colour) in enumerate(marks):
            shift = 0.18 * (2 * k - (len(marks) - 1)) / 2 if len(marks) > 1 else 0.0
            y, half = j + shift, 0.32 if len(marks) == 1 else 0.16
            ax.plot([theta, theta], [y - half, y + half], color=colour, lw=1.4, ls="--")
            ax.text(theta + 0.01, y - half, f"θ {theta:g}", fontsize=TICK, color=colour, va="top")
    for k, (label, metrics, colour) in enumerate(runs):
        shift = 0.18 * (2 * k - (len(runs) - 1)) / 2
        for j, rid in enumerate(rules):
            m = metrics.get(rid)
            if m is None:
                continue
            lo, hi = m.satisfaction_ci95
            y = j + shift
            ax.errorbar(
                [m.satisfaction],
                [y],
                xerr=[[m.satisfaction - lo], [hi - m.satisfaction]],
                fmt="o",
                color=colour,
                capsize=3,
                markersize=4,
                label=printable(label) if j == 0 else None,
            )
            ax.text(1.04, y, fmt_pct(m.satisfaction), fontsize=TICK, va="center", color=colour)
    names = [f"{rid} (required)" if any(rid in t[1] for t in thresholds) else rid for rid in rules]
    ax.set_yticks(range(len(rules)), names, fontsize=LABEL)
    ax.set_ylim(len(rules) - 0.5, -0.5)
    ax.set_xlim(-0.02, 1.02)
    xlabel = "satisfaction (with confidence interval)"
    if thresholds:
        xlabel += "; dashed: the threshold θ each run required"
    _style(ax, None, xlabel)
    ax.legend(fontsize=TICK, loc="lower left", frameon=False)
    return to_svg(fig, salt)
