"""Offline robustness: one function dispatched on the core node type, numpy over whole traces.

Values are arrays of shape ``(rows, n)``: one row for a single trace, several rows when
:mod:`harness.stl._batch` stacks traces of similar length. ``valid`` marks the samples that
exist in each row; future operators treat the rest as outside the trace (so windows are
truncated at each row's own end), past operators never look there.

The same code gives the exact Boolean semantics when ``boolean=True``: a predicate then yields
+1 where it holds and -1 where not, and since every other operator is min / max / negation /
shift, the sign of the result is the Boolean value (strict and non-strict comparisons differ
only in the predicates). ``Iff`` is the one operator handled separately.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from harness.errors import MissingSignalError, NonFiniteSignalError, TraceError
from harness.stl import _ast as syntax
from harness.stl import _windows as windows

__all__ = ["Context", "bounds", "children", "combine", "evaluate", "prepare_signals"]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class Context:
    """What the evaluator needs besides the node: the signals, validity, mode, trace ids."""

    env: Mapping[str, F64]
    shape: tuple[int, int]
    valid: NDArray[np.bool_] | None = None
    boolean: bool = False
    trace_ids: Sequence[str | None] = (None,)
    offset: int = 0  # sample index of column 0 (the online monitor evaluates blocks)

    def mask(self, x: F64, fill: float) -> F64:
        """``x`` with the samples past each row's end replaced by ``fill``."""
        return x if self.valid is None else np.where(self.valid, x, fill)


def _where(trace_id: str | None) -> str:
    return f" in trace {trace_id!r}" if trace_id is not None else ""


