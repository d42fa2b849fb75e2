"""The kart circuit's geometry: a closed centre line after Mario Circuit 1, its road and walls.

The circuit is built from straights and circular arcs (so every bend has a known radius) and
closed exactly by solving for the lengths of the two straights that run north and west. It is
sampled every metre; everything the env needs per step (where the kart is along the line, how
far off the centre it is, the road edges a ray meets) is a small numpy query on a window of
those samples around the kart.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["CIRCUITS", "Circuit", "TrackPoint", "build_circuit", "get_circuit"]

FloatArray = npt.NDArray[np.float64]

#: ("straight", length m) or ("arc", radius m, turn deg; negative = right / clockwise).
Piece = tuple[str, float] | tuple[str, float, float]

#: Mario Circuit 1 as a driver remembers it, clockwise: the start straight north, a right
#: bend onto the top straight, two sweeping 45-degree rights down the east side, a right into
#: a short westward straight, the tight left hairpin, a right-hand U-turn, the long bottom
#: straight west and the last right onto the start straight. ``None`` lengths are solved so
#: that the loop closes.
MARIO_CIRCUIT_1: tuple[Piece | tuple[str, None], ...] = (
    ("straight", None),  # start / finish straight, north (solved)
    ("arc", 30.0, -90.0),
    ("straight", 70.0),
    ("arc", 50.0, -45.0),
    ("straight", 30.0),
    ("arc", 50.0, -45.0),
    ("straight", 130.0),
    ("arc", 25.0, -90.0),
    ("straight", 20.0),
    ("arc", 14.0, 180.0),  # the hairpin (left)
    ("straight", 30.0),
    ("arc", 25.0, -180.0),
    ("straight", None),  # bottom straight, west (solved)
    ("arc", 30.0, -90.0),
)


class TrackPoint:
    """Where a point lies relative to the centre line (one query's answer)."""

    __slots__ = ("heading", "index", "lateral", "s")

    def __init__(self, index: int, s: float, lateral: float, heading: float) -> None:
        self.index, self.s, self.lateral, self.heading = index, s, lateral, heading


@dataclass(frozen=True, eq=False)
class Circuit:
    """A sampled closed circuit.

    Attributes:
        name: layout name.
        points: (N, 2) centre-line samples, ``points[0]`` on the start/finish line.
        tangents: (N, 2) unit driving directions.
        s: (N,) distance along the line from the start line (m).
        length: lap length (m).
        half_width: half the road width (m): beyond it the kart is off the track.
        apron: width of the off-road band between the road edge and the wall (m).
        min_radius: the tightest bend's centre-line radius (m).
    """

    name: str
    points: FloatArray
    tangents: FloatArray
    s: FloatArray
    length: float
    half_width: float
    apron: float
    min_radius: float

    @property
    def normals(self) -> FloatArray:
        """(N, 2) unit normals pointing left of the driving direction."""
        return np.column_stack([-self.tangents[:, 1], self.tangents[:, 0]])

    def offset_line(self, offset: float) -> FloatArray:
        """(N, 2) the curve at ``offset`` metres left (positive) of the centre line."""
        return self.points + offset * self.normals

    @property
    def n(self) -> int:
        return len(self.points)

    def locate(self, x: float, y: float, hint: int | None, window: int = 8) -> TrackPoint:
        """Project (x, y) on the centre line, searching near ``hint`` (everywhere if ``None``)."""
        n = self.n
        idx = np.arange(n) if hint is None else np.arange(hint - window, hint + window + 1) % n
        pts = self.points[idx]
        d2 = (pts[:, 0] - x) ** 2 + (pts[:, 1] - y) ** 2
        i = int(idx[int(np.argmin(d2))])
        tx, ty = self.tangents[i]
        dx, dy = x - self.points[i, 0], y - self.points[i, 1]
        along = dx * tx + dy * ty
        lateral = -dx * ty + dy * tx
        s = (float(self.s[i]) + along) % self.length
        return TrackPoint(i, s, lateral, math.atan2(ty, tx))

    def heading_at(self, index: int) -> float:
        """Driving direction (rad) of sample ``index`` (taken modulo the lap)."""
        return self._headings[index % self.n]

    @functools.cached_property
    def _headings(self) -> list[float]:
        return [math.atan2(ty, tx) for tx, ty in self.tangents.tolist()]


def _end(piece: Piece, x: float, y: float, heading: float) -> tuple[float, float, float]:
    """Where a piece started at (x, y) with ``heading`` ends, and the heading there."""
    if piece[0] == "straight":
        return x + piece[1] * math.cos(heading), y + piece[1] * math.sin(heading), heading
    radius, turn = piece[1], math.radians(piece[2])  # type: ignore[misc]
    side = 1.0 if turn > 0 else -1.0
    cx = x - side * radius * math.sin(heading)
    cy = y + side * radius * math.cos(heading)
    heading += turn
    return cx + side * radius * math.sin(heading), cy - side * radius * math.cos(heading), heading


def _pieces_delta(pieces: list[Piece], heading: float) -> tuple[float, float, float]:
    """Displacement (dx, dy) and final heading of a run of pieces."""
    x = y = 0.0
    for piece in pieces:
        x, y, heading = _end(piece, x, y, heading)
    return x, y, heading


def _solve(pieces: tuple[Piece | tuple[str, None], ...]) -> list[Piece]:
    """Fill the two ``None`` straights so the loop closes (a 2x2 linear system)."""
    free = [i for i, p in enumerate(pieces) if p[0] == "straight" and p[1] is None]
    if len(free) != 2:
        raise ValueError(f"expected two straights of unknown length, found {len(free)}")
    base: list[Piece] = [p if p[1] is not None else ("straight", 0.0) for p in pieces]  # type: ignore[misc]
    dx, dy, _ = _pieces_delta(base, math.pi / 2)
    dirs = []
    for i in free:
        _, _, h = _pieces_delta(base[:i], math.pi / 2)
        dirs.append((math.cos(h), math.sin(h)))
    (a, c), (b, d) = dirs
    det = a * d - b * c
    lengths = ((-dx) * d - b * (-dy)) / det, (a * (-dy) - (-dx) * c) / det
    if min(lengths) <= 0:
        raise ValueError(f"the circuit does not close with positive straights: {lengths}")
    for i, length in zip(free, lengths, strict=True):
        base[i] = ("straight", length)
    return base


def _sample(pieces: list[Piece], spacing: float) -> tuple[FloatArray, FloatArray]:
    """Points and tangents every ``spacing`` metres (the last point precedes the start)."""
    pts: list[tuple[float, float]] = []
    tans: list[tuple[float, float]] = []
    x, y, heading, carry = 0.0, 0.0, math.pi / 2, 0.0
    for piece in pieces:
        if piece[0] == "straight":
            length = piece[1]
            u = carry
            while u < length:
                pts.append((x + u * math.cos(heading), y + u * math.sin(heading)))
                tans.append((math.cos(heading), math.sin(heading)))
                u += spacing
            carry = u - length
        else:
            radius, turn = piece[1], math.radians(piece[2])  # type: ignore[misc]
            side = 1.0 if turn > 0 else -1.0
            cx = x - side * radius * math.sin(heading)
            cy = y + side * radius * math.cos(heading)
            length = radius * abs(turn)
            u = carry
            while u < length:
                h = heading + side * u / radius
                pts.append((cx + side * radius * math.sin(h), cy - side * radius * math.cos(h)))
                tans.append((math.cos(h), math.sin(h)))
                u += spacing
            carry = u - length
        x, y, heading = _end(piece, x, y, heading)
    return np.array(pts, dtype=np.float64), np.array(tans, dtype=np.float64)


def build_circuit(
    name: str,
    pieces: tuple[Piece | tuple[str, None], ...],
    *,
    half_width: float,
    apron: float,
    spacing: float = 1.0,
) -> Circuit:
    """Sample a closed circuit; checks that no two stretches of wall overlap.

    >>> c = get_circuit("mario-circuit-1")
    >>> round(c.length), c.min_radius, c.half_width
    (985, 14.0, 6.0)
    """
    solved = _solve(pieces)
    points, tangents = _sample(solved, spacing)
    n = len(points)
    s = np.arange(n, dtype=np.float64) * spacing
    length = float(
        sum(p[1] if p[0] == "straight" else p[1] * math.radians(abs(p[2])) for p in solved)
    )  # type: ignore[misc]
    radii = [p[1] for p in solved if p[0] == "arc"]
    reach = half_width + apron
    # two stretches of centre line more than a bend apart must keep their walls apart
    d2 = ((points[:, None, :] - points[None, :, :]) ** 2).sum(axis=2)
    gap = np.abs(s[:, None] - s[None, :])
    gap = np.minimum(gap, length - gap)
    far = gap > math.pi * reach * 2
    if far.any() and float(np.sqrt(d2[far].min())) < 2 * reach:
        raise ValueError(f"circuit {name!r}: two stretches of road overlap")
    return Circuit(name, points, tangents, s, length, half_width, apron, float(min(radii)))


#: Layout name -> builder arguments.
_LAYOUTS = {"mario-circuit-1": (MARIO_CIRCUIT_1, 6.0, 7.0)}
CIRCUITS = tuple(_LAYOUTS)


@functools.cache
def get_circuit(name: str) -> Circuit:
    """The named circuit (built once per process)."""
    pieces, half_width, apron = _LAYOUTS[name]
    return build_circuit(name, pieces, half_width=half_width, apron=apron)
