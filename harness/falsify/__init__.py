"""Falsification: search the scenario space for counterexamples (search, not estimation).

``falsify(campaign, ...)`` minimises one rule's robustness over the campaign's
``sampling.vary`` ranges with CMA-ES (the ``cma`` package), the cross-entropy method or random
search, on the campaign's executor, into a run directory of its own (``docs/falsification.md``).
Its results never enter a verdict.
"""

from harness.falsify._optimisers import METHODS, default_population, make_optimiser
from harness.falsify._search import (
    FALSIFICATION_FILE,
    FALSIFICATION_FORMAT,
    NOTE,
    Evaluation,
    FalsificationResult,
    default_falsify_dir,
    falsify,
)
from harness.falsify._space import SearchSpace

__all__ = [
    "FALSIFICATION_FILE",
    "FALSIFICATION_FORMAT",
    "METHODS",
    "NOTE",
    "Evaluation",
    "FalsificationResult",
    "SearchSpace",
    "default_falsify_dir",
    "default_population",
    "falsify",
    "make_optimiser",
]
