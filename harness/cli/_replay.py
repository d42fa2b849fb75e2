"""``rover-harness replay RUN_DIR ROLLOUT``: re-run one rollout and compare it bit for bit.

The rollout runs in this process from what the verdict records: its seed and scenario
parameters, the policy (``--policy PATH``, checked against the subject), the effective batch
and its slot. With ``--key`` the verdict's signature and consistency are checked first; without,
the verdict is read as it is (a reproduction, not a verification) and the output says so. With
``--json`` the comparison is one document on standard output (docs/json-output.md).

Exit status: 0 bit-identical, 1 different (the first differing sample is printed), 2 unusable
input.
"""

from __future__ import annotations

import argparse
import os
import stat
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from harness._files import file_kind
from harness._text import printable
from harness.cli._options import add_trust_policy_code_option
from harness.cli._output import add_json_option, print_json, text_stream
from harness.errors import TraceError, VerificationError

if TYPE_CHECKING:
    from harness.verdict import VerifiedStatement


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "replay",
        help="re-run one archived rollout and check the new trace is bit-identical",
        description=(
            "Re-run rollout ROLLOUT of RUN_DIR from its recorded seed, parameters, policy and "
            "batch slot, and compare the trace with the archived one bit for bit. Exit status: "
            "0 identical, 1 different, 2 unusable input."
        ),
    )
    p.add_argument("run_dir", metavar="RUN_DIR", type=Path, help="a run directory")
    p.add_argument(
        "rollout", metavar="ROLLOUT", help="rollout index (7) or trace id (rollout-00007)"
    )
    p.add_argument("--key", type=Path, default=None, help="check the verdict with this key first")
    p.add_argument(
        "--policy",
        type=Path,
        default=None,
        help="the policy checkpoint, or a callable's package folder or module file",
    )
    p.add_argument("--record", type=Path, default=None, help="write the replayed trace here")
    add_trust_policy_code_option(p)
    add_json_option(p, "the comparison")
    p.set_defaults(handler=_handle)


def _index(text: str) -> int:
    from harness.verdict import trace_id_of

    try:
        index = int(text.removeprefix("rollout-"))
    except ValueError:
        index = -1
    if index < 0 or text not in (str(index), trace_id_of(index)):
        raise VerificationError(
            f"ROLLOUT: expected a rollout index or a trace id like rollout-00007, found {text!r}"
        )
    return index


def _statement(run_dir: Path, key: Path | None, out: TextIO) -> VerifiedStatement:
    from harness._runfolder import VERDICT as VERDICT_FILE
    from harness.verdict import read_unverified, verify_verdict

    verdict = run_dir / VERDICT_FILE
    if not verdict.is_file():
        raise VerificationError(f"{run_dir}: not a run directory (it has no {VERDICT_FILE})")
    if key is not None:
        report = verify_verdict(verdict, key)
        if not report.ok or report.statement is None:
            raise VerificationError(f"{verdict}: invalid: " + "; ".join(report.reasons))
        return report.statement
    print(
        f"note: {printable(str(verdict))} read without checking its signature (no --key)", file=out
    )
    return read_unverified(verdict)


def _is_regular(path: Path) -> bool:
    return stat.S_ISREG(os.lstat(path).st_mode)


def _handle(args: argparse.Namespace) -> int:
    from harness.certification import Replayer
    from harness.traces import write_parquet

    run_dir: Path = args.run_dir
    index = _index(args.rollout)
    record: Path | None = args.record
    if record is not None and (record.is_dir() or record.name in ("", ".", "..")):
        raise VerificationError(f"--record {record}: expected a file path, found a directory")
    if record is not None and record.suffix != ".parquet":
        raise VerificationError(
            f"--record {record}: the replayed trace is written as Parquet; expected a path "
            "ending in .parquet"
        )
    if record is not None and os.path.lexists(record) and not _is_regular(record):
        raise VerificationError(
            f"--record {record}: expected a new or regular file to write, found "
            f"{file_kind(os.lstat(record).st_mode)}; nothing was replayed"
        )
    out = text_stream(args)
    vs = _statement(run_dir, args.key, out)
    replayer = Replayer(
        run_dir,
        vs,
        policy_path=args.policy,
        trust_policy_code=args.trust_policy_code,
        sandbox=not args.unsandboxed,
    )
    try:
        result = replayer.replay(index)
    finally:
        replayer.close()
    recorded = record is not None and result.trace is not None  # nothing to write otherwise
    if record is not None and result.trace is not None:
        try:
            write_parquet(result.trace, record)
        except OSError as err:
            raise TraceError(f"--record {record}: cannot write the trace: {err.strerror}") from err
        print(f"recorded the replayed trace in {printable(str(record))}", file=out)
    batch = vs.predicate.execution.batch
    incomplete_again = result.identical and result.trace is None
    status = 0 if result.identical else 1
    if args.json:
        doc = {
            "identical": result.identical,
            "rollout": index,
            "seed": result.seed,
            "slot": result.slot,
            "batch": batch,
            "incomplete_again": incomplete_again,
            "difference": result.difference,
            "run_dir": str(run_dir),
            "recorded": str(record) if recorded else None,
            "signature_checked": args.key is not None,
        }
        return print_json("replay", doc, status)
    where = f"rollout {index} (seed {result.seed}, slot {result.slot} of batch {batch})"
    if incomplete_again:
        print(f"IDENTICAL {where}: incomplete again, as the archive lists it")
    elif result.identical:
        print(f"IDENTICAL {where}: the replay is bit-identical to the archive")
    else:
        print(f"DIFFERENT {where}: {printable(str(result.difference))}")
    return status
