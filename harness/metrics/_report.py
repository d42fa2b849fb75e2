"""The metrics report: per-rule metrics, safety score, versioned JSON and the terminal table.

:class:`MetricsReport` is ``metrics.json``'s model (``{"format": "rover.metrics", "version": 1,
...}``, documented in ``docs/metrics-format.md``): written with ``model_dump(mode="json")``,
read with :func:`read_metrics`, which rejects other formats and versions.
"""

from __future__ import annotations

from collections.abc import Mapping
from enum import Enum
from typing import IO, Annotated, Final, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from harness._text import printable
from harness._validation import summary
from harness.errors import VerificationError
from harness.rules import Band

__all__ = [
    "METRICS_FORMAT",
    "METRICS_VERSION",
    "JointMetrics",
    "MetricBands",
    "MetricsReport",
    "Recommendation",
    "RequirementTag",
    "RuleMetrics",
    "SafetyScore",
    "ScoreVector",
    "read_metrics",
    "render_table",
    "role_text",
]

METRICS_FORMAT: Final = "rover.metrics"
METRICS_VERSION: Final = 1

#: How ``SafetyScore.scalar`` is defined (recorded in the JSON so a reader never guesses).
SCALAR_DEFINITION: Final = "weighted_satisfaction"


class Recommendation(Enum):
    """What the Regulator tells the Designer about one rule (paper, "Recommendations")."""

    NONE = "none"  #: normal behaviour, no action
    POLICY_IMPROVEMENT = "policy_improvement"  #: frequent or severe violations: retrain
    EDGE_CASE_ANALYSIS = "edge_case_analysis"  #: rare but severe failures: study those traces


class _Model(BaseModel):
    # NaN/inf stay floats in a dump, so that render_json refuses them (JSON has neither)
    model_config = ConfigDict(frozen=True, extra="forbid", ser_json_inf_nan="constants")


class MetricBands(_Model):
    """The band of each metric; ``None`` where the metric is undefined (``null``)."""

    trv: Band | None
    lrv: Band | None
    avrv: Band | None


class RequirementTag(_Model):
    """The campaign's requirement on a rule: satisfaction rate θ (``threshold``) certified when
    the one-sided lower bound at ``confidence`` reaches it; with ``joint``, the name of the
    requirement on several rules together that the rule decides with the others (a rollout
    counts when it satisfies all of them)."""

    threshold: float
    confidence: float
    joint: Annotated[str | None, Field(exclude_if=lambda v: v is None)] = None


class RuleMetrics(_Model):
    """The ROVER metrics of one rule over N traces.

    Attributes:
        name: the rule's human-readable name.
        weight: the weight used in the safety score.
        n: number of traces.
        satisfied: traces satisfying the rule (Boolean semantics).
        satisfaction: ``satisfied / n``.
        satisfaction_ci95: two-sided exact (Clopper–Pearson) interval at ``confidence``.
        satisfaction_lower95: one-sided exact lower bound at ``confidence``.
        trv: the paper's TRV, the *sum* of finite robustness values (``None`` if none finite).
        mean: the mean of finite robustness values (what the paper's tables print as TRV).
        lrv: the smallest finite robustness value; ``lrv_trace`` is the trace attaining it.
        avrv: mean of the negative finite values; ``None`` when no trace violates.
        n_violated: number of finite negative robustness values (AVRV's denominator).
        n_infinite: traces whose robustness is infinite (kept out of TRV, mean, LRV and AVRV):
            ``n_pos_infinite`` (+inf: a window past the trace end, vacuous) and
            ``n_neg_infinite`` (-inf: an eventually never given a chance).
        bands: band of each metric (the TRV band classifies ``mean``).
        recommendation: the rule's recommendation.
        role: in a campaign run, ``"required"`` (the campaign certifies against the rule's
            ``requirement``) or ``"informative"`` (measured, decides nothing); left out of
            documents written without a campaign.
        requirement: the requirement of a required rule (left out otherwise).
    """

    name: str
    weight: float
    n: int
    satisfied: int
    satisfaction: float
    satisfaction_ci95: tuple[float, float]
    satisfaction_lower95: float
    trv: float | None
    mean: float | None
    lrv: float | None
    lrv_trace: str | None
    avrv: float | None
    n_violated: int
    n_infinite: int
    n_pos_infinite: int
    n_neg_infinite: int
    bands: MetricBands
    recommendation: Recommendation
    role: Annotated[
        Literal["required", "informative"] | None, Field(exclude_if=lambda v: v is None)
    ] = None
    requirement: Annotated[RequirementTag | None, Field(exclude_if=lambda v: v is None)] = None


