"""``parse`` and the :class:`Formula` value: a parsed rule text plus its evaluators."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from harness.errors import SpecError
from harness.stl import _ast as syntax
from harness.stl import _desugar, _offline
from harness.stl._parser import parse_node

__all__ = ["Formula", "parse"]

TimeUnit = Literal["samples", "seconds"]
UntilReading = Literal["rtamt", "standard"]
SignalsLike = Mapping[str, object]


def parse(
    text: str,
    *,
    source: str | None = None,
    time_unit: TimeUnit = "samples",
    until: UntilReading = "rtamt",
) -> Formula:
    """Parse a rule text (grammar in docs/spec-language.md) into a :class:`Formula`.

    Args:
        text: the formula, e.g. ``"G((obstacle_dist < 0.5) -> F[0:50] (obstacle_dist >= 0.5))"``.
        source: where the text came from (``"rules.yaml:12"``), used in error messages.
        time_unit: ``"samples"`` (intervals count samples, bounds must be whole numbers) or
            ``"seconds"`` (convert with :meth:`Formula.in_samples` before evaluating).
        until: ``"rtamt"``: the left side of ``U`` must hold strictly before the step where the
            right side holds; ``"standard"``: also at that step (argus, banquo, mstlo).

    Raises:
        SpecError: with line, column and a caret excerpt.

    >>> f = parse("G[0:2] (x > 1)")
    >>> f.robustness({"x": [3.0, 2.0, 4.0, 0.0]}), sorted(f.signals), f.horizon
    (1.0, ['x'], 2.0)
    """
    if time_unit not in ("samples", "seconds"):
        raise SpecError(
            f"time_unit must be 'samples' or 'seconds', got {time_unit!r}", source=source
        )
    if until not in ("rtamt", "standard"):
        raise SpecError(f"until must be 'rtamt' or 'standard', got {until!r}", source=source)
    if not isinstance(text, str):
        raise SpecError(f"a formula must be text, got {type(text).__name__}", source=source)
    node = parse_node(text, source=source, time_unit=time_unit, strict_until=until == "rtamt")
    return Formula(text=text, node=node, time_unit=time_unit, source=source)


@dataclass(frozen=True)
class Formula:
    """A parsed STL formula.

    Attributes:
        text: the text it was parsed from.
        node: the syntax tree as written (sugar included; see :mod:`harness.stl._ast`).
        time_unit: ``"samples"`` or ``"seconds"`` (the unit of the intervals and the horizon).
        source: where the text came from, for messages.
    """

    text: str
    node: syntax.Node
    time_unit: TimeUnit = "samples"
    source: str | None = None

    @cached_property
    def core(self) -> syntax.Node:
        """The desugared tree the evaluators run on."""
        return _desugar.desugar(self.node)

    @cached_property
    def signals(self) -> frozenset[str]:
        """The signal names the formula reads."""
        return _desugar.signals_of(self.node)

    @cached_property
    def horizon(self) -> float:
        """How far ahead (in ``time_unit``) the value at ``t`` looks; ``inf`` if unbounded."""
        return _desugar.future_reach(self.node)

    def in_samples(self, dt: float) -> Formula:
        """This formula with intervals in samples of period ``dt`` seconds.

        A window ``[a, b]`` seconds becomes ``[ceil(a/dt - 1e-9), floor(b/dt + 1e-9)]`` samples
        (the samples whose time lies in the window, with a 1e-9 tolerance for float error);
        a window holding no sample raises :class:`SpecError`. Identity for sample formulas.

        >>> parse("F[0:0.5] x > 0", time_unit="seconds").in_samples(0.1).node.interval
        Interval(lo=0.0, hi=5.0)
        """
        if self.time_unit == "samples":
            return self
        try:
            node = _desugar.map_intervals(self.node, _desugar.seconds_to_samples(dt))
        except SpecError as err:
            raise SpecError(f"{err.message} in formula {self.text!r}", source=self.source) from err
        return Formula(text=self.text, node=node, time_unit="samples", source=self.source)

    def _check_unit(self) -> None:
        if self.time_unit != "samples":
            raise SpecError(
                "this formula's intervals are in seconds: call .in_samples(dt) with the "
                "trace's sampling period before evaluating it",
                text=self.text,
                source=self.source,
            )

    def _run(
        self, signals: SignalsLike, trace_id: str | None, boolean: bool
    ) -> NDArray[np.float64]:
        self._check_unit()
        env, n = _offline.prepare_signals(signals, self.signals, trace_id)
        ctx = _offline.Context(
            env={k: v.reshape(1, n) for k, v in env.items()},
            shape=(1, n),
            boolean=boolean,
            trace_ids=(trace_id,),
        )
        out: NDArray[np.float64] = np.ascontiguousarray(_offline.evaluate(self.core, ctx)[0])
        return out

    def robustness_trace(
        self, signals: SignalsLike, *, trace_id: str | None = None
    ) -> NDArray[np.float64]:
        """The robustness at every sample (float64; ±inf where a window is empty).

        Raises:
            MissingSignalError, NonFiniteSignalError, TraceError: on bad signals.
        """
        return self._run(signals, trace_id, boolean=False)

    def robustness(self, signals: SignalsLike, *, trace_id: str | None = None) -> float:
        """The robustness at ``t = 0``: positive means satisfied with that margin."""
        return float(self._run(signals, trace_id, boolean=False)[0])

    def satisfied(self, signals: SignalsLike, *, trace_id: str | None = None) -> bool:
        """The exact Boolean semantics at ``t = 0`` (``x > c`` fails at ``x == c``).

        Agrees with ``robustness(...) > 0`` wherever the robustness is not 0, except under
        ``iff``, whose rtamt robustness ``-|a - b|`` is not sign-faithful.
        """
        return bool(self._run(signals, trace_id, boolean=True)[0] > 0)

    def __str__(self) -> str:
        return self.text

    def __repr__(self) -> str:
        unit = "" if self.time_unit == "samples" else f", time_unit={self.time_unit!r}"
        return f"Formula({self.text!r}{unit})"
