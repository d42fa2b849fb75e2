"""The run directory: traces persisted as they arrive, a journal that makes resume exact.

Layout (documented in ``docs/run-output.md``)::

    RUN_DIR/
      campaign.yaml        the campaign file as given (byte copy)
      campaign.json        the effective campaign (overrides applied), with its digest
      rules.yaml           the rule file as read (byte copy), so the archive is self-contained
      traces/rollout-00000.parquet ...
      journal.jsonl        one line per archived trace, appended (and fsynced) after its file
      run.log              what happened, line by line, across every invocation
      manifest.json        every archived trace with its file's SHA-256 and its data digest
      status.json          counts and the rollouts that did not complete, with the reason
      metrics.json         the metrics report
      verdict.json         the signed verdict (DSSE envelope)
      report.html          the run's report: a view rebuilt from the above, listed in the
                           manifest as unsigned, never evidence

A trace counts as archived only when its Parquet file exists, its journal line exists and the
file's SHA-256 matches that line: a process killed between the two writes leaves a file that
resume simply writes again.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from harness.errors import ExecutionError, TraceError
from harness.execution._types import RolloutResult, RolloutTask

if TYPE_CHECKING:
    from harness.traces import Trace

__all__ = [
    "MANIFEST_FORMAT",
    "RUN_FORMAT",
    "STATUS_FORMAT",
    "UNSIGNED_FILES",
    "RunDir",
    "TraceRecord",
    "atomic_write_json",
    "campaign_doc",
    "file_sha256",
    "incomplete_reason",
    "manifest_doc",
    "render_json",
    "status_doc",
]

#: Version tag of the run directory layout and of its JSON files.
RUN_FORMAT = "rover-harness/run/v1"
MANIFEST_FORMAT = "rover-harness/manifest/v1"
STATUS_FORMAT = "rover-harness/status/v2"  # v2: outcome spelt as in the verdict


def file_sha256(path: Path) -> str:
    """SHA-256 (hex) of a file's bytes."""
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def render_json(doc: Mapping[str, Any]) -> bytes:
    """The bytes of every JSON file in a run directory: indented, key-sorted, one final newline.

    One rendering, so ``verify`` can regenerate a file from the verdict and compare bytes.
    """
    return (json.dumps(doc, indent=2, sort_keys=True, allow_nan=False) + "\n").encode("utf-8")


def atomic_write_json(path: Path, doc: Mapping[str, Any]) -> None:
    """Write ``doc`` with :func:`render_json`, atomically."""
    _atomic_write_bytes(path, render_json(doc))


def incomplete_reason(result: RolloutResult) -> str:
    """``"<status>: <error>"``, the reason the verdict and ``status.json`` give for a rollout.

    >>> from harness.execution._types import RolloutStatus
    >>> incomplete_reason(RolloutResult(3, 9, RolloutStatus.TIMEOUT, error="rollout 3: slow"))
    'timeout: rollout 3: slow'
    """
    return f"{result.status.value}: {result.error or 'no result'}"


def campaign_doc(digest: str, content: Mapping[str, Any], policy_sha256: str) -> dict[str, Any]:
    """The content of ``campaign.json``: the effective campaign, its digest and the policy's."""
    return {
        "format": RUN_FORMAT,
        "digest": digest,
        "campaign": dict(content),
        "policy": {"sha256": policy_sha256},
    }


#: Files of a run directory that are views of the evidence, rebuilt from it, never signed.
UNSIGNED_FILES = ("report.html",)


def manifest_doc(
    records: Iterable[TraceRecord], unsigned: Iterable[str] = UNSIGNED_FILES
) -> dict[str, Any]:
    """The content of ``manifest.json``: every archived trace in plan order, and the files
    that are views, not evidence (``unsigned``: listed, never hashed or signed)."""
    ordered = sorted(records, key=lambda r: r.index)
    doc: dict[str, Any] = {"format": MANIFEST_FORMAT, "traces": [r.to_json() for r in ordered]}
    unsigned = sorted(unsigned)
    if unsigned:
        doc["unsigned"] = unsigned
    return doc


