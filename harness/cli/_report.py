"""``rover-harness report RUN_DIR``: rebuild a run's ``report.html`` from its archive alone.

Exit status: 0 written, 2 bad input (not a run directory, unreadable file, missing extra).
``--json`` prints the page's path, size and the signature's status as one document.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from harness.cli._output import add_json_option, print_json


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "report",
        help="rebuild a run's report.html (one self-contained page) from its archive",
        description=(
            "Build the report page of a finished run directory: the verdict, the paper's "
            "tables coloured by band, trajectories with violating segments, distributions, "
            "the worst rollouts and every rollout. Needs the 'report' extra."
        ),
    )
    p.add_argument(
        "run_dir", metavar="RUN_DIR", type=Path, help="a run directory (rover-harness run --out)"
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="where to write the page (default RUN_DIR/report.html)",
    )
    p.add_argument(
        "--key",
        type=Path,
        default=None,
        help="public (or private) key PEM to check the signature with (default: the per-user key)",
    )
    add_json_option(p, "the page written and the signature's status")
    p.set_defaults(handler=_handle)


def _handle(args: argparse.Namespace) -> int:
    from harness.report import write_checked_report

    path, signature = write_checked_report(args.run_dir, args.out, key=args.key)
    size = path.stat().st_size
    if args.json:
        seal = {"status": signature.status, "detail": signature.detail}
        return print_json("report", {"page": str(path), "bytes": size, "signature": seal}, 0)
    print(f"wrote {path} ({size / 1e6:.2f} MB)")
    print(f"signature: {signature.status} ({signature.detail})")
    return 0
