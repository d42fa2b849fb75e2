"""``rover-harness plan``: how many rollouts a certification needs, fixed-N and sequential.

``plan --threshold θ --confidence c [--expected p] [--power π]`` sizes a design; ``plan
CAMPAIGN`` does it per requirement of a campaign file and says what the campaign's own N gives.
Exact binomial arithmetic throughout (``harness.stats``), no simulation. Exit status 0, or 2 for
bad input.

The plan is computed once, as plain values (one dict per requirement, :func:`_requirement`), and
printed from them: as text, or as the ``--json`` document (``docs/json-output.md``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from harness.cli._options import add_set_option
from harness.cli._output import add_json_option, print_json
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
    add_json_option(p, "the plan")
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
        planned = _requirement(args.threshold, args.confidence, args.expected, args.power)
        return _finish(args, None, [planned])
    if args.threshold is not None or args.confidence is not None:
        raise CampaignError("plan: --threshold/--confidence size a design without a campaign file")
    from harness.campaign import load_campaign
    from harness.verdict import judged_requirements

    campaign = load_campaign(args.campaign, overrides=tuple(args.overrides))
    s = campaign.sampling
    about = {
        "name": campaign.name,
        "path": str(args.campaign),
        "design": s.design.value,
        "rollouts": s.rollouts,
        "runs": campaign.certification.runs,
    }
    requirements = []
    for req in judged_requirements(campaign):  # at each run's share of the error, as run does
        expected = args.expected
        if expected is not None and expected <= req.min_satisfaction:
            expected = None  # no design has power at or below the threshold
        planned = _requirement(req.min_satisfaction, req.confidence, expected, args.power)
        planned.update(name=req.name, joint=req.joint)
        planned["campaign"] = _campaign_n(planned, s.rollouts, s.design)
        requirements.append(planned)
    return _finish(args, about, requirements)


def _finish(
    args: argparse.Namespace, campaign: dict[str, Any] | None, requirements: list[dict[str, Any]]
) -> int:
    """Print the plan from its values, as text or as the ``--json`` document (its notes on
    stderr); exit status 0."""
    if args.json:
        for req in requirements:
            if note := _no_power(args.expected, req):
                print(f"requirement {req['name']}: {note}", file=sys.stderr)
        doc = {
            "campaign": campaign,
            "expected": args.expected,
            "power": args.power,
            "requirements": requirements,
        }
        return print_json("plan", doc, 0)
    if campaign is not None:
        runs = campaign["runs"]
        print(
            f"campaign {campaign['name']}: {campaign['design']} design, "
            f"{campaign['rollouts']} rollouts"
            + (
                f"; certification.runs {runs}: each run is judged at 1 − α / {runs}"
                if runs > 1
                else ""
            )
        )
    for req in requirements:
        if campaign is not None:
            print(f"\nrequirement {req['name']}" + (" (rules together)" if req["joint"] else ""))
            if note := _no_power(args.expected, req):
                print(f"  {note}")
        _print_requirement(req, args.power, None if campaign is None else campaign["design"])
    return 0


def _no_power(expected: float | None, req: dict[str, Any]) -> str | None:
    """The note for a requirement whose threshold ``--expected`` is not above (it is planned
    without an expected rate), else ``None``."""
    if expected is None or req["expected"] is not None:
        return None
    return f"--expected {expected} is not above its threshold: no power"


def _requirement(
    theta: float, confidence: float, expected: float | None, power: float
) -> dict[str, Any]:
    """One requirement's plan: the zero-failure N, the fixed and sequential designs for the
    power at ``expected`` (``None`` without an expected rate), and the fewest rollouts a
    sequential design certifies with. ``name``, ``joint`` and ``campaign`` are the caller's
    (``None``/``False`` without a campaign file)."""
    from harness.stats import SequentialDesign, zero_failure_n

    zero = zero_failure_n(theta, confidence)
    fixed = sequential = None
    if expected is not None:
        fixed = _fixed(theta, confidence, expected, power)
        sequential = _sequential(theta, confidence, expected, power)
    return {
        "name": None,
        "joint": False,
        "threshold": theta,
        "confidence": confidence,
        "expected": expected,
        "zero_failure_n": zero,
        "fixed": fixed,
        "sequential": sequential,
        "first_pass": SequentialDesign(theta, confidence, max(4 * zero, 64)).first_pass,
        "campaign": None,
    }


def _fixed(theta: float, confidence: float, expected: float, power: float) -> dict[str, Any]:
    """The fixed N for the power and where its power dips below it again (``n`` ``None`` and a
    ``reason`` when no N within the planner's limit reaches the power)."""
    from harness.stats import fixed_n, power_dips

    try:
        plan = fixed_n(theta, confidence, expected, power)
    except ValueError as err:  # no N within the planner's limit reaches the power
        return {"n": None, "critical": None, "power": None, "dips": None, "reason": str(err)}
    dips = power_dips(theta, confidence, expected, power, first=plan.n)
    return {
        "n": plan.n,
        "critical": plan.critical,
        "power": plan.power,
        "dips": dips._asdict(),
        "reason": None,
    }


def _sequential(theta: float, confidence: float, expected: float, power: float) -> dict[str, Any]:
    """The sequential design for the power: its maximum N and its operating points at the
    expected rate and at the threshold (all ``None`` and a ``reason`` when none reaches it)."""
    from harness.stats import sequential_n

    try:
        seq = sequential_n(theta, confidence, expected, power)
    except ValueError as err:  # no maximum N within the planner's limit reaches the power
        none = {"max_rollouts": None, "at_expected": None, "at_threshold": None}
        return {**none, "reason": str(err)}
    return {
        "max_rollouts": seq.max_rollouts,
        "at_expected": seq.at_expected._asdict(),
        "at_threshold": seq.at_threshold._asdict(),
        "reason": None,
    }


def _campaign_n(planned: dict[str, Any], n: int, design: Any) -> dict[str, Any]:
    """What the campaign's own N gives the requirement ``planned``: whether it can pass at all;
    for a fixed design the passes it needs (``critical``) and its ``power`` at the expected
    rate; for a sequential one its operating points at the expected rate, the threshold and 1."""
    from harness.campaign import Design
    from harness.stats import SequentialDesign, critical_passes, fixed_power

    theta, confidence, expected = planned["threshold"], planned["confidence"], planned["expected"]
    out: dict[str, Any] = {"rollouts": n, "can_pass": False, "critical": None, "power": None}
    out["operating_points"] = None
    if design is Design.FIXED:
        c = int(critical_passes(n, theta, confidence))
        if c <= n:
            out.update(can_pass=True, critical=c)
            if expected is not None:
                out["power"] = float(fixed_power(n, theta, confidence, expected))
        return out
    seq_design = SequentialDesign(theta, confidence, n)
    if seq_design.first_pass is not None:
        rates = dict.fromkeys(r for r in (expected, theta, 1.0) if r is not None)
        points = [seq_design.operating_point(rate)._asdict() for rate in rates]
        out.update(can_pass=True, operating_points=points)
    return out


def _print_requirement(req: dict[str, Any], power: float, design: str | None) -> None:
    """The plan of one requirement (:func:`_requirement`) as text (``design``: the campaign's,
    ``None`` without a campaign file)."""
    theta, expected = req["threshold"], req["expected"]
    print(f"  threshold {theta:g} at {req['confidence']:.4g} confidence")
    print(f"  fixed N: at least {req['zero_failure_n']} rollouts (zero-failure N: all must pass)")
    fixed, seq = req["fixed"], req["sequential"]
    if fixed is not None:
        _print_fixed(fixed, expected, power)
    if seq is not None:
        _print_sequential(seq, req["confidence"], expected, power, fixed["n"] if fixed else None)
    print(f"  sequential: at least {req['first_pass']} rollouts (all passing) to certify")
    if req["campaign"] is not None:
        _print_campaign_n(req["campaign"], req, sequential=design == "sequential")


def _print_fixed(fixed: dict[str, Any], expected: float, power: float) -> None:
    if fixed["n"] is None:
        print(f"  fixed N for power {power:g} at rate {expected:g}: none ({fixed['reason']})")
        return
    print(
        f"  fixed N for power {power:g} at rate {expected:g}: {fixed['n']} "
        f"(certifies with >= {fixed['critical']} passes; power {fixed['power']:.3f})"
    )
    dips = fixed["dips"]
    if dips["dips"]:
        print(
            f"  its power dips below {power:g} again at {len(dips['dips'])} larger N "
            f"({dips['dips'][0]} to {dips['dips'][-1]}, down to {dips['lowest']:.4g}): from "
            f"N = {dips['stable']} it stays >= {power:g} (checked to N = {dips['checked_to']})"
        )
    else:
        print(
            f"  from N = {fixed['n']} its power stays >= {power:g} (checked to N = "
            f"{dips['checked_to']})"
        )


def _print_sequential(
    seq: dict[str, Any], confidence: float, expected: float, power: float, fixed: int | None
) -> None:
    if seq["max_rollouts"] is None:
        print(f"  sequential for power {power:g} at rate {expected:g}: none ({seq['reason']})")
        return
    at = seq["at_expected"]
    print(
        f"  sequential for power {power:g} at rate {expected:g}: maximum N {seq['max_rollouts']}"
        f"; at {expected:g} it stops after {at['mean_n']:.1f} rollouts on average, "
        f"95th percentile {at['quantile_n']} (power {at['p_certify']:.3f})"
    )
    if fixed is not None and at["mean_n"] > fixed:
        print(
            f"  at rate {expected:g} the sequential design needs MORE rollouts on average "
            f"({at['mean_n']:.1f}) than the fixed N ({fixed})"
        )
    th = seq["at_threshold"]
    print(
        f"  sequential at rate = threshold: mean N {th['mean_n']:.1f}, 95th percentile "
        f"{th['quantile_n']}, P(certify) {th['p_certify']:.4f} <= {1 - confidence:.4g}"
    )


def _print_campaign_n(campaign: dict[str, Any], req: dict[str, Any], *, sequential: bool) -> None:
    n = campaign["rollouts"]
    if not campaign["can_pass"]:
        what = "maximum N" if sequential else "N"
        needs = req["first_pass"] if sequential else req["zero_failure_n"]
        print(
            f"  this campaign's {what} = {n} can NEVER pass: `run` refuses it; "
            f"it needs at least {needs}"
        )
        return
    if not sequential:
        print(f"  this campaign's N = {n}: certifies with >= {campaign['critical']} passes")
        if campaign["power"] is not None:
            print(f"  its power at rate {req['expected']:g}: {campaign['power']:.3f}")
        return
    for point in campaign["operating_points"]:
        print(
            f"  this campaign's maximum N = {n} at rate {point['rate']:g}: P(certify) "
            f"{point['p_certify']:.4f}, mean N {point['mean_n']:.1f}, 95th percentile "
            f"{point['quantile_n']}"
        )
