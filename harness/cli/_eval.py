"""``rover-harness eval RULES TRACES...``: the ROVER metrics of recorded traces.

Evaluates a rule file over trace files (CSV, Parquet, NPZ), prints the paper's per-rule table
(satisfaction with its exact lower bound, TRV, mean, LRV and its trace, AVRV, coloured by band,
and the recommendation) and the safety score; with ``--out DIR`` it also writes
``DIR/metrics.json`` (``docs/metrics-format.md``), and nothing otherwise. Exit status: 0 on
success, 2 on bad input.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from harness.errors import SpecError

__all__ = ["parse_weights", "register"]


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "eval",
        help="compute the ROVER metrics of trace files against a rule file",
        description=(
            "Evaluate the rules of RULES over the traces in TRACES (CSV, Parquet or NPZ), print "
            "the per-rule metrics table and the safety score; --out DIR also writes "
            "DIR/metrics.json. "
            "Exit status: 0 on success, 2 on bad input."
        ),
    )
    p.add_argument("rules", type=Path, metavar="RULES", help="rule file (specs/*.yaml)")
    p.add_argument("traces", type=Path, nargs="+", metavar="TRACES", help="trace files")
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="write metrics.json into this directory (default: write nothing)",
    )
    p.add_argument(
        "--weight",
        "--weights",
        dest="weights",
        action="append",
        default=[],
        metavar="ID=W",
        help="replace a rule's weight, e.g. --weight no_sharp_turns=2 (repeatable; default: the "
        "rule file's weights)",
    )
    p.add_argument(
        "--confidence",
        type=float,
        default=0.95,
        help="confidence of the Clopper-Pearson bounds (default 0.95)",
    )
    p.add_argument(
        "--id-column",
        default="trace_id",
        help="trace-id column in multi-trace tables (default: trace_id)",
    )
    p.add_argument("--time-column", default="t", help="time column used to infer dt (default: t)")
    p.add_argument(
        "--json",
        "--json-only",
        dest="json_only",
        action="store_true",
        help="print the metrics JSON instead of the table (default: the table)",
    )
    p.set_defaults(handler=_handle)


def parse_weights(items: list[str]) -> dict[str, float]:
    """``["a=2", "b=0.5"]`` -> ``{"a": 2.0, "b": 0.5}``.

    >>> parse_weights(["no_sharp_turns=2", "timed_completion=0.5"])
    {'no_sharp_turns': 2.0, 'timed_completion': 0.5}
    """
    out: dict[str, float] = {}
    for item in items:
        key, sep, value = item.partition("=")
        try:
            if not sep or not key.strip():
                raise ValueError(item)
            out[key.strip()] = float(value)
        except ValueError as err:
            raise SpecError(
                f"--weights: expected RULE_ID=WEIGHT (e.g. timed_completion=2), found {item!r}"
            ) from err
    return out


def _handle(args: argparse.Namespace) -> int:
    from harness import _runfolder as runfolder
    from harness._files import atomic_write_json, render_json
    from harness._text import printable
    from harness.metrics import compute_metrics, evaluate, render_table
    from harness.rules import load_rules
    from harness.traces import read_traces

    if not 0.0 < args.confidence < 1.0:
        raise SpecError(f"--confidence must be in (0, 1), found {args.confidence}")
    ruleset = load_rules(args.rules)
    for note in ruleset.deprecations:
        print(f"deprecated: {printable(note)}", file=sys.stderr)
    weights = parse_weights(args.weights)
    if weights:
        ruleset = ruleset.with_weights(weights)
    traces = read_traces(args.traces, id_column=args.id_column, time_column=args.time_column)
    report = compute_metrics(ruleset, evaluate(ruleset, traces), confidence=args.confidence)
    doc = report.model_dump(mode="json")
    path = None
    if args.out is not None:
        path = args.out / runfolder.METRICS
        atomic_write_json(path, doc)  # the same bytes a campaign run writes for these metrics
    if args.json_only:
        sys.stdout.write(render_json(doc).decode())  # the bytes --out writes
    else:
        render_table(report, sys.stdout)
        if path is not None:
            print(f"wrote {path}")
    return 0
