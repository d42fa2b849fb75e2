"""Tests for harness/metrics/_metrics.py: metrics, bands, recommendations, safety score.

Rules are built in memory here (no formula needed: these functions start from robustness).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from harness.errors import TraceError
from harness.metrics import (
    MetricBands,
    Recommendation,
    RobustnessMatrix,
    compute_metrics,
    recommend_with_reason,
)
from harness.rules import (
    Band,
    BandLimits,
    Bands,
    RecommendationThresholds,
    Rule,
    RuleSet,
)

# The paper's footnotes.
TURTLE = Bands(
    trv=BandLimits(red_below=-0.2, yellow_above=-0.01),
    lrv=BandLimits(red_below=-0.5, yellow_above=-0.1),
    avrv=BandLimits(red_below=-0.5, yellow_above=-0.1),
)
MARIO = Bands(
    trv=BandLimits(red_below=-1.0, yellow_above=0.0),
    lrv=BandLimits(red_below=-10.0, yellow_above=-5.0),
    avrv=BandLimits(red_below=-10.0, yellow_above=-5.0),
)
R, O, Y = Band.RED, Band.ORANGE, Band.YELLOW  # noqa: E741  (the paper's cell colours)
PI, EC, NONE = (
    Recommendation.POLICY_IMPROVEMENT,
    Recommendation.EDGE_CASE_ANALYSIS,
    Recommendation.NONE,
)


def _rule(rid: str, bands: Bands = TURTLE, weight: float = 1.0) -> Rule:
    return Rule(
        id=rid,
        name=rid.replace("_", " ").title(),
        formula="x > 0",  # not evaluated here
        weight=weight,
        signals={"x": "m"},
        bands=bands,
    )


def _ruleset(*rules: Rule) -> RuleSet:
    return RuleSet.model_validate(
        {"schema": 1, "scenario": "test", "rules": rules}, context={"digest": "d" * 64}
    )


def _matrix(rho: list[list[float]], rules: RuleSet, sat: list[list[bool]] | None = None):
    arr = np.array(rho, dtype=np.float64)
    s = arr > 0 if sat is None else np.array(sat, dtype=bool)
    ids = tuple(f"tr{i}" for i in range(arr.shape[0]))
    return RobustnessMatrix(arr, s, ids, rules.ids)


def test_hand_computed_single_rule() -> None:
    rs = _ruleset(_rule("a"))
    # rho = 0.30, -0.05, 0.10, -0.60, 0.05
    # satisfied 3/5 = 0.6
    # TRV = 0.30 - 0.05 + 0.10 - 0.60 + 0.05 = -0.20; mean = -0.04
    # LRV = -0.60 (tr3); AVRV = (-0.05 - 0.60) / 2 = -0.325
    # bands (TurtleBot): mean -0.04 in [-0.2, -0.01] orange; LRV -0.6 < -0.5 red;
    # AVRV -0.325 in [-0.5, -0.1] orange
    # recommendation: sat 0.6 >= 0.5, TRV not red; LRV red and LRV -0.6 > 2 * AVRV = -0.65,
    # violation rate 0.4 > 0.05 -> severe and typical -> policy improvement
    m = compute_metrics(rs, _matrix([[0.30], [-0.05], [0.10], [-0.60], [0.05]], rs)).rules["a"]
    assert (m.n, m.satisfied, m.satisfaction) == (5, 3, 0.6)
    assert m.trv == pytest.approx(-0.20)
    assert m.mean == pytest.approx(-0.04)
    assert (m.lrv, m.lrv_trace) == (-0.60, "tr3")
    assert m.avrv == pytest.approx(-0.325)
    assert m.n_violated == 2
    assert m.bands == MetricBands(trv=O, lrv=R, avrv=O)
    assert m.recommendation is PI
    lo, hi = m.satisfaction_ci95
    assert lo < m.satisfaction_lower95 < 0.6 < hi


def test_satisfaction_comes_from_boolean_semantics_not_sign() -> None:
    rs = _ruleset(_rule("a"))
    # rho = 0.0 exactly: `x < 1` at x = 1 is false with robustness 0 -> counts as a violation
    m = compute_metrics(rs, _matrix([[0.0], [1.0]], rs, sat=[[False], [True]])).rules["a"]
    assert m.satisfied == 1
    assert m.avrv is None  # 0 is not negative: AVRV averages rho < 0 only
    assert m.n_violated == 0


def test_avrv_is_null_when_nothing_violates() -> None:
    rs = _ruleset(_rule("a"))
    report = compute_metrics(rs, _matrix([[0.2], [0.4]], rs))
    m = report.rules["a"]
    assert m.avrv is None
    assert m.bands.avrv is None
    assert m.recommendation is NONE
    assert report.model_dump(mode="json")["rules"]["a"]["avrv"] is None


def test_infinite_robustness_is_counted_and_kept_out() -> None:
    rs = _ruleset(_rule("a"))
    # +inf: vacuously satisfied (window past the end); -inf: an eventually never given a chance
    # finite values 0.5, -0.25 -> TRV 0.25, mean 0.125, LRV -0.25, AVRV -0.25
    mat = _matrix([[np.inf], [0.5], [-np.inf], [-0.25]], rs, sat=[[True], [True], [False], [False]])
    m = compute_metrics(rs, mat).rules["a"]
    assert (m.n_pos_infinite, m.n_neg_infinite, m.n_infinite) == (1, 1, 2)
    assert (m.trv, m.mean, m.lrv, m.lrv_trace, m.avrv) == (0.25, 0.125, -0.25, "tr3", -0.25)
    assert (m.satisfied, m.n) == (2, 4)
    doc = compute_metrics(rs, mat).model_dump(mode="json")["rules"]["a"]
    assert doc["n_infinite"] == 2
    assert math.isfinite(doc["trv"])


def test_all_infinite_leaves_metrics_null_not_infinite() -> None:
    rs = _ruleset(_rule("a"))
    m = compute_metrics(rs, _matrix([[np.inf], [np.inf]], rs, sat=[[True], [True]])).rules["a"]
    assert (m.trv, m.mean, m.lrv, m.lrv_trace, m.avrv) == (None, None, None, None, None)
    assert m.bands == MetricBands(trv=None, lrv=None, avrv=None)


def test_safety_score_vector_and_scalar() -> None:
    rs = _ruleset(_rule("a", weight=2.0), _rule("b", weight=1.0))
    # a: rho 1, -1, 3 -> TRV 3, mean 1, LRV -1, AVRV -1, sat 2/3
    # b: rho 0.5, 0.5, 0.5 -> TRV 1.5, mean 0.5, LRV 0.5, AVRV null (contributes 0), sat 1
    # vector: TRV 2*3 + 1.5 = 7.5; mean 2*1 + 0.5 = 2.5; LRV 2*-1 + 0.5 = -1.5; AVRV 2*-1 = -2
    # scalar: (2 * 2/3 + 1 * 1) / 3 = 7/9
    report = compute_metrics(rs, _matrix([[1, 0.5], [-1, 0.5], [3, 0.5]], rs))
    s = report.safety_score
    v = s.vector
    assert (v.trv, v.mean, v.lrv, v.avrv) == pytest.approx((7.5, 2.5, -1.5, -2.0))
    assert s.scalar == pytest.approx(7 / 9)
    assert s.scalar_lower95 < s.scalar
    assert dict(s.weights) == {"a": 2.0, "b": 1.0}
    reweighted = compute_metrics(
        rs.with_weights({"b": 2.0}), _matrix([[1, 0.5], [-1, 0.5], [3, 0.5]], rs)
    )
    assert reweighted.safety_score.scalar == pytest.approx((2 * 2 / 3 + 2) / 4)
    assert dict(reweighted.weight_overrides) == {"b": 2.0}


def test_with_weights_rejects_unknown_ids_and_bad_weights() -> None:
    rs = _ruleset(_rule("no_sharp_turns"), _rule("timed_completion"))
    with pytest.raises(ValueError, match=r"'no_sharp_turn' \(did you mean 'no_sharp_turns'\?\)"):
        rs.with_weights({"no_sharp_turn": 2.0})
    with pytest.raises(ValueError, match="known rule ids: no_sharp_turns, timed_completion"):
        rs.with_weights({"zzz": 2.0})
    with pytest.raises(ValueError, match="positive"):
        rs.with_weights({"timed_completion": 0.0})


def test_matrix_must_match_the_ruleset() -> None:
    rs = _ruleset(_rule("a"))
    with pytest.raises(TraceError, match="matrix holds rules"):
        compute_metrics(
            rs, RobustnessMatrix(np.zeros((1, 1)), np.ones((1, 1), bool), ("t",), ("b",))
        )
    with pytest.raises(TraceError, match="no traces"):
        compute_metrics(rs, RobustnessMatrix(np.zeros((0, 1)), np.ones((0, 1), bool), (), ("a",)))
    with pytest.raises(TraceError, match=r"trace 'tr1'.*NaN"):
        compute_metrics(rs, _matrix([[1.0], [np.nan]], rs))


@pytest.mark.parametrize(
    ("sat", "lrv", "avrv", "bands", "expected"),
    [
        (1.0, 0.1, None, MetricBands(trv=Y, lrv=Y, avrv=None), NONE),  # nothing violated
        (0.3, -0.01, -0.01, MetricBands(trv=Y, lrv=Y, avrv=Y), PI),  # frequent (even if mild)
        (0.9, -0.5, -0.4, MetricBands(trv=R, lrv=O, avrv=O), PI),  # poor on average
        (
            0.9,
            -5.0,
            -0.6,
            MetricBands(trv=Y, lrv=R, avrv=R),
            EC,
        ),  # LRV << AVRV: atypical worst case
        (
            0.99,
            -19.0,
            -19.0,
            MetricBands(trv=Y, lrv=R, avrv=R),
            EC,
        ),  # a single severe failure: rare
        (0.8, -19.0, -15.0, MetricBands(trv=O, lrv=R, avrv=R), PI),  # severe and typical
        (0.87, -2.14, -1.56, MetricBands(trv=O, lrv=Y, avrv=Y), NONE),  # largely satisfied, mild
    ],
)
def test_recommendation_rules(
    sat: float, lrv: float, avrv: float | None, bands: MetricBands, expected: Recommendation
) -> None:
    got, why = recommend_with_reason(
        satisfaction=sat, lrv=lrv, avrv=avrv, bands=bands, thresholds=RecommendationThresholds()
    )
    assert got is expected
    assert why


# --- the paper's tables -------------------------------------------------------------------------


def _table_column(k: int, mean: float, lrv: float, avrv: float, n: int = 100) -> np.ndarray:
    """n robustness values with k satisfied, the given mean, LRV and AVRV (exactly).

    One violation at LRV, the other n-k-1 at x with (LRV + (n-k-1)x) / (n-k) = AVRV, and the k
    satisfying traces share the remaining total n*mean - (n-k)*AVRV equally (must be > 0).
    """
    nv = n - k
    rest = [] if nv == 1 else [(nv * avrv - lrv) / (nv - 1)] * (nv - 1)
    pos = (n * mean - nv * avrv) / k
    assert pos > 0, "table not internally consistent"
    assert all(lrv <= x < 0 for x in rest), "table not internally consistent"
    return np.array([pos] * k + [lrv, *rest])


# (table, k, mean, LRV, AVRV, bands, paper's cell colours (TRV, LRV, AVRV) or None where the
#  paper's cell contradicts its own footnote). Printed values are rounded; where the rounded
# values are inconsistent with each other (e.g. TurtleBot pre table 2: 82 x -0.48 > 100 x -0.40
# with 18 positive traces) the column uses values that round to the printed ones.
PAPER = [
    ("turtle1-pre", 9, -0.0101, -0.03, -0.0112, TURTLE, (O, Y, Y)),
    ("turtle1-post", 36, -0.0049, -0.03, -0.0078, TURTLE, (Y, Y, Y)),
    ("turtle2-pre", 18, -0.396, -1.66, -0.484, TURTLE, (R, R, O)),
    ("turtle2-post", 54, -0.14, -0.88, -0.31, TURTLE, (O, R, O)),
    ("turtle3-pre", 45, 0.02, -0.23, -0.14, TURTLE, (Y, O, O)),
    ("turtle3-post", 67, 0.1, -0.22, -0.13, TURTLE, (Y, O, O)),
    # Mario table 1 pre: TRV -0.13 is coloured red, but the footnote puts [-1, 0] in orange.
    ("mario1-pre", 30, -0.13, -12.0, -11.45, MARIO, (None, R, R)),
    ("mario1-post", 83, 10.08, -10.0, -5.25, MARIO, (Y, O, O)),
    ("mario2-pre", 8, -17.4, -19.0, -19.0, MARIO, (R, R, R)),
    ("mario2-post", 99, 0.8, -19.0, -19.0, MARIO, (Y, R, R)),
    ("mario3-pre", 87, -0.06, -2.14, -1.56, MARIO, (O, Y, Y)),
    ("mario3-post", 95, 0.55, -2.14, -2.13, MARIO, (Y, Y, Y)),
]

# What the paper says it recommended for the pre-verification models: "the pre-verification
# model triggered policy-improvement recommendations for all three rules" (TurtleBot); Mario
# rules 1 and 2 "Regulators recommended policy improvement", rule 3 "prioritizing other rules".
PAPER_RECOMMENDATION = {
    "turtle1-pre": PI,
    "turtle2-pre": PI,
    "turtle3-pre": PI,
    "mario1-pre": PI,
    "mario2-pre": PI,
    "mario3-pre": NONE,
}


@pytest.mark.parametrize(("table", "k", "mean", "lrv", "avrv", "bands", "colours"), PAPER)
def test_paper_tables(
    table: str,
    k: int,
    mean: float,
    lrv: float,
    avrv: float,
    bands: Bands,
    colours: tuple[Band | None, Band, Band],
) -> None:
    rs = _ruleset(_rule("r", bands))
    col = _table_column(k, mean, lrv, avrv)
    m = compute_metrics(rs, _matrix([[x] for x in col], rs)).rules["r"]
    assert round(100 * m.satisfaction) == k
    assert m.mean == pytest.approx(mean)
    assert m.trv == pytest.approx(100 * mean)  # TRV is the paper's sum; its tables print means
    assert (m.lrv, m.avrv) == pytest.approx((lrv, avrv))
    got = (m.bands.trv, m.bands.lrv, m.bands.avrv)
    assert all(c is None or g is c for g, c in zip(got, colours, strict=True)), got
    if table in PAPER_RECOMMENDATION:
        assert m.recommendation is PAPER_RECOMMENDATION[table]
