"""The detail figure, written as SVG without matplotlib (harness/report/_svg.py): where its
axes sit (against matplotlib laying out the same figure), what it draws (against the
rollout's trace and violation masks), and that it is well-formed and the same bytes again."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
from matplotlib.figure import Figure

from harness.report import _figures as F
from harness.report import _svg as S
from harness.report._load import (
    RolloutView,
    RunView,
    body_formula,
    load_run,
    read_full_trace,
    violation_mask,
)

pytestmark = pytest.mark.pybullet

_NS = {"s": "http://www.w3.org/2000/svg"}


def _stroked(axes: ET.Element, colour: str) -> list[ET.Element]:
    """The ``<path>`` elements of the line groups stroked in ``colour``."""
    groups = axes.findall(f".//s:g[@stroke='{colour}']", _NS)
    return [p for g in groups for p in g.findall("s:path", _NS)]


def _points(path: ET.Element) -> npt.NDArray[np.float64]:
    """A polyline's points from its path data (``M x y L x y ...``)."""
    words = path.get("d", "").replace("M", " ").replace("L", " ").split()
    return np.array([float(w) for w in words]).reshape(-1, 2)


def _matplotlib_figure(
    size: tuple[float, float],
    grid: tuple[int, int],
    *,
    left: float,
    bottom: float,
    top: float,
    wgap: float = 0.0,
    hgap: float = 0.0,
    right: float = 0.12,
) -> Figure:
    """A matplotlib figure laid out as the report's figures were when matplotlib drew them:
    margins and gaps in inches through ``subplots_adjust`` (whose gaps are fractions of the
    mean axes' size), each axes at least an inch wide."""
    w, h = size
    rows, cols = grid
    if cols > 1:
        wgap = min(wgap, (w - left - right - cols * 1.0) / (cols - 1))
    axis_w = (w - left - right - (cols - 1) * wgap) / cols
    axis_h = (h - bottom - top - (rows - 1) * hgap) / rows
    fig = Figure(figsize=size, dpi=72)
    fig.subplots_adjust(
        left=left / w,
        right=1 - right / w,
        bottom=bottom / h,
        top=1 - top / h,
        wspace=wgap / axis_w,
        hspace=hgap / axis_h,
    )
    return fig


def _matplotlib_boxes(
    labels: float, xlim: tuple[float, float], ylim: tuple[float, float]
) -> list[tuple[float, float, float, float]]:
    """The two axes of the detail figure as matplotlib lays them out (the layout the figure
    had when matplotlib drew it): (left, top, width, height) in points from the top left."""
    fig = _matplotlib_figure(
        (7.0, 2.8), (1, 2), left=0.4, bottom=0.45, top=0.25, wgap=labels + 0.35
    )
    ax_path, ax_time = fig.subplots(1, 2, width_ratios=[1, 1.6])
    ax_path.set_xlim(*xlim)
    ax_path.set_ylim(*ylim)
    ax_path.set_aspect("equal")
    ax_path.apply_aspect()
    out = []
    for ax in (ax_path, ax_time):
        pos = ax.get_position()
        out.append((pos.x0 * 504, (1 - pos.y1) * 201.6, pos.width * 504, pos.height * 201.6))
    return out


@pytest.mark.parametrize(
    ("labels", "xlim", "ylim"),
    [
        (1.5, (-2.5, 2.5), (-2.5, 2.5)),  # the TurtleBot3 arena: square
        (0.4, (-3.0, 3.0), (-1.0, 1.0)),  # wide: the box shrinks in height
        (2.0, (0.0, 1.0), (0.0, 4.0)),  # tall: it shrinks in width
        (9.0, (-1.0, 1.0), (-1.0, 1.0)),  # labels too long for the gap: each axes keeps 1 in
    ],
)
def test_axes_sit_where_matplotlib_puts_them(
    labels: float, xlim: tuple[float, float], ylim: tuple[float, float]
) -> None:
    cells = F._cells((7.0, 2.8), (1.0, 1.6), left=0.4, bottom=0.45, top=0.25, wgap=labels + 0.35)
    ours = [F._equal(cells[0], xlim, ylim), cells[1]]
    for got, want in zip(ours, _matplotlib_boxes(labels, xlim, ylim), strict=True):
        assert got == pytest.approx(want, abs=0.01)


