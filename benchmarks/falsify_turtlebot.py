"""Falsification vs random sampling: rollouts to the first Don't Linger violation (TurtleBot3).

On ``pybullet/turtlebot3-nav`` with the pre-verification policy (``campaigns/turtlebot_cert.yaml``)
and the Don't Linger rule, the goal varies over a box around the start
(``--box``, default [-0.9, 0.9]²: open floor, with the cylinders at (±1, ±1) just outside it,
so most goals are reached without lingering). For each of ``--seeds`` search seeds (default 10),
each method searches until its first counterexample (robustness < 0) or ``--budget`` rollouts;
prints the rollouts each took and the median per method, and the ratio random / method.

Usage::

    .venv/bin/python benchmarks/falsify_turtlebot.py [--seeds 10] [--budget 100]
        [--methods cma,cross-entropy,random] [--executor inprocess|ray]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CAMPAIGN = REPO / "campaigns" / "turtlebot_cert.yaml"
RULE = "dont_linger_near_obstacle"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--budget", type=int, default=100)
    parser.add_argument("--box", type=float, default=0.9, help="goal box half-width (m)")
    parser.add_argument("--methods", default="cma,cross-entropy,random")
    parser.add_argument("--executor", choices=("inprocess", "ray"), default="inprocess")
    parser.add_argument("--population", type=int, default=None)
    args = parser.parse_args()
    from harness.campaign import load_campaign
    from harness.certification import make_executor
    from harness.falsify import falsify

    b = args.box
    campaign = load_campaign(
        CAMPAIGN, overrides=(f"sampling.vary.goal={{uniform: [[{-b}, {-b}], [{b}, {b}]]}}",)
    )
    methods = args.methods.split(",")
    took: dict[str, list[int]] = {m: [] for m in methods}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(args.seeds):
            row = []
            for method in methods:
                result = falsify(
                    campaign,
                    executor=make_executor(campaign, args.executor),
                    out_dir=Path(tmp) / f"{method}-{seed}",
                    rule=RULE,
                    budget=args.budget,
                    method=method,
                    population=args.population,
                    seed=seed,
                    stop_at_first=True,
                )
                # no violation within the budget counts as budget + 1 (a lower bound)
                n = result.first_violation or args.budget + 1
                took[method].append(n)
                row.append(f"{method} {n:4d}")
            print(f"seed {seed:2d}: " + "   ".join(row), flush=True)
    print(
        f"\nrollouts to the first violation of {RULE}, goal in [-{b}, {b}]², "
        f"{args.seeds} seeds, executor {args.executor} ({time.perf_counter() - t0:.0f} s):"
    )
    medians = {m: statistics.median(v) for m, v in took.items()}
    for m, v in took.items():
        print(f"  {m:14s} median {medians[m]:6.1f}   mean {statistics.mean(v):6.1f}   {v}")
    if "random" in medians:
        for m in methods:
            if m != "random":
                print(f"  random / {m}: {medians['random'] / medians[m]:.2f}")


if __name__ == "__main__":
    main()
