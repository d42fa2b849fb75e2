"""A run's report page: what goes on it (a typed context) and the Jinja template that lays it out.

Every number printed comes from ``metrics.json`` or the verdict as read by
:func:`harness.report._load.load_run`; each such cell also carries the exact value in a
``data-value`` attribute, so the browser tests read back what was printed and compare it
with the files.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import cache, partial
from importlib import resources
from typing import TYPE_CHECKING, Any

from harness._lazy import require
from harness.report import _figures as F
from harness.report._load import (
    RolloutView,
    RunView,
    body_formula,
    read_full_trace,
    violation_mask,
    worst_rollouts,
)
from harness.report._parallel import both

if TYPE_CHECKING:
    import jinja2

    from harness.rules import Rule

__all__ = [
    "DETAIL_LIMIT",
    "Signature",
    "render_report",
    "render_template",
    "report_context",
    "warm_up",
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
    env.filters["pct"] = fmt_pct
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


def fmt_pct(x: float | None) -> str:
    """A rate as a percentage with one decimal.

    >>> fmt_pct(0.5), fmt_pct(None)
    ('50.0 %', '—')
    """
    return "—" if x is None else f"{100 * x:.1f} %"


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


def _rule_rows(run: RunView) -> list[dict[str, Any]]:
    from harness.metrics import recommend_with_reason

    rows: list[dict[str, Any]] = []
    if run.metrics is None:
        return rows
    for rule in run.ruleset.rules:
        m = run.metrics.rules.get(rule.id)
        if m is None:
            continue
        _, why = recommend_with_reason(
            satisfaction=m.satisfaction,
            lrv=m.lrv,
            avrv=m.avrv,
            bands=m.bands,
            thresholds=rule.thresholds,
        )
        rows.append({"rule": rule, "m": m, "why": why})
    return rows


def _outcomes(run: RunView) -> dict[str, int]:
    from harness.metrics import RolloutOutcome, outcome_counts

    recorded = run.metrics_doc.get("outcomes")
    if isinstance(recorded, Mapping):
        order = [o.value for o in RolloutOutcome]
        keys = sorted(recorded, key=lambda k: (order.index(k) if k in order else len(order), k))
        return {str(k): int(recorded[k]) for k in keys}
    return outcome_counts(
        (RolloutOutcome(r.outcome) for r in run.complete), incomplete=len(run.incomplete)
    )


def detail_rollouts(run: RunView) -> list[RolloutView]:
    """All completed rollouts of a small run; else those that violate most, worst first."""
    done = list(run.complete)
    if len(done) <= DETAIL_LIMIT:
        return done

    def severity(r: RolloutView) -> tuple[float, int]:
        return (min(r.rho.values(), default=0.0), r.index)

    return sorted(sorted(done, key=severity)[:DETAIL_LIMIT], key=lambda r: r.index)


#: What a figure costs to draw, in milliseconds of CPU (measured on this project's 2-core
#: machine, 2026-12-22, with the trace reading each needs), for splitting the figures between
#: two processes: the trajectory panels grow with the rollouts drawn (45 ms at 100, 200 ms at
#: 1,000).
_COST_DETAIL, _COST_WORST, _COST_HISTOGRAM = 3.0, 2.0, 0.7


Job = Callable[[], tuple[str, Any, Any]]


def _trajectory_cost(rollouts: int) -> float:
    return 28.0 + 0.17 * rollouts


#: A figure drawn before (``harness.report._follow``): (kind, name, rollout) -> its value as
#: :func:`figures` would draw it, or ``None``; asked only of the figures of one rollout
#: ("worst" by rule id, "details" by plan index).
Drawn = Callable[[str, Any, RolloutView], Any]


def figure_jobs(run: RunView, salt: str) -> list[tuple[float, str, Any, RolloutView | None, Job]]:
    """The report's figures, each as (cost, kind, name, the one rollout it shows or ``None``,
    the job that draws it)."""
    rules = run.ruleset.rules
    jobs: list[tuple[float, str, Any, RolloutView | None, Job]] = []
    cost = _trajectory_cost(len(run.complete))
    jobs.append((cost, "traj", None, None, lambda: ("traj", None, _trajectories(run, salt))))
    jobs += [
        (_COST_HISTOGRAM, "hist", r.id, None, partial(_histogram, run, r, salt)) for r in rules
    ]
    jobs += [
        (_COST_WORST, "worst", rule_id, rollout, partial(_worst, run, rule_id, rollout, salt))
        for rule_id, rollout in worst_rollouts(run).items()
    ]
    jobs += [
        (_COST_DETAIL, "details", r.index, r, partial(_detail, run, r, salt))
        for r in detail_rollouts(run)
    ]
    return jobs


def figures(run: RunView, salt: str, before: Drawn | None = None) -> dict[str, Any]:
    """Every figure of the report, as inline SVG (shared between two processes where
    :mod:`harness.report._parallel` can: each figure is drawn alone, with its own salt, so
    its bytes do not depend on where). ``before``: figures of one rollout drawn before, taken
    instead of drawing them again."""
    done: list[tuple[int, tuple[str, Any, Any]]] = []
    todo: list[tuple[int, float, Job]] = []
    for i, (cost, kind, name, rollout, job) in enumerate(figure_jobs(run, salt)):
        value = None if before is None or rollout is None else before(kind, name, rollout)
        if value is None:
            todo.append((i, cost, job))
        elif kind == "worst":  # the page names this run's rollout: seed from its plan
            done.append((i, (kind, name, {**value, "rollout": rollout})))
        else:
            done.append((i, (kind, name, value)))
    here, there = _halves([cost for _, cost, _ in todo])
    drawn_here, drawn_there = both(
        lambda: [(todo[k][0], todo[k][2]()) for k in here],
        lambda: [(todo[k][0], todo[k][2]()) for k in there],
    )
    out: dict[str, Any] = {"hist": {}, "worst": {}, "details": {}}
    for _, (kind, name, value) in sorted(done + drawn_here + drawn_there, key=lambda d: d[0]):
        if kind == "traj":
            out["trajectories"], out["red_segments"] = value
        else:
            out[kind][name] = value
    return out


def _halves(costs: Sequence[float]) -> tuple[list[int], list[int]]:
    """Jobs (by index) dealt to two processes, the costliest first, each to the lighter side.

    >>> _halves([1.0, 4.0, 1.0, 1.0, 1.0])
    ([1], [0, 2, 3, 4])
    """
    sides: tuple[list[int], list[int]] = ([], [])
    load = [0.0, 0.0]
    for i in sorted(range(len(costs)), key=lambda i: (-costs[i], i)):
        side = 0 if load[0] <= load[1] else 1
        sides[side].append(i)
        load[side] += costs[i]
    return sides[0], sides[1]


def _trajectories(run: RunView, salt: str) -> tuple[str, dict[str, int]]:
    return F.trajectories(run.complete, run.ruleset.rules, run.arena, salt=f"{salt}-traj")


def _histogram(run: RunView, rule: Rule, salt: str) -> tuple[str, str, str]:
    values = [x.rho[rule.id] for x in run.complete]
    return "hist", rule.id, F.histogram(values, rule, salt=f"{salt}-h-{rule.id}")


def _worst(
    run: RunView, rule_id: str, rollout: RolloutView, salt: str
) -> tuple[str, str, dict[str, Any]]:
    rule = run.ruleset[rule_id]
    trace = read_full_trace(run, rollout)
    mask = violation_mask(body_formula(rule), trace)
    svg, spans = F.signals_of_worst(rule, trace, mask, salt=f"{salt}-w-{rule_id}")
    return "worst", rule_id, {"rollout": rollout, "svg": svg, "intervals": spans}


def _detail(run: RunView, rollout: RolloutView, salt: str) -> tuple[str, int, str]:
    rules = run.ruleset.rules
    trace = read_full_trace(run, rollout)
    masks = {r.id: violation_mask(body_formula(r), trace) for r in rules}
    svg = F.rollout_detail(
        rollout, trace, rules, masks, run.arena, salt=f"{salt}-d-{rollout.index}"
    )
    return "details", rollout.index, svg


def report_context(
    run: RunView,
    signature: Signature,
    drawn: Mapping[str, Any] | None = None,
    before: Drawn | None = None,
) -> dict[str, Any]:
    """Everything the report template shows (``drawn``: its figures, if already drawn;
    ``before``: some of them, see :func:`figures`)."""
    p = run.predicate
    subject = run.statement.get("subject", [{}])[0]
    return {
        "run": run,
        "p": p,
        "outcome": run.outcome,
        "signature": signature,
        "policy_sha256": subject.get("digest", {}).get("sha256", ""),
        "requirements": p.get("requirements", []),
        "rules": _rule_rows(run),
        "metrics": run.metrics,
        "outcomes": _outcomes(run),
        "rollouts": run.rollouts,
        "incomplete": run.incomplete,
        "figures": figures(run, run.name, before) if drawn is None else drawn,
        "detail_limit": DETAIL_LIMIT,
    }


def warm_up() -> None:
    """Do now what the first page would pay for: import the figures' writer, compile the
    templates, import the verdict's reader and checks and scipy.special (the signature
    check's Clopper-Pearson bound). No matplotlib: the run's page draws none of its figures
    with it. The page does not depend on it; a report child calls it while the rollouts run."""
    import harness.report._svg  # the figures' writer
    import harness.verdict  # noqa: F401  (reading and checking the verdict)
    from harness.metrics import clopper_pearson_lower

    env = environment()
    for name in env.list_templates(filter_func=lambda name: name.endswith(".j2")):
        env.get_template(name)  # the page's includes are compiled on first use too
    clopper_pearson_lower(1, 2, 0.95)


def render_template(name: str, context: Mapping[str, Any]) -> str:
    """Render one of the package's templates with the page's own CSS and script inlined."""
    env = environment()
    return env.get_template(name).render(
        css=_static("report.css"), script=_static("report.js"), **context
    )


def render_report(
    run: RunView,
    signature: Signature,
    drawn: Mapping[str, Any] | None = None,
    before: Drawn | None = None,
) -> str:
    """The whole report page of one run (self-contained HTML)."""
    return render_template("report.html.j2", report_context(run, signature, drawn, before))