def _detail(
    run: Path, index: int = 0, salt: str = "s"
) -> tuple[str, RunView, RolloutView, dict[str, npt.NDArray[np.bool_]]]:
    view = load_run(run)
    rollout = view.complete[index]
    trace = read_full_trace(view, rollout)
    rules = view.ruleset.rules
    masks = {r.id: violation_mask(body_formula(r), trace) for r in rules}
    svg = F.rollout_detail(rollout, trace, rules, masks, view.arena, salt=salt)
    return svg, view, rollout, masks


def test_the_figure_draws_the_rollout(edge_run: Path) -> None:
    svg, view, rollout, masks = _detail(edge_run)
    root = ET.fromstring(svg)  # well-formed
    assert root.get("viewBox") == "0 0 504 201.6"
    path_axes, time_axes = (
        root.findall(".//s:g[@id='axes_1']", _NS),
        root.findall(".//s:g[@id='axes_2']", _NS),
    )
    assert len(path_axes) == len(time_axes) == 1
    rules = view.ruleset.rules
    # the time panel: one red bar per violating interval of each rule, one grey line per rule
    bars = _stroked(time_axes[0], F.VIOLATION)
    intervals = sum(len(F._intervals(masks[r.id])) for r in rules)
    assert len(bars) == intervals
    assert len(_stroked(time_axes[0], F.PATH)) == len(rules)
    texts = [t.text for t in time_axes[0].findall(".//s:text", _NS)]
    assert [r.id for r in rules] == [t for t in texts if t in {r.id for r in rules}]
    assert "violating intervals per rule" in texts
    # the path panel: the arena's walls and obstacles, the path, the start, the title
    arena = view.arena
    assert arena is not None
    assert rollout.path is not None
    assert len(path_axes[0].findall(".//s:rect", _NS)) == len(arena.boxes) + 2  # + frame, edge
    assert len(path_axes[0].findall(".//s:circle", _NS)) == len(arena.circles)
    (path,) = _stroked(path_axes[0], F.PATH)
    assert 2 <= len(_points(path)) <= len(rollout.path)  # simplified, never more
    any_bad = np.logical_or.reduce(list(rollout.violating.values()))
    assert len(_stroked(path_axes[0], F.VIOLATION)) == len(F._segments(rollout.path, any_bad))
    titles = [t.text for t in path_axes[0].findall(".//s:text", _NS)]
    assert f"{rollout.trace_id} ({rollout.outcome})" in titles


def test_the_path_is_drawn_to_scale(edge_run: Path) -> None:
    svg, view, rollout, _ = _detail(edge_run)
    root = ET.fromstring(svg)
    frame = root.find(".//s:g[@id='patch_2']/s:rect", _NS)
    assert frame is not None
    left, top = float(frame.get("x", "")), float(frame.get("y", ""))
    width, height = float(frame.get("width", "")), float(frame.get("height", ""))
    xmin, xmax, ymin, ymax = view.arena.bounds
    assert width / (xmax - xmin) == pytest.approx(height / (ymax - ymin), rel=1e-3)
    axes = root.find(".//s:g[@id='axes_1']", _NS)
    assert axes is not None
    moved = axes.find(".//s:g[@transform]", _NS)
    assert moved is not None
    shift = re.fullmatch(r"translate\(([-\d.]+) ([-\d.]+)\)", moved.get("transform", ""))
    assert shift is not None
    assert (float(shift[1]), float(shift[2])) == pytest.approx((left, top), abs=0.01)
    drawn = _points(_stroked(axes, F.PATH)[0]) + np.array([left, top])
    data = rollout.path
    assert data is not None
    want = np.column_stack(
        [
            left + (data[:, 0] - xmin) / (xmax - xmin) * width,
            top + (ymax - data[:, 1]) / (ymax - ymin) * height,
        ]
    )
    # every drawn point is one of the path's points, to 0.1 pt (as written), ends included
    gaps = np.hypot(*(drawn[:, None, :] - want[None, :, :]).transpose(2, 0, 1)).min(axis=1)
    assert gaps.max() < 0.08
    assert np.abs(drawn[[0, -1]] - want[[0, -1]]).max() < 0.06


