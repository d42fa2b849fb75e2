"""``rover-harness ledger list|show LEDGER --key PUB``: read a nightly ledger, verifying each line.

``list`` prints one line per verdict (issued, checkpoint, outcome, k/n per requirement, the
claim level its registered runs leave, run folder; a checkpoint's file name quoted as
``harness.nightly.shown_name`` does); ``show`` prints one verdict in full (the last, or
``--line N``). Both check the chain (a line dropped,
duplicated, moved or cut short is INVALID), say how many lines they checked, and report
regressions: a checkpoint doing worse on a requirement than the one certified before it in the
same campaign. Exit status: 0 every line verifies and nothing regressed, 1 a line is INVALID
or a regression is reported, 2 bad input (no such ledger, an empty one, not a regular file).
``--json`` prints the same as one document (``docs/json-output.md``), whatever the exit status.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from harness.cli._options import folder_argument
from harness.cli._output import add_json_option, print_json
from harness.errors import VerificationError

if TYPE_CHECKING:
    from harness.nightly import LedgerEntry, LedgerLines, Regression


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "ledger",
        help="list or show the verdicts of a nightly ledger, verifying each line",
        description=(
            "Read a ledger written by `rover-harness nightly`, verify every line and the chain "
            "that links them with --key, and print it. Exit status: 0 all lines verify and "
            "nothing regressed, 1 a line is INVALID (a verdict that does not verify; a line "
            "dropped, duplicated, moved or cut short) or a regression is reported, 2 bad input "
            "(no such ledger, an empty one)."
        ),
    )
    sub = p.add_subparsers(dest="ledger_command", metavar="ACTION", required=True)
    for name, text in (
        ("list", "one line per verdict: issued, checkpoint, outcome, k/n, run folder"),
        ("show", "one verdict in full: every requirement, the digests it was issued under"),
    ):
        q = sub.add_parser(name, help=text, description=text)
        q.add_argument("ledger", type=Path, help="the ledger (*.intoto.jsonl)")
        q.add_argument(
            "--key", type=Path, required=True, help="public key (PEM) the verdicts are signed with"
        )
        q.add_argument(
            "--runs",
            type=folder_argument,
            default=None,
            help="folder of the nightly run directories (default: the ledger's folder)",
        )
        if name == "show":
            q.add_argument("--line", type=int, default=None, help="ledger line (default: last)")
        add_json_option(q, "the lines checked" if name == "list" else "the verdict")
        q.set_defaults(handler=_handle)


def _run_folders(root: Path) -> dict[str, Path]:
    """Run directories under ``root`` by the sha256 of their verdict's payload."""
    import hashlib

    from harness._files import load_json, read_regular
    from harness.verdict import read_envelope

    found: dict[str, Path] = {}
    for verdict in sorted(root.glob("*/verdict.json")):
        try:
            doc = load_json(read_regular(verdict, what="a verdict"))
            payload = read_envelope(doc, source=str(verdict)).payload
        except (OSError, ValueError):
            continue
        found[hashlib.sha256(payload).hexdigest()] = verdict.parent
    return found


def _reqs(entry: LedgerEntry) -> str:
    return ", ".join(f"{r.rule} {r.k}/{r.n}" for r in entry.requirements)


def _handle(args: argparse.Namespace) -> int:
    from harness.nightly import read_ledger_lines, regressions, shown_name
    from harness.verdict import load_public_key

    if not args.ledger.exists():
        raise VerificationError(f"{args.ledger}: no such ledger")
    if args.runs is not None and not args.runs.is_dir():
        raise VerificationError(f"--runs {args.runs}: expected the folder of the run directories")
    read = read_ledger_lines(args.ledger, load_public_key(args.key))
    if read.checked == 0:
        raise VerificationError(
            f"{args.ledger}: the ledger is empty: no line to check (nightly writes one line "
            "per verdict; an emptied ledger has lost them all)"
        )
    lines = read.lines
    folders = _run_folders(args.runs or args.ledger.parent)
    entries = [e for _, found in lines if not isinstance(found, str) for e in found]
    invalid = read.invalid
    worse = regressions(entries)
    status = 1 if invalid or worse else 0
    chosen = _chosen(args, entries) if args.ledger_command == "show" else None
    if chosen is not None:
        for number, why in invalid:
            print(f"INVALID line {number}: {why}", file=sys.stderr)
    if args.json:
        doc = _document(read, chosen, folders)
        doc |= {
            "regressions": [_regression_doc(r) for r in worse],
            "checked": read.checked,
            "verified": len(entries),
            "invalid": [{"line": number, "reason": why} for number, why in invalid],
        }
        return print_json(f"ledger {args.ledger_command}", doc, status)
    if chosen is not None:
        _show(chosen, folders.get(chosen.payload_sha256))
    else:
        for number, line in lines:
            if isinstance(line, str):
                print(f"{number:>4}  INVALID  {line}")
                continue
            for e in line:
                run = folders.get(e.payload_sha256)
                print(
                    f"{number:>4}  {e.issued_at or '-':20}  {shown_name(e.policy)} "
                    f"({e.policy_sha256[:12]})  "
                    f"{e.outcome:13}  {_reqs(e)}  {e.registry_text()}  "
                    f"{run or '(run folder not found)'}"
                )
    for r in worse:
        print(r.describe())
    print(
        f"{read.checked} lines checked: {len(entries)} verdicts verified, {len(invalid)} invalid "
        f"lines, {len(worse)} regressions" + ("; the ledger is INVALID" if invalid else "")
    )
    return status


