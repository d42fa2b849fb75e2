"""Optimisers over the unit cube, behind one ask/tell interface.

- ``cma``: CMA-ES from the maintained ``cma`` package (Hansen), bounded to [0, 1]^d;
- ``cross-entropy``: the cross-entropy method (as VerifAI's sampler): a diagonal Gaussian
  refitted to the best quarter of each generation, smoothed;
- ``random``: uniform points, the baseline a search has to beat.

All are seeded from one ``numpy.random.SeedSequence``, so a search is reproducible.
"""

from __future__ import annotations

import math
import warnings
from typing import Any, Protocol

import numpy as np

from harness._lazy import require

__all__ = ["METHODS", "Optimiser", "default_population", "make_optimiser"]

METHODS = ("cma", "cross-entropy", "random")


class Optimiser(Protocol):
    """Proposes points of [0, 1]^d and learns from their robustness (lower is better)."""

    library: str

    def ask(self) -> np.ndarray: ...

    def tell(self, points: np.ndarray, values: np.ndarray) -> None: ...


def default_population(dims: int) -> int:
    """CMA-ES's default population, ``4 + ⌊3 ln d⌋``, used for every method.

    >>> default_population(1), default_population(4)
    (4, 8)
    """
    return 4 + int(3 * math.log(max(dims, 1)))


class RandomSearch:
    library = "numpy"

    def __init__(self, dims: int, population: int, rng: np.random.Generator) -> None:
        self.dims, self.population, self.rng = dims, population, rng

    def ask(self) -> np.ndarray:
        return self.rng.random((self.population, self.dims))

    def tell(self, points: np.ndarray, values: np.ndarray) -> None:
        del points, values


class CrossEntropySearch:
    library = "numpy"
    ELITE = 0.25
    SMOOTHING = 0.7
    MIN_STD = 0.02

    def __init__(self, dims: int, population: int, rng: np.random.Generator) -> None:
        self.population, self.rng = population, rng
        self.mean = np.full(dims, 0.5)
        self.std = np.full(dims, 0.3)

    def ask(self) -> np.ndarray:
        draws = self.rng.normal(self.mean, self.std, size=(self.population, len(self.mean)))
        return np.clip(draws, 0.0, 1.0)

    def tell(self, points: np.ndarray, values: np.ndarray) -> None:
        elite = points[np.argsort(values, kind="stable")[: max(2, int(self.ELITE * len(values)))]]
        a = self.SMOOTHING
        self.mean = a * elite.mean(axis=0) + (1 - a) * self.mean
        self.std = np.maximum(a * elite.std(axis=0) + (1 - a) * self.std, self.MIN_STD)


class CmaSearch:
    def __init__(self, dims: int, population: int, seed: int) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # cma warns at import when matplotlib is absent
            cma = require("cma", "falsify", "CMA-ES falsification")
        self.library = f"cma {cma.__version__}"
        self.dims = dims
        # CMA-ES needs two coordinates at least: a lone parameter gets an unused partner
        self._pad = max(0, 2 - dims)
        options = {
            "bounds": [0.0, 1.0],
            "popsize": population,
            "seed": seed,
            "verbose": -9,
            "CMA_stds": None,
        }
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # cma's own notes (flat fitness...) are not ours
            self.es: Any = cma.CMAEvolutionStrategy([0.5] * (dims + self._pad), 0.3, options)
        self._asked: list[Any] = []

    def ask(self) -> np.ndarray:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self._asked = self.es.ask()
        return np.array([np.asarray(x)[: self.dims] for x in self._asked])

    def tell(self, points: np.ndarray, values: np.ndarray) -> None:
        del points
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self.es.tell(self._asked, [float(v) for v in values])


def make_optimiser(method: str, dims: int, population: int, seed: int) -> Optimiser:
    """The optimiser ``method`` names, seeded with ``seed``."""
    rng = np.random.default_rng(seed)
    if method == "cma":
        return CmaSearch(dims, population, seed % (2**31 - 1) + 1)
    if method == "cross-entropy":
        return CrossEntropySearch(dims, population, rng)
    if method == "random":
        return RandomSearch(dims, population, rng)
    raise ValueError(f"method: expected one of {', '.join(METHODS)}, found {method!r}")