def test_same_input_same_bytes_and_ids_of_its_own(edge_run: Path) -> None:
    first, *_ = _detail(edge_run, 0, salt="run-d-0")
    again, *_ = _detail(edge_run, 0, salt="run-d-0")
    other, *_ = _detail(edge_run, 1, salt="run-d-1")
    assert first == again
    ids = re.findall(r' id="(clip[^"]*)"', first)
    assert ids
    assert not set(ids) & set(re.findall(r' id="(clip[^"]*)"', other))


def test_ticks_and_labels() -> None:
    assert S.nice_ticks(0.0, 0.0, 5) == [0.0]
    assert S.nice_ticks(-0.05, 1.05, 9) == [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]
    assert S.tick_labels(S.nice_ticks(-0.05, 1.05, 9))[0] == "0.0"
    assert S.tick_labels([-1.0, -0.5, 0.0]) == ["\u22121.0", "\u22120.5", "0.0"]
    assert S.tick_labels([-0.0]) == ["0"]  # no negative zero


@pytest.mark.parametrize(("rows", "cols"), [(1, 1), (1, 3), (2, 3)])
def test_trajectory_panels_sit_where_matplotlib_puts_them(rows: int, cols: int) -> None:
    size = (3.6 * cols, 3.6 * rows)
    fig = _matplotlib_figure(
        size, (rows, cols), left=0.4, bottom=0.3, top=0.25, wgap=0.45, hgap=0.45
    )
    want = []
    for ax in fig.subplots(rows, cols, squeeze=False).ravel():
        ax.set_xlim(-2.5, 2.5)
        ax.set_ylim(-2.0, 2.0)
        ax.set_aspect("equal")
        ax.apply_aspect()
        pos = ax.get_position()
        w, h = size[0] * 72, size[1] * 72
        want.append((pos.x0 * w, (1 - pos.y1) * h, pos.width * w, pos.height * h))
    cells = F._cells(
        size, (1.0,) * cols, left=0.4, bottom=0.3, top=0.25, wgap=0.45, rows=rows, hgap=0.45
    )
    got = [F._equal(c, (-2.5, 2.5), (-2.0, 2.0)) for c in cells]
    assert len(got) == len(want)
    for g, m in zip(got, want, strict=True):
        assert g == pytest.approx(m, abs=0.01)


