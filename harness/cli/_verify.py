"""``rover-harness verify RUN_DIR_OR_VERDICT --key PUBLIC_KEY``: check a signed verdict.

With a run directory (or a ``verdict.json`` inside one) it checks the signature, every digest
in the archive, and re-evaluates every rule from the archived traces; with a verdict file on its
own, the signature and the statement. Exit status: 0 valid, 1 invalid, 2 bad input or usage.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from harness.errors import VerificationError

EXIT_VALID = 0
EXIT_INVALID = 1


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "verify",
        help="verify a signed verdict and, with its run directory, re-evaluate the archive",
        description=(
            "Check a verdict's signature and digests; with the run directory present, "
            "re-evaluate every rule from the archived traces and check that the metrics and "
            "the outcome match. Exit status: 0 valid, 1 invalid, 2 bad input."
        ),
    )
    p.add_argument("target", type=Path, help="run directory, or its verdict.json")
    p.add_argument("--key", type=Path, required=True, help="Ed25519 public key (PEM)")
    p.set_defaults(handler=_handle)


def _run_dir_of(target: Path) -> Path | None:
    """The run directory behind ``target``, when its archive is there."""
    from harness.verdict import METRICS_FILE, TRACES_DIR, VERDICT_FILE

    folder = target if target.is_dir() else target.parent
    named = target.is_dir() or target.name == VERDICT_FILE
    if named and ((folder / METRICS_FILE).exists() or (folder / TRACES_DIR).is_dir()):
        return folder
    return None


def _canonical_form(path: Path) -> list[str]:
    """A verdict file must be byte for byte what rover-harness writes: bytes outside the signed
    payload (whitespace, key order) cannot change unnoticed either."""
    import json

    from harness._files import read_regular

    try:
        raw = read_regular(path, what="a verdict")
    except OSError:
        return []  # verify_envelope gives the precise reason
    try:
        doc = json.loads(raw)
        expected = (json.dumps(doc, indent=2, sort_keys=True) + "\n").encode("utf-8")
    except (UnicodeDecodeError, json.JSONDecodeError, TypeError, ValueError):
        return []  # not JSON: verify_envelope gives the precise reason
    if raw != expected:
        at = next(
            (i for i, (a, b) in enumerate(zip(raw, expected, strict=False)) if a != b),
            len(expected),
        )
        return [f"{path}: not in the form rover-harness writes (bytes differ at offset {at})"]
    return []


def _handle(args: argparse.Namespace) -> int:
    from harness.certification import reevaluate_run
    from harness.verdict import VERDICT_FILE, load_public_key, verify_envelope, verify_run_dir

    target: Path = args.target
    if not target.exists():
        raise VerificationError(f"{target}: no such run directory or verdict file")
    public_key = load_public_key(args.key)  # a bad key file is bad input (exit 2)
    run_dir = _run_dir_of(target)
    if run_dir is None:
        if target.is_dir():
            raise VerificationError(f"{target}: not a run directory (no verdict.json archive)")
        try:
            vs = verify_envelope(target, public_key)
        except VerificationError as err:
            print(f"INVALID {target}\n  {err}")
            return EXIT_INVALID
        form = _canonical_form(target)
        if form:
            print(f"INVALID {target}\n  {form[0]}")
            return EXIT_INVALID
        print(f"VALID   {target}: outcome {vs.outcome.value}, signed by key {vs.keyid[:16]}")
        print("        (signature and statement only: no archive next to the verdict)")
        return EXIT_VALID
    report = verify_run_dir(run_dir, public_key, reevaluate=reevaluate_run)
    reasons = list(report.reasons)
    if (run_dir / VERDICT_FILE).is_file():
        reasons += _canonical_form(run_dir / VERDICT_FILE)
    if reasons:
        print(f"INVALID {run_dir}")
        for reason in reasons:
            print(f"  {reason}")
        return EXIT_INVALID
    checked = report.statement
    assert checked is not None
    print(
        f"VALID   {run_dir}: outcome {checked.outcome.value}, {len(checked.traces)} traces "
        f"re-evaluated, signed by key {checked.keyid[:16]}"
    )
    return EXIT_VALID
