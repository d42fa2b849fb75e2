"""A run's report page: what goes on it (a typed context) and the Jinja template that lays it out.

Every number printed comes from ``metrics.json`` or the verdict as read by
:func:`harness.report._load.load_run`; each such cell also carries the exact value in a
``data-value`` attribute, so the browser tests read back what was printed and compare it
with the files.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache
from importlib import resources
from typing import TYPE_CHECKING, Any

from harness._lazy import require
from harness.report import _figures as draw
from harness.report._load import RolloutView, RunView

if TYPE_CHECKING:
    import jinja2

__all__ = [
    "DETAIL_LIMIT",
    "Signature",
    "render_report",
    "render_template",
    "report_context",
]

#: Rollouts that get their own detail figure: all of a small run, else the worst ones.
DETAIL_LIMIT = 12


@dataclass(frozen=True)
class Signature:
    """What the report says about the verdict's signature."""

    status: str  # "verified", "not checked", "invalid"
    detail: str


@cache
def environment() -> jinja2.Environment:
    """The templates' environment (one a process: it compiles each template once)."""
    jinja = require("jinja2", "report", "the HTML report")
    env = jinja.Environment(
        loader=jinja.PackageLoader("harness.report", "templates"),
        autoescape=jinja.select_autoescape(["html", "j2"]),
        undefined=jinja.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.filters["num"] = fmt_num
    env.filters["pct"] = draw.fmt_pct
    env.filters["jsnum"] = data_num
    return env  # type: ignore[no-any-return]


def fmt_num(x: float | None, digits: int = 4) -> str:
    """A metric as printed: ``—`` when undefined, ``+inf``/``−inf``, else 4 significant digits.

    >>> fmt_num(None), fmt_num(float("-inf")), fmt_num(-0.123456)
    ('—', '−inf', '-0.1235')
    """
    if x is None:
        return "—"
    if math.isinf(x):
        return "+inf" if x > 0 else "−inf"
    return f"{x:.{digits}g}"


def data_num(x: float | None) -> str:
    """A number for a ``data-value`` attribute: ``repr`` (round-trips), ``inf``, or empty.

    >>> data_num(0.1), data_num(float("inf")), data_num(None)
    ('0.1', 'inf', '')
    """
    if x is None:
        return ""
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return repr(float(x))


def _static(name: str) -> str:
    return (resources.files("harness.report") / "templates" / name).read_text(encoding="utf-8")


#: Counterexamples listed per failed requirement: its worst violating rollouts.
COUNTEREXAMPLES = 5


def requirement_rows(run: RunView) -> dict[str, Mapping[str, Any]]:
    """Rule id -> the verdict's row for the requirement deciding it (the rules that decide the
    outcome): its own requirement's, else the first joint requirement (``rules: [a, b]`` or
    ``rules: all``) that holds it."""
    rows = [r for r in run.predicate.get("requirements", []) if isinstance(r, Mapping)]
    own = {str(r["rule"]): r for r in rows if "rule" in r and r.get("rules") is None}
    for row in rows:
        if row.get("rules") is None:
            continue
        for rule_id in rules_of(run, row):
            own.setdefault(rule_id, row)
    return own


def deciding_rules(run: RunView) -> tuple[str, ...]:
    """The rules a rollout's result is over: the required ones (every rule when the verdict
    states no requirement)."""
    required = requirement_rows(run)
    return tuple(r for r in run.ruleset.ids if r in required) or run.ruleset.ids


def role_label(requirement: Mapping[str, Any] | None) -> str:
    """``"required (θ 0.8, 95 %)"``, ``"required jointly as NAME (…)"`` for a verdict row of
    several rules together, or ``"informative"``.

    >>> role_label({"threshold": 0.8, "confidence": 0.95}), role_label(None)
    ('required (θ 0.8, 95 %)', 'informative')
    >>> role_label({"rule": "safe", "rules": ["a", "b"], "threshold": 0.9, "confidence": 0.95})
    'required jointly as safe (θ 0.9, 95 %)'
    """
    if requirement is None:
        return "informative"
    jointly = "" if requirement.get("rules") is None else f" jointly as {requirement['rule']}"
    threshold, confidence = requirement["threshold"], requirement["confidence"]
    return f"required{jointly} (θ {threshold:g}, {100 * confidence:g} %)"


def counterexamples(run: RunView, rule_ids: Sequence[str]) -> list[dict[str, Any]]:
    """A requirement's worst violating rollouts (those violating any of its ``rule_ids``,
    lowest robustness over them first, at most :data:`COUNTEREXAMPLES`), then the rollouts the
    policy failed (violations of every rule), each with its seed and the command that replays
    it."""
    import shlex

    def worst(r: RolloutView) -> float:
        return min(float(r.rho[rule_id]) for rule_id in rule_ids)

    bad = [r for r in run.complete if any(not r.satisfied.get(i, True) for i in rule_ids)]
    bad.sort(key=lambda r: (worst(r), r.index))
    chosen = bad[:COUNTEREXAMPLES] + list(run.policy_failed)[:COUNTEREXAMPLES]
    return [
        {
            "rollout": r,
            "rho": None if r.policy_failed else worst(r),
            "replay": f"rover-harness replay {shlex.quote(str(run.path))} {r.index}",
        }
        for r in chosen
    ]


def rules_of(run: RunView, row: Mapping[str, Any]) -> tuple[str, ...]:
    """The rule ids a verdict's requirement row is over (its ``rule``, or its ``rules``)."""
    together = row.get("rules")
    if together is None:
        return (str(row["rule"]),)
    return tuple(run.ruleset.ids) if together == "all" else tuple(map(str, together))


def _rule_rows(run: RunView) -> list[dict[str, Any]]:
    from harness.metrics import Recommendation, recommend_with_reason

    rows: list[dict[str, Any]] = []
    if run.metrics is None:
        return rows
    required = requirement_rows(run)
    for rule in run.ruleset.rules:
        m = run.metrics.rules.get(rule.id)
        if m is None:
            continue
        plain, why = recommend_with_reason(
            satisfaction=m.satisfaction,
            lrv=m.lrv,
            avrv=m.avrv,
            bands=m.bands,
            thresholds=rule.thresholds,
        )
        req = required.get(rule.id)
        rec = m.recommendation
        if req is not None and req.get("status") == "failed" and rec is Recommendation.NONE:
            rec = Recommendation.POLICY_IMPROVEMENT  # a failed requirement is never "none"
        if req is not None and rec is not plain:
            why = (
                f"the requirement is not met: lower bound {fmt_num(req.get('lower_bound'))} "
                f"is below θ {req['threshold']:g}"
            )
        rows.append(
            {
                "rule": rule,
                "m": m,
                "why": why,
                "recommendation": rec,
                "requirement": req,
                "role": role_label(req),
            }
        )
    return rows


def rollout_results(run: RunView) -> dict[int, dict[str, Any]]:
    """Plan index -> the rollout's ``result`` over the deciding rules (pass, fail, incomplete,
    policy failed) and the informative rules it ``violates`` (shown apart)."""
    deciding = deciding_rules(run)
    out: dict[int, dict[str, Any]] = {}
    for r in run.rollouts:
        if r.policy_failed:
            result = "policy failed"
        elif not r.complete:
            result = "incomplete"
        else:
            result = "pass" if all(r.satisfied.get(rid, True) for rid in deciding) else "fail"
        informative = [
            rid for rid in run.ruleset.ids if rid not in deciding and not r.satisfied.get(rid, True)
        ]
        out[r.index] = {"result": result, "informative": informative}
    return out


def _outcomes(run: RunView) -> dict[str, int]:
    from harness.metrics import RolloutOutcome, outcome_counts

    recorded = run.metrics_doc.get("outcomes")
    if isinstance(recorded, Mapping):
        order = [o.value for o in RolloutOutcome]
        keys = sorted(recorded, key=lambda k: (order.index(k) if k in order else len(order), k))
        return {str(k): int(recorded[k]) for k in keys}
    return outcome_counts(
        (r.outcome for r in run.complete),
        incomplete=len(run.incomplete),
        policy_failed=len(run.policy_failed),
    )


def detail_rollouts(run: RunView) -> list[RolloutView]:
    """All completed rollouts of a small run; else those that violate most, worst first."""
    done = list(run.complete)
    if len(done) <= DETAIL_LIMIT:
        return done

    def severity(r: RolloutView) -> tuple[float, int]:
        return (min(r.rho.values(), default=0.0), r.index)

    return sorted(sorted(done, key=severity)[:DETAIL_LIMIT], key=lambda r: r.index)


def no_paths_reason(run: RunView) -> str | None:
    """Why the trajectory panels are empty (``None`` when some rollout has a path)."""
    if any(r.path is not None for r in run.complete):
        return None
    if not run.complete:
        return "No rollout completed, so there is no path to draw."
    return (
        'The traces record no x and y signals (the env\'s info["signals"] holds no position), '
        "so there is no path to draw; the robustness figures below show every rule."
    )


def figures(run: RunView, salt: str) -> dict[str, Any]:
    """Every figure of the report, as inline SVG, each with its own salt (``salt`` + what it
    shows): the trajectory panels, a histogram per rule, each rule's worst rollout and the
    detail figures (:func:`detail_rollouts`)."""
    from harness.stl import thresholds

    rules = run.ruleset.rules
    out: dict[str, Any] = {"hist": {}, "worst": {}, "no_paths": no_paths_reason(run)}
    out["trajectories"], out["red_segments"] = draw.trajectories(
        run.complete, rules, run.arena, salt=f"{salt}-traj"
    )
    for rule in rules:
        values = [x.rho[rule.id] for x in run.complete]
        out["hist"][rule.id] = draw.histogram(values, rule, salt=f"{salt}-h-{rule.id}")
    for rule_id, (rollout, trace) in run.worst.items():
        rule, spans = run.ruleset[rule_id], rollout.intervals[rule_id]
        limits = thresholds(rule.formula)
        svg = draw.signals_of_worst(rule, trace, spans, limits, salt=f"{salt}-w-{rule_id}")
        out["worst"][rule_id] = {"rollout": rollout, "svg": svg, "intervals": len(spans)}
    detailed = detail_rollouts(run)
    drawn = draw.rollout_details(detailed, run.arena, salt=f"{salt}-d")
    out["details"] = {r.index: {"svg": drawn[r.index], "intervals": r.intervals} for r in detailed}
    return out


def _registry(p: Mapping[str, Any]) -> dict[str, Any] | None:
    """The statement's run registry block as the page shows it (read unverified: any value of
    the wrong type shows as nothing)."""
    record = p.get("registry")
    if not isinstance(record, Mapping):
        return None
    rows = record.get("registered")
    levels = record.get("claim_confidence")
    runs = [
        {
            "run": str(r.get("run", "")),
            "registered_at": str(r.get("registered_at", "")),
            "alpha": ", ".join(
                f"{rule} {a:.4g}"
                for rule, a in (r.get("alpha") or {}).items()
                if isinstance(a, int | float)
            ),
            "spends": r.get("spends") is not False,
            "outcome": "this run"
            if r.get("run") == record.get("run")
            else str(r.get("outcome") or "not recorded (aborted, or running)"),
        }
        for r in (rows if isinstance(rows, list) else [])
        if isinstance(r, Mapping) and isinstance(r.get("alpha", {}), Mapping)
    ]
    return {
        "run": str(record.get("run", "")),
        "runs": runs,
        "levels": ", ".join(
            f"{rule} {level:.4g}"
            for rule, level in (levels.items() if isinstance(levels, Mapping) else ())
            if isinstance(level, int | float)
        ),
    }


def report_context(run: RunView, signature: Signature) -> dict[str, Any]:
    """Everything the report template shows."""
    p = run.predicate
    subject = run.statement.get("subject", [{}])[0]
    return {
        "run": run,
        "p": p,
        "outcome": run.outcome,
        "signature": signature,
        "policy_sha256": subject.get("digest", {}).get("sha256", ""),
        "policy_trust": p.get("policy", {}).get("trust", "data"),
        "policy_sandboxed": p.get("policy", {}).get("sandboxed", True) is not False,
        "requirements": p.get("requirements", []),
        "registry": _registry(p),
        "counterexamples": {
            str(r["rule"]): counterexamples(run, rules_of(run, r))
            for r in p.get("requirements", [])
            if r.get("status") == "failed"
        },
        "deciding": deciding_rules(run),
        "results": rollout_results(run),
        "rules": _rule_rows(run),
        "metrics": run.metrics,
        "outcomes": _outcomes(run),
        "rollouts": run.rollouts,
        "incomplete": run.incomplete,
        "policy_failed": run.policy_failed,
        "figures": figures(run, run.name),
        "detail_limit": DETAIL_LIMIT,
    }


def render_template(name: str, context: Mapping[str, Any]) -> str:
    """Render one of the package's templates with the page's own CSS and script inlined."""
    env = environment()
    return env.get_template(name).render(
        css=_static("report.css"), script=_static("report.js"), **context
    )


def render_report(run: RunView, signature: Signature) -> str:
    """The whole report page of one run (self-contained HTML)."""
    return render_template("report.html.j2", report_context(run, signature))
