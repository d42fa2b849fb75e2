"""Command-line options that several subcommands share."""

from __future__ import annotations

import argparse
from pathlib import Path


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
    p.add_argument(
        "--address",
        type=ray_address,
        help="join this Ray cluster: HOST:PORT, ray://HOST:PORT or auto (default: $RAY_ADDRESS "
        "or local)",
    )


def path_argument(text: str) -> Path:
    """An argparse type: a path, never the empty string (which ``Path`` reads as ``.``, the
    current folder)."""
    if not text:
        raise argparse.ArgumentTypeError("expected a path, found an empty string")
    return Path(text)


def folder_argument(text: str) -> Path:
    """An argparse type: a folder that exists (not a file, device or FIFO)."""
    path = path_argument(text)
    if not path.is_dir():
        found = "nothing" if not path.exists() else "something that is not a folder"
        raise argparse.ArgumentTypeError(f"{text}: expected a folder, found {found}")
    return path


def ray_address(text: str) -> str:
    """An argparse type: a Ray address ``check_address`` accepts (else a usage error, exit 2)."""
    from harness.errors import ExecutionError
    from harness.execution import check_address

    try:
        check_address(text)
    except ExecutionError as err:
        raise argparse.ArgumentTypeError(str(err).removeprefix("--address ")) from err
    return text


def add_unsandboxed_option(p: argparse.ArgumentParser) -> None:
    """``--unsandboxed``: run a ``trust: code`` policy without its sandbox (recorded)."""
    p.add_argument(
        "--unsandboxed",
        action="store_true",
        help="run a trust: code policy's code without the sandbox when none can be made here "
        "(the verdict records sandboxed: false; see docs/campaign-format.md)",
    )


def add_trust_policy_code_option(p: argparse.ArgumentParser) -> None:
    """``--trust-policy-code`` (and ``--unsandboxed``) for commands that re-run a run's policy."""
    p.add_argument(
        "--trust-policy-code",
        action="store_true",
        help="re-run a policy whose run says trust: code (its code runs in the sandbox)",
    )
    add_unsandboxed_option(p)
