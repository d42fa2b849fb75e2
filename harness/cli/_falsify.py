"""``rover-harness falsify CAMPAIGN``: search the scenario space for counterexamples.

Search, not estimation: the output lists violating scenarios, never a satisfaction rate, and
nothing it finds enters a verdict. Exit status: 0 no counterexample within the budget, 1 at least
one found, 2 bad input.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from harness.cli._options import add_campaign_options
from harness.cli._output import add_json_option, print_json

if TYPE_CHECKING:
    from harness.falsify import Evaluation

#: Counterexamples printed (all are in falsification.json).
SHOWN = 10


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "falsify",
        help="search the scenario parameters for rule violations (search, not estimation)",
        description=(
            "Minimise one rule's robustness over the campaign's sampling.vary ranges "
            "(CMA-ES, cross-entropy or random search) on the campaign's executor, and list the "
            "counterexamples found, each with its parameters, seed and trace. Adaptive search "
            "gives no estimate of the satisfaction rate and never enters a verdict. "
            "Exit status: 0 none found, 1 found, 2 bad input."
        ),
    )
    p.add_argument(
        "campaign", metavar="CAMPAIGN", type=Path, help="campaign file (campaigns/*.yaml)"
    )
    p.add_argument("--budget", type=int, default=200, help="rollouts in total (default 200)")
    p.add_argument(
        "--method", choices=("cma", "cross-entropy", "random"), default="cma", help="optimiser"
    )
    p.add_argument("--rule", help="rule id (default: the first requirement's first rule)")
    p.add_argument("--population", type=int, help="rollouts per generation")
    p.add_argument("--seed", type=int, help="search seed (default: campaign's)")
    p.add_argument("--out", type=Path, help="run directory (default runs/<name>-falsify/...)")
    add_campaign_options(p)
    add_json_option(p, "the search's result, every counterexample in it")
    p.set_defaults(handler=_handle)


def _handle(args: argparse.Namespace) -> int:
    from harness.campaign import load_campaign
    from harness.certification import make_executor
    from harness.falsify import FALSIFICATION_FILE, NOTE, default_falsify_dir, falsify

    campaign = load_campaign(args.campaign, overrides=tuple(args.overrides))
    executor = make_executor(campaign, args.executor, workers=args.workers, address=args.address)
    out_dir = args.out or default_falsify_dir(campaign)
    result = falsify(
        campaign,
        executor=executor,
        out_dir=out_dir,
        rule=args.rule,
        budget=args.budget,
        method=args.method,
        population=args.population,
        seed=args.seed,
    )
    found = result.counterexamples
    status = 1 if found else 0
    if args.json:
        doc = {
            "campaign": campaign.name,
            "rule": result.rule,
            "method": result.method,
            "budget": args.budget,
            "rollouts": len(result.evaluations),
            "counterexamples": [
                _counterexample(rank, e, result.run_dir) for rank, e in enumerate(found, start=1)
            ],
            "first_violation": result.first_violation,
            "run_dir": str(result.run_dir),
            "falsification": str(result.run_dir / FALSIFICATION_FILE),
            "note": NOTE,
        }
        return print_json("falsify", doc, status)
    print(f"falsify    {campaign.name}: rule {result.rule}, {result.method}")
    print(f"NOTE       {NOTE}")
    print(
        f"rollouts   {len(result.evaluations)}; counterexamples (robustness < 0, or failed by "
        f"the policy): {len(found)}"
        + (f", first after {result.first_violation} rollouts" if found else "")
    )
    for rank, e in enumerate(found[:SHOWN], start=1):
        params = ", ".join(f"{k}={_show(v)}" for k, v in e.params.items())
        print(
            f"  #{rank:<3d} {_how(e.robustness)}  rollout {e.index}  seed {e.seed}  "
            f"{params}  {e.trace}"
        )
    if len(found) > SHOWN:
        print(f"  ... {len(found) - SHOWN} more in falsification.json")
    print(f"run dir    {result.run_dir}")
    return status


def _counterexample(rank: int, e: Evaluation, run_dir: Path) -> dict[str, object]:
    """One counterexample of ``falsify --json``: ``robustness`` is ``None`` when the policy
    failed the rollout (or it is not finite); ``trace`` is ``run_dir`` joined with the trace
    path ``falsification.json`` records."""
    from harness.execution import RolloutStatus

    finite = e.robustness is not None and math.isfinite(e.robustness)
    return {
        "rank": rank,
        "index": e.index,
        "seed": e.seed,
        "params": e.params,
        "robustness": e.robustness if finite else None,
        "policy_failed": e.status == RolloutStatus.POLICY_FAILED.value,
        "reason": e.error,
        "trace": None if e.trace is None else str(run_dir / e.trace),
    }


def _show(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, tuple):
        return "(" + ", ".join(_show(v) for v in value) + ")"
    return str(value)


def _how(robustness: float | None) -> str:
    """A counterexample's robustness, or that the policy failed the rollout (no robustness)."""
    return "policy failed" if robustness is None else f"robustness {robustness:+.4g}"
