"""Fixed-N designs: the critical count is the Clopper–Pearson criterion, exact power and size."""

from __future__ import annotations

import numpy as np
import pytest

from harness.metrics import clopper_pearson_lower
from harness.stats import critical_passes, fixed_n, fixed_power, zero_failure_n


@pytest.mark.parametrize(("theta", "n"), [(0.9, 29), (0.95, 59), (0.99, 299), (0.999, 2995)])
def test_zero_failure_sample_sizes_are_the_published_ones(theta: float, n: int) -> None:
    assert zero_failure_n(theta, 0.95) == n
    assert clopper_pearson_lower(n, n, 0.95) >= theta
    assert clopper_pearson_lower(n - 1, n - 1, 0.95) < theta


@pytest.mark.parametrize("theta", [0.5, 0.8, 0.9, 0.97])
def test_the_critical_count_is_where_the_clopper_pearson_bound_reaches_the_threshold(
    theta: float,
) -> None:
    for n in range(1, 400, 7):
        c = int(critical_passes(n, theta, 0.95))
        passes = [k for k in range(n + 1) if clopper_pearson_lower(k, n, 0.95) >= theta]
        assert c == (passes[0] if passes else n + 1), n


def test_power_is_the_binomial_tail_above_the_critical_count() -> None:
    rng = np.random.default_rng(5)
    n, theta, rate = 120, 0.8, 0.9
    c = int(critical_passes(n, theta, 0.95))
    simulated = (rng.binomial(n, rate, size=200_000) >= c).mean()
    assert abs(simulated - float(fixed_power(n, theta, 0.95, rate))) < 0.005


def test_fixed_n_is_the_smallest_n_with_the_power() -> None:
    plan = fixed_n(0.9, 0.95, 0.97, 0.8)
    assert plan.power >= 0.8
    below = fixed_power(np.arange(zero_failure_n(0.9, 0.95), plan.n), 0.9, 0.95, 0.97)
    assert (below < 0.8).all()
    assert fixed_n(0.99, 0.95, 1.0, 0.8).n == 299


def test_an_expected_rate_at_or_below_the_threshold_has_no_n() -> None:
    with pytest.raises(ValueError, match="only above the threshold"):
        fixed_n(0.9, 0.95, 0.9, 0.8)