def prepare_signals(
    signals: Mapping[str, object], needed: Iterable[str], trace_id: str | None
) -> tuple[dict[str, F64], int]:
    """Check and convert the signals a formula needs into 1-D float64 arrays of one length."""
    needed = sorted(needed)
    missing = [name for name in needed if name not in signals]
    if missing:
        present = ", ".join(sorted(map(str, signals))) or "none"
        raise MissingSignalError(
            f"the formula needs signal(s) {', '.join(map(repr, missing))} which the trace"
            f"{_where(trace_id)} lacks; signals present: {present}"
        )
    names = needed or sorted(map(str, signals))[:1]
    env: dict[str, F64] = {}
    length: int | None = None
    first = ""
    for name in names:
        try:
            arr = np.asarray(signals[name], dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise TraceError(f"signal {name!r}{_where(trace_id)} is not numeric: {err}") from err
        if arr.ndim != 1:
            raise TraceError(
                f"signal {name!r}{_where(trace_id)} must be 1-D, got shape {arr.shape}"
            )
        if length is None:
            length, first = arr.shape[0], name
        elif arr.shape[0] != length:
            raise TraceError(
                f"signals of different lengths{_where(trace_id)}: {first!r} has {length} "
                f"samples, {name!r} has {arr.shape[0]}"
            )
        bad = ~np.isfinite(arr)
        if bad.any():
            idx = int(np.argmax(bad))
            raise NonFiniteSignalError(
                f"signal {name!r}{_where(trace_id)} holds {arr[idx]!r} at sample {idx}; "
                "every sample must be a finite number"
            )
        if name in needed:
            env[name] = arr
    if not length:
        raise TraceError(f"empty trace{_where(trace_id)}: no samples to evaluate")
    return env, length


def _term(term: syntax.Term, ctx: Context) -> F64 | float:
    """A term's values; a constant stays a scalar (numpy broadcasts it)."""
    match term:
        case syntax.Signal(name):
            return ctx.env[name]
        case syntax.Const(value):
            return value
        case syntax.Neg(arg):
            return -_term(arg, ctx)
        case syntax.Abs(arg):
            return np.abs(_term(arg, ctx))
        case syntax.Arith(op, left, right):
            lv, rv = _term(left, ctx), _term(right, ctx)
            with np.errstate(all="ignore"):
                if op is syntax.ArithOp.ADD:
                    out = lv + rv
                elif op is syntax.ArithOp.SUB:
                    out = lv - rv
                elif op is syntax.ArithOp.MUL:
                    out = lv * rv
                else:
                    out = lv / rv
            _check_finite(out, term, ctx)
            return out
    raise TypeError(f"not a term: {term!r}")  # pragma: no cover


def _has_inf(term: syntax.Term) -> bool:
    match term:
        case syntax.Const(value):
            return math.isinf(value)
        case syntax.Neg(arg) | syntax.Abs(arg):
            return _has_inf(arg)
        case syntax.Arith(_, left, right):
            return _has_inf(left) or _has_inf(right)
    return False


def _full(x: F64 | float, ctx: Context) -> F64:
    if np.ndim(x) == 0:
        return np.full(ctx.shape, x, dtype=np.float64)
    assert isinstance(x, np.ndarray)
    return x


def _check_finite(
    out: F64 | float, term: syntax.Term, ctx: Context, *, nan_only: bool = False
) -> None:
    bad = np.broadcast_to(np.isnan(out) if nan_only else ~np.isfinite(out), ctx.shape)
    if ctx.valid is not None:
        bad = bad & ctx.valid
    if bad.any():
        row, idx = np.unravel_index(int(np.argmax(bad)), bad.shape)
        where = _where(ctx.trace_ids[int(row)])
        raise NonFiniteSignalError(
            f"the expression {syntax.to_text(term)!r}{where} is not finite "
            f"at sample {int(idx) + ctx.offset} (division by zero, overflow or inf - inf)"
        )


def _compare(node: syntax.Compare, ctx: Context) -> F64:
    lv, rv = _term(node.left, ctx), _term(node.right, ctx)
    op = node.op
    if ctx.boolean:
        if op is syntax.CmpOp.GT:
            cond = lv > rv
        elif op is syntax.CmpOp.GE:
            cond = lv >= rv
        elif op is syntax.CmpOp.LT:
            cond = lv < rv
        elif op is syntax.CmpOp.LE:
            cond = lv <= rv
        elif op is syntax.CmpOp.EQ:
            cond = lv == rv
        else:
            cond = lv != rv
        return _full(np.where(cond, 1.0, -1.0), ctx)
    with np.errstate(all="ignore"):
        if op in (syntax.CmpOp.GT, syntax.CmpOp.GE):
            out = lv - rv
        elif op in (syntax.CmpOp.LT, syntax.CmpOp.LE):
            out = rv - lv
        elif op is syntax.CmpOp.EQ:
            out = -np.abs(lv - rv)
        else:
            out = np.abs(lv - rv)
    if _has_inf(node.left) or _has_inf(node.right):  # finite inputs cannot make a NaN here
        _check_finite(
            out, syntax.Arith(syntax.ArithOp.SUB, node.left, node.right), ctx, nan_only=True
        )
    return _full(out, ctx)


def bounds(iv: syntax.Interval | None) -> tuple[int, float]:
    """``(lo, hi)`` of a sample interval; no interval means ``[0, inf]``."""
    if iv is None:
        return 0, math.inf
    return int(iv.lo), iv.hi


def _until(node: syntax.Until, p: F64, q: F64, ctx: Context) -> F64:
    """``p U[a,b] q`` = ``min(G[0,a-1] p, shift_a(min(F[0,b-a] q, p U q)))``.

    Proof sketch (both readings): with ``P_j`` the min of ``p`` over the steps the witness ``j``
    needs (non-increasing in ``j``), a witness of the unbounded until beyond ``b`` is dominated
    by the best ``q`` inside ``[0, b]``, whose ``P`` is at least as large; the ``[0, a-1]`` part
    of ``P_j`` is common to every witness ``j >= a`` and factors out of the max. The identity
    holds whatever the extent of the data past ``t + b``, which the online monitor relies on.
    """
    p = ctx.mask(p, math.inf)
    q = ctx.mask(q, -math.inf)
    a, b = bounds(node.interval)
    lo = q if node.strict else np.minimum(p, q)
    v = windows.clamp_scan_suffix(lo, p)
    if math.isfinite(b):
        v = np.minimum(v, -windows.future_min(-q, 0, b - a))
    if a == 0:
        return v
    return np.minimum(windows.future_min(p, 0, a - 1), windows.shift_future(v, a, -math.inf))


def _since(node: syntax.Since, p: F64, q: F64) -> F64:
    """``p S[a,b] q`` = ``min(H[0,a-1] p, shift_a(min(O[0,b-a] q, p S q)))`` (mirror of until)."""
    a, b = bounds(node.interval)
    v = windows.clamp_scan_prefix(q, p)
    if math.isfinite(b):
        v = np.minimum(v, -windows.past_min(-q, 0, b - a))
    if a == 0:
        return v
    return np.minimum(windows.past_min(p, 0, a - 1), windows.shift_past(v, a, -math.inf))


def _iff(lv: F64, rv: F64, ctx: Context) -> F64:
    if ctx.boolean:
        return np.where((lv > 0) == (rv > 0), 1.0, -1.0)
    with np.errstate(invalid="ignore"):
        # rtamt: -|l - r|; equal infinities (nan there) count as equal here
        return np.where(lv == rv, -0.0, -np.abs(lv - rv))


def children(node: syntax.Node) -> tuple[syntax.Node, ...]:
    """The formula children of a core node, in the order :func:`combine` takes their values."""
    match node:
        case syntax.Compare() | syntax.BoolConst():
            return ()
        case (
            syntax.Not(arg)
            | syntax.Always(arg, _)
            | syntax.Historically(arg, _)
            | syntax.Next(arg)
            | syntax.Prev(arg)
        ):
            return (arg,)
        case (
            syntax.And(l, r)
            | syntax.Or(l, r)
            | syntax.Iff(l, r)
            | syntax.Until(l, r, _, _)
            | syntax.Since(l, r, _)
        ):
            return (l, r)
    raise TypeError(f"not a core STL node: {node!r} (desugar it first)")  # pragma: no cover


def combine(node: syntax.Node, kids: Sequence[F64], ctx: Context) -> F64:
    """The value of core ``node`` from its children's values (the one semantics per node).

    The children's arrays belong to the caller's evaluation and are not used afterwards, so
    pointwise nodes overwrite the first one instead of allocating (fewer page faults on long
    traces).
    """
    match node:
        case syntax.Compare():
            return _compare(node, ctx)
        case syntax.BoolConst(value):
            return np.full(ctx.shape, math.inf if value else -math.inf)
        case syntax.Not():
            return np.negative(kids[0], out=kids[0])
        case syntax.And():
            return np.minimum(kids[0], kids[1], out=kids[0])
        case syntax.Or():
            return np.maximum(kids[0], kids[1], out=kids[0])
        case syntax.Iff():
            return _iff(kids[0], kids[1], ctx)
        case syntax.Always(_, iv):
            a, b = bounds(iv)
            return windows.future_min(ctx.mask(kids[0], math.inf), a, b)
        case syntax.Historically(_, iv):
            a, b = bounds(iv)
            return windows.past_min(kids[0], a, b)
        case syntax.Until():
            return _until(node, kids[0], kids[1], ctx)
        case syntax.Since():
            return _since(node, kids[0], kids[1])
        case syntax.Next():
            return windows.shift_future(ctx.mask(kids[0], math.inf), 1, math.inf)
        case syntax.Prev():
            return windows.shift_past(kids[0], 1, math.inf)
    raise TypeError(f"not a core STL node: {node!r} (desugar it first)")  # pragma: no cover


def evaluate(node: syntax.Node, ctx: Context) -> F64:
    """The robustness (or ±1 Boolean value) of core ``node`` at every sample."""
    return combine(node, [evaluate(kid, ctx) for kid in children(node)], ctx)
