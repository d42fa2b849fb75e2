"""Tests for harness/metrics/_stats.py: exact binomial bounds against FACTS.md and scipy."""

from __future__ import annotations

import pytest
from scipy.stats import binomtest

from harness.metrics import clopper_pearson, clopper_pearson_lower


def test_one_sided_lower_bound_matches_facts() -> None:
    # FACTS.md: 990/1000 at 95% -> 0.9831
    assert round(clopper_pearson_lower(990, 1000), 4) == 0.9831


@pytest.mark.parametrize(("k", "n"), [(990, 1000), (9, 100), (45, 100), (1, 3), (50, 51)])
def test_bounds_agree_with_scipy_binomtest(k: int, n: int) -> None:
    two = binomtest(k, n).proportion_ci(confidence_level=0.95, method="exact")
    one = binomtest(k, n, alternative="greater").proportion_ci(0.95, method="exact")
    lo, hi = clopper_pearson(k, n)
    assert lo == pytest.approx(two.low, abs=1e-12)
    assert hi == pytest.approx(two.high, abs=1e-12)
    assert clopper_pearson_lower(k, n) == pytest.approx(one.low, abs=1e-12)


def test_edges_zero_and_all_successes() -> None:
    assert clopper_pearson(0, 20) == (0.0, pytest.approx(1 - 0.025 ** (1 / 20)))
    assert clopper_pearson(20, 20) == (pytest.approx(0.025 ** (1 / 20)), 1.0)
    assert clopper_pearson_lower(0, 20) == 0.0
    # zero failures: L = alpha^(1/n); 299 clean runs certify 0.99 (FACTS.md)
    assert clopper_pearson_lower(20, 20) == pytest.approx(0.05 ** (1 / 20))
    assert clopper_pearson_lower(299, 299) >= 0.99 > clopper_pearson_lower(298, 298)


def test_one_sided_bound_is_tighter_than_two_sided_lower() -> None:
    assert clopper_pearson(990, 1000)[0] < clopper_pearson_lower(990, 1000) < 0.99


@pytest.mark.parametrize(
    ("k", "n", "conf"), [(-1, 5, 0.95), (6, 5, 0.95), (0, 0, 0.95), (1, 2, 1.0)]
)
def test_invalid_arguments(k: int, n: int, conf: float) -> None:
    with pytest.raises(ValueError, match=r"must|need"):
        clopper_pearson(k, n, conf)


def test_bounds_are_scipy_stats_beta_ppf_bit_for_bit() -> None:
    # the bounds use scipy.special's inverse incomplete beta, not scipy.stats (0.9 s of CPU to
    # import); a verdict signed before that change must re-check to the same bits
    from scipy.stats import beta

    ns = [*range(1, 120), 299, 300, 999, 1000, 4321, 10_000]
    for conf in (0.9, 0.95, 0.99, 0.999):
        alpha = 1.0 - conf
        for n in ns:
            for k in sorted({1, 2, n // 3, n // 2, n - 2, n - 1} & set(range(1, n))):
                assert clopper_pearson_lower(k, n, conf) == float(beta.ppf(alpha, k, n - k + 1))
                lo, hi = clopper_pearson(k, n, conf)
                assert lo == float(beta.ppf(alpha / 2, k, n - k + 1))
                assert hi == float(beta.ppf(1 - alpha / 2, k + 1, n - k))


def test_bounds_do_not_import_scipy_stats() -> None:
    import subprocess
    import sys

    code = (
        "import sys; from harness.metrics import clopper_pearson, clopper_pearson_lower; "
        "clopper_pearson(3, 10); clopper_pearson_lower(990, 1000); "
        "print('scipy.stats' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
