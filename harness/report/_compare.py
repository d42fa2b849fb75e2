"""Two runs side by side: the paper's pre/post layout, as a page and as a terminal table.

Both runs must have been judged by the same rule file (same SHA-256) unless the caller allows
otherwise; then the page and the table show the rules the two share, and say what differs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from harness._text import printable
from harness.errors import ReportError

if TYPE_CHECKING:
    from harness.metrics import RuleMetrics
    from harness.report._load import RunView
    from harness.report._page import Signature

__all__ = [
    "METRICS",
    "Comparison",
    "build_compare",
    "compare_runs",
    "comparison_doc",
    "exact_mcnemar",
    "paired_tests",
    "pairing",
    "render_compare_table",
    "rule_differences",
]

#: The compared metrics: (key, label, RuleMetrics attribute). Higher is better for all.
METRICS: tuple[tuple[str, str, str], ...] = (
    ("satisfaction", "satisfaction", "satisfaction"),
    ("satisfaction_lower95", "lower bound", "satisfaction_lower95"),
    ("trv", "TRV (sum)", "trv"),
    ("mean", "mean", "mean"),
    ("lrv", "LRV", "lrv"),
    ("avrv", "AVRV", "avrv"),
)


@dataclass(frozen=True)
class Comparison:
    """Two loaded runs and how their rule files relate."""

    a: RunView
    b: RunView
    rules: tuple[str, ...]  # rule ids both runs have, in A's order
    differences: tuple[str, ...]  # what differs between the rule files (empty: the same)


def rule_differences(a: RunView, b: RunView) -> list[str]:
    """What differs between the rule files two runs were judged by (empty: same digest)."""
    da = a.predicate["rules"]["digest"]["sha256"]
    db = b.predicate["rules"]["digest"]["sha256"]
    if da == db:
        return []
    out = [f"rule file sha256 {da[:12]}… ({a.path}) vs {db[:12]}… ({b.path})"]
    ra, rb = {r.id: r for r in a.ruleset.rules}, {r.id: r for r in b.ruleset.rules}
    if only := sorted(set(ra) - set(rb)):
        out.append(f"only in A: {', '.join(only)}")
    if only := sorted(set(rb) - set(ra)):
        out.append(f"only in B: {', '.join(only)}")
    for rid in (r for r in ra if r in rb):
        x, y = ra[rid], rb[rid]
        if x.formula_text.strip() != y.formula_text.strip():
            out.append(f"{rid}: formula {x.formula_text!r} vs {y.formula_text!r}")
        if x.weight != y.weight:
            out.append(f"{rid}: weight {x.weight:g} vs {y.weight:g}")
        if x.bands != y.bands:
            out.append(f"{rid}: bands differ")
        if x.thresholds != y.thresholds:
            out.append(f"{rid}: recommendation thresholds differ")
    return out


def compare_runs(
    run_a: str | Path, run_b: str | Path, *, allow_different_rules: bool = False
) -> Comparison:
    """Load two runs for comparison.

    Raises:
        ReportError: a run cannot be read, or the rule files differ and that is not allowed
            (the message lists the differences).
    """
    from harness.report._load import load_run

    a, b = load_run(run_a), load_run(run_b)
    diffs = rule_differences(a, b)
    if diffs and not allow_different_rules:
        raise ReportError(
            "the two runs were judged by different rule files, so their metrics do not "
            "compare: " + "; ".join(diffs) + " (pass --allow-different-rules to compare the "
            "rules they share anyway)"
        )
    ids_b = set(b.ruleset.ids)
    return Comparison(a, b, tuple(r for r in a.ruleset.ids if r in ids_b), tuple(diffs))


def pairing(c: Comparison) -> dict[str, Any]:
    """Whether A and B ran the same rollouts: the same seeds and the same scenario (backend,
    parameters and varied parameters), so rollout i of A and of B faced the same situation.

    Returns ``paired``, ``same_seeds``, ``same_scenario`` and a sentence ``why``.
    """

    def plan(run: RunView) -> tuple[Any, Any, Any]:
        p = run.predicate
        vary = p.get("campaign", {}).get("content", {}).get("sampling", {}).get("vary", {})
        return p.get("sampling", {}).get("seeds"), p.get("scenario"), vary

    (seeds_a, scenario_a, vary_a), (seeds_b, scenario_b, vary_b) = plan(c.a), plan(c.b)
    same_seeds = bool(seeds_a) and seeds_a == seeds_b
    same_scenario = scenario_a == scenario_b and vary_a == vary_b
    if same_seeds and same_scenario:
        why = (
            f"Paired: A and B ran the same {len(seeds_a)} seeds in the same scenario, so rollout "
            "i of each faced the same situation"
        )
    else:
        differs = [
            w for w, same in (("seeds", same_seeds), ("scenario", same_scenario)) if not same
        ]
        why = f"Not paired: the {' and the '.join(differs)} differ, so the runs compare as samples"
    return {
        "paired": same_seeds and same_scenario,
        "same_seeds": same_seeds,
        "same_scenario": same_scenario,
        "why": why,
    }


def _outcome_by_index(run: RunView, rule_id: str) -> dict[int, bool]:
    """Plan index -> whether the rollout satisfied the rule; a rollout the policy failed is a
    violation, one that did not complete has no outcome."""
    out = {r.index: bool(r.satisfied[rule_id]) for r in run.complete if rule_id in r.satisfied}
    out.update({r.index: False for r in run.policy_failed})
    return out


def exact_mcnemar(b: int, c: int) -> float:
    """The two-sided exact McNemar p-value of ``b`` and ``c`` discordant pairs: twice the
    smaller binomial(b + c, 1/2) tail, at most 1.

    >>> exact_mcnemar(0, 0), round(exact_mcnemar(0, 6), 5), round(exact_mcnemar(2, 9), 5)
    (1.0, 0.03125, 0.06543)
    """
    n = b + c
    if n == 0:
        return 1.0
    tail: float = sum(math.comb(n, i) for i in range(min(b, c) + 1)) / 2**n
    return min(1.0, 2.0 * tail)


def paired_tests(c: Comparison) -> dict[str, dict[str, Any]]:
    """Per shared rule, over the plan indices both runs have an outcome for: ``pairs``,
    ``a_only`` (A satisfied, B violated), ``b_only`` (the reverse) and the exact McNemar
    ``p`` of the difference (:func:`exact_mcnemar`)."""
    out = {}
    for rid in c.rules:
        a, b = _outcome_by_index(c.a, rid), _outcome_by_index(c.b, rid)
        both = sorted(set(a) & set(b))
        a_only = sum(1 for i in both if a[i] and not b[i])
        b_only = sum(1 for i in both if b[i] and not a[i])
        out[rid] = {
            "pairs": len(both),
            "a_only": a_only,
            "b_only": b_only,
            "p": exact_mcnemar(a_only, b_only),
        }
    return out


def requirements_of(run: RunView) -> dict[str, float]:
    """Rule id -> the threshold θ the run's verdict required of it (alone, or jointly)."""
    from harness.report._page import requirement_rows

    rows = requirement_rows(run).items()
    return {rule_id: float(r["threshold"]) for rule_id, r in rows if "threshold" in r}


