"""Exact-delay online evaluation: the core formula compiled into small per-node step closures.

Every node becomes a *stream*: a ``step()`` closure called once per received sample that
returns the node's value at ``t - delay`` (``None`` while ``t < delay``), and a ``flush()``
that, once the trace has ended, returns the values not yet returned with the offline
end-of-trace conventions (windows truncated at the end, an empty window giving its fill).
A node pulls its children's new values by calling their ``step`` closures, so one update is
one call of the root: no dict lookup, no numpy scalar, only Python floats and small deques.

Per node (``d`` its delay, equal to :func:`harness.stl._desugar.future_reach`):

- predicates: one generated ``lambda`` over the current sample's values (``d = 0``);
- ``and``/``or``/``iff``: pair the children's values, buffering the one with the smaller delay;
- bounded future windows (``G[a:b]``, ``F[a:b]``, ``X`` as a window ``[1:1]``): a monotonic
  deque (Lemire's sliding minimum), O(1) amortised; ``d = d_child + b``;
- past windows (``H``, ``O``, ``Y`` as ``[1:1]``): the same deque over the child's past, or a
  running min/max when unbounded;
- ``since``: the running recurrence ``r = max(q, min(p, r))`` with a sliding max of ``q`` for
  a bound; ``until[0:B]``: the recurrence evaluated over the last ``B + 1`` aligned samples
  (O(B) per sample, stopping early once nothing later can win); a lower bound ``a > 0``
  composes both from ``min(G[0:a-1] p, shift_a(...))`` exactly as the offline evaluator.

Negations are pushed to the predicates at compile time (``-min(x) = max(-x)`` is exact in
floating point), so ``F``, ``O`` and ``->`` cost no extra node. All operators select one of
their inputs (min/max) or negate it, so the values equal the offline ones bit for bit, up to
the sign of zero.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

from harness.stl import _ast as syntax
from harness.stl import _offline

__all__ = ["Program", "TermError", "compile_program"]

INF = math.inf
Step = Callable[[], float | None]
Flush = Callable[[], list[float]]
Op = Callable[[float, float], float]


class TermError(ArithmeticError):
    """A predicate's expression was not finite (the monitor re-evaluates it to say where)."""


def _fin(value: float) -> float:
    if -INF < value < INF:
        return value
    raise TermError


def _nonan(value: float) -> float:
    if value == value:
        return value
    raise TermError


def _min(x: float, y: float) -> float:
    return x if x < y else y


def _max(x: float, y: float) -> float:
    return x if x > y else y


def _iff(x: float, y: float) -> float:
    return -0.0 if x == y else -abs(x - y)


@dataclass(frozen=True)
class _Stream:
    step: Step
    flush: Flush
    delay: int


@dataclass(frozen=True)
class Program:
    """A compiled formula: write the sample's values into ``cur`` then call ``step``."""

    cur: list[float]
    step: Step
    flush: Flush
    delay: int


# ----------------------------------------------------------------------------- predicates


def _term_code(term: syntax.Term, index: Mapping[str, int]) -> str:
    match term:
        case syntax.Signal(name):
            return f"s[{index[name]}]"
        case syntax.Const(value):
            if math.isinf(value):
                return "inf" if value > 0 else "(-inf)"
            return f"({float(value)!r})"
        case syntax.Neg(arg):
            return f"(-{_term_code(arg, index)})"
        case syntax.Abs(arg):
            return f"abs({_term_code(arg, index)})"
        case syntax.Arith(op, left, right):
            return f"_fin({_term_code(left, index)} {op.value} {_term_code(right, index)})"
    raise TypeError(f"not a term: {term!r}")  # pragma: no cover