def _chosen(args: argparse.Namespace, entries: list[LedgerEntry]) -> LedgerEntry:
    """The entry ``ledger show`` shows: the last valid one, or the one on ``--line``."""
    chosen = [e for e in entries if args.line is None or e.line == args.line]
    if not chosen:
        where = "in it" if args.line is None else f"on line {args.line}"
        raise VerificationError(f"{args.ledger}: no valid verdict {where}")
    return chosen[-1]


def _document(
    read: LedgerLines, chosen: LedgerEntry | None, folders: dict[str, Path]
) -> dict[str, Any]:
    """The ``--json`` document's first key: ``entry`` (``show``: the chosen verdict) or
    ``lines`` (``list``: every line, valid or not, with its entries)."""
    if chosen is not None:
        return {"entry": _entry_doc(chosen, folders)}
    lines = []
    for number, found in read.lines:
        if isinstance(found, str):
            lines.append({"line": number, "valid": False, "reason": found, "entries": []})
        else:
            entries = [_entry_doc(e, folders) for e in found]
            lines.append({"line": number, "valid": True, "reason": None, "entries": entries})
    return {"lines": lines}


def _entry_doc(e: LedgerEntry, folders: dict[str, Path]) -> dict[str, Any]:
    """A verified ledger entry in full, with its run folder (``None``: not found)."""
    run = folders.get(e.payload_sha256)
    registry = None
    if e.claim_level is not None and e.registered_runs is not None:
        registry = {"claim_level": e.claim_level, "registered_runs": e.registered_runs}
    return {
        "line": e.line,
        "issued_at": e.issued_at,
        "checkpoint": e.policy,
        "policy_sha256": e.policy_sha256,
        "campaign": e.campaign_name,
        "campaign_digest": e.campaign_digest,
        "rules_sha256": e.key.rules_sha256,
        "code": e.key.code,
        "env": e.key.env,
        "outcome": e.outcome,
        "requirements": [dataclasses.asdict(r) for r in e.requirements],
        "registry": registry,
        "payload_sha256": e.payload_sha256,
        "run_folder": None if run is None else str(run),
    }


def _regression_doc(r: Regression) -> dict[str, Any]:
    def side(e: LedgerEntry) -> dict[str, Any]:
        return {"line": e.line, "checkpoint": e.policy, "policy_sha256": e.policy_sha256}

    return {
        "campaign": r.campaign,
        "rule": r.rule,
        "before": side(r.before),
        "after": side(r.after),
        "was": dataclasses.asdict(r.was),
        "now": dataclasses.asdict(r.now),
    }


def _show(e: LedgerEntry, run: Path | None) -> None:
    from harness.nightly import shown_name

    print(f"line        {e.line}")
    print(f"issued      {e.issued_at or '-'}")
    print(f"checkpoint  {shown_name(e.policy)} (sha256 {e.policy_sha256})")
    print(f"campaign    {e.campaign_name} (digest {e.campaign_digest})")
    print(f"rules       sha256 {e.key.rules_sha256}")
    print(f"code        {e.key.code or '(not recorded)'}")
    print(f"outcome     {e.outcome}")
    print(f"registry    {e.registry_text()}")
    for r in e.requirements:
        print(f"  {r.describe()}")
    print(f"run folder  {run or '(not found)'}")