def _value(m: RuleMetrics | None, attr: str) -> float | None:
    if m is None:
        return None
    v = getattr(m, attr)
    return None if v is None else float(v)


def _rows(c: Comparison) -> list[dict[str, Any]]:
    rows = []
    for rid in c.rules:
        ma = c.a.metrics.rules.get(rid) if c.a.metrics else None
        mb = c.b.metrics.rules.get(rid) if c.b.metrics else None
        cells = []
        for key, label, attr in METRICS:
            x, y = _value(ma, attr), _value(mb, attr)
            delta = None if x is None or y is None else y - x
            cells.append({"key": key, "label": label, "a": x, "b": y, "delta": delta})
        rows.append(
            {
                "rule": c.a.ruleset[rid],
                "a": ma,
                "b": mb,
                "cells": cells,
                "role_a": _role(c.a, rid),
                "role_b": _role(c.b, rid),
            }
        )
    return rows


def _role(run: RunView, rule_id: str) -> str:
    from harness.report._page import requirement_rows, role_label

    row = requirement_rows(run).get(rule_id)
    return "informative" if row is None else f"{role_label(row)}: {row['status']}"


def _compare_figures(c: Comparison) -> dict[str, Any]:
    from harness.report import _figures as draw
    from harness.report._page import no_paths_reason

    shared = [c.a.ruleset[r] for r in c.rules]
    sides = (("A", c.a, draw.PATH), ("B", c.b, draw.SECOND))
    figures: dict[str, Any] = {
        f"traj_{label.lower()}": draw.trajectories(
            run.complete, shared, run.arena, salt=f"cmp-{label.lower()}"
        )[0]
        for label, run, _ in sides
    }
    figures["hist"] = {
        r.id: draw.histogram(
            [x.rho[r.id] for x in c.a.complete],
            r,
            salt=f"cmp-h-{r.id}",
            second=[x.rho[r.id] for x in c.b.complete],
        )
        for r in shared
    }
    rates = [
        (label, run.metrics.rules if run.metrics else {}, colour) for label, run, colour in sides
    ]
    for label, run, _ in sides:
        figures[f"no_paths_{label.lower()}"] = no_paths_reason(run)
    required = [(label, requirements_of(run), colour) for label, run, colour in sides]
    figures["satisfaction"] = draw.satisfaction(c.rules, rates, salt="cmp-sat", thresholds=required)
    return figures


def _side(run: RunView, signature: Signature) -> dict[str, Any]:
    from harness.report._page import _outcomes

    return {
        "run": run,
        "p": run.predicate,
        "signature": signature,
        "outcomes": _outcomes(run),
        "policy_sha256": run.statement.get("subject", [{}])[0].get("digest", {}).get("sha256"),
    }