def _leaf(node: syntax.Compare, neg: bool, cur: list[float], index: Mapping[str, int]) -> _Stream:
    lc, rc = _term_code(node.left, index), _term_code(node.right, index)
    op = node.op
    if op in (syntax.CmpOp.GT, syntax.CmpOp.GE):
        code = f"{lc} - {rc}"
    elif op in (syntax.CmpOp.LT, syntax.CmpOp.LE):
        code = f"{rc} - {lc}"
    elif op is syntax.CmpOp.EQ:
        code = f"-abs({lc} - {rc})"
    else:
        code = f"abs({lc} - {rc})"
    if neg:
        code = f"-({code})"
    if _offline._has_inf(node.left) or _offline._has_inf(node.right):
        code = f"_nonan({code})"
    namespace = {"inf": INF, "_fin": _fin, "_nonan": _nonan, "cur": cur}
    # the code is built from the syntax tree only: indices, float reprs and operator symbols
    step: Step = eval(
        f"lambda s=cur, abs=abs, _fin=_fin, _nonan=_nonan, inf=inf: {code}", namespace
    )
    return _Stream(step, list, 0)


def _const(value: float) -> _Stream:
    return _Stream(lambda: value, list, 0)


# ----------------------------------------------------------------------------- plumbing


def _neg(kid: _Stream) -> _Stream:
    ks, kf = kid.step, kid.flush

    def step() -> float | None:
        v = ks()
        return None if v is None else -v

    def flush() -> list[float]:
        return [-v for v in kf()]

    return _Stream(step, flush, kid.delay)


def _tee(kid: _Stream, parents: int) -> _Stream:
    """Share one stream between ``parents`` consumers that each call it once per update."""
    ks, kf = kid.step, kid.flush
    calls = 0
    value: float | None = None
    tail: list[float] = []

    def step() -> float | None:
        nonlocal calls, value
        if calls == 0:
            value = ks()
        calls += 1
        if calls == parents:
            calls = 0
        return value

    fcalls = 0

    def flush() -> list[float]:
        nonlocal fcalls, tail
        if fcalls == 0:
            tail = kf()
        fcalls += 1
        return list(tail)

    return _Stream(step, flush, kid.delay)


def _binary(op: Op, left: _Stream, right: _Stream) -> _Stream:
    """A pointwise combination; the child with the smaller delay is buffered to align."""
    ls, rs = left.step, right.step
    lf, rf = left.flush, right.flush
    buf: deque[float] = deque()
    push, pop = buf.append, buf.popleft
    if left.delay == right.delay:

        def step() -> float | None:
            x = ls()
            y = rs()
            if x is None or y is None:
                return None
            return op(x, y)

        def flush() -> list[float]:
            return [op(x, y) for x, y in zip(lf(), rf(), strict=True)]

    elif left.delay > right.delay:

        def step() -> float | None:
            y = rs()
            if y is not None:
                push(y)
            x = ls()
            if x is None:
                return None
            return op(x, pop())

        def flush() -> list[float]:
            xs, ys = lf(), [*buf, *rf()]
            buf.clear()
            return [op(x, y) for x, y in zip(xs, ys, strict=True)]

    else:

        def step() -> float | None:
            x = ls()
            if x is not None:
                push(x)
            y = rs()
            if y is None:
                return None
            return op(pop(), y)

        def flush() -> list[float]:
            xs, ys = [*buf, *lf()], rf()
            buf.clear()
            return [op(x, y) for x, y in zip(xs, ys, strict=True)]

    return _Stream(step, flush, max(left.delay, right.delay))


def _pairs(
    left: _Stream, right: _Stream
) -> tuple[Callable[[], tuple[float, float] | None], Callable[[], list[tuple[float, float]]]]:
    """The two children's values at the same time, as one stream of pairs."""
    ls, rs = left.step, right.step
    lbuf: deque[float] = deque()
    rbuf: deque[float] = deque()

    def step() -> tuple[float, float] | None:
        x = ls()
        y = rs()
        if x is not None:
            lbuf.append(x)
        if y is not None:
            rbuf.append(y)
        if lbuf and rbuf:
            return lbuf.popleft(), rbuf.popleft()
        return None

    def flush() -> list[tuple[float, float]]:
        xs, ys = [*lbuf, *left.flush()], [*rbuf, *right.flush()]
        lbuf.clear()
        rbuf.clear()
        return list(zip(xs, ys, strict=True))

    return step, flush


