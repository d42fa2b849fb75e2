"""False CERTIFIED rates of re-running and aborting, without and with the run registry.

A policy whose true rate is exactly the threshold (θ = p = 0.5, 95 % confidence, N = 325) is
certified falsely with probability at most α = 5 % by one run. Two ways of driving runs break
that when nothing counts them:

- **re-run with a new seed after each non-certified run**, up to 2, 10 or 20 runs (sequential
  design, each run to its end; and 20 runs of the fixed design);
- **Ctrl-C any run not certified by rollout 50 and restart** with a new seed, up to 20 tries
  (sequential design: a run that certifies early stops there).

Every simulated run goes through the run's own decision path: ``harness.verdict.decide`` of the
campaign's judged requirements (``judged_requirements``: confidence ``1 − α / R``), or for the
sequential design the design ``harness.certification.designs_of`` builds from them (its
vectorised walk, ``SequentialDesign.simulate``); then, with the registry, the statement's
registry block that ``registry_record`` builds from a chain of that many registrations and
``hold_for_spent_error`` (a run may certify only while the claim's error is unspent). Fixed-
design outcomes are tabulated over k = 0..N per run index (the same function, called once per
k). Each strategy is simulated over ``--campaigns`` campaigns (default 20,000; the fixed
design's ten times as many, as one fixed run certifies falsely at 0.048, close to α); every
rate is printed with its two-sided 95 % Clopper–Pearson interval. Goal: with the registry, the upper
end of every interval ≤ α.

Usage::

    .venv/bin/python benchmarks/rerun_level.py [--campaigns 20000] [--seed 1]
"""

from __future__ import annotations

import argparse
import functools
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.stats import beta

from harness.campaign import Campaign, parse_campaign
from harness.certification._sequential import designs_of  # the run's own designs
from harness.stats import SequentialDesign
from harness.verdict import (
    Chain,
    ChainLine,
    Outcome,
    Registration,
    RequirementResult,
    RequirementStatus,
    decide,
    hold_for_spent_error,
    judged_requirements,
    registry_record,
)

THETA = 0.5
CONFIDENCE = 0.95
ALPHA = 1 - CONFIDENCE
N = 325
ABORT_AT = 50

CAMPAIGN = """\
schema: 1
name: rerun
policy: {{kind: torchscript, path: policy.pt}}
scenario: {{backend: pybullet/turtlebot3-nav, params: {{}}}}
sampling: {{rollouts: {n}, seed: 1, design: {design}}}
specs: {{file: rules.yaml}}
requirements:
  - {{rule: safe, min_satisfaction: {theta}, confidence: {confidence}}}
certification: {{runs: {runs}}}
"""


def campaign(design: str = "fixed", runs: int = 1) -> Campaign:
    text = CAMPAIGN.format(n=N, design=design, theta=THETA, confidence=CONFIDENCE, runs=runs)
    return parse_campaign(text, source=Path("/nonexistent/rerun.yaml"))


def registered(c: Campaign, runs: int) -> Chain:
    """A registry chain holding ``runs`` registrations of the claim, each of a new seed."""
    r = c.certification.runs
    alpha = {req.rule: (1 - req.confidence) / r for req in c.requirements}
    lines = tuple(
        ChainLine(
            i + 1,
            f"{i:064x}",
            {
                "kind": "register",
                "run": f"run{i}",
                "claim": "0" * 64,
                "experiment": f"{i + 1:064x}",  # a new seed each time: a new experiment
                "repeatable": True,
                "alpha": alpha,
                "registered_at": "2026-12-25T00:00:00Z",
            },
            b"",
        )
        for i in range(runs)
    )
    return Chain(Path("registry"), "rover-harness/run-registry", lines, (), runs)


def may_certify(c: Campaign, try_index: int) -> bool:
    """Whether a passing run that is the ``try_index``-th registration (0-based) of its claim
    is CERTIFIED under the registry's rule."""
    chain = registered(c, try_index + 1)
    record = registry_record(
        chain, Registration(f"run{try_index}", chain.lines[-1], chain.path, True), c
    )
    (req,) = judged_requirements(c)
    passed = RequirementResult(
        rule=req.rule,
        threshold=req.min_satisfaction,
        confidence=req.confidence,
        k=N,
        n=N,
        lower_bound=1.0,
        passed=True,
        status=RequirementStatus.PASSED,
    )
    return hold_for_spent_error([passed], record, 0)[1] is Outcome.CERTIFIED


def certified_by_k(c: Campaign) -> np.ndarray:
    """``certified[k]``: the fixed design's decision for k passes of N (``decide``)."""
    reqs = judged_requirements(c)
    return np.array(
        [decide(reqs, {"safe": (k, N)}, incomplete=0)[1] is Outcome.CERTIFIED for k in range(N + 1)]
    )


@functools.cache
def sequential_design(runs: int = 1) -> SequentialDesign:
    """The design a sequential run of the campaign walks (``designs_of``), made once."""
    (design,) = designs_of(judged_requirements(campaign("sequential", runs)), N)
    return design


