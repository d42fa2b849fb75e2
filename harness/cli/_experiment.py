"""``rover-harness experiment``: the paper's experiments, run by the ``experiments`` package.

The package is imported by name, and only by this subcommand's handler: building the parser
(which every command does) imports nothing beside harness.
"""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path

from harness.cli._output import add_json_option, print_json, text_stream

#: The studies of ``experiments/paper.json`` (a test holds the two lists equal).
STUDIES = ("turtlebot3-prepost", "kart-prepost")


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``experiment`` subcommand (its handler imports the ``experiments`` package)."""
    p = subparsers.add_parser(
        "experiment",
        help="reproduce one of the paper's experiments",
        description="turtlebot3-prepost / kart-prepost: certify the pre and post checkpoints "
        "of the paper's navigation / racing study on the same rollouts and print the paper's "
        "tables side by side.",
    )
    p.add_argument(
        "name", choices=STUDIES, metavar="STUDY", help=f"the study: {', '.join(STUDIES)}"
    )
    p.add_argument("--rollouts", type=int, default=100)
    p.add_argument("--seed", type=int, default=2026, help="root seed of the rollout seeds")
    p.add_argument("--out", type=Path, default=None, help="default runs/<name>")
    for arm in ("pre", "post"):
        p.add_argument(
            f"--{arm}",
            type=Path,
            default=None,
            help=f"default: the shipped models/<study>_{arm}.zip",
        )
    p.add_argument(
        "--rules", type=Path, default=None, help="default: the study's shipped specs/*.yaml"
    )
    p.add_argument("--layout", default=None, help="default stage2 / mario-circuit-1")
    p.add_argument(
        "--key", type=Path, default=None, help="Ed25519 private key (PEM) to sign both runs"
    )
    mode = p.add_mutually_exclusive_group()
    mode.add_argument(
        "--stochastic",
        action="store_const",
        const=True,
        dest="stochastic",
        help="sample actions from the policy (seeded per rollout); the default of kart-prepost "
        "(the paper's racing policy is probabilistic)",
    )
    mode.add_argument(
        "--deterministic",
        action="store_const",
        const=False,
        dest="stochastic",
        help="the policy's most probable action, as a deployed controller and SB3's "
        "evaluate_policy do; the default of turtlebot3-prepost",
    )
    p.add_argument(
        "--turtlebot3-run",
        type=Path,
        default=Path("runs/turtlebot3-prepost"),
        help="kart-prepost: a turtlebot3-prepost output folder for the six-rule mean",
    )
    add_json_option(p, "the result (no tables)")
    p.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    doc = importlib.import_module("experiments").run_experiment(args, text_stream(args))
    return print_json("experiment", doc, 0) if args.json else 0