def status_doc(
    *, planned: int, completed: int, incomplete: Iterable[tuple[int, int, str]], outcome: str
) -> dict[str, Any]:
    """The content of ``status.json``; ``incomplete`` holds (index, seed, reason) triples."""
    rows = [
        {"index": i, "seed": seed, "status": reason.partition(":")[0], "reason": reason}
        for i, seed, reason in sorted(incomplete)
    ]
    return {
        "format": STATUS_FORMAT,
        "planned": planned,
        "completed": completed,
        "incomplete": rows,
        "outcome": outcome,
    }


@dataclass(frozen=True)
class TraceRecord:
    """One archived trace: where its file is and what it must hash to."""

    index: int
    seed: int
    trace_id: str
    file: str  # relative to the run directory, POSIX separators
    sha256: str  # of the file's bytes
    digest: str  # Trace.digest() of its data

    def to_json(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "seed": self.seed,
            "trace_id": self.trace_id,
            "file": self.file,
            "sha256": self.sha256,
            "digest": self.digest,
        }

    @classmethod
    def from_json(cls, doc: Mapping[str, Any]) -> TraceRecord:
        return cls(
            index=int(doc["index"]),
            seed=int(doc["seed"]),
            trace_id=str(doc["trace_id"]),
            file=str(doc["file"]),
            sha256=str(doc["sha256"]),
            digest=str(doc["digest"]),
        )


