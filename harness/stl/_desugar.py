"""The one place where sugar becomes core nodes, plus the tree walks that need the core.

Core nodes: ``BoolConst Compare Not And Or Iff Always Historically Until Since Next Prev``.
Sugar, each rewrite exact in floating point (negation is exact):

- ``a -> b``            = ``not a or b``            (rtamt: ``max(-a, b)``)
- ``F[I] a``            = ``not G[I] not a``        (window max = -(window min of -a))
- ``O[I] a``            = ``not H[I] not a``

``Iff`` stays a core node because rtamt's robustness for it, ``-|a - b|``, is not expressible
through min/max/negation.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

from harness.errors import SpecError
from harness.stl import _ast as syntax

__all__ = ["desugar", "future_reach", "map_intervals", "signals_of"]


#: The fields of a formula node that hold formula children.
_KIDS = ("arg", "left", "right")


def _rebuild(node: syntax.Node, kid: Callable[[syntax.Node], syntax.Node]) -> syntax.Node:
    """``node`` with each formula child replaced by ``kid(child)`` (leaves as they are)."""
    if isinstance(node, syntax.BoolConst | syntax.Compare):
        return node
    changes = {name: kid(getattr(node, name)) for name in _KIDS if hasattr(node, name)}
    return dataclasses.replace(node, **changes)  # type: ignore[arg-type]


def desugar(node: syntax.Node) -> syntax.Node:
    """Rewrite ``node`` into core nodes only.

    >>> from harness.stl._ast import Eventually, Compare, CmpOp, Signal, Const, to_text
    >>> to_text(desugar(Eventually(Compare(CmpOp.GT, Signal("x"), Const(0.0)))))
    'not (G (not (x > 0)))'
    """
    match node:
        case syntax.Implies(left, right):
            return syntax.Or(syntax.Not(desugar(left)), desugar(right))
        case syntax.Eventually(arg, iv):
            return syntax.Not(syntax.Always(syntax.Not(desugar(arg)), iv))
        case syntax.Once(arg, iv):
            return syntax.Not(syntax.Historically(syntax.Not(desugar(arg)), iv))
    return _rebuild(node, desugar)


def _lo_hi(iv: syntax.Interval | None) -> tuple[float, float]:
    return (0.0, math.inf) if iv is None else (iv.lo, iv.hi)


def future_reach(node: syntax.Node) -> float:
    """How many samples after ``t`` the value at ``t`` is determined (inf if never).

    That is the largest sample index read minus ``t``, except that past operators never make
    it negative: ``X Y x`` at ``t`` reads only ``x[t]`` but is +inf at the last sample, so it
    is determined only once sample ``t + 1`` arrives (or the trace ends).

    >>> from harness.stl import parse
    >>> [future_reach(parse(t).node) for t in ("F[0:50] G[0:5] x > 0", "X Y x > 0", "Y X x > 0")]
    [55.0, 1.0, 0.0]
    """
    match node:
        case syntax.BoolConst() | syntax.Compare():
            return 0.0
        case syntax.Not(arg):
            return future_reach(arg)
        case syntax.And(l, r) | syntax.Or(l, r) | syntax.Implies(l, r) | syntax.Iff(l, r):
            return max(future_reach(l), future_reach(r))
        case syntax.Always(arg, iv) | syntax.Eventually(arg, iv):
            return _lo_hi(iv)[1] + future_reach(arg)
        case syntax.Historically(arg, iv) | syntax.Once(arg, iv):
            return max(0.0, future_reach(arg) - _lo_hi(iv)[0])
        case syntax.Until(l, r, iv, _):
            return _lo_hi(iv)[1] + max(future_reach(l), future_reach(r))
        case syntax.Since(l, r, iv):
            return max(future_reach(l), future_reach(r) - _lo_hi(iv)[0], 0.0)
        case syntax.Next(arg):
            return future_reach(arg) + 1.0
        case syntax.Prev(arg):
            return max(0.0, future_reach(arg) - 1.0)
    raise TypeError(f"not an STL node: {node!r}")  # pragma: no cover


def _term_signals(term: syntax.Term, out: set[str]) -> None:
    match term:
        case syntax.Signal(name):
            out.add(name)
        case syntax.Neg(arg) | syntax.Abs(arg):
            _term_signals(arg, out)
        case syntax.Arith(_, left, right):
            _term_signals(left, out)
            _term_signals(right, out)


def signals_of(node: syntax.Node) -> frozenset[str]:
    """The signal names ``node`` reads."""
    out: set[str] = set()

    def walk(n: syntax.Node) -> None:
        if isinstance(n, syntax.Compare):
            _term_signals(n.left, out)
            _term_signals(n.right, out)
        for name in _KIDS:
            if hasattr(n, name):
                walk(getattr(n, name))

    walk(node)
    return frozenset(out)


def map_intervals(
    node: syntax.Node, fn: Callable[[syntax.Interval], syntax.Interval]
) -> syntax.Node:
    """Rebuild ``node`` with every interval replaced by ``fn(interval)``."""

    def go(n: syntax.Node) -> syntax.Node:
        out = _rebuild(n, go)
        interval = getattr(out, "interval", None)
        if interval is None:
            return out
        return dataclasses.replace(out, interval=fn(interval))  # type: ignore[arg-type]

    return go(node)


def seconds_to_samples(dt: float) -> Callable[[syntax.Interval], syntax.Interval]:
    """The conversion of ``Formula.in_samples``: ``[ceil(a/dt - 1e-9), floor(b/dt + 1e-9)]``."""
    if not (math.isfinite(dt) and dt > 0):
        raise SpecError(f"the sampling period dt must be a positive finite number, got {dt!r}")

    def conv(i: syntax.Interval) -> syntax.Interval:
        lo = float(math.ceil(i.lo / dt - 1e-9))
        hi = math.inf if math.isinf(i.hi) else float(math.floor(i.hi / dt + 1e-9))
        if lo > hi:
            raise SpecError(
                f"interval {i} (seconds) holds no sample at dt={dt!r} s: it becomes "
                f"[{int(lo)}:{int(hi)}] samples"
            )
        return syntax.Interval(max(lo, 0.0), hi)

    return conv
