"""What the trajectories are drawn over: the backend's arena, asked for by name.

A backend that can describe its scene exposes ``arena(params) -> dict`` beside its factory
(``harness.registry`` resolves ``"pybullet/turtlebot3-nav"`` to ``backends.pybullet:make_env``,
so the report looks for ``backends.pybullet:arena``). The dict holds ``bounds`` (xmin, xmax,
ymin, ymax), ``boxes`` (x, y, half_x, half_y) and ``circles`` (x, y, radius, moving). A
backend without one, or one that cannot be imported here, gives ``None``: paths are drawn on
their own bounding box.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any, NamedTuple

__all__ = ["Arena", "arena_for"]


class Arena(NamedTuple):
    """A top-down scene: walls and obstacles as rectangles and circles (m)."""

    bounds: tuple[float, float, float, float]
    boxes: tuple[tuple[float, float, float, float], ...]
    circles: tuple[tuple[float, float, float, bool], ...]
    name: str


def arena_for(backend: str, params: Mapping[str, Any]) -> Arena | None:
    """The arena of ``backend`` with ``params``, or ``None`` when it has none to give."""
    from harness.errors import HarnessError
    from harness.registry import resolve

    try:
        module_name = resolve(backend).factory.split(":")[0]
        describe = getattr(importlib.import_module(module_name), "arena", None)
        if describe is None:
            return None
        doc = describe(dict(params))
        return Arena(
            bounds=tuple(float(v) for v in doc["bounds"]),  # type: ignore[arg-type]
            boxes=tuple(tuple(float(v) for v in b) for b in doc["boxes"]),  # type: ignore[misc]
            circles=tuple(
                (float(c[0]), float(c[1]), float(c[2]), bool(c[3])) for c in doc["circles"]
            ),
            name=str(doc.get("name", backend)),
        )
    except (HarnessError, ImportError, KeyError, TypeError, ValueError, IndexError):
        return None