# ----------------------------------------------------------------------------- windows


def _future_shift(kid: _Stream, k: int, fill: float) -> _Stream:
    """The child's value at ``t + k`` (``fill`` past the end): the window ``[k, k]``."""
    ks, kf = kid.step, kid.flush
    count = 0  # child values received

    def step() -> float | None:
        nonlocal count
        v = ks()
        if v is None:
            return None
        count += 1
        return v if count > k else None

    def flush() -> list[float]:
        nonlocal count
        out = []
        for v in kf():
            count += 1
            if count > k:
                out.append(v)
        out.extend([fill] * min(k, count))
        return out

    return _Stream(step, flush, kid.delay + k)


def _future_window(kid: _Stream, lo: int, hi: int, is_max: bool, fill: float) -> _Stream:
    """``min`` (or ``max``) of the child over ``[t + lo, t + hi]``, ``fill`` when empty.

    The value at ``t`` is final once the child's value at ``t + hi`` arrives; a monotonic
    deque of (index, value) keeps the candidates, so each sample costs O(1) amortised.
    """
    ks, kf = kid.step, kid.flush
    delay = kid.delay + hi
    if lo == hi:
        return _future_shift(kid, hi, fill)
    count = 0  # child values received
    idx: deque[int] = deque()
    val: deque[float] = deque()

    def make_step(source: Step) -> Step:
        """The step over values from ``source``, specialised for min or max (the hot path)."""
        if is_max:

            def step() -> float | None:
                nonlocal count
                v = source()
                if v is None:
                    return None
                while val and val[-1] <= v:
                    val.pop()
                    idx.pop()
                idx.append(count)
                val.append(v)
                count += 1
                if count <= hi:
                    return None
                start = count - 1 - hi + lo
                while idx[0] < start:
                    idx.popleft()
                    val.popleft()
                return val[0]

            return step

        def step_min() -> float | None:
            nonlocal count
            v = source()
            if v is None:
                return None
            while val and val[-1] >= v:
                val.pop()
                idx.pop()
            idx.append(count)
            val.append(v)
            count += 1
            if count <= hi:
                return None
            start = count - 1 - hi + lo
            while idx[0] < start:
                idx.popleft()
                val.popleft()
            return val[0]

        return step_min

    step = make_step(ks)

    def flush() -> list[float]:
        tail = kf()
        feed = make_step(iter(tail).__next__)
        out = [w for w in (feed() for _ in tail) if w is not None]
        for t in range(max(0, count - hi), count):  # windows truncated at the end
            while idx and idx[0] < t + lo:
                idx.popleft()
                val.popleft()
            out.append(val[0] if val else fill)
        return out

    return _Stream(step, flush, delay)


