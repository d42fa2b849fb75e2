"""Sequential vs fixed-N certification on simulated Bernoulli campaigns (no robot, numpy only).

Prints, in one run, for thresholds θ = 0.5, 0.7, 0.85 (95 % confidence; the design is powered
for 80 % at the expected rate θ + 0.1, the fixed-N design likewise):

1. the false-CERTIFIED rate at true rate = θ over ``--campaigns`` simulated campaigns (default
   100,000), with its two-sided 95 % Clopper–Pearson interval, and the exact value from the
   design's dynamic programme. Goal: ≤ α = 0.05.
2. the mean rollouts of the sequential design on clear cases (|p − θ| ≥ 0.2), simulated and
   exact, as a fraction of the fixed N of the same power. Goal: ≤ 0.5.
3. the peeking problem the sequential design removes: a fixed design re-run with N raised in
   steps of 50 up to 1,000 (one sample path), stopping at the first CERTIFIED, at p = θ.

Usage::

    .venv/bin/python benchmarks/sequential_simulated.py [--campaigns 100000] [--seed 1]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.stats import beta

from harness.stats import SequentialDesign, critical_passes, fixed_n, sequential_n

ALPHA = 0.05
POWER = 0.8


def interval(hits: int, n: int) -> tuple[float, float]:
    lo = 0.0 if hits == 0 else float(beta.ppf(0.025, hits, n - hits + 1))
    hi = 1.0 if hits == n else float(beta.ppf(0.975, hits + 1, n - hits))
    return lo, hi


def one_threshold(theta: float, campaigns: int, rng: np.random.Generator) -> bool:
    expected = round(theta + 0.1, 10)
    fixed = fixed_n(theta, 1 - ALPHA, expected, POWER)
    plan = sequential_n(theta, 1 - ALPHA, expected, POWER)
    design = SequentialDesign(theta, 1 - ALPHA, plan.max_rollouts)
    print(
        f"\nθ = {theta}: powered for {POWER:.0%} at p = {expected}: fixed N = {fixed.n} "
        f"(power {fixed.power:.3f}); sequential max N = {plan.max_rollouts} "
        f"(power {plan.at_expected.p_certify:.3f}, mean N there {plan.at_expected.mean_n:.1f}, "
        f"95th percentile {plan.at_expected.quantile_n})"
    )
    ok = True
    t0 = time.perf_counter()
    outcomes = rng.random((campaigns, design.max_rollouts)) < theta
    times, codes = design.simulate(outcomes)
    hits = int((codes == 1).sum())
    lo, hi = interval(hits, campaigns)
    exact = design.operating_point(theta)
    ok &= hi <= ALPHA
    print(
        f"  p = θ: false CERTIFIED {hits / campaigns:.4f} (95 % CI {lo:.4f}–{hi:.4f}) over "
        f"{campaigns:,} campaigns; exact {exact.p_certify:.4f}; α = {ALPHA} -> "
        f"{'ok' if hi <= ALPHA else 'FAIL'}  [{time.perf_counter() - t0:.1f} s]"
    )
    for rate in (theta - 0.3, theta - 0.2, theta + 0.2, theta + 0.3):
        if not 0.0 <= rate <= 1.0:
            continue
        rate = round(rate, 10)
        outcomes = rng.random((campaigns, design.max_rollouts)) < rate
        times, codes = design.simulate(outcomes)
        point = design.operating_point(rate)
        ratio = float(times.mean()) / fixed.n
        ok &= ratio <= 0.5
        print(
            f"  p = {rate:.2f}: mean N {times.mean():6.1f} (exact {point.mean_n:6.1f}, 95th pct "
            f"{point.quantile_n}), CERTIFIED {(codes == 1).mean():.4f}; "
            f"mean / fixed N = {ratio:.3f} -> {'ok' if ratio <= 0.5 else 'FAIL'}"
        )
    return ok


def peeking(theta: float, campaigns: int, rng: np.random.Generator) -> None:
    steps = np.arange(50, 1001, 50)
    crit = critical_passes(steps, theta, 1 - ALPHA)
    outcomes = rng.random((campaigns, 1000)) < theta
    k = np.cumsum(outcomes, axis=1)[:, steps - 1]
    peeked = (k >= crit[None, :]).any(axis=1).mean()
    design = SequentialDesign(theta, 1 - ALPHA, 1000)
    print(
        f"\npeeking at p = θ = {theta}: fixed N raised 50, 100, ... 1000 until CERTIFIED -> "
        f"false CERTIFIED {peeked:.3f}; the sequential design with max N 1000 (every rollout a "
        f"look): {design.operating_point(theta).p_certify:.4f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--campaigns", type=int, default=100_000)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    results = [one_threshold(theta, args.campaigns, rng) for theta in (0.5, 0.7, 0.85)]
    ok = all(results)  # every threshold printed, even after a miss
    peeking(0.5, min(args.campaigns, 20_000), rng)
    print(f"\nall goals met: {ok}")


if __name__ == "__main__":
    main()
