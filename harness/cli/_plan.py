"""``rover-harness plan``: how many rollouts a certification needs, fixed-N and sequential.

``plan --threshold θ --confidence c [--expected p] [--power π]`` sizes a design; ``plan
CAMPAIGN`` does it per requirement of a campaign file and says what the campaign's own N gives.
Exact binomial arithmetic throughout (``harness.stats``), no simulation. Exit status 0, or 2 for
bad input.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from harness.cli._options import add_set_option
from harness.errors import CampaignError


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "plan",
        help="sample sizes: fixed N (exact binomial) and the sequential design's N",
        description=(
            "How many rollouts a requirement needs: the fixed design's N (exact binomial, "
            "including the zero-failure N) and the sequential design's maximum, expected and "
            "95th-percentile N. Give a campaign file, or --threshold and --confidence."
        ),
    )
    p.add_argument(
        "campaign",
        metavar="CAMPAIGN",
        type=Path,
        nargs="?",
        help="campaign file (campaigns/*.yaml)",
    )
    p.add_argument("--threshold", type=float, default=None, help="rate to demonstrate, θ")
    p.add_argument("--confidence", type=float, default=None, help="one-sided confidence")
    p.add_argument(
        "--expected", type=float, default=None, help="the rate the policy is expected to have"
    )
    p.add_argument("--power", type=float, default=0.8, help="P(certify) wanted at --expected")
    add_set_option(p)
    p.set_defaults(handler=_handle)


def _probability(value: float | None, what: str, *, open_top: bool = True) -> None:
    if value is None:
        return
    if not (0.0 < value < 1.0 or (not open_top and value == 1.0)):
        top = "< 1" if open_top else "<= 1"
        raise CampaignError(f"{what}: expected a number > 0 and {top}, found {value}")


def _handle(args: argparse.Namespace) -> int:
    _probability(args.threshold, "--threshold")
    _probability(args.confidence, "--confidence")
    _probability(args.expected, "--expected", open_top=False)
    _probability(args.power, "--power")
    if args.expected is not None and args.threshold is not None and args.expected <= args.threshold:
        raise CampaignError(
            f"--expected {args.expected} must be above --threshold {args.threshold}: no design "
            "has power at or below the threshold"
        )
    if args.campaign is None:
        if args.threshold is None or args.confidence is None:
            raise CampaignError("plan: give a campaign file, or both --threshold and --confidence")
        if args.overrides:
            raise CampaignError("plan: --set changes a campaign file; none was given")
        from harness.campaign import MIN_CONFIDENCE

        if args.confidence < MIN_CONFIDENCE:
            raise CampaignError(
                f"--confidence {args.confidence:g}: a claim below {MIN_CONFIDENCE} confidence "
                "is one a campaign refuses (it needs allow_weak_claims: true); plan it from a "
                "campaign file that says so"
            )
        _requirement(args.threshold, args.confidence, args.expected, args.power, None, None)
        return 0
    if args.threshold is not None or args.confidence is not None:
        raise CampaignError("plan: --threshold/--confidence size a design without a campaign file")
    from harness.campaign import load_campaign

    campaign = load_campaign(args.campaign, overrides=tuple(args.overrides))
    s = campaign.sampling
    print(f"campaign {campaign.name}: {s.design.value} design, {s.rollouts} rollouts")
    for req in campaign.requirements:
        print(f"\nrequirement {req.name}" + (" (rules together)" if req.joint else ""))
        expected = args.expected
        if expected is not None and expected <= req.min_satisfaction:
            print(f"  --expected {expected} is not above its threshold: no power")
            expected = None
        _requirement(
            req.min_satisfaction, req.confidence, expected, args.power, s.rollouts, s.design
        )
    return 0


def _requirement(
    theta: float,
    confidence: float,
    expected: float | None,
    power: float,
    campaign_n: int | None,
    design: Any,
) -> None:
    from harness.stats import (
        SequentialDesign,
        critical_passes,
        fixed_power,
        zero_failure_n,
    )

    zero = zero_failure_n(theta, confidence)
    print(f"  threshold {theta:g} at {confidence:.4g} confidence")
    print(f"  fixed N: at least {zero} rollouts (zero-failure N: all must pass)")
    if expected is not None:
        fixed = _fixed_lines(theta, confidence, expected, power)
        _sequential_lines(theta, confidence, expected, power, fixed)
    first = SequentialDesign(theta, confidence, max(4 * zero, 64)).first_pass
    print(f"  sequential: at least {first} rollouts (all passing) to certify")
    if campaign_n is None:
        return
    from harness.campaign import Design

    if design is Design.FIXED:
        c = int(critical_passes(campaign_n, theta, confidence))
        if c > campaign_n:
            print(
                f"  this campaign's N = {campaign_n} can NEVER pass: `run` refuses it; "
                f"it needs at least {zero}"
            )
            return
        print(f"  this campaign's N = {campaign_n}: certifies with >= {c} passes")
        if expected is not None:
            got = float(fixed_power(campaign_n, theta, confidence, expected))
            print(f"  its power at rate {expected:g}: {got:.3f}")
        return
    seq_design = SequentialDesign(theta, confidence, campaign_n)
    if seq_design.first_pass is None:
        print(
            f"  this campaign's maximum N = {campaign_n} can NEVER pass: `run` refuses it; "
            f"it needs at least {first}"
        )
        return
    for rate in dict.fromkeys(r for r in (expected, theta, 1.0) if r is not None):
        point = seq_design.operating_point(rate)
        print(
            f"  this campaign's maximum N = {campaign_n} at rate {rate:g}: P(certify) "
            f"{point.p_certify:.4f}, mean N {point.mean_n:.1f}, 95th percentile "
            f"{point.quantile_n}"
        )


def _fixed_lines(theta: float, confidence: float, expected: float, power: float) -> int | None:
    """Print the fixed N for the power and where its power dips; return it (``None``: none)."""
    from harness.stats import fixed_n, power_dips

    try:
        plan = fixed_n(theta, confidence, expected, power)
    except ValueError as err:  # no N within the planner's limit reaches the power
        print(f"  fixed N for power {power:g} at rate {expected:g}: none ({err})")
        return None
    print(
        f"  fixed N for power {power:g} at rate {expected:g}: {plan.n} "
        f"(certifies with >= {plan.critical} passes; power {plan.power:.3f})"
    )
    dips = power_dips(theta, confidence, expected, power, first=plan.n)
    if dips.dips:
        assert dips.lowest is not None
        print(
            f"  its power dips below {power:g} again at {len(dips.dips)} larger N "
            f"({dips.dips[0]} to {dips.dips[-1]}, down to {dips.lowest:.4g}): from "
            f"N = {dips.stable} it stays >= {power:g} (checked to N = {dips.checked_to})"
        )
    else:
        print(
            f"  from N = {plan.n} its power stays >= {power:g} (checked to N = {dips.checked_to})"
        )
    return plan.n


def _sequential_lines(
    theta: float, confidence: float, expected: float, power: float, fixed: int | None
) -> None:
    """Print the sequential design for the power, and whether it beats the fixed N."""
    from harness.stats import sequential_n

    try:
        seq = sequential_n(theta, confidence, expected, power)
    except ValueError as err:  # no maximum N within the planner's limit reaches the power
        print(f"  sequential for power {power:g} at rate {expected:g}: none ({err})")
        return
    at = seq.at_expected
    print(
        f"  sequential for power {power:g} at rate {expected:g}: maximum N {seq.max_rollouts}"
        f"; at {expected:g} it stops after {at.mean_n:.1f} rollouts on average, "
        f"95th percentile {at.quantile_n} (power {at.p_certify:.3f})"
    )
    if fixed is not None and at.mean_n > fixed:
        print(
            f"  at rate {expected:g} the sequential design needs MORE rollouts on average "
            f"({at.mean_n:.1f}) than the fixed N ({fixed})"
        )
    th = seq.at_threshold
    print(
        f"  sequential at rate = threshold: mean N {th.mean_n:.1f}, 95th percentile "
        f"{th.quantile_n}, P(certify) {th.p_certify:.4f} <= {1 - confidence:.4g}"
    )