def interval(hits: int, n: int) -> tuple[float, float]:
    lo = 0.0 if hits == 0 else float(beta.ppf(0.025, hits, n - hits + 1))
    hi = 1.0 if hits == n else float(beta.ppf(0.975, hits + 1, n - hits))
    return lo, hi


@dataclass(frozen=True)
class Rate:
    strategy: str
    registry: bool
    hits: int
    campaigns: int

    @property
    def rate(self) -> float:
        return self.hits / self.campaigns

    def line(self) -> str:
        lo, hi = interval(self.hits, self.campaigns)
        mode = "with the registry" if self.registry else "today (no registry)"
        return (
            f"  {self.strategy:66} {mode:21} false CERTIFIED {self.rate:.4f} "
            f"(95 % CI {lo:.4f}–{hi:.4f})"
        )


def rerun_until_certified(
    runs: int,
    campaigns: int,
    rng: np.random.Generator,
    *,
    registry: bool,
    split: int = 1,
    design: str = "sequential",
) -> Rate:
    """A new seed after each run that did not certify, up to ``runs`` runs; each run runs to
    its end (sequential: until the design settles it; fixed: all N rollouts)."""
    c = campaign(design, split)
    allowed = np.array([may_certify(c, i) if registry else True for i in range(runs)])
    if design == "fixed":
        k = rng.binomial(N, THETA, size=(campaigns, runs))
        certified = certified_by_k(c)[k]
    else:
        walk = sequential_design(split)
        certified = np.stack(
            [walk.simulate(rng.random((campaigns, N)) < THETA)[1] == 1 for _ in range(runs)],
            axis=1,
        )
    certified &= allowed[None, :]
    name = f"{design}: re-run after each non-certified run, {runs} runs" + (
        f" (runs: {split})" if split > 1 else ""
    )
    return Rate(name, registry, int(certified.any(axis=1).sum()), campaigns)


def abort_and_restart(
    tries: int, campaigns: int, rng: np.random.Generator, *, registry: bool
) -> Rate:
    """Ctrl-C every run not certified by rollout ``ABORT_AT`` and start a new one (sequential
    design), up to ``tries`` tries; an aborted run stays registered."""
    c = campaign("sequential")
    design = sequential_design()
    allowed = [may_certify(c, i) if registry else True for i in range(tries)]
    hit = np.zeros(campaigns, dtype=bool)
    for i in range(tries):
        outcomes = rng.random((campaigns, N)) < THETA
        times, codes = design.simulate(outcomes)
        early = (codes == 1) & (times <= ABORT_AT)
        hit |= early & allowed[i]
    name = f"sequential: Ctrl-C if not certified by rollout {ABORT_AT}, {tries} tries"
    return Rate(name, registry, int(hit.sum()), campaigns)


def all_rates(campaigns: int, seed: int, *, fixed: bool = True) -> list[Rate]:
    """Every strategy, today and with the registry (``fixed``: the fixed design's too)."""
    rng = np.random.default_rng(seed)
    rates = [rerun_until_certified(1, campaigns, rng, registry=False)]
    for runs in (2, 10, 20):
        for registry in (False, True):
            rates.append(rerun_until_certified(runs, campaigns, rng, registry=registry))
    rates.append(rerun_until_certified(20, campaigns, rng, registry=True, split=20))
    for registry in (False, True):
        rates.append(abort_and_restart(20, campaigns, rng, registry=registry))
    if fixed:  # 10x the campaigns: one fixed run is at 0.048, close to α (table look-ups: cheap)
        for registry in (False, True):
            rates.append(
                rerun_until_certified(20, 10 * campaigns, rng, registry=registry, design="fixed")
            )
    return rates


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--campaigns", type=int, default=20_000)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    t0 = time.perf_counter()
    print(
        f"θ = p = {THETA}, N = {N}, confidence {CONFIDENCE:.0%} (α = {ALPHA:.2f}), "
        f"{args.campaigns:,} simulated campaigns per strategy"
    )
    rates = all_rates(args.campaigns, args.seed)
    for r in rates:
        print(r.line())
    ok = all(holds(r) for r in rates if r.registry)
    one_run = fixed_one_run_rate()
    print(
        f"fixed design: one run certifies falsely with probability {one_run:.4f} exactly "
        "(the binomial tail at the critical k): with the registry, 20 runs certify falsely as "
        "often as the first alone"
    )
    print(
        f"with the registry every rate's upper 95 % bound ≤ α: "
        f"{'yes' if ok else 'NO'} ({time.perf_counter() - t0:.1f} s)"
    )
    return 0 if ok else 1


def fixed_one_run_rate() -> float:
    """The exact false CERTIFIED probability of one fixed-design run at p = θ."""
    from scipy.stats import binom

    certified = certified_by_k(campaign("fixed"))
    critical = int(np.argmax(certified))
    return float(binom.sf(critical - 1, N, THETA))


def holds(rate: Rate) -> bool:
    """A registry rate keeps the level: the upper end of its 95 % interval is at most α."""
    return interval(rate.hits, rate.campaigns)[1] <= ALPHA


if __name__ == "__main__":
    raise SystemExit(main())
