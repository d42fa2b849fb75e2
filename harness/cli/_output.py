"""``--json``: a command's result as one JSON document on standard output.

The contract every command keeps (``docs/json-output.md``, tested in
``tests/harness/cli/test_json_output.py``):

- standard output holds exactly one JSON object and a newline, nothing else: progress, notes,
  warnings and deprecation lines go to standard error;
- its first key, ``format``, names its shape and version (:func:`output_format`), and its
  ``exit_status`` is the command's exit status, which ``--json`` never changes;
- every number is finite (``allow_nan=False``): a value that is not a number is ``null``;
- bad input (exit 2) prints nothing on standard output; the error is on standard error, as
  without ``--json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping
from typing import TextIO


def add_json_option(p: argparse.ArgumentParser, what: str = "the result") -> None:
    """``--json`` into ``args.json``."""
    p.add_argument(
        "--json",
        action="store_true",
        help=f"print {what} as one JSON document on stdout and nothing else there (notes go to "
        "stderr; docs/json-output.md)",
    )


def output_format(command: str) -> str:
    """The ``format`` of a command's document: ``rover-harness/<command>-output/v1``, the
    words of a subcommand joined by ``-`` (``ledger list`` → ``ledger-list``).

    >>> output_format("ledger list")
    'rover-harness/ledger-list-output/v1'
    """
    return f"rover-harness/{command.replace(' ', '-')}-output/v1"


def print_json(command: str, doc: Mapping[str, object], exit_status: int) -> int:
    """Print ``doc`` as ``command``'s document (its ``format`` first, its ``exit_status``
    last) and return ``exit_status``, so a handler ends with ``return print_json(...)``."""
    body = {k: v for k, v in doc.items() if k not in ("format", "exit_status")}
    out = {"format": output_format(command), **body, "exit_status": exit_status}
    text = json.dumps(out, indent=2, allow_nan=False)  # fails before anything is printed
    sys.stdout.write(text + "\n")
    return exit_status


def text_stream(args: argparse.Namespace) -> TextIO:
    """Where a command's human-readable lines go: standard output, or standard error under
    ``--json`` (standard output is the document's alone)."""
    return sys.stderr if getattr(args, "json", False) else sys.stdout
