"""Signal Temporal Logic: parser, offline robustness, batch evaluation and an online monitor;
:func:`evaluate` (robustness, verdict and violating samples at once) and :func:`thresholds`.

The semantics are rtamt 0.4.10's discrete-time semantics, value for value (see
docs/spec-language.md); the implementation is a small frozen syntax tree and one numpy
evaluator, O(n) per operator whatever the window width.

>>> from harness.stl import parse
>>> rule = parse("G((obstacle_dist < 0.5) -> F[0:2] (obstacle_dist >= 0.5))")
>>> round(rule.robustness({"obstacle_dist": [0.9, 0.4, 0.45, 0.7, 0.8]}), 6)
0.2
>>> rule.satisfied({"obstacle_dist": [0.9, 0.4, 0.45, 0.7, 0.8]})
True
"""

from harness.errors import SpecError
from harness.stl._batch import robustness_batch, satisfied_batch
from harness.stl._evaluation import Evaluation, evaluate, thresholds
from harness.stl._formula import Formula, parse
from harness.stl._online import OnlineMonitor

__all__ = [
    "Evaluation",
    "Formula",
    "OnlineMonitor",
    "SpecError",
    "evaluate",
    "parse",
    "robustness_batch",
    "satisfied_batch",
    "thresholds",
]