def _past_window(kid: _Stream, lo: int, hi: float, is_max: bool, fill: float) -> _Stream:
    """``min`` (or ``max``) of the child over ``[t - hi, t - lo]``, ``fill`` when empty.

    The child's values wait in ``pending`` until the window reaches them (when the child's
    delay is below ``lo``, the value at ``t`` is known before sample ``t`` exists).
    """
    ks, kf = kid.step, kid.flush
    delay = max(0, kid.delay - lo)
    pending: deque[float] = deque()
    idx: deque[int] = deque()
    val: deque[float] = deque()
    k = 0  # updates seen
    nxt = 0  # index of the next child value to enter the window
    run = fill  # the running value of an unbounded window
    bounded = math.isfinite(hi)
    width = int(hi) if bounded else 0

    def emit(t: int) -> float:
        nonlocal nxt, run
        need = t - lo
        while nxt <= need:
            v = pending.popleft()
            if not bounded:
                if (v > run) if is_max else (v < run):
                    run = v
            else:
                if is_max:
                    while val and val[-1] <= v:
                        val.pop()
                        idx.pop()
                else:
                    while val and val[-1] >= v:
                        val.pop()
                        idx.pop()
                idx.append(nxt)
                val.append(v)
            nxt += 1
        if not bounded:
            return run if nxt > 0 else fill
        start = t - width
        while idx and idx[0] < start:
            idx.popleft()
            val.popleft()
        return val[0] if val else fill

    def step() -> float | None:
        nonlocal k
        v = ks()
        if v is not None:
            pending.append(v)
        t = k - delay
        k += 1
        if t < 0:
            return None
        return emit(t)

    def flush() -> list[float]:
        pending.extend(kf())
        return [emit(t) for t in range(max(0, k - delay), k)]

    return _Stream(step, flush, delay)


# ----------------------------------------------------------------------------- until / since


def _since_core(p: _Stream, q: _Stream, width: float) -> _Stream:
    """``p S[0:width] q`` on aligned values: ``r = max(q, min(p, r))``, bounded by the
    sliding max of ``q`` over the last ``width + 1`` samples (the offline identity)."""
    pair_step, pair_flush = _pairs(p, q)
    bounded = math.isfinite(width)
    w = int(width) if bounded else 0
    r = -INF
    count = 0
    idx: deque[int] = deque()
    val: deque[float] = deque()

    def feed(pv: float, qv: float) -> float:
        nonlocal r, count
        m = pv if pv < r else r
        r = qv if qv > m else m
        if not bounded:
            return r
        while val and val[-1] <= qv:
            val.pop()
            idx.pop()
        idx.append(count)
        val.append(qv)
        start = count - w
        count += 1
        while idx[0] < start:
            idx.popleft()
            val.popleft()
        top = val[0]
        return r if r < top else top

    def step() -> float | None:
        pq = pair_step()
        if pq is None:
            return None
        return feed(pq[0], pq[1])

    def flush() -> list[float]:
        return [feed(pv, qv) for pv, qv in pair_flush()]

    return _Stream(step, flush, max(p.delay, q.delay))


def _until_core(p: _Stream, q: _Stream, width: int, strict: bool) -> _Stream:
    """``p U[0:width] q`` on aligned values, from the last ``width + 1`` samples.

    The value at ``t`` is ``max_j min(lo_j, min(p over [t, j)))`` for ``j`` in the window,
    ``lo = q`` (rtamt's strict reading) or ``min(p, q)`` (standard); the scan stops once the
    running minimum of ``p`` is below the best candidate, since no later one can beat it.
    """
    pair_step, pair_flush = _pairs(p, q)
    ps: deque[float] = deque(maxlen=width + 1)
    los: deque[float] = deque(maxlen=width + 1)
    count = 0

    def scan(pl: Sequence[float], ll: Sequence[float], start: int) -> float:
        best = -INF
        run = INF
        for j in range(start, len(pl)):
            c = ll[j]
            if run < c:
                c = run
            if c > best:
                best = c
            pj = pl[j]
            if pj < run:
                run = pj
                if run <= best:
                    break
        return best

    def feed(pv: float, qv: float) -> float | None:
        nonlocal count
        ps.append(pv)
        los.append(qv if strict or qv < pv else pv)
        count += 1
        if count <= width:
            return None
        return scan(ps, los, 0)

    def step() -> float | None:
        pq = pair_step()
        if pq is None:
            return None
        return feed(pq[0], pq[1])

    def flush() -> list[float]:
        out = [w for w in (feed(pv, qv) for pv, qv in pair_flush()) if w is not None]
        pl, ll = list(ps), list(los)
        first = count - len(pl)  # the time of pl[0]
        for t in range(max(0, count - width), count):
            out.append(scan(pl, ll, t - first))
        return out

    return _Stream(step, flush, max(p.delay, q.delay) + width)


