"""A policy that crashes on its failing scenarios: counted as incomplete, or as its failures.

Issue 23 item 4: at θ = 0.99, 95 %, N = 299 and a true rate p = 0.985 (below θ: every
CERTIFIED is false), a policy that raises (or hangs past its deadline) on each scenario it would
fail turned those rollouts into *incomplete* ones. One run was then CERTIFIED 1.1 % of the time,
NOT_CERTIFIED never and INCONCLUSIVE otherwise, and re-running the INCONCLUSIVE runs with new
seeds certified it with probability 1 after about 92 runs. Today such a rollout is
``POLICY_FAILED``: in n, never in k, exactly like a rollout that violates the rules.

Every simulated run goes through ``harness.verdict.decide`` (the run's own decision), tabulated
over the k passes of a run (the outcome depends on k alone). Strategy: re-run with a new seed
while the outcome is INCONCLUSIVE, up to ``--runs`` runs. Without the run registry; with it, a
second run of the same claim cannot certify (``certification.runs: 1``), which only lowers the
"policy failed" column further. Rates over ``--campaigns`` campaigns, each with its two-sided
95 % Clopper-Pearson interval.

Usage::

    .venv/bin/python benchmarks/policy_failures.py [--campaigns 20000] [--runs 400] [--seed 1]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.stats import beta

from harness.campaign import Requirement
from harness.verdict import Outcome, decide

THETA, CONFIDENCE, N, P = 0.99, 0.95, 299, 0.985


def interval(hits: int, n: int) -> tuple[float, float]:
    lo = 0.0 if hits == 0 else float(beta.ppf(0.025, hits, n - hits + 1))
    hi = 1.0 if hits == n else float(beta.ppf(0.975, hits + 1, n - hits))
    return lo, hi


def outcome_table(policy_failed: bool) -> list[Outcome]:
    """The outcome of one run with k passes, k = 0..N, the N − k failing rollouts counted as
    incomplete (``policy_failed`` false) or as the policy's failures."""
    req = Requirement(rule="safe", min_satisfaction=THETA, confidence=CONFIDENCE)
    table = []
    for k in range(N + 1):
        if policy_failed:
            _, outcome = decide([req], {"safe": (k, N)}, incomplete=0)
        else:
            _, outcome = decide([req], {"safe": (k, k)}, incomplete=N - k)
        table.append(outcome)
    return table


def simulate(policy_failed: bool, campaigns: int, runs: int, rng: np.random.Generator) -> dict:
    table = outcome_table(policy_failed)
    passes = rng.binomial(N, P, size=(campaigns, runs))
    outcomes = np.vectorize(lambda k: table[k].value)(passes)
    first = outcomes[:, 0]
    certified_ever = np.zeros(campaigns, dtype=bool)
    runs_taken = np.full(campaigns, runs)
    for c in range(campaigns):
        for r in range(runs):
            if outcomes[c, r] != Outcome.INCONCLUSIVE.value:
                certified_ever[c] = outcomes[c, r] == Outcome.CERTIFIED.value
                runs_taken[c] = r + 1
                break
    return {
        "one run": {o.value: int((first == o.value).sum()) for o in Outcome},
        "certified after re-running INCONCLUSIVE": int(certified_ever.sum()),
        "mean runs": float(runs_taken.mean()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--campaigns", type=int, default=20_000)
    parser.add_argument("--runs", type=int, default=400)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    t0 = time.perf_counter()
    print(f"theta {THETA}, confidence {CONFIDENCE}, N {N}, true rate {P} (every CERTIFIED false)")
    print(f"{args.campaigns} campaigns, re-running INCONCLUSIVE runs up to {args.runs} runs\n")
    for policy_failed, label in ((False, "incomplete (before)"), (True, "policy failed (now)")):
        got = simulate(policy_failed, args.campaigns, args.runs, np.random.default_rng(args.seed))
        print(f"failing rollouts counted as {label}:")
        for outcome, hits in got["one run"].items():
            lo, hi = interval(hits, args.campaigns)
            print(f"  one run {outcome:<14} {hits / args.campaigns:.4f} ({lo:.4f}-{hi:.4f})")
        hits = got["certified after re-running INCONCLUSIVE"]
        lo, hi = interval(hits, args.campaigns)
        print(
            f"  certified after re-running INCONCLUSIVE runs: {hits / args.campaigns:.4f} "
            f"({lo:.4f}-{hi:.4f}), {got['mean runs']:.1f} runs on average"
        )
    print(f"\n({time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
