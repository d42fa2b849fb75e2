"""Command-line options that several subcommands share."""

from __future__ import annotations

import argparse


def add_set_option(p: argparse.ArgumentParser) -> None:
    """``--set KEY=VALUE`` (repeatable) into ``args.overrides``."""
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a campaign value, e.g. --set sampling.rollouts=20 (repeatable)",
    )


def add_campaign_options(p: argparse.ArgumentParser) -> None:
    """``--set``, ``--executor``, ``--workers`` and ``--address`` (see ``run --help``)."""
    add_set_option(p)
    p.add_argument("--workers", type=int, help="worker count (default: campaign's)")
    p.add_argument(
        "--executor",
        choices=("ray", "inprocess"),
        default="ray",
        help="ray (default: a local instance, or --address) or inprocess (no Ray)",
    )
    p.add_argument("--address", help="join this Ray cluster (default: $RAY_ADDRESS or local)")