def _running_min(kid: _Stream) -> _Stream:
    ks, kf = kid.step, kid.flush
    low = INF

    def step() -> float | None:
        nonlocal low
        v = ks()
        if v is None:
            return None
        if v < low:
            low = v
        return low

    def flush() -> list[float]:
        nonlocal low
        out = []
        for v in kf():
            if v < low:
                low = v
            out.append(low)
        return out

    return _Stream(step, flush, kid.delay)


# ----------------------------------------------------------------------------- compile


def compile_program(
    core: syntax.Node, names: Sequence[str], *, running_min: bool = False
) -> Program:
    """Compile a desugared, bounded-future formula over the signals ``names`` (in order).

    With ``running_min`` the values are the running minimum of ``core``'s (the online
    reading of an outer ``G(core)``).

    >>> from harness.stl import parse
    >>> prog = compile_program(parse("F[0:1] x > 2").core, ["x"])
    >>> outs = []
    >>> for v in (1.0, 3.0, 0.0):
    ...     prog.cur[0] = v
    ...     outs.append(prog.step())
    >>> outs, prog.flush(), prog.delay
    ([None, 1.0, 1.0], [-2.0], 1)
    """
    cur = [0.0] * len(names)
    index = {name: i for i, name in enumerate(names)}

    def build(node: syntax.Node, neg: bool) -> _Stream:
        match node:
            case syntax.BoolConst(value):
                return _const(INF if value != neg else -INF)
            case syntax.Compare():
                return _leaf(node, neg, cur, index)
            case syntax.Not(arg):
                return build(arg, not neg)
            case syntax.And(left, right):
                return _binary(_max if neg else _min, build(left, neg), build(right, neg))
            case syntax.Or(left, right):
                return _binary(_min if neg else _max, build(left, neg), build(right, neg))
            case syntax.Iff(left, right):
                out = _binary(_iff, build(left, False), build(right, False))
                return _neg(out) if neg else out
            case syntax.Always(arg, iv):
                lo, hi = _offline.bounds(iv)
                return _future_window(build(arg, neg), lo, int(hi), neg, -INF if neg else INF)
            case syntax.Historically(arg, iv):
                lo, hi = _offline.bounds(iv)
                return _past_window(build(arg, neg), lo, hi, neg, -INF if neg else INF)
            case syntax.Next(arg):
                return _future_window(build(arg, neg), 1, 1, neg, -INF if neg else INF)
            case syntax.Prev(arg):
                return _past_window(build(arg, neg), 1, 1, neg, -INF if neg else INF)
            case syntax.Until(left, right, iv, strict):
                lo, hi = _offline.bounds(iv)
                if lo == 0:
                    out = _until_core(build(left, False), build(right, False), int(hi), strict)
                else:
                    p = _tee(build(left, False), 2)
                    core = _until_core(p, build(right, False), int(hi) - lo, strict)
                    out = _binary(
                        _min,
                        _future_window(p, 0, lo - 1, False, INF),
                        _future_window(core, lo, lo, False, -INF),
                    )
                return _neg(out) if neg else out
            case syntax.Since(left, right, iv):
                lo, hi = _offline.bounds(iv)
                if lo == 0:
                    out = _since_core(build(left, False), build(right, False), hi)
                else:
                    p = _tee(build(left, False), 2)
                    core = _since_core(p, build(right, False), hi - lo)
                    out = _binary(
                        _min,
                        _past_window(p, 0, lo - 1, False, INF),
                        _past_window(core, lo, lo, False, -INF),
                    )
                return _neg(out) if neg else out
        raise TypeError(f"not a core STL node: {node!r}")  # pragma: no cover

    root = build(core, False)
    if running_min:
        root = _running_min(root)
    return Program(cur, root.step, root.flush, root.delay)