def test_a_run_page_is_built_without_matplotlib(edge_run: Path, tmp_path: Path) -> None:
    # every figure of the run's page is the SVG writer's: matplotlib (0.4 s of CPU to import in
    # the report's process) is not even imported
    import subprocess
    import sys

    code = (
        "import sys; from pathlib import Path; from harness.report import warm_up, write_report; "
        f"warm_up(); write_report(Path({str(edge_run)!r}), Path({str(tmp_path / 'p.html')!r})); "
        "print('matplotlib' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "False"
    assert (tmp_path / "p.html").stat().st_size > 10_000


def heights_of(bars: ET.Element | None) -> list[float]:
    assert bars is not None
    return [float(r.get("height", "")) for r in bars.findall("s:rect", _NS)]


def test_histogram_bars_are_the_bin_counts_and_infinities_are_counted(edge_run: Path) -> None:
    view = load_run(edge_run)
    seen_inf = False
    for rule in view.ruleset.rules:
        values = np.array([r.rho[rule.id] for r in view.complete])
        root = ET.fromstring(F.histogram(values.tolist(), rule, salt=f"h-{rule.id}"))
        groups = root.findall(".//s:g[@fill-opacity='0.7']", _NS)
        bars = groups[0] if groups else None
        finite = values[np.isfinite(values)]
        texts = [t.text or "" for t in root.iter("{http://www.w3.org/2000/svg}text")]
        if finite.size:
            lo, hi = finite.min(), finite.max()
            if F._one_value(lo, hi):  # one value: bins over it and zero
                lo, hi = min(lo, 0.0), max(hi, 0.0)
                if F._one_value(lo, hi):
                    lo, hi = lo - 0.05, hi + 0.05
            counts, _ = np.histogram(finite, np.linspace(lo, hi, 21))
            assert bars is not None
            heights = heights_of(bars)
            assert len(heights) == int((counts > 0).sum())
            # heights in proportion to the counts (to the 0.01 pt they are written to)
            ratio = np.array(heights) / counts[counts > 0]
            assert np.ptp(ratio) < 0.02
        if np.isinf(values).any():
            seen_inf = True
            pos, neg = int((values == np.inf).sum()), int((values == -np.inf).sum())
            assert f"+inf {pos}, \u2212inf {neg}" in texts
        assert rule.name in texts
    assert seen_inf  # the edge run has rules past the trace's end


def test_worst_signals_shade_every_violating_interval(edge_run: Path) -> None:
    view = load_run(edge_run)
    for rule in view.ruleset.rules:
        rollout = view.complete[0]
        trace = read_full_trace(view, rollout)
        mask = violation_mask(body_formula(rule), trace)
        svg, spans = F.signals_of_worst(rule, trace, mask, salt="w")
        root = ET.fromstring(svg)
        assert spans == len(F._intervals(mask))
        shaded = root.findall(".//s:g[@fill-opacity='0.25']/s:rect", _NS)
        rows = len(rule.formula.signals)
        assert len(shaded) == spans * rows
        dashed = root.findall(".//s:line[@stroke-dasharray]", _NS)
        limits = F.thresholds_of(rule)
        assert len(dashed) == sum(len(limits.get(n, [])) for n in rule.formula.signals)
        assert len([g for g in root.iter() if g.get("id", "").startswith("axes_")]) == rows


@pytest.mark.parametrize(
    "values",
    [[-1.7e308, 1.7e308], [1e-12, 2e-12, 3e-12], [5e7, 5e7 + 1], [float("nan"), 1.0], []],
)
def test_a_histogram_of_extreme_values_is_drawn_with_finite_coordinates(
    values: list[float], edge_run: Path
) -> None:
    rule = load_run(edge_run).ruleset.rules[0]
    with np.errstate(all="raise"):
        svg = F.histogram(values, rule, salt="x")
    ET.fromstring(svg)
    assert "nan" not in svg
    assert not re.search(r'="[^"]*inf', svg)  # no infinite coordinate


@pytest.mark.parametrize("value", [0.5, 0.0, -3.0, -0.9875])
def test_a_single_value_gets_a_bar_one_can_see(value: float, edge_run: Path) -> None:
    rule = load_run(edge_run).ruleset.rules[0]
    # the same value, but for the last bits of its rounding (as min over a trace gives it)
    values = [value, float(np.nextafter(value, 1.0)), float(np.nextafter(value, -1.0))] * 4
    if value == 0.0:  # (its neighbours are either side of zero: two bars)
        values = [0.0] * 12
    root = ET.fromstring(F.histogram(values, rule, salt="one"))
    (bar,) = root.findall(".//s:g[@fill-opacity='0.7']/s:rect", _NS)
    assert float(bar.get("width", "")) > 3.0  # a twentieth of the axes, not 1e-9 of it
    assert float(bar.get("height", "")) > 50.0
