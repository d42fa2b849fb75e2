"""``rover-harness nightly CAMPAIGN --checkpoints DIR``: certify every new checkpoint.

Meant to be run by a scheduler; see ``docs/nightly.md``. The exit status is the newest state of
every checkpoint in the folder (tonight's verdict, or the ledger's under the same conditions):
1 when any is NOT_CERTIFIED, else 2 when any could not be certified (or bad input), else 3 when
any is INCONCLUSIVE, else 0.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from harness.cli._options import add_campaign_options, add_unsandboxed_option
from harness.cli._output import add_json_option, print_json, text_stream

if TYPE_CHECKING:
    from harness.campaign import Campaign
    from harness.execution import Executor
    from harness.nightly import NightlyResult


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "nightly",
        help="certify every checkpoint a ledger has not seen (for scheduled runs)",
        description=(
            "Certify each checkpoint in --checkpoints that the ledger holds no verdict for "
            "under the same checkpoint bytes, effective campaign, rule file and code, with "
            "CAMPAIGN (its policy.path replaced), and append the signed verdicts to the "
            "ledger (chained JSON Lines of signed verdicts). Exit status: 1 if any checkpoint is "
            "NOT_CERTIFIED, else 2 if any could not be certified, else 3 if any is "
            "INCONCLUSIVE, else 0."
        ),
    )
    p.add_argument("campaign", metavar="CAMPAIGN", type=Path, help="campaign file to certify with")
    p.add_argument("--checkpoints", type=Path, required=True, help="folder of checkpoints")
    p.add_argument("--pattern", default="*.zip", help="glob of checkpoint files (default *.zip)")
    p.add_argument(
        "--order",
        choices=("natural", "name", "mtime"),
        default="natural",
        help=(
            "the order checkpoints are certified and their ledger lines written in, which is "
            "what a regression is measured against: natural (step_9000 before step_10000), "
            "name, or mtime (oldest first) (default natural)"
        ),
    )
    p.add_argument(
        "--ledger",
        type=Path,
        default=Path("runs/nightly/certifications.intoto.jsonl"),
        help="verdict ledger (default runs/nightly/certifications.intoto.jsonl)",
    )
    p.add_argument("--out", type=Path, default=Path("runs/nightly"), help="run directories root")
    p.add_argument("--key", type=Path, required=True, help="Ed25519 private key (PEM)")
    p.add_argument(
        "--registry",
        type=Path,
        default=None,
        metavar="PATH",
        help="the run registry each run is registered in (default: beside --key, "
        "<key stem>.runs.jsonl)",
    )
    p.add_argument(
        "--dry-run", action="store_true", help="say what would be certified and why; run nothing"
    )
    p.add_argument(
        "--force", action="store_true", help="certify every checkpoint again, even those certified"
    )
    add_campaign_options(p)
    add_unsandboxed_option(p)
    add_json_option(p, "the night: what it did with each checkpoint")
    p.set_defaults(handler=_handle)


def _handle(args: argparse.Namespace) -> int:
    from harness.certification import make_executor
    from harness.nightly import CheckpointOrder, certify_new, overall_exit_status

    def executor_for(campaign: Campaign) -> Executor:
        return make_executor(campaign, args.executor, workers=args.workers, address=args.address)

    lines = text_stream(args)
    results = certify_new(
        args.campaign,
        args.checkpoints,
        ledger=args.ledger,
        out_root=args.out,
        key=args.key,
        pattern=args.pattern,
        order=CheckpointOrder(args.order),
        overrides=tuple(args.overrides),
        make_executor=executor_for,
        dry_run=args.dry_run,
        force=args.force,
        sandbox=not args.unsandboxed,
        registry=args.registry,
        announce=lambda line: print(line, file=lines),
    )
    status = overall_exit_status(results)
    if args.json:
        doc = {
            "order": args.order,
            "dry_run": args.dry_run,
            "ledger": str(args.ledger),
            "checkpoints": [_checkpoint(r) for r in results],
        }
        return print_json("nightly", doc, status)
    return status


def _checkpoint(result: NightlyResult) -> dict[str, object]:
    """One checkpoint of ``nightly --json``."""
    return {
        "name": _text(result.checkpoint.name),
        "path": _text(str(result.checkpoint)),
        "sha256": result.sha256,
        "state": result.state.name.lower(),
        "outcome": result.outcome,
        "detail": result.detail,
        "run_dir": None if result.run_dir is None else str(result.run_dir),
        "ledger_line": result.ledger_line,
    }


def _text(name: str) -> str:
    r"""A file name as JSON text: a byte that is not UTF-8 (which the night refuses) as ``\xNN``.

    >>> _text("b\udcff.zip"), _text("é.zip")
    ('b\\xff.zip', 'é.zip')
    """
    return os.fsencode(name).decode("utf-8", "backslashreplace")
