"""From a robustness matrix to the ROVER metrics, bands, recommendations and safety score.

Definitions (``docs/metrics-format.md`` is the reference):

* satisfaction = satisfied / n from the Boolean semantics, with exact Clopper–Pearson bounds;
  n counts the rollouts whose policy failed, as violations (``RobustnessMatrix.policy_failed``);
  they have no robustness value, so TRV, mean, LRV and AVRV are over the evaluated traces;
* TRV = Σρ (the paper's definition) and mean = TRV / n_finite beside it;
* LRV = min ρ and the trace attaining it; AVRV = mean of the ρ < 0 (``None`` if none);
* ±inf robustness (a window past the trace end) is counted, and kept out of TRV, mean, LRV
  and AVRV so one short trace never makes a metric infinite;
* S(π) = Σ wᵢ·(TRVᵢ, LRVᵢ, AVRVᵢ) (plus Σ wᵢ·meanᵢ), and the scalar Σ wᵢ·satᵢ / Σ wᵢ.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import numpy.typing as npt

from harness.errors import TraceError
from harness.metrics._evaluate import RobustnessMatrix
from harness.metrics._report import (
    JointMetrics,
    MetricBands,
    MetricsReport,
    Recommendation,
    RequirementTag,
    RuleMetrics,
    SafetyScore,
    ScoreVector,
)
from harness.metrics._stats import clopper_pearson, clopper_pearson_lower
from harness.rules import Band, RecommendationThresholds, Rule, RuleSet

__all__ = ["compute_metrics", "recommend_with_reason"]


def recommend_with_reason(
    *,
    satisfaction: float,
    lrv: float | None,
    avrv: float | None,
    bands: MetricBands,
    thresholds: RecommendationThresholds,
) -> tuple[Recommendation, str]:
    """The paper's three recommendation rules, made precise, and the sentence saying which of
    them decided (for reports).

    In order (first match wins):

    1. every trace satisfies the rule -> ``NONE``;
    2. violations are *frequent* (satisfaction < ``recommend_improvement_below``) or the
       average is poor
       (TRV band red) -> ``POLICY_IMPROVEMENT``;
    3. the worst violation is severe (LRV band red): if it is *atypical*
       (``LRV <= edge_case_ratio * AVRV``, the paper's "LRV << AVRV") or violations are *rare*
       (violation rate <= ``rare_violation_rate``) -> ``EDGE_CASE_ANALYSIS``, else the severe
       violations are typical -> ``POLICY_IMPROVEMENT``;
    4. the average violation is severe (AVRV band red) -> ``POLICY_IMPROVEMENT``;
    5. otherwise (metrics near zero, mild or moderate) -> ``NONE``.

    >>> from harness.rules import RecommendationThresholds
    >>> usual = RecommendationThresholds()
    >>> b = MetricBands(trv=Band.YELLOW, lrv=Band.RED, avrv=Band.YELLOW)
    >>> rec, why = recommend_with_reason(
    ...     satisfaction=0.97, lrv=-3.0, avrv=-0.2, bands=b, thresholds=usual)
    >>> rec.value, why
    ('edge_case_analysis', 'the worst violation (LRV -3, red) is atypical: at most 2 x AVRV (-0.2)')
    >>> recommend_with_reason(satisfaction=1.0, lrv=0.1, avrv=None, bands=b, thresholds=usual)[0]
    <Recommendation.NONE: 'none'>
    """
    if satisfaction >= 1.0:
        return Recommendation.NONE, "every rollout satisfies the rule"
    if satisfaction < thresholds.recommend_improvement_below:
        return Recommendation.POLICY_IMPROVEMENT, (
            f"violations are frequent: satisfaction {satisfaction:.1%} is below "
            f"recommend_improvement_below {thresholds.recommend_improvement_below:.0%}"
        )
    if bands.trv is Band.RED:
        return Recommendation.POLICY_IMPROVEMENT, "the mean robustness (TRV) is in the red band"
    if bands.lrv is Band.RED and lrv is not None:
        atypical = avrv is not None and lrv <= thresholds.edge_case_ratio * avrv
        rare = 1.0 - satisfaction <= thresholds.rare_violation_rate
        if atypical:
            return Recommendation.EDGE_CASE_ANALYSIS, (
                f"the worst violation (LRV {lrv:.3g}, red) is atypical: at most "
                f"{thresholds.edge_case_ratio:g} x AVRV ({avrv:.3g})"
            )
        if rare:
            return Recommendation.EDGE_CASE_ANALYSIS, (
                f"the worst violation (LRV {lrv:.3g}) is severe (red) but violations are rare "
                f"({1.0 - satisfaction:.1%} <= {thresholds.rare_violation_rate:.0%} of rollouts)"
            )
        return Recommendation.POLICY_IMPROVEMENT, (
            f"severe violations (LRV {lrv:.3g}, red) are typical, not rare edge cases"
        )
    if bands.avrv is Band.RED:
        return Recommendation.POLICY_IMPROVEMENT, "the average violation (AVRV) is in the red band"
    return Recommendation.NONE, "violations are mild or moderate (no metric in the red band)"


def rule_metrics(
    rule: Rule,
    rho: npt.NDArray[np.float64],
    satisfied: npt.NDArray[np.bool_],
    trace_ids: Sequence[str],
    *,
    confidence: float = 0.95,
    policy_failed: int = 0,
) -> RuleMetrics:
    """The metrics of one rule from its column of the robustness matrix, and the number of
    rollouts whose policy failed (violations without a robustness value).

    >>> import numpy as np
    >>> from harness.rules import BandLimits, Bands, Rule
    >>> lim = BandLimits(red_below=-0.5, yellow_above=-0.1)
    >>> rule = Rule(id="r", name="R", formula="x > 0", signals={"x": "m"},
    ...             bands=Bands(trv=lim, lrv=lim, avrv=lim))
    >>> m = rule_metrics(rule, np.array([0.5, -0.25, np.inf, -0.75]),
    ...                  np.array([True, False, True, False]), ["a", "b", "c", "d"])
    >>> (m.trv, m.mean, m.lrv, m.lrv_trace, m.avrv, m.n_pos_infinite)
    (-0.5, -0.16666666666666666, -0.75, 'd', -0.5, 1)
    >>> m = rule_metrics(rule, np.array([0.5]), np.array([True]), ["a"], policy_failed=1)
    >>> (m.n, m.satisfied, m.satisfaction, m.trv, m.lrv, m.avrv)
    (2, 1, 0.5, 0.5, 0.5, None)
    """
    n = int(rho.shape[0]) + policy_failed
    if n == 0:
        raise TraceError(f"rule {rule.id!r}: no traces to compute metrics from")
    if np.isnan(rho).any():
        bad = trace_ids[int(np.flatnonzero(np.isnan(rho))[0])]
        raise TraceError(f"rule {rule.id!r}, trace {bad!r}: robustness is NaN")
    k = int(np.count_nonzero(satisfied))
    finite = np.isfinite(rho)
    values = rho[finite]
    ids = [t for t, f in zip(trace_ids, finite, strict=True) if f]
    trv = math.fsum(values.tolist()) if values.size else None
    mean = trv / values.size if trv is not None else None
    lrv, lrv_trace = None, None
    if values.size:
        at = int(np.argmin(values))
        lrv, lrv_trace = float(values[at]), ids[at]
    neg = values[values < 0.0]
    avrv = math.fsum(neg.tolist()) / neg.size if neg.size else None
    limits = rule.bands
    bands = MetricBands.model_construct(
        trv=None if mean is None else limits.trv.classify(mean),
        lrv=None if lrv is None else limits.lrv.classify(lrv),
        avrv=None if avrv is None else limits.avrv.classify(avrv),
    )
    n_pos, n_neg = int(np.count_nonzero(rho == np.inf)), int(np.count_nonzero(rho == -np.inf))
    return RuleMetrics.model_construct(
        name=rule.name,
        weight=rule.weight,
        n=n,
        satisfied=k,
        satisfaction=k / n,
        satisfaction_ci95=clopper_pearson(k, n, confidence),
        satisfaction_lower95=clopper_pearson_lower(k, n, confidence),
        trv=trv,
        mean=mean,
        lrv=lrv,
        lrv_trace=lrv_trace,
        avrv=avrv,
        n_violated=int(neg.size),
        n_infinite=n_pos + n_neg,
        n_pos_infinite=n_pos,
        n_neg_infinite=n_neg,
        bands=bands,
        recommendation=recommend_with_reason(
            satisfaction=k / n, lrv=lrv, avrv=avrv, bands=bands, thresholds=rule.thresholds
        )[0],
    )


def _safety_score(ruleset: RuleSet, metrics: Sequence[RuleMetrics]) -> SafetyScore:
    def wsum(values: Sequence[float | None]) -> float:
        return math.fsum(m.weight * (v or 0.0) for m, v in zip(metrics, values, strict=True))

    total_w = math.fsum(m.weight for m in metrics)
    return SafetyScore.model_construct(
        vector=ScoreVector.model_construct(
            trv=wsum([m.trv for m in metrics]),
            mean=wsum([m.mean for m in metrics]),
            lrv=wsum([m.lrv for m in metrics]),
            avrv=wsum([m.avrv for m in metrics]),
        ),
        scalar=wsum([m.satisfaction for m in metrics]) / total_w,
        scalar_lower95=wsum([m.satisfaction_lower95 for m in metrics]) / total_w,
        weights={rule.id: m.weight for rule, m in zip(ruleset.rules, metrics, strict=True)},
    )


def tag_requirement(metrics: RuleMetrics, requirement: RequirementTag | None) -> RuleMetrics:
    """``metrics`` tagged ``required`` with its ``requirement`` or ``informative``.

    A required rule whose exact one-sided lower bound at its confidence is below the threshold
    (the requirement fails on these rollouts; a joint one too, since its rollouts satisfying
    every rule are at most this rule's) is recommended at least ``policy_improvement``, never
    ``none``.
    """
    if requirement is None:
        return metrics.model_copy(update={"role": "informative"})
    update: dict[str, object] = {"role": "required", "requirement": requirement}
    lower = clopper_pearson_lower(metrics.satisfied, metrics.n, requirement.confidence)
    below = lower < requirement.threshold
    if below and metrics.recommendation is Recommendation.NONE:
        update["recommendation"] = Recommendation.POLICY_IMPROVEMENT
    return metrics.model_copy(update=update)


def compute_metrics(
    ruleset: RuleSet,
    matrix: RobustnessMatrix,
    *,
    confidence: float = 0.95,
    joint: Mapping[str, Sequence[str]] | None = None,
    requirements: Mapping[str, RequirementTag] | None = None,
) -> MetricsReport:
    """Per-rule metrics and the safety score of ``matrix`` (columns must be ``ruleset``'s rules),
    and the satisfaction of each group of rules in ``joint`` (name -> rule ids) together.

    With ``requirements`` (a campaign's: rule id -> the requirement deciding it) every rule is
    tagged required or informative (:func:`tag_requirement`).

    Raises:
        TraceError: the matrix is empty (no row and no policy-failed rollout), has the wrong
            shape or other rules, or holds NaN.
    """
    rho = np.asarray(matrix.rho, dtype=np.float64)
    sat = np.asarray(matrix.satisfied, dtype=np.bool_)
    n = len(matrix.trace_ids)
    if tuple(matrix.rule_ids) != ruleset.ids:
        raise TraceError(
            f"the matrix holds rules {list(matrix.rule_ids)}, the rule set has {list(ruleset.ids)}"
        )
    shape = (n, len(ruleset.ids))
    if rho.shape != shape or sat.shape != shape:
        raise TraceError(
            f"robustness matrix must be {shape} (traces x rules), found rho {rho.shape} and "
            f"satisfied {sat.shape}"
        )
    failed = len(matrix.policy_failed)
    metrics = [
        rule_metrics(
            rule,
            rho[:, j],
            sat[:, j],
            matrix.trace_ids,
            confidence=confidence,
            policy_failed=failed,
        )
        for j, rule in enumerate(ruleset.rules)
    ]
    if requirements is not None:
        metrics = [
            tag_requirement(m, requirements.get(r))
            for r, m in zip(ruleset.ids, metrics, strict=True)
        ]
    return MetricsReport.model_construct(
        scenario=ruleset.scenario,
        rules_digest=ruleset.digest,
        confidence=confidence,
        n_traces=n,
        weight_overrides=dict(ruleset.weight_overrides),
        rules=dict(zip(ruleset.ids, metrics, strict=True)),
        safety_score=_safety_score(ruleset, metrics),
        policy_failed=failed,
        joint={name: _joint(matrix, rules, confidence) for name, rules in (joint or {}).items()},
    )


def _joint(matrix: RobustnessMatrix, rules: Sequence[str], confidence: float) -> JointMetrics:
    k, n = matrix.joint_counts(rules)
    return JointMetrics.model_construct(
        rules=tuple(rules),
        n=n,
        satisfied=k,
        satisfaction=k / n,
        satisfaction_ci95=clopper_pearson(k, n, confidence),
        satisfaction_lower95=clopper_pearson_lower(k, n, confidence),
    )
