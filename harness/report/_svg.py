"""A small SVG writer for the report's simplest figures: axes boxes with linear scales, ticks
and their labels, lines, bars, rectangles, circles and markers, written straight as SVG text.

matplotlib drew a detailed rollout's figure in 87 ms of CPU (most of it making and measuring
tick and text artists); this writes it in 3 ms (docs/performance.md), which matters for the
figures the report draws once per rollout it details, and for the trajectory panels of
every path. Sizes are in points (1/72 inch) as in matplotlib's SVGs (``dpi=72``: one user
unit is one point), text stays text (as ``svg.fonttype = none``), and the look follows
matplotlib's defaults (0.8 pt axes lines, 3.5 pt outward ticks, 3.5 pt label pads, 6 pt title
pad, DejaVu Sans), so the figures look as they did when matplotlib drew them. The same input
gives the same bytes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from xml.sax.saxutils import escape

import numpy as np
import numpy.typing as npt

__all__ = [
    "Axes",
    "SvgFigure",
    "nice_ticks",
    "simplify",
    "simplify_all",
    "text_width",
    "tick_labels",
]

#: matplotlib's defaults, in points
AXES_LINE = 0.8
TICK_LENGTH = 3.5
TICK_PAD = 3.5
TITLE_PAD = 6.0
LABEL_PAD = 4.0
FONT = "'DejaVu Sans'"
#: DejaVu Sans, as fractions of the font size: from a line's top to its baseline (the height
#: of "l", as matplotlib lays text out), the height of a digit (to centre a label on a tick)
#: and the depth of a descender
TOP, DIGIT_HEIGHT, DESCENT = 0.760, 0.729, 0.236

#: Marker outlines around (0, 0), radius 1, y down: a five-pointed star (matplotlib's inner
#: radius 0.382) and a 16-sided dot.
_STAR = np.array(
    [
        (
            (1.0 if i % 2 == 0 else 0.382) * math.cos(math.pi / 2 + i * math.pi / 5),
            -(1.0 if i % 2 == 0 else 0.382) * math.sin(math.pi / 2 + i * math.pi / 5),
        )
        for i in range(10)
    ]
)
_DOT = np.array([(math.cos(i * math.pi / 8), math.sin(i * math.pi / 8)) for i in range(16)])

#: matplotlib's MaxNLocator steps (``steps=[1, 2, 2.5, 5, 10]``)
_STEPS = (1.0, 2.0, 2.5, 5.0, 10.0)


def _num(v: float) -> str:
    """A coordinate to 0.01 pt (shorter than matplotlib's six decimals, invisible)."""
    text = f"{v:.2f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def nice_ticks(lo: float, hi: float, bins: int, *, integer: bool = False) -> list[float]:
    """Tick values in ``[lo, hi]`` at a step of 1, 2, 2.5 or 5 times a power of ten, the
    smallest giving at most ``bins`` intervals across the range (matplotlib's MaxNLocator);
    ``integer``: whole steps only (counts).

    >>> nice_ticks(-2.5, 2.5, 5)
    [-2.0, -1.0, 0.0, 1.0, 2.0]
    >>> nice_ticks(-4.0, 84.0, 9)
    [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0]
    >>> nice_ticks(0.0, 1.0, 4)
    [0.0, 0.25, 0.5, 0.75, 1.0]
    """
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return [lo] if math.isfinite(lo) else []
    if not math.isfinite(hi - lo):  # a range wider than the largest float: its ends
        return [lo, hi]
    raw = (hi - lo) / max(1, bins)
    power = 10.0 ** math.floor(math.log10(raw))
    step = next((s * power for s in _STEPS if s * power >= raw * (1 - 1e-9)), 10.0 * power)
    if integer:  # whole steps; 2.5 becomes 5 (still at most ``bins`` intervals)
        step = 5.0 if step == 2.5 else max(1.0, step)
    first = math.ceil(lo / step - 1e-9)
    last = math.floor(hi / step + 1e-9)
    return [round(i * step, 12) + 0.0 for i in range(first, last + 1)]


def tick_labels(ticks: Sequence[float]) -> list[str]:
    """Labels with as many decimals as the step needs, all alike, and a real minus sign (as
    matplotlib writes them).

    >>> tick_labels([-2.0, 0.0, 2.0])
    ['\u22122', '0', '2']
    >>> tick_labels([0.0, 0.25, 0.5])
    ['0.00', '0.25', '0.50']
    >>> tick_labels([0.0, 2e-6, 4e-6]), tick_labels([0.0, 5e5, 1e6])
    (['0', '2e\u221206', '4e\u221206'], ['0', '5e+05', '1e+06'])
    """
    if len(ticks) < 2:
        decimals = 0 if not ticks or float(ticks[0]).is_integer() else 2
    else:
        step = abs(ticks[1] - ticks[0])
        decimals = 0 if math.isfinite(step) else 7  # (a step past the largest float: 3 digits)
        while decimals < 7 and abs(step * 10**decimals - round(step * 10**decimals)) > 1e-6:
            decimals += 1
    big = max((abs(t) for t in ticks), default=0.0) >= 1e5
    short = decimals > 4 or big  # too many digits for a tick: three significant ones
    out = []
    for t in ticks:
        text = f"{t:.3g}" if short else f"{t:.{decimals}f}"
        if float(text) == 0.0:
            text = text.lstrip("-")
        out.append(text.replace("-", "\u2212"))
    return out


#: DejaVu Sans' advance widths (in ems) of the printable ASCII characters, as matplotlib
#: measures them; anything else counts as :data:`_WIDE`.
# fmt: off
_WIDTHS = dict(
    zip(
        " !\"#$%&'()*+,-./0123456789:;<=>?@ABCDEFGHIJKLMNOPQRSTUVWXYZ[\\]^_`abcdefghijklmnopqrstu"
        "vwxyz{|}~",
        (
            0.3178, 0.4009, 0.46, 0.838, 0.6362, 0.9502, 0.7798, 0.2748, 0.3902, 0.3902, 0.5,
            0.838, 0.3178, 0.3608, 0.3178, 0.3369, *(0.6362,) * 10, 0.3369, 0.3369, 0.838, 0.838,
            0.838, 0.5308, 1.0, 0.6841, 0.6861, 0.6983, 0.77, 0.6319, 0.5752, 0.7748, 0.752,
            0.295, 0.295, 0.6558, 0.5572, 0.8628, 0.7481, 0.7872, 0.603, 0.7872, 0.6948, 0.6348,
            0.6108, 0.7319, 0.6841, 0.9888, 0.685, 0.6108, 0.685, 0.3902, 0.3369, 0.3902, 0.838,
            0.5, 0.5, 0.6128, 0.6348, 0.5498, 0.6348, 0.6153, 0.352, 0.6348, 0.6338, 0.2778,
            0.2778, 0.5791, 0.2778, 0.9741, 0.6338, 0.6119, 0.6348, 0.6348, 0.4111, 0.5209,
            0.392, 0.6338, 0.5919, 0.8178, 0.5919, 0.5919, 0.5248, 0.6362, 0.3369, 0.6362, 0.838,
        ),
        strict=True,
    )
)
# fmt: on
_WIDE = 0.838  # the minus sign's width; most other glyphs are narrower


def text_width(text: str, size: float) -> float:
    """The width (points) of ``text`` at ``size`` points in DejaVu Sans, without kerning
    (within a few tenths of a percent of matplotlib's measure for the report's labels).

    >>> round(text_width("dont_linger_near_obstacle", 7.0), 2)
    91.78
    """
    return size * sum(_WIDTHS.get(c, _WIDE) for c in text)


#: How far (points) :func:`simplify` may move a line, per pass, and its passes: the drawn line
#: stays within 0.2 pt of every point (matplotlib simplifies to 1/9 pixel).
SIMPLIFY_TOLERANCE, SIMPLIFY_PASSES = 0.05, 4


def simplify(xy: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """A polyline (points, ``(n, 2)``) without the inner points that lie within
    :data:`SIMPLIFY_TOLERANCE` of the chord between their neighbours and between them: each
    pass looks at every other point (never two neighbours at once); the ends always stay. A
    dense path drawn at the report's scale loses about half its points, invisibly.

    >>> simplify(np.array([[0.0, 0.0], [1.0, 0.01], [2.0, 0.0], [2.0, 5.0]])).tolist()
    [[0.0, 0.0], [2.0, 0.0], [2.0, 5.0]]
    """
    return simplify_all([xy])[0]


def simplify_all(paths: Sequence[npt.NDArray[np.float64]]) -> list[npt.NDArray[np.float64]]:
    """:func:`simplify` of every polyline at once, each as alone (one numpy pass over all
    their points, not one per path: a thousand paths in a few milliseconds)."""
    if not paths:
        return []
    lengths = np.array([len(p) for p in paths])
    xy = np.concatenate([np.asarray(p, dtype=np.float64).reshape(-1, 2) for p in paths])
    owner = np.repeat(np.arange(len(paths)), lengths)
    fixed = np.zeros(len(xy), dtype=bool)  # each path's first and last point
    ends = np.cumsum(lengths)
    fixed[(ends - lengths)[lengths > 0]] = True
    fixed[(ends - 1)[lengths > 0]] = True
    for k in range(SIMPLIFY_PASSES):
        counts = np.bincount(owner, minlength=len(paths))
        local = np.arange(len(xy)) - (np.cumsum(counts) - counts)[owner]  # index in its path
        inner = np.flatnonzero((local % 2 == (1 + k) % 2) & ~fixed)  # both neighbours its own
        if not inner.size:
            break
        a, b = xy[inner - 1], xy[inner + 1]
        chord, off = b - a, xy[inner] - a
        length2 = np.einsum("ij,ij->i", chord, chord)
        along = np.einsum("ij,ij->i", off, chord)
        cross = np.abs(chord[:, 0] * off[:, 1] - chord[:, 1] * off[:, 0])
        near = (cross <= SIMPLIFY_TOLERANCE * np.sqrt(length2)) & (along >= 0) & (along <= length2)
        drop = inner[near & (length2 > 0)]
        if drop.size:
            keep = np.ones(len(xy), dtype=bool)
            keep[drop] = False
            xy, owner, fixed = xy[keep], owner[keep], fixed[keep]
    counts = np.bincount(owner, minlength=len(paths))
    return np.split(xy, np.cumsum(counts)[:-1])


def _bins(length: float, spacing: float) -> int:
    """How many tick intervals fit in ``length`` points, ``spacing`` apart: 1 to 9."""
    return int(min(9, max(1, math.floor(length / spacing))))


def _text(
    x: float, y: float, text: str, size: float, anchor: str = "middle", *, upright: bool = False
) -> str:
    style = f"font: {_num(size)}px {FONT}; text-anchor: {anchor}"
    turn = f' transform="rotate(-90 {_num(x)} {_num(y)})"' if upright else ""
    return f'<text x="{_num(x)}" y="{_num(y)}"{turn} style="{style}">{escape(text)}</text>'


@dataclass
class Axes:
    """An axes box (points, from the figure's top left) and its data limits; y grows upwards
    in data and downwards in the SVG."""

    left: float
    top: float
    width: float
    height: float
    xlim: tuple[float, float]
    ylim: tuple[float, float]
    number: int
    clip: str
    body: list[str] = field(default_factory=list)
    decorations: list[str] = field(default_factory=list)

    def x(self, v: float) -> float:
        """A data x as an SVG x (from the figure's corner)."""
        return self.left + float(self._xy([v], [self.ylim[0]])[0, 0])

    def y(self, v: float) -> float:
        """A data y as an SVG y (from the figure's corner)."""
        return self.top + float(self._xy([self.xlim[0]], [v])[0, 1])

    def _xy(self, xs: npt.ArrayLike, ys: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Data points as points from the box's top left (the body is drawn translated there,
        so that equal boxes with equal limits give equal path data), ``(n, 2)``."""
        # in halves (exact: a power of two), so limits near the largest float do not overflow
        (x0, x1), (y0, y1) = ((a * 0.5, b * 0.5) for a, b in (self.xlim, self.ylim))
        px = (np.asarray(xs, dtype=np.float64) * 0.5 - x0) * (self.width / (x1 - x0))
        py = (y1 - np.asarray(ys, dtype=np.float64) * 0.5) * (self.height / (y1 - y0))
        return np.column_stack([px, py])

    @staticmethod
    def _d(xy: npt.NDArray[np.float64]) -> str:
        """A polyline's path data, to 0.1 pt (as the other figures are written)."""
        n = len(xy)
        return ("M %.1f %.1f L" + " %.1f %.1f" * (n - 1)) % tuple(xy.ravel().tolist())

    def lines(
        self,
        paths: Sequence[npt.NDArray[np.float64]],
        colour: str,
        width: float,
        *,
        opacity: float = 1.0,
        butt: bool = False,
    ) -> str:
        """Polylines through data points (each ``(n, 2)``), one ``<path>`` each, in one group:
        round joins, square caps unless ``butt``; paths of fewer than two points are left
        out. Returns the group, which :meth:`add` puts in an axes of the same box (its points
        are drawn from the box's corner), or ``""`` when nothing was drawn."""
        drawn = [np.asarray(p, dtype=np.float64) for p in paths if len(p) >= 2]
        if not drawn:
            return ""
        every = np.concatenate(drawn)  # moved and simplified all at once
        moved = np.split(
            self._xy(every[:, 0], every[:, 1]), np.cumsum([len(p) for p in drawn])[:-1]
        )
        alpha = f' stroke-opacity="{opacity:g}"' if opacity < 1.0 else ""
        cap = "butt" if butt else "square"
        group = (
            f'<g fill="none" stroke="{colour}" stroke-width="{_num(width)}"{alpha} '
            f'stroke-linejoin="round" stroke-linecap="{cap}">'
            + "".join(f'<path d="{self._d(xy)}"/>' for xy in simplify_all(moved))
            + "</g>"
        )
        self.body.append(group)
        return group

    def add(self, element: str) -> None:
        """An element drawn for another axes with the same box and limits (:meth:`lines`)."""
        if element:
            self.body.append(element)

    @property
    def box(self) -> tuple[float, float, tuple[float, float], tuple[float, float]]:
        """What the body's points depend on: the box's size and the data limits."""
        return self.width, self.height, self.xlim, self.ylim

    def line(
        self,
        xs: Sequence[float],
        ys: Sequence[float],
        colour: str,
        width: float,
        *,
        opacity: float = 1.0,
        butt: bool = False,
    ) -> None:
        """One polyline through the data points."""
        xy = np.column_stack([np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)])
        self.lines([xy], colour, width, opacity=opacity, butt=butt)

    def rect(self, x0: float, y0: float, x1: float, y1: float, colour: str) -> None:
        """A filled rectangle between two data corners."""
        (left, top), (right, bottom) = self._xy([x0, x1], [y1, y0])
        self.body.append(
            f'<rect x="{_num(left)}" y="{_num(top)}" width="{_num(right - left)}" '
            f'height="{_num(bottom - top)}" fill="{colour}"/>'
        )

    def circle(
        self,
        x: float,
        y: float,
        r: float,
        colour: str,
        *,
        filled: bool = True,
        dashed: bool = False,
    ) -> None:
        """A circle of data radius ``r`` (the axes' scales are equal where this is used)."""
        (cx, cy), (ex, _) = self._xy([x, x + r], [y, y])
        paint = f'fill="{colour}"' if filled else 'fill="none"'
        dash = ' stroke-dasharray="3.7,1.6"' if dashed else ""
        self.body.append(
            f'<circle cx="{_num(cx)}" cy="{_num(cy)}" r="{_num(abs(ex - cx))}" {paint} '
            f'stroke="{colour}" stroke-width="1"{dash}/>'
        )

    def markers(
        self, xs: npt.ArrayLike, ys: npt.ArrayLike, shape: str, size: float, colour: str
    ) -> None:
        """Markers ``size`` points across at the data points, all in one ``<path>``:
        ``"star"`` (five-pointed) or ``"dot"``."""
        at = self._xy(xs, ys)
        if not len(at):
            return
        outline = _STAR if shape == "star" else _DOT
        corners = at[:, None, :] + outline[None, :, :] * (size / 2)  # (n, k, 2)
        k = outline.shape[0]
        one = "M %.1f %.1f" + " L %.1f %.1f" * (k - 1) + " Z"
        d = (one * len(at)) % tuple(corners.ravel().tolist())
        self.body.append(f'<path d="{d}" fill="{colour}"/>')

    def bars(
        self, edges: npt.ArrayLike, heights: npt.ArrayLike, colour: str, opacity: float
    ) -> None:
        """A histogram's bars: bin ``i`` from ``edges[i]`` to ``edges[i + 1]``, ``heights[i]``
        tall from 0 (bars of no height are left out)."""
        e, h = np.asarray(edges, dtype=np.float64), np.asarray(heights, dtype=np.float64)
        keep = np.flatnonzero(h > 0)
        if not keep.size:
            return
        low = self._xy(e[keep], np.zeros(keep.size))
        high = self._xy(e[keep + 1], h[keep])
        boxes = np.column_stack(
            [low[:, 0], high[:, 1], high[:, 0] - low[:, 0], low[:, 1] - high[:, 1]]
        )
        one = '<rect x="%.2f" y="%.2f" width="%.2f" height="%.2f"/>'
        self.body.append(
            f'<g fill="{colour}" fill-opacity="{opacity:g}">'
            + (one * len(boxes)) % tuple(boxes.ravel().tolist())
            + "</g>"
        )

    def vspans(self, spans: Sequence[tuple[float, float]], colour: str, opacity: float) -> None:
        """Bands across the box's height from x0 to x1 (data)."""
        if not spans:
            return
        x = self._xy([v for span in spans for v in span], np.zeros(2 * len(spans)))[:, 0]
        rows = [(a, 0.0, b - a, self.height) for a, b in zip(x[::2], x[1::2], strict=True)]
        one = '<rect x="%.2f" y="%.2f" width="%.2f" height="%.2f"/>'
        self.body.append(
            f'<g fill="{colour}" fill-opacity="{opacity:g}">'
            + (one * len(rows)) % tuple(v for row in rows for v in row)
            + "</g>"
        )

    def hline(self, y: float, colour: str, width: float, *, dashed: bool = False) -> None:
        """A line across the box's width at data ``y``."""
        py = float(self._xy([0.0], [y])[0, 1])
        dash = ' stroke-dasharray="2.96,1.28"' if dashed else ""
        self.body.append(
            f'<line x1="0" y1="{_num(py)}" x2="{_num(self.width)}" y2="{_num(py)}" '
            f'stroke="{colour}" stroke-width="{_num(width)}"{dash}/>'
        )

    def vline(self, x: float, colour: str, width: float) -> None:
        """A line across the box's height at data ``x``."""
        px = float(self._xy([x], [0.0])[0, 0])
        self.body.append(
            f'<line x1="{_num(px)}" y1="0" x2="{_num(px)}" y2="{_num(self.height)}" '
            f'stroke="{colour}" stroke-width="{_num(width)}"/>'
        )

    def note(self, text: str, size: float) -> None:
        """Text in the box's top left corner (at 2 %, 5 % of its size, as ``ax.text``)."""
        x = self.left + 0.02 * self.width
        base = self.top + 0.05 * self.height + TOP * size
        self.decorations.append(_text(x, base, text, size, "start"))

    def legend(self, entries: Sequence[tuple[str, str]], size: float) -> None:
        """A legend in the top right corner: a colour patch and a label per entry."""
        width = max(text_width(label, size) for label, _ in entries) + 2.8 * size
        left = self.left + self.width - width - 0.5 * size
        line = 1.25 * size
        out = [
            f'<rect x="{_num(left)}" y="{_num(self.top + 0.5 * size)}" width="{_num(width)}" '
            f'height="{_num(line * len(entries) + 0.6 * size)}" fill="#ffffff" fill-opacity="0.8" '
            f'stroke="#cccccc" stroke-width="0.8"/>'
        ]
        for i, (label, colour) in enumerate(entries):
            top = self.top + 0.8 * size + i * line
            out.append(
                f'<rect x="{_num(left + 0.4 * size)}" y="{_num(top + 0.1 * size)}" '
                f'width="{_num(1.6 * size)}" height="{_num(0.7 * size)}" fill="{colour}" '
                f'fill-opacity="0.7"/>'
            )
            out.append(_text(left + 2.4 * size, top + TOP * size, label, size, "start"))
        self.decorations += out

    def xticks(self, size: float, *, labelled: bool = True) -> None:
        """Nice ticks below the box across its x limits (as many as labels of ``size`` points
        fit, three label heights apart: matplotlib's AutoLocator), labelled unless not
        ``labelled`` (an inner shared axis)."""
        ticks = nice_ticks(*self.xlim, _bins(self.width, 3 * size))
        bottom = self.top + self.height
        for t, label in zip(ticks, tick_labels(ticks), strict=True):
            px = self.x(t)
            self.decorations.append(self._tick(px, bottom, px, bottom + TICK_LENGTH))
            if labelled:
                base = bottom + TICK_LENGTH + TICK_PAD + TOP * size
                self.decorations.append(_text(px, base, label, size))

    def yticks(
        self,
        size: float,
        *,
        integer: bool = False,
        at: Sequence[float] | None = None,
        labels: Sequence[str] | None = None,
    ) -> float:
        """Ticks left of the box: nice ones across its y limits (two label heights apart;
        ``integer``: whole steps), or ``at`` with ``labels``; returns the widest label's
        width (points)."""
        ticks = (
            list(at)
            if at is not None
            else nice_ticks(*self.ylim, _bins(self.height, 2 * size), integer=integer)
        )
        names = list(labels) if labels is not None else tick_labels(ticks)
        for t, label in zip(ticks, names, strict=True):
            py = self.y(t)
            self.decorations.append(self._tick(self.left - TICK_LENGTH, py, self.left, py))
            right = self.left - TICK_LENGTH - TICK_PAD
            self.decorations.append(_text(right, py + DIGIT_HEIGHT * size / 2, label, size, "end"))
        return max((text_width(label, size) for label in names), default=0.0)

    def ylabel(self, text: str, size: float, labels_width: float) -> None:
        """A label turned upright, centred beside the tick labels (``labels_width`` wide)."""
        x = self.left - TICK_LENGTH - TICK_PAD - labels_width - LABEL_PAD - DESCENT * size
        self.decorations.append(_text(x, self.top + self.height / 2, text, size, upright=True))

    @staticmethod
    def _tick(x0: float, y0: float, x1: float, y1: float) -> str:
        return (
            f'<line x1="{_num(x0)}" y1="{_num(y0)}" x2="{_num(x1)}" y2="{_num(y1)}" '
            f'stroke="#000000" stroke-width="{AXES_LINE}"/>'
        )

    def title(self, text: str, size: float) -> None:
        """A title centred above the box."""
        base = self.top - TITLE_PAD  # the baseline, as matplotlib places a title
        self.decorations.append(_text(self.left + self.width / 2, base, text, size))

    def xlabel(self, text: str, size: float, tick_size: float) -> None:
        """A label centred below the tick labels."""
        below = self.top + self.height + TICK_LENGTH + TICK_PAD + (TOP + DESCENT) * tick_size
        base = below + LABEL_PAD + TOP * size
        self.decorations.append(_text(self.left + self.width / 2, base, text, size))

    def svg(self) -> str:
        """The axes as one group: frame (``patch_*``), clipped body, frame lines, ticks, text."""
        n, box = self.number, (self.left, self.top, self.width, self.height)
        x, y, w, h = (_num(v) for v in box)
        frame = f'<rect x="{x}" y="{y}" width="{w}" height="{h}" fill="#ffffff"/>'
        edge = (
            f'<rect x="{x}" y="{y}" width="{w}" height="{h}" fill="none" stroke="#000000" '
            f'stroke-width="{AXES_LINE}" stroke-linejoin="miter"/>'
        )
        return "".join(
            [
                f'\n  <g id="axes_{n}">\n   <g id="patch_{2 * n}">{frame}</g>',
                f'\n   <g clip-path="url(#{self.clip})"><g transform="translate({x} {y})">',
                *("\n    " + part for part in self.body),
                "\n   </g></g>",
                f'\n   <g id="patch_{2 * n + 1}">{edge}</g>',
                *("\n   " + part for part in self.decorations),
                "\n  </g>",
            ]
        )


@dataclass
class SvgFigure:
    """A figure ``width`` x ``height`` inches of :class:`Axes`; ``salt`` makes its clip-path
    ids its own on a page of many figures."""

    width: float
    height: float
    salt: str
    axes: list[Axes] = field(default_factory=list)

    def add_axes(
        self,
        box: tuple[float, float, float, float],
        xlim: tuple[float, float],
        ylim: tuple[float, float],
    ) -> Axes:
        """An axes at ``(left, top, width, height)`` in points."""
        n = len(self.axes) + 1
        clip = f"clip-{_slug(self.salt)}-{n}"
        ax = Axes(*box, xlim=xlim, ylim=ylim, number=n, clip=clip)
        self.axes.append(ax)
        return ax

    def svg(self) -> str:
        """The figure as an inline ``<svg>`` element."""
        w, h = self.width * 72, self.height * 72
        clips = "".join(
            f'\n  <clipPath id="{ax.clip}"><rect x="{_num(ax.left)}" y="{_num(ax.top)}" '
            f'width="{_num(ax.width)}" height="{_num(ax.height)}"/></clipPath>'
            for ax in self.axes
        )
        return (
            f'<svg xmlns="http://www.w3.org/2000/svg" width="{_num(w)}pt" height="{_num(h)}pt" '
            f'viewBox="0 0 {_num(w)} {_num(h)}" version="1.1">\n <g id="figure_1">'
            f'\n  <g id="patch_1"><rect width="{_num(w)}" height="{_num(h)}" fill="#ffffff"/></g>'
            + "".join(ax.svg() for ax in self.axes)
            + f"\n </g>\n <defs>{clips}\n </defs>\n</svg>\n"
        )


def _slug(text: str) -> str:
    """``text`` as characters an XML id may hold (the salt is a run name and a number).

    >>> _slug("turtle bot/1")
    'turtle_bot_1'
    """
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in text)