class JointMetrics(_Model):
    """The satisfaction of several rules together: a trace counts when it satisfies each of
    ``rules`` (a campaign's joint requirement, keyed by its name in ``MetricsReport.joint``).

    Attributes:
        rules: the rule ids, in the rule file's order for ``all``, else as the campaign lists them.
        n, satisfied, satisfaction, satisfaction_ci95, satisfaction_lower95: as for one rule.
    """

    rules: tuple[str, ...]
    n: int
    satisfied: int
    satisfaction: float
    satisfaction_ci95: tuple[float, float]
    satisfaction_lower95: float


class ScoreVector(_Model):
    """Σ wᵢ·metricᵢ over rules (undefined metrics contribute 0: no finite value, or no
    violation)."""

    trv: float
    mean: float
    lrv: float
    avrv: float


class SafetyScore(_Model):
    """S(π) = Σ wᵢ·Mᵢ: the paper's vector form plus one documented scalar.

    Attributes:
        vector: Σ wᵢ·(TRVᵢ, meanᵢ, LRVᵢ, AVRVᵢ).
        scalar: Σ wᵢ·satisfactionᵢ / Σ wᵢ, in [0, 1] (``scalar_definition``).
        scalar_lower95: the same with each rule's one-sided lower bound (conservative).
        weights: rule id -> weight used.
    """

    vector: ScoreVector
    scalar: float
    scalar_lower95: float
    scalar_definition: Literal["weighted_satisfaction"] = SCALAR_DEFINITION
    weights: dict[str, float]


class MetricsReport(_Model):
    """Everything ``metrics.json`` holds. ``rules`` keeps the rule file's order; ``outcomes``
    (how the rollouts ended, ``outcome_counts``) is there in a campaign run's file only.
    ``n_traces`` counts the traces evaluated; ``policy_failed`` the rollouts whose policy
    failed (each rule's ``n`` holds both; left out when 0); ``joint`` the satisfaction of rules
    together, per joint requirement of a campaign (left out when there is none)."""

    format: Literal["rover.metrics"] = METRICS_FORMAT
    version: Literal[1] = METRICS_VERSION
    scenario: str
    rules_digest: str
    confidence: float
    n_traces: int
    weight_overrides: dict[str, float] = {}
    rules: dict[str, RuleMetrics]
    safety_score: SafetyScore
    outcomes: Annotated[dict[str, int] | None, Field(exclude_if=lambda v: v is None)] = None
    policy_failed: Annotated[int, Field(ge=0, exclude_if=lambda v: v == 0)] = 0
    joint: Annotated[dict[str, JointMetrics], Field(exclude_if=lambda v: not v)] = {}


def read_metrics(doc: object) -> MetricsReport:
    """The report of a ``metrics.json`` document.

    Raises:
        VerificationError: not a ``rover.metrics`` document, another version, or a field
            missing or of the wrong type (the message names the field).
    """
    if not isinstance(doc, Mapping) or doc.get("format") != METRICS_FORMAT:
        found = doc.get("format") if isinstance(doc, Mapping) else type(doc).__name__
        raise VerificationError(
            f"not a metrics document: expected format {METRICS_FORMAT!r}, found {found!r}"
        )
    if doc.get("version") != METRICS_VERSION:
        raise VerificationError(
            f"metrics format version {doc.get('version')!r} is not supported; this reader "
            f"supports version {METRICS_VERSION}"
        )
    try:
        return MetricsReport.model_validate(dict(doc))
    except ValidationError as err:
        raise VerificationError(
            f"malformed metrics document: {summary(err, MetricsReport)}"
        ) from err


# --- terminal table ----------------------------------------------------------------------------

_STYLE = {Band.RED: "bold red", Band.ORANGE: "dark_orange", Band.YELLOW: "yellow"}
#: Recommendations are shown as metrics.json spells them, on every page and terminal.
_REC_TEXT = {r: r.value for r in Recommendation}


