"""``rover-harness compare RUN_A RUN_B``: two runs side by side (the paper's pre/post layout).

Prints the per-rule change as a terminal table and writes a comparison page. Refuses two runs
judged by different rule files unless ``--allow-different-rules`` (then it says what differs).
Exit status: 0 compared, 2 bad input or different rule files. ``--json`` prints the comparison
as one document instead of the table (``docs/json-output.md``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from harness.cli._output import add_json_option, print_json


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "compare",
        help="compare two runs: tables side by side with the change per metric and rule",
        description=(
            "Compare run A (e.g. the pre-verification policy) with run B (post): both tables "
            "with the change per metric and per rule, both runs' trajectories, and the "
            "satisfaction change with each run's confidence interval. Writes a page and "
            "prints a terminal table."
        ),
    )
    p.add_argument("run_a", metavar="RUN_A", type=Path, help="run directory A (the baseline)")
    p.add_argument("run_b", metavar="RUN_B", type=Path, help="run directory B")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="where to write the page (default compare.html in the current folder)",
    )
    p.add_argument(
        "--allow-different-rules",
        action="store_true",
        help="compare runs judged by different rule files (only the shared rules)",
    )
    p.add_argument(
        "--key",
        type=Path,
        default=None,
        help=(
            "public (or private) key PEM to check both signatures with (default: the per-user "
            "key, rover.pub beside $XDG_CONFIG_HOME/rover-harness/rover.key, if there is one)"
        ),
    )
    add_json_option(p, "the change per rule and the page's path (no table)")
    p.set_defaults(handler=_handle)


def _handle(args: argparse.Namespace) -> int:
    from harness.report import comparison_doc, render_compare_table, write_compare

    out = args.out if args.out is not None else Path("compare.html")
    path, comparison = write_compare(
        args.run_a,
        args.run_b,
        out,
        allow_different_rules=args.allow_different_rules,
        key=args.key,
    )
    if args.json:
        doc = {**comparison_doc(comparison), "page": str(path)}  # type: ignore[arg-type]
        return print_json("compare", doc, 0)
    render_compare_table(comparison, sys.stdout)  # type: ignore[arg-type]
    print(f"wrote {path}")
    return 0