class RunDir:
    """A run directory being written (or resumed)."""

    CAMPAIGN_YAML = "campaign.yaml"
    CAMPAIGN_JSON = "campaign.json"
    RULES = "rules.yaml"
    JOURNAL = "journal.jsonl"
    LOG = "run.log"
    MANIFEST = "manifest.json"
    STATUS = "status.json"
    METRICS = "metrics.json"
    VERDICT = "verdict.json"
    TRACES = "traces"

    def __init__(self, path: Path) -> None:
        self.path = Path(path)

    # -- creation -------------------------------------------------------------------------

    @classmethod
    def create(
        cls,
        path: Path,
        *,
        campaign_source: Path | None,
        campaign_digest: str,
        campaign_content: Mapping[str, Any],
        policy_sha256: str,
        rules_source: Path | None = None,
    ) -> RunDir:
        """Start a new run directory; refuses one that already holds a run."""
        run = cls(path)
        if (run.path / cls.CAMPAIGN_JSON).exists():
            raise ExecutionError(
                f"{run.path} already holds a run (found {cls.CAMPAIGN_JSON}); pass --resume to "
                "continue it, or choose another --out directory"
            )
        (run.path / cls.TRACES).mkdir(parents=True, exist_ok=True)
        if campaign_source is not None:
            shutil.copyfile(campaign_source, run.path / cls.CAMPAIGN_YAML)
        if rules_source is not None:
            shutil.copyfile(rules_source, run.path / cls.RULES)
        atomic_write_json(
            run.path / cls.CAMPAIGN_JSON,
            campaign_doc(campaign_digest, campaign_content, policy_sha256),
        )
        return run

    @classmethod
    def open_for_resume(
        cls,
        path: Path,
        *,
        campaign_digest: str,
        policy_sha256: str | None = None,
        rules_sha256: str | None = None,
    ) -> RunDir:
        """Reopen a run directory written for the same campaign, policy and rule file.

        The digests guard against mixing traces: a checkpoint or rule file changed in place
        keeps the campaign digest (same paths) but would change what the traces mean.
        """
        run = cls(path)
        doc_path = run.path / cls.CAMPAIGN_JSON
        try:
            doc = json.loads(doc_path.read_text(encoding="utf-8"))
        except FileNotFoundError as err:
            raise ExecutionError(
                f"cannot resume {run.path}: it has no {cls.CAMPAIGN_JSON}, so it is not a run "
                "directory (or the run never started)"
            ) from err
        except json.JSONDecodeError as err:
            raise ExecutionError(
                f"cannot resume {run.path}: {doc_path} is not JSON ({err})"
            ) from err
        if doc.get("format") != RUN_FORMAT:
            raise ExecutionError(
                f"cannot resume {run.path}: expected run format {RUN_FORMAT!r}, found "
                f"{doc.get('format')!r}"
            )
        found = doc.get("digest")
        if found != campaign_digest:
            raise ExecutionError(
                f"cannot resume {run.path}: it was written for campaign digest {found}, but the "
                f"campaign (with these overrides) has digest {campaign_digest}; resume with the "
                "same campaign file and --set values"
            )
        recorded = (doc.get("policy") or {}).get("sha256")
        if policy_sha256 is not None and recorded != policy_sha256:
            raise ExecutionError(
                f"cannot resume {run.path}: the policy has changed since the run started "
                f"(sha256 {recorded}, now {policy_sha256})"
            )
        rules = run.path / cls.RULES
        if rules_sha256 is not None and (not rules.is_file() or file_sha256(rules) != rules_sha256):
            raise ExecutionError(
                f"cannot resume {run.path}: the rule file has changed since the run started "
                f"(its copy {rules} differs from the campaign's rule file)"
            )
        (run.path / cls.TRACES).mkdir(parents=True, exist_ok=True)
        return run

    # -- traces ---------------------------------------------------------------------------

    def trace_file(self, trace_id: str) -> str:
        return f"{self.TRACES}/{trace_id}.parquet"

    def persist(self, result: RolloutResult) -> TraceRecord:
        """Write a completed rollout's trace atomically, then journal it."""
        from harness.traces import write_parquet

        trace = result.trace
        if trace is None:
            raise ExecutionError(f"rollout {result.index} has no trace to archive")
        rel = self.trace_file(trace.trace_id)
        path = self.path / rel
        write_parquet(trace, path)
        record = TraceRecord(
            result.index, result.seed, trace.trace_id, rel, file_sha256(path), trace.digest()
        )
        line = json.dumps(record.to_json(), sort_keys=True) + "\n"
        with (self.path / self.JOURNAL).open("a", encoding="utf-8") as fh:
            fh.write(line)
            fh.flush()
            os.fsync(fh.fileno())
        return record

    def archived(self, tasks: Iterable[RolloutTask]) -> dict[int, TraceRecord]:
        """The planned rollouts whose trace is safely archived (file + matching journal line)."""
        wanted = {t.index: t for t in tasks}
        journal = self.path / self.JOURNAL
        found: dict[int, TraceRecord] = {}
        if not journal.exists():
            return found
        for line in journal.read_text(encoding="utf-8").splitlines():
            try:
                record = TraceRecord.from_json(json.loads(line))
            except (json.JSONDecodeError, KeyError, TypeError, ValueError):
                continue  # a line cut short by a kill: that trace is simply run again
            task = wanted.get(record.index)
            if task is None or task.seed != record.seed or task.trace_id != record.trace_id:
                continue
            path = self.path / record.file
            if path.is_file() and file_sha256(path) == record.sha256:
                found[record.index] = record
        return found

    def read_trace(self, record: TraceRecord) -> Trace:
        """Read an archived trace back, checking its data digest."""
        from harness.traces import read_parquet

        trace = read_parquet(self.path / record.file)
        if trace.digest() != record.digest:
            raise TraceError(
                f"{self.path / record.file}: trace data digest {trace.digest()} does not match "
                f"the journal's {record.digest}"
            )
        return trace

    # -- log and summary files ------------------------------------------------------------

    def log(self, message: str) -> None:
        """Append one timestamped line to ``run.log`` (wall clock: for people, not results)."""
        stamp = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        with (self.path / self.LOG).open("a", encoding="utf-8") as fh:
            fh.write(f"{stamp} {message}\n")

    def write_manifest(self, records: Iterable[TraceRecord]) -> Path:
        path = self.path / self.MANIFEST
        atomic_write_json(path, manifest_doc(records))
        return path

    def write_status(
        self, *, planned: int, completed: int, incomplete: Iterable[RolloutResult], outcome: str
    ) -> Path:
        path = self.path / self.STATUS
        rows = [(r.index, r.seed, incomplete_reason(r)) for r in incomplete]
        doc = status_doc(planned=planned, completed=completed, incomplete=rows, outcome=outcome)
        atomic_write_json(path, doc)
        return path