def role_text(m: RuleMetrics) -> str:
    """``"required (θ 0.8, 95%)"``, ``"required jointly as safety (θ 0.8, 95%)"``,
    ``"informative"``, or ``""`` for an untagged rule."""
    req = m.requirement
    if req is not None:
        jointly = "" if req.joint is None else f" jointly as {req.joint}"
        return f"required{jointly} (θ {req.threshold:g}, {req.confidence:.0%})"
    return m.role or ""


def _fmt(x: float | None) -> str:
    return "—" if x is None else f"{x:.4g}"


def render_table(
    report: MetricsReport, file: IO[str] | None = None, *, color: bool | None = None
) -> None:
    """Print the paper's per-rule table (coloured by band) and the safety score.

    Args:
        report: the metrics to show.
        file: where to print (default stdout).
        color: ``True`` forces band colours, ``False`` gives plain text (tests, logs),
            ``None`` colours only when ``file`` is a terminal.
    """
    from rich.console import Console
    from rich.table import Table
    from rich.text import Text

    console = Console(
        file=file,
        force_terminal=color,
        no_color=color is False,
        width=None if file is None or file.isatty() else 160,  # terminals: their own width
        highlight=False,
        soft_wrap=False,
        markup=False,
    )
    pct = round(report.confidence * 100)
    failed = f", {report.policy_failed} policy failed" if report.policy_failed else ""
    title = f"ROVER metrics — {printable(report.scenario)} ({report.n_traces} traces{failed})"
    table = Table(title=title)
    table.add_column("Rule")
    tagged = any(m.role is not None for m in report.rules.values())
    if tagged:
        table.add_column("Decides")
    numeric = ("w", "Satisfied", f"≥ (CP {pct}%)", "TRV (sum)", "Mean", "LRV (trace)", "AVRV")
    for col in (*numeric, "inf"):
        table.add_column(col, justify="right")
    table.add_column("Recommendation")

    def cell(text: str, band: Band | None = None) -> Text:
        return Text(printable(text), style=_STYLE[band] if band else "")

    for rid, m in report.rules.items():
        lrv = "—" if m.lrv is None else f"{m.lrv:.4g} ({m.lrv_trace})"
        table.add_row(
            cell(f"{m.name} [{rid}]"),
            *([cell(role_text(m))] if tagged else []),
            cell(f"{m.weight:g}"),
            cell(f"{m.satisfied}/{m.n} ({100 * m.satisfaction:.1f}%)"),
            cell(f"{100 * m.satisfaction_lower95:.1f}%"),
            cell(_fmt(m.trv)),
            cell(_fmt(m.mean), m.bands.trv),
            cell(lrv, m.bands.lrv),
            cell(_fmt(m.avrv), m.bands.avrv),
            cell(str(m.n_infinite)),
            cell(_REC_TEXT[m.recommendation]),
        )
    for name, j in report.joint.items():
        table.add_row(
            cell(f"together [{name}]"),
            *([cell("required")] if tagged else []),
            cell(""),
            cell(f"{j.satisfied}/{j.n} ({100 * j.satisfaction:.1f}%)"),
            cell(f"{100 * j.satisfaction_lower95:.1f}%"),
            *(cell("—") for _ in range(5)),
            cell(""),
        )
    console.print(table)
    s, v = report.safety_score, report.safety_score.vector
    console.print(
        f"Safety score S(π): weighted satisfaction {s.scalar:.4f} "
        f"(lower bound {s.scalar_lower95:.4f}); vector Σw·(TRV, LRV, AVRV) = "
        f"({v.trv:.4g}, {v.lrv:.4g}, {v.avrv:.4g}), Σw·mean = {v.mean:.4g}"
    )
    if tagged:
        console.print(
            "Required rules decide the verdict (θ: the satisfaction rate the lower bound must "
            "reach, at that confidence); informative rules are measured and decide nothing."
        )
    if report.policy_failed:
        console.print(
            f"Note: {report.policy_failed} rollouts ended because the policy failed (it raised, "
            "answered late or malformed, or its process died); each counts as a violation of "
            "every rule and has no robustness value."
        )
    if any(m.n_infinite for m in report.rules.values()):
        console.print(
            "Note: 'inf' counts traces with infinite robustness (a window reaching past the "
            "trace end); they count for satisfaction but are kept out of TRV, mean, LRV, AVRV."
        )
