"""The sequential design: false-CERTIFIED ≤ α on 100,000+ simulated campaigns, exact OC, walks."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import beta

from harness.stats import (
    Decision,
    JointWalk,
    RequirementWalk,
    SequentialDesign,
    anytime_lower_bound,
    fixed_n,
    sequential_n,
)

CAMPAIGNS = 100_000


def simulate_joint(
    designs: tuple[SequentialDesign, ...], outcomes: tuple[np.ndarray, ...]
) -> tuple[np.ndarray, np.ndarray]:
    """Stopping time and CERTIFIED flag of simulated campaigns with several requirements.

    The campaign is certified exactly when every requirement, walked alone, reaches its
    certify boundary; it stops at the first failure, or at the last requirement to pass.
    """
    times, codes = zip(
        *(d.simulate(o) for d, o in zip(designs, outcomes, strict=True)), strict=True
    )
    t = np.stack(times)
    passed = np.stack(codes) == list(Decision).index(Decision.PASS)
    certified = passed.all(axis=0)
    fail_time = np.where(passed, np.iinfo(np.int64).max, t).min(axis=0)
    return np.where(certified, t.max(axis=0), fail_time), certified


def walk(design: SequentialDesign, outcomes: list[bool | None]) -> RequirementWalk:
    """The requirement walked along ``outcomes`` (until it is settled)."""
    w = RequirementWalk(design)
    for x in outcomes:
        w.push(x)
    return w


def upper_99(hits: int, n: int) -> float:
    """One-sided 99 % Clopper–Pearson upper bound of a simulated rate."""
    return 1.0 if hits == n else float(beta.ppf(0.99, hits + 1, n - hits))


@pytest.mark.parametrize(("theta", "max_n"), [(0.5, 300), (0.9, 400)])
def test_false_certified_at_the_threshold_stays_below_alpha(theta: float, max_n: int) -> None:
    design = SequentialDesign(theta, 0.95, max_n)
    rng = np.random.default_rng(2026)
    outcomes = rng.random((CAMPAIGNS, max_n)) < theta  # true rate exactly θ: H0 holds
    _, codes = design.simulate(outcomes)
    hits = int((codes == 1).sum())
    assert upper_99(hits, CAMPAIGNS) <= 0.05
    # the simulation and the exact dynamic programme agree (99.9 % band of the simulation)
    exact = design.operating_point(theta).p_certify
    sd = np.sqrt(exact * (1 - exact) / CAMPAIGNS)
    assert abs(hits / CAMPAIGNS - exact) < 3.3 * sd


def test_the_intersection_of_two_requirements_keeps_the_level() -> None:
    """One requirement at its threshold, one far above: CERTIFIED still at most α."""
    rng = np.random.default_rng(7)
    designs = (SequentialDesign(0.7, 0.95, 250), SequentialDesign(0.5, 0.9, 250))
    outcomes = (rng.random((CAMPAIGNS, 250)) < 0.7, rng.random((CAMPAIGNS, 250)) < 0.95)
    stop, certified = simulate_joint(designs, outcomes)
    assert upper_99(int(certified.sum()), CAMPAIGNS) <= 0.05
    assert (stop <= 250).all()
    assert (stop >= 1).all()


def test_peeking_after_every_rollout_cannot_raise_the_error() -> None:
    """Optional stopping: certify at the first crossing of any of the 2,000 looks."""
    design = SequentialDesign(0.8, 0.95, 2000)
    exact = design.operating_point(0.8).p_certify
    assert exact <= 0.05


@pytest.mark.parametrize("rate", [0.1, 0.3, 0.7, 0.9])
def test_clear_cases_take_at_most_half_the_fixed_n_of_the_same_power(rate: float) -> None:
    theta, expected, power = 0.5, 0.6, 0.8
    fixed = fixed_n(theta, 0.95, expected, power).n
    plan = sequential_n(theta, 0.95, expected, power)
    assert plan.at_expected.p_certify >= power
    design = SequentialDesign(theta, 0.95, plan.max_rollouts)
    assert design.operating_point(rate).mean_n <= fixed / 2


def test_the_vectorised_simulation_settles_like_the_walk() -> None:
    rng = np.random.default_rng(3)
    design = SequentialDesign(0.6, 0.9, 80)
    outcomes = rng.random((300, 80)) < 0.62
    times, codes = design.simulate(outcomes)
    for row, t, code in zip(outcomes, times, codes, strict=True):
        walked = walk(design, [bool(x) for x in row])
        assert walked.settled_n == t
        assert int(code) == list(Decision).index(walked.settled)


def test_an_incomplete_rollout_counts_against_both_decisions() -> None:
    design = SequentialDesign(0.5, 0.95, 100)
    assert walk(design, [True] * 7).settled is Decision.PASS
    gap = walk(design, [True, None, True, True, True, True, True])
    assert gap.settled is Decision.CONTINUE  # the gap is a failure on the certify side
    assert walk(design, [False] * 7).settled is Decision.FAIL
    fail_gap = walk(design, [False, None, False, False, False, False, False])
    assert fail_gap.settled is Decision.CONTINUE  # ... and a pass on the fail side


def test_the_joint_walk_stops_at_the_first_failure() -> None:
    designs = (SequentialDesign(0.5, 0.95, 100), SequentialDesign(0.5, 0.95, 100))
    joint = JointWalk(designs)
    while not joint.push([True, False]):
        pass
    assert joint.walks[1].settled is Decision.FAIL
    assert joint.n == joint.walks[1].settled_n
    assert "fail" in joint.reason


def test_the_maximum_n_ends_an_undecided_requirement() -> None:
    design = SequentialDesign(0.5, 0.95, 20)
    walked = walk(design, [True, False] * 10)
    assert walked.settled in (Decision.FUTILE, Decision.EXHAUSTED)
    assert walked.settled_n <= 20


def test_the_anytime_lower_bound_is_below_the_fixed_design_bound_and_certifies_consistently() -> (
    None
):
    from harness.metrics import clopper_pearson_lower

    for k, n in [(90, 100), (30, 40), (299, 299)]:
        low = anytime_lower_bound(k, n, 0.95, (1.0, 1.0))
        assert 0.0 < low < clopper_pearson_lower(k, n, 0.95)
        design = SequentialDesign(low - 1e-6, 0.95, n)
        assert design.log_e(k, n)[0] >= design.log_boundary


def lower_99(hits: int, n: int) -> float:
    """One-sided 99 % Clopper–Pearson lower bound of a simulated rate."""
    return 0.0 if hits == 0 else float(beta.ppf(0.01, hits, n - hits + 1))


def test_a_fixed_order_breaks_the_sequential_bound_that_iid_draws_keep() -> None:
    # Why `design: sequential` needs `strategy: random` (harness.campaign refuses the others):
    # with rollout i on cell i mod 20 of a grid whose first 10 cells pass and last 10 fail, a
    # rate of exactly θ = 0.5 certifies after 7 rollouts; cells passing at 0.95 / 0.05 certify
    # falsely far above α, while the same population drawn i.i.d. stays within α.
    from harness.campaign import Sampling, Strategy, Uniform, plan_rollouts
    from harness.campaign._sampling import _sobol_points

    design = SequentialDesign(0.5, 0.95, 400)
    cells = np.arange(400) % 20
    times, codes = design.simulate((cells < 10)[None, :])
    assert (int(times[0]), int(codes[0])) == (7, 1)
    rng = np.random.default_rng(7)
    rates = np.where(np.arange(20) < 10, 0.95, 0.05)
    n = 4000
    _, in_grid_order = design.simulate(rng.random((n, 400)) < rates[cells][None, :])
    _, iid = design.simulate(rng.random((n, 400)) < rates[rng.integers(0, 20, (n, 400))])
    assert lower_99(int((in_grid_order == 1).sum()), n) > 0.6
    assert upper_99(int((iid == 1).sum()), n) <= 0.05
    # Scrambled Sobol points (the product's plan: its points, without building 400 rollout
    # seeds per campaign) against 16 stripes of measure θ.
    m = 1500

    def sobol(seed: int) -> Sampling:
        vary = {"u": Uniform(uniform=(0.0, 1.0))}
        return Sampling(rollouts=400, seed=seed, strategy=Strategy.SOBOL, vary=vary)

    first = [float(r.params["u"]) for r in plan_rollouts(sobol(0))]  # type: ignore[arg-type]
    assert np.concatenate(_sobol_points(sobol(0), ["u"])).tolist() == first
    u = np.array([np.concatenate(_sobol_points(sobol(c), ["u"])) for c in range(m)])
    _, sobol = design.simulate((u * 16) % 1.0 < 0.5)
    hits = int((sobol == 1).sum())
    assert hits / m > 0.05, hits


@pytest.mark.parametrize(
    ("threshold", "confidence", "max_rollouts", "prior"),
    [
        (0.5, 0.95, 60, (1.0, 1.0)),
        (0.9, 0.95, 400, (1.0, 1.0)),
        (0.99, 0.99, 400, (1.0, 1.0)),
        (0.3, 0.8, 150, (2.0, 0.5)),
        (0.97, 0.9, 300, (0.5, 3.0)),
    ],
)
def test_the_boundaries_give_the_decisions_the_e_processes_give_on_the_whole_lattice(
    threshold: float, confidence: float, max_rollouts: int, prior: tuple[float, float]
) -> None:
    """The codes read from the two threshold boundaries equal the codes from comparing M⁺,
    M⁻ and the best reachable M⁺ with 1/α at every (k, n)."""
    design = SequentialDesign(threshold, confidence, max_rollouts, *prior)
    bound, big_n = design.log_boundary, max_rollouts
    for n in range(1, big_n + 1):
        k = np.arange(n + 1)
        up, down = design.log_e(k, n)
        best, _ = design.log_e(k + big_n - n, big_n)
        direct = np.zeros(n + 1, dtype=np.int8)
        direct[best < bound] = 3
        direct[down >= bound] = 2
        direct[up >= bound] = 1
        if n == big_n:
            direct[direct == 0] = 4
        assert design.codes(k, n).tolist() == direct.tolist(), n
