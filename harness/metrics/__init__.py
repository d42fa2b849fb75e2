"""ROVER metrics: from N traces x m rules of robustness to satisfaction, TRV, LRV, AVRV,
bands, recommendations and the safety score (``docs/metrics-format.md``)."""

from harness.metrics._evaluate import RobustnessMatrix, evaluate
from harness.metrics._metrics import (
    compute_metrics,
    recommend_with_reason,
)
from harness.metrics._outcomes import RolloutOutcome, outcome_counts, trace_outcome
from harness.metrics._report import (
    METRICS_FORMAT,
    METRICS_VERSION,
    JointMetrics,
    MetricBands,
    MetricsReport,
    Recommendation,
    RequirementTag,
    RuleMetrics,
    read_metrics,
    render_table,
    role_text,
)
from harness.metrics._stats import clopper_pearson, clopper_pearson_lower

__all__ = [
    "METRICS_FORMAT",
    "METRICS_VERSION",
    "JointMetrics",
    "MetricBands",
    "MetricsReport",
    "Recommendation",
    "RequirementTag",
    "RobustnessMatrix",
    "RolloutOutcome",
    "RuleMetrics",
    "clopper_pearson",
    "clopper_pearson_lower",
    "compute_metrics",
    "evaluate",
    "outcome_counts",
    "read_metrics",
    "recommend_with_reason",
    "render_table",
    "role_text",
    "trace_outcome",
]