def build_compare(c: Comparison, sig_a: Signature, sig_b: Signature) -> str:
    """The comparison page (self-contained HTML)."""
    from harness.report._page import render_template

    return render_template(
        "compare.html.j2",
        {
            "a": _side(c.a, sig_a),
            "b": _side(c.b, sig_b),
            "rows": _rows(c),
            "differences": c.differences,
            "figures": _compare_figures(c),
            "pairing": pairing(c),
            "tests": paired_tests(c),
        },
    )


def _fmt(x: float | None, pct: bool) -> str:
    if x is None:
        return "—"
    return f"{100 * x:.1f} %" if pct else f"{x:.4g}"


def render_compare_table(c: Comparison, file: IO[str] | None = None) -> None:
    """The comparison as a terminal table (plain text when ``file`` is not a terminal)."""
    from rich.console import Console
    from rich.table import Table

    console = Console(file=file, width=None if file is None else 140, highlight=False, markup=False)
    table = Table(title=f"A: {c.a.name} ({c.a.outcome})  vs  B: {c.b.name} ({c.b.outcome})")
    for col in ("rule", "metric", "A", "B", "B − A"):
        table.add_column(col, justify="left" if col in ("rule", "metric") else "right")
    for row in _rows(c):
        for k, cell in enumerate(row["cells"]):
            pct = cell["key"].startswith("satisfaction")
            d = cell["delta"]
            delta = "—" if d is None else (f"{100 * d:+.1f} pp" if pct else f"{d:+.4g}")
            table.add_row(
                row["rule"].id if k == 0 else "",
                cell["label"],
                _fmt(cell["a"], pct),
                _fmt(cell["b"], pct),
                delta,
            )
    console.print(table)
    for side, run in (("A", c.a), ("B", c.b)):
        m = run.metrics
        score = "—" if m is None else f"{m.safety_score.scalar:.4f}"
        failed = f"{len(run.policy_failed)} policy failed, " if run.policy_failed else ""
        console.print(
            f"{side}: {printable(str(run.path))}  outcome {run.outcome}, safety score {score}, "
            f"{len(run.complete)} completed, {failed}{len(run.incomplete)} incomplete"
        )
    for diff in c.differences:
        console.print(f"rule files differ: {printable(diff)}")
    for row in _rows(c):
        console.print(f"{row['rule'].id}: A {row['role_a']}; B {row['role_b']}")
    paired = pairing(c)
    console.print(paired["why"])
    if paired["paired"]:
        for rid, t in paired_tests(c).items():
            console.print(
                f"  {rid}: of {t['pairs']} pairs, A satisfied and B violated {t['a_only']}, "
                f"B satisfied and A violated {t['b_only']}; exact McNemar p = {t['p']:.3g}"
            )


def comparison_doc(c: Comparison) -> dict[str, Any]:
    """The comparison as plain JSON values (``compare --json``): what the terminal table shows.

    ``a`` and ``b`` say what each run is; ``rules`` holds, per shared rule, each run's
    requirement (``None``: informative), each metric of :data:`METRICS` in A, in B and B − A,
    and the paired test (:func:`paired_tests`) when the runs are paired (``pairing``), else
    ``None``. A run folder may come from anyone and is read unverified: every number is finite,
    ``None`` where it is undefined or is not a finite number.
    """
    paired = pairing(c)
    tests = paired_tests(c) if paired["paired"] else {}
    rules = []
    for row in _rows(c):
        rid = row["rule"].id
        metrics = {
            cell["key"]: {k: _finite(cell[k]) for k in ("a", "b", "delta")} for cell in row["cells"]
        }
        rules.append(
            {
                "rule": rid,
                "requirement_a": _requirement_doc(c.a, rid),
                "requirement_b": _requirement_doc(c.b, rid),
                "metrics": metrics,
                "paired_test": tests.get(rid),
            }
        )
    return {
        "a": _run_doc(c.a),
        "b": _run_doc(c.b),
        "differences": list(c.differences),
        "pairing": paired,
        "rules": rules,
    }


def _finite(x: object) -> float | None:
    """``x`` if it is a finite number, else ``None``."""
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        return None
    return float(x)


def _requirement_doc(run: RunView, rule_id: str) -> dict[str, Any] | None:
    """The run's requirement deciding the rule (``threshold``, ``confidence``, ``status``, and
    ``joint``: the name of the joint requirement it decides with others, or ``None``), if any."""
    from harness.report._page import requirement_rows

    row = requirement_rows(run).get(rule_id)
    if row is None or "threshold" not in row:
        return None
    return {
        "threshold": _finite(row["threshold"]),
        "confidence": _finite(row.get("confidence")),
        "status": str(row.get("status")),
        "joint": None if row.get("rules") is None else str(row["rule"]),
    }


def _run_doc(run: RunView) -> dict[str, Any]:
    m = run.metrics
    return {
        "path": str(run.path),
        "campaign": run.name,
        "outcome": run.outcome,
        "safety_score": None if m is None else _finite(m.safety_score.scalar),
        "completed": len(run.complete),
        "policy_failed": len(run.policy_failed),
        "incomplete": len(run.incomplete),
    }
