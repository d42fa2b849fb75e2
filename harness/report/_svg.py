"""A small SVG writer for the report's simplest figures: axes boxes with linear scales, ticks
and their labels, lines, bars, rectangles, circles and markers, written straight as SVG text.

matplotlib drew a detailed rollout's figure in 87 ms of CPU (most of it making and measuring
tick and text artists); this writes it in 3 ms (docs/performance.md), which matters for the
figures the report draws once per rollout it details. Sizes are in points (1/72 inch) as in matplotlib's SVGs (``dpi=72``:
one user unit is one point), text stays text (``svg.fonttype = none``), and the look follows
matplotlib's defaults (0.8 pt axes lines, 3.5 pt outward ticks, 3.5 pt label pads, 6 pt title
pad, DejaVu Sans) so these figures sit beside the matplotlib ones unnoticed. The same input
gives the same bytes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from xml.sax.saxutils import escape

__all__ = ["Axes", "SvgFigure", "nice_ticks", "tick_labels"]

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

#: matplotlib's MaxNLocator steps (``steps=[1, 2, 2.5, 5, 10]``)
_STEPS = (1.0, 2.0, 2.5, 5.0, 10.0)


def _num(v: float) -> str:
    """A coordinate to 0.01 pt (shorter than matplotlib's six decimals, invisible)."""
    text = f"{v:.2f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def nice_ticks(lo: float, hi: float, bins: int) -> list[float]:
    """Tick values in ``[lo, hi]`` at a step of 1, 2, 2.5 or 5 times a power of ten, the
    smallest giving at most ``bins`` intervals across the range (matplotlib's MaxNLocator).

    >>> nice_ticks(-2.5, 2.5, 5)
    [-2.0, -1.0, 0.0, 1.0, 2.0]
    >>> nice_ticks(-4.0, 84.0, 9)
    [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0]
    >>> nice_ticks(0.0, 1.0, 4)
    [0.0, 0.25, 0.5, 0.75, 1.0]
    """
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return [lo] if math.isfinite(lo) else []
    raw = (hi - lo) / max(1, bins)
    power = 10.0 ** math.floor(math.log10(raw))
    step = next((s * power for s in _STEPS if s * power >= raw * (1 - 1e-9)), 10.0 * power)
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
    """
    if len(ticks) < 2:
        decimals = 0 if not ticks or float(ticks[0]).is_integer() else 2
    else:
        step = abs(ticks[1] - ticks[0])
        decimals = 0
        while decimals < 6 and abs(step * 10**decimals - round(step * 10**decimals)) > 1e-6:
            decimals += 1
    out = []
    for t in ticks:
        text = f"{t:.{decimals}f}"
        if float(text) == 0.0:
            text = text.lstrip("-")
        out.append(text.replace("-", "\u2212"))
    return out


def _text(x: float, y: float, text: str, size: float, anchor: str = "middle") -> str:
    style = f"font: {_num(size)}px {FONT}; text-anchor: {anchor}"
    return f'<text x="{_num(x)}" y="{_num(y)}" style="{style}">{escape(text)}</text>'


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
        lo, hi = self.xlim
        return self.left + (v - lo) / (hi - lo) * self.width

    def y(self, v: float) -> float:
        lo, hi = self.ylim
        return self.top + (hi - v) / (hi - lo) * self.height

    def _points(self, xs: Sequence[float], ys: Sequence[float]) -> str:
        x, y = self.x, self.y
        return " ".join(
            f"{_num(x(float(a)))},{_num(y(float(b)))}" for a, b in zip(xs, ys, strict=True)
        )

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
        """A polyline through the data points (round joins; square caps unless ``butt``)."""
        if len(xs) < 2:
            return
        alpha = f' stroke-opacity="{opacity:g}"' if opacity < 1.0 else ""
        cap = "butt" if butt else "square"
        self.body.append(
            f'<polyline points="{self._points(xs, ys)}" fill="none" stroke="{colour}" '
            f'stroke-width="{_num(width)}"{alpha} stroke-linejoin="round" stroke-linecap="{cap}"/>'
        )

    def rect(self, x0: float, y0: float, x1: float, y1: float, colour: str) -> None:
        """A filled rectangle between two data corners."""
        left, right = sorted((self.x(x0), self.x(x1)))
        top, bottom = sorted((self.y(y0), self.y(y1)))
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
        radius = abs(self.x(x + r) - self.x(x))
        paint = f'fill="{colour}"' if filled else 'fill="none"'
        dash = ' stroke-dasharray="3.7,1.6"' if dashed else ""
        self.body.append(
            f'<circle cx="{_num(self.x(x))}" cy="{_num(self.y(y))}" r="{_num(radius)}" {paint} '
            f'stroke="{colour}" stroke-width="1"{dash}/>'
        )

    def dot(self, x: float, y: float, diameter: float, colour: str) -> None:
        """A round marker of ``diameter`` points."""
        self.body.append(
            f'<circle cx="{_num(self.x(x))}" cy="{_num(self.y(y))}" r="{_num(diameter / 2)}" '
            f'fill="{colour}"/>'
        )

    def star(self, x: float, y: float, size: float, colour: str) -> None:
        """A five-pointed star marker ``size`` points across."""
        cx, cy, outer = self.x(x), self.y(y), size / 2
        pts = []
        for i in range(10):
            r = outer if i % 2 == 0 else outer * 0.382
            a = math.pi / 2 + i * math.pi / 5
            pts.append(f"{_num(cx + r * math.cos(a))},{_num(cy - r * math.sin(a))}")
        self.body.append(f'<polygon points="{" ".join(pts)}" fill="{colour}"/>')

    def xticks(self, ticks: Sequence[float], size: float) -> None:
        """Ticks below the box, labelled."""
        bottom = self.top + self.height
        for t, label in zip(ticks, tick_labels(ticks), strict=True):
            px = self.x(t)
            self.decorations.append(self._tick(px, bottom, px, bottom + TICK_LENGTH))
            base = bottom + TICK_LENGTH + TICK_PAD + TOP * size
            self.decorations.append(_text(px, base, label, size))

    def yticks(
        self, ticks: Sequence[float], size: float, labels: Sequence[str] | None = None
    ) -> None:
        """Ticks left of the box, labelled (``labels``: text instead of the values)."""
        names = list(labels) if labels is not None else tick_labels(ticks)
        for t, label in zip(ticks, names, strict=True):
            py = self.y(t)
            self.decorations.append(self._tick(self.left - TICK_LENGTH, py, self.left, py))
            right = self.left - TICK_LENGTH - TICK_PAD
            self.decorations.append(_text(right, py + DIGIT_HEIGHT * size / 2, label, size, "end"))

    @staticmethod
    def _tick(x0: float, y0: float, x1: float, y1: float) -> str:
        return (
            f'<line x1="{_num(x0)}" y1="{_num(y0)}" x2="{_num(x1)}" y2="{_num(y1)}" '
            f'stroke="#000000" stroke-width="{AXES_LINE}"/>'
        )

    def title(self, text: str, size: float) -> None:
        """A title centred above the box."""
        base = self.top - TITLE_PAD - DESCENT * size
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
                f'\n   <g clip-path="url(#{self.clip})">',
                *("\n    " + part for part in self.body),
                "\n   </g>",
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
