"""Several requirements, and joint ones: the false-CERTIFIED rate of simulated campaigns.

CERTIFIED needs every requirement to pass (an intersection–union test), so when some
requirement is false the probability of CERTIFIED is at most that requirement's α: at most the
largest α of the campaign (its weakest confidence), with no Σα. Each case below has two
requirements at different confidences (0.90 and 0.95) on the same rollouts, and prints the
false-CERTIFIED rate over ``--campaigns`` simulated campaigns (default 20,000) with its
two-sided 95 % Clopper–Pearson interval, for the fixed design (N = 300, decided by
``harness.verdict.decide`` on ``certification.counts_of`` of a robustness matrix, as a run does)
and the sequential one (maximum N = 300, each requirement walked by the vectorised twin of
its ``RequirementWalk``, CERTIFIED when every one reaches its certify boundary, as
``JointWalk`` decides). Goal: the upper end of the interval at most the weaker α (0.10).

The last case is the joint requirement's reason to be: two rules each failing on 5 % of the
rollouts, never on the same one, so only 90 % satisfy both. Required one at a time at 0.9, the
campaign certifies nearly always; ``rules: [a, b]`` at 0.9 is false at its threshold and
certifies at most α of the time.

Usage::

    .venv/bin/python benchmarks/joint_requirements.py [--campaigns 20000] [--seed 1]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
from scipy.stats import beta

from harness.campaign import Requirement
from harness.certification._sequential import columns_of, designs_of
from harness.certification._signing import counts_of
from harness.metrics import RobustnessMatrix
from harness.stats import Decision, fixed_power
from harness.verdict import Outcome, decide

N = 300
RULES = ("a", "b")
TRACE_IDS = tuple(f"rollout-{i:05d}" for i in range(N))
PASS = list(Decision).index(Decision.PASS)

#: (campaigns, N, 2) satisfied flags of rules a and b from a random generator.
Draw = Callable[[np.random.Generator, int], np.ndarray]


class Case(NamedTuple):
    name: str
    requirements: tuple[Requirement, ...]
    draw: Draw
    bound: float  # the rate the false-CERTIFIED interval must stay below (nan: none)
    rates: tuple[float, ...] | None = None  # each requirement's true rate, when independent


def independent(p_a: float, p_b: float) -> Draw:
    def draw(rng: np.random.Generator, campaigns: int) -> np.ndarray:
        u = rng.random((campaigns, N, 2))
        return u < np.array([p_a, p_b])

    return draw


def disjoint(fail: float) -> Draw:
    """a fails on a fraction ``fail`` of rollouts, b on another ``fail``, never both."""

    def draw(rng: np.random.Generator, campaigns: int) -> np.ndarray:
        u = rng.random((campaigns, N))
        return np.stack([u >= fail, (u < fail) | (u >= 2 * fail)], axis=2)

    return draw


def req(theta: float, confidence: float, rule: str | None = None, **joint: object) -> Requirement:
    named = joint if rule is None else {"rule": rule}
    return Requirement(**named, min_satisfaction=theta, confidence=confidence)


def fixed_certified(requirements: Sequence[Requirement], satisfied: np.ndarray) -> np.ndarray:
    """CERTIFIED per campaign, through the run's decision (``counts_of`` then ``decide``)."""
    out = np.empty(len(satisfied), dtype=bool)
    for i, sat in enumerate(satisfied):
        matrix = RobustnessMatrix(np.zeros(sat.shape), sat, TRACE_IDS, RULES)
        _, outcome = decide(requirements, counts_of(matrix, requirements), incomplete=0)
        out[i] = outcome is Outcome.CERTIFIED
    return out


def sequential_certified(requirements: Sequence[Requirement], satisfied: np.ndarray) -> np.ndarray:
    """CERTIFIED per campaign of the sequential design: every requirement reaches its certify
    boundary (the joint walk stops at the first failure, which then never certifies)."""
    certified = np.ones(len(satisfied), dtype=bool)
    columns = columns_of(requirements, RULES)
    for design, cols in zip(designs_of(requirements, N), columns, strict=True):
        _, codes = design.simulate(satisfied[:, :, cols].all(axis=2))
        certified &= codes == PASS
    return certified


def exact(design: str, requirements: Sequence[Requirement], rates: Sequence[float]) -> float:
    """P(CERTIFIED) when the requirements' outcomes are independent with these rates."""
    if design == "fixed":
        each = [
            float(fixed_power(N, r.min_satisfaction, r.confidence, p))
            for r, p in zip(requirements, rates, strict=True)
        ]
    else:
        each = [
            d.operating_point(p).p_certify
            for d, p in zip(designs_of(requirements, N), rates, strict=True)
        ]
    return float(np.prod(each))


def interval(hits: int, n: int) -> tuple[float, float]:
    lo = 0.0 if hits == 0 else float(beta.ppf(0.025, hits, n - hits + 1))
    hi = 1.0 if hits == n else float(beta.ppf(0.975, hits + 1, n - hits))
    return lo, hi


CASES = (
    Case(
        "a false at θ with the weaker confidence (0.90), b true (p 0.97, θ 0.8 at 0.95)",
        (req(0.9, 0.90, "a"), req(0.8, 0.95, "b")),
        independent(0.9, 0.97),
        0.10,
        (0.9, 0.97),
    ),
    Case(
        "a false at θ with the stronger confidence (0.95), b true (p 0.97, θ 0.8 at 0.90)",
        (req(0.9, 0.95, "a"), req(0.8, 0.90, "b")),
        independent(0.9, 0.97),
        0.10,
        (0.9, 0.97),
    ),
    Case(
        "both false at θ (a: 0.9 at 0.90, b: 0.8 at 0.95)",
        (req(0.9, 0.90, "a"), req(0.8, 0.95, "b")),
        independent(0.9, 0.8),
        0.10,
        (0.9, 0.8),
    ),
    Case(
        "disjoint failures, 5 % each: a and b one at a time at 0.9 (both true)",
        (req(0.9, 0.90, "a"), req(0.9, 0.95, "b")),
        disjoint(0.05),
        float("nan"),
    ),
    Case(
        "the same rollouts: rules [a, b] together at 0.9 at 0.90 (false at θ), a at 0.9 at 0.95",
        (req(0.9, 0.90, rules=("a", "b")), req(0.9, 0.95, "a")),
        disjoint(0.05),
        0.10,
    ),
)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--campaigns", type=int, default=20_000)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    ok = True
    for case in CASES:
        print(f"\n{case.name}")
        satisfied = case.draw(rng, args.campaigns)
        for design, certify in (("fixed", fixed_certified), ("sequential", sequential_certified)):
            t0 = time.perf_counter()
            hits = int(certify(case.requirements, satisfied).sum())
            lo, hi = interval(hits, args.campaigns)
            verdict = ""
            if case.rates is not None:
                verdict += f", exact {exact(design, case.requirements, case.rates):.4f}"
            if not np.isnan(case.bound):
                ok &= hi <= case.bound
                verdict += f" -> {'ok' if hi <= case.bound else 'FAIL'} (≤ {case.bound})"
            print(
                f"  {design:10} CERTIFIED {hits / args.campaigns:.4f} (95 % CI {lo:.4f}–{hi:.4f}) "
                f"of {args.campaigns:,}{verdict}  [{time.perf_counter() - t0:.1f} s]"
            )
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
