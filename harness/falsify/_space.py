"""The search space of a falsification: the campaign's ``sampling.vary`` as a unit cube.

Every distribution already maps unit-cube coordinates to a value (``Uniform.value``,
``Choice.value``); a ``grid`` axis is searched as a choice among its values. An optimiser
therefore only ever sees points of [0, 1]^d, whatever the parameters are.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from harness.campaign import Choice, Distribution, Grid, ParamValue, Uniform
from harness.errors import CampaignError

__all__ = ["SearchSpace"]


@dataclass(frozen=True)
class SearchSpace:
    """The varied parameters, in sorted order, and the cube coordinates each one takes.

    >>> space = SearchSpace.of({"yaw": Uniform(uniform=(-1.0, 1.0))})
    >>> space.dims, space.params(np.array([0.75]))
    (1, {'yaw': 0.5})
    """

    vary: Mapping[str, Distribution]

    @classmethod
    def of(cls, vary: Mapping[str, Distribution]) -> SearchSpace:
        if not vary:
            raise CampaignError(
                "falsify: the campaign varies no scenario parameter, so there is nothing to "
                "search; add a range under sampling.vary (or --set sampling.vary.NAME="
                "'{uniform: [low, high]}')"
            )
        return cls({name: vary[name] for name in sorted(vary)})

    def _axis(self, dist: Distribution) -> Uniform | Choice:
        return Choice(choice=dist.grid) if isinstance(dist, Grid) else dist

    @property
    def dims(self) -> int:
        return sum(self._axis(d).dims for d in self.vary.values())

    def params(self, u: np.ndarray) -> dict[str, ParamValue]:
        """The scenario parameters at cube point ``u`` (clipped into [0, 1])."""
        point = np.clip(np.asarray(u, dtype=np.float64), 0.0, 1.0)
        if point.shape != (self.dims,):
            raise ValueError(f"expected a point of {self.dims} coordinates, found {point.shape}")
        out: dict[str, ParamValue] = {}
        at = 0
        for name, dist in self.vary.items():
            axis = self._axis(dist)
            out[name] = axis.value(point[at : at + axis.dims])
            at += axis.dims
        return out
