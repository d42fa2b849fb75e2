"""ROVER metrics: from N traces x m rules of robustness to satisfaction, TRV, LRV, AVRV,
bands, recommendations and the safety score (``docs/metrics-format.md``)."""

from harness.metrics._evaluate import RobustnessMatrix, evaluate
from harness.metrics._metrics import (
    compute_metrics,
    recommend_with_reason,
    rule_metrics,
)
from harness.metrics._outcomes import RolloutOutcome, outcome_counts, trace_outcome
from harness.metrics._report import (
    METRICS_FORMAT,
    METRICS_VERSION,
    MetricBands,
    MetricsReport,
    Recommendation,
    RuleMetrics,
    SafetyScore,
    ScoreVector,
    read_metrics,
    render_table,
)
from harness.metrics._stats import clopper_pearson, clopper_pearson_lower, zero_failure_runs

__all__ = [
    "METRICS_FORMAT",
    "METRICS_VERSION",
    "MetricBands",
    "MetricsReport",
    "Recommendation",
    "RobustnessMatrix",
    "RolloutOutcome",
    "RuleMetrics",
    "SafetyScore",
    "ScoreVector",
    "clopper_pearson",
    "clopper_pearson_lower",
    "compute_metrics",
    "evaluate",
    "outcome_counts",
    "read_metrics",
    "recommend_with_reason",
    "render_table",
    "rule_metrics",
    "trace_outcome",
    "zero_failure_runs",
]
