"""The run directory: traces persisted as they arrive, a journal that makes resume exact.

The folder's file names, and what each holds, are :mod:`harness._runfolder`'s.

A rollout its policy failed is archived the same way, its partial trace (the samples before
the failing policy call) at the place its complete trace would have, its journal line and
manifest entry carrying the failure (``TraceRecord.failure``): a resumed run does not run it
again, so a vendor cannot retry its failures.

A trace counts as archived only when its Parquet file exists, its journal line exists and the
file's SHA-256 matches that line (and so does every file of its attachment folders, written
before the trace): a process killed between the writes leaves files that resume simply writes
again. On resume everything the journal does not vouch for is removed
(temporary files of a killed write, trace files without a matching line) and the journal is
rewritten with the vouched lines only, so a resumed archive holds exactly what a clean run
would.

A run directory has one writer: ``.lock`` is held with an exclusive OS file lock
(``flock``) from the moment the directory is created or reopened until :meth:`RunDir.close`,
and a second process (a second fresh run into the same ``--out``, a ``--resume`` of a run still
going) is refused naming the holder's pid. The kernel drops the lock when its holder dies, even
by SIGKILL, so a killed run never blocks its resume.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Final, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from harness import _runfolder as runfolder
from harness._files import (
    append_durably,
    atomic_write,
    atomic_write_json,
    file_sha256,
    is_temporary,
    read_regular,
)
from harness._runfolder import UNSIGNED_FILES
from harness._validation import summary
from harness.errors import ExecutionError, TraceError
from harness.execution._attachments import (
    Attachment,
    Kind,
    attachment_path,
    attachments_of,
    problems,
    remove_entry,
    write_attachment,
)
from harness.execution._types import RolloutResult, RolloutStatus, RolloutTask

if TYPE_CHECKING:
    from harness.traces import Trace

__all__ = [
    "MANIFEST_FORMAT",
    "RUN_FORMAT",
    "STATUS_FORMAT",
    "UNSIGNED_FILES",
    "Manifest",
    "RunDir",
    "RunRecord",
    "TraceRecord",
    "campaign_doc",
    "check_attachments",
    "incomplete_reason",
    "manifest_doc",
    "status_doc",
]

#: Version tag of the run directory layout and of its JSON files.
RUN_FORMAT: Final = "rover-harness/run/v1"
MANIFEST_FORMAT: Final = "rover-harness/manifest/v1"
STATUS_FORMAT = "rover-harness/status/v2"  # v2: outcome spelt as in the verdict


def log_stamp(when: float) -> str:
    """The UTC stamp of a ``run.log`` line, to the millisecond.

    >>> log_stamp(1765913531.0416)
    '2025-12-16T19:32:11.041Z'
    """
    whole = int(when)
    millis = min(999, int((when - whole) * 1000))
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(whole)) + f".{millis:03d}Z"


def incomplete_reason(result: RolloutResult) -> str:
    """``"<status>: <error>"``, the reason the verdict and ``status.json`` give for a rollout.

    >>> from harness.execution._types import RolloutStatus
    >>> incomplete_reason(RolloutResult(3, 9, RolloutStatus.TIMEOUT, error="rollout 3: slow"))
    'timeout: rollout 3: slow'
    """
    return f"{result.status.value}: {result.error or 'no result'}"


class PolicyDigest(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    sha256: str


class RunRecord(BaseModel):
    """``campaign.json``: the effective campaign, its digest and the policy's, which a resume
    must match."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    format: Literal["rover-harness/run/v1"] = RUN_FORMAT
    digest: str
    campaign: dict[str, Any]
    policy: PolicyDigest


def campaign_doc(digest: str, content: Mapping[str, Any], policy_sha256: str) -> dict[str, Any]:
    """The content of ``campaign.json``."""
    policy = PolicyDigest(sha256=policy_sha256)
    return RunRecord(digest=digest, campaign=dict(content), policy=policy).model_dump()


def manifest_doc(
    records: Iterable[TraceRecord], unsigned: Iterable[str] = UNSIGNED_FILES
) -> dict[str, Any]:
    """The content of ``manifest.json`` (``unsigned``: the files that are views)."""
    traces = tuple(sorted(records, key=lambda r: r.index))
    return Manifest(traces=traces, unsigned=tuple(sorted(unsigned))).model_dump(mode="json")


def check_attachments(
    run_dir: Path, manifest: object, traces: Iterable[str], where: str
) -> tuple[list[str], set[str]]:
    """Check every attachment ``manifest.json`` lists against the files; ``verify`` calls it.

    Args:
        run_dir: the run directory.
        manifest: the parsed ``manifest.json``.
        traces: the trace ids the verdict lists (an attachment of any other trace is a reason).
        where: the manifest's path, for messages.

    Returns:
        The reasons the attachments are not intact, and the folder names (in ``traces/``) they
        occupy. Whether the manifest's listing is the one the signed traces vouch for is
        checked when ``manifest.json`` is regenerated from them (``reevaluate_run``).
    """
    try:
        listing = Manifest.model_validate(manifest)
    except ValidationError as err:
        return [f"{where}: {summary(err, Manifest)}"], set()
    signed = set(traces)
    reasons: list[str] = []
    names: set[str] = set()
    for i, entry in enumerate(listing.traces):
        at = f"{where}: traces[{i}]"
        if entry.attachments and entry.trace_id not in signed:
            reasons.append(
                f"{at}: attachments of trace {entry.trace_id!r}, which the verdict lacks"
            )
            continue
        for kind, att in sorted(entry.attachments.items()):
            expected = attachment_path(entry.trace_id, kind)
            if att.path != expected:
                reasons.append(f"{at}: attachment {kind!r} is at {att.path!r}, not {expected!r}")
                continue
            names.add(Path(att.path).name)
            reasons += problems(run_dir, kind, att)
    return reasons, names


def status_doc(
    *,
    planned: int,
    completed: int,
    incomplete: Iterable[tuple[int, int, str]],
    outcome: str,
    policy_failed: Iterable[tuple[int, int, str]] = (),
) -> dict[str, Any]:
    """The content of ``status.json``; ``incomplete`` and ``policy_failed`` hold (index, seed,
    reason) triples (``policy_failed`` is left out when empty)."""
    rows = [
        {"index": i, "seed": seed, "status": reason.partition(":")[0], "reason": reason}
        for i, seed, reason in sorted(incomplete)
    ]
    doc: dict[str, Any] = {
        "format": STATUS_FORMAT,
        "planned": planned,
        "completed": completed,
        "incomplete": rows,
        "outcome": outcome,
    }
    failed = [{"index": i, "seed": seed, "reason": why} for i, seed, why in sorted(policy_failed)]
    if failed:
        doc["policy_failed"] = failed
    return doc


class TraceRecord(BaseModel):
    """One archived trace (a journal line, an entry of ``manifest.json``): where its file is,
    what it must hash to, and the folders attached to it (listed only when there are any).
    ``failure`` is set for the partial trace of a rollout its policy failed: why it failed.
    ``attempts`` is how many attempts the rollout took (left out when 1)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    index: int
    seed: int
    trace_id: str
    file: str  # relative to the run directory, POSIX separators
    sha256: str  # of the file's bytes
    digest: str  # Trace.digest() of its data
    attachments: Annotated[
        dict[Kind, Attachment], Field(exclude_if=lambda attachments: not attachments)
    ] = {}
    failure: Annotated[str | None, Field(exclude_if=lambda failure: failure is None)] = None
    attempts: Annotated[int, Field(ge=1, exclude_if=lambda attempts: attempts == 1)] = 1

    def line(self) -> bytes:
        """The record as a journal line."""
        return (json.dumps(self.model_dump(mode="json"), sort_keys=True) + "\n").encode("utf-8")


class Manifest(BaseModel):
    """``manifest.json``: every archived trace in plan order, and the files that are views, not
    evidence (``unsigned``: listed, never hashed or signed; absent when there are none)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    format: Literal["rover-harness/manifest/v1"] = MANIFEST_FORMAT
    traces: tuple[TraceRecord, ...]
    unsigned: Annotated[tuple[str, ...], Field(exclude_if=lambda names: not names)] = ()


class RunDir:
    """A run directory being written (or resumed)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._lock_fd: int | None = None

    # -- the one-writer lock --------------------------------------------------------------

    def _lock(self) -> None:
        """Take the run directory's lock (creating the directory), or refuse naming its holder."""
        lock = self.path / runfolder.LOCK
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            # read-only: a file held open for writing would keep the file system from being
            # remounted read-only (the pid is written through a second, short-lived descriptor)
            fd = os.open(lock, os.O_RDONLY | os.O_CREAT, 0o666)
        except OSError as err:
            raise ExecutionError(
                f"{self.path}: cannot create the run directory: {err.strerror or err}"
            ) from err
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as err:
            holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "unknown"
            os.close(fd)
            raise ExecutionError(
                f"{self.path} is being written by another process (pid {holder} holds "
                f"{runfolder.LOCK}); a run directory has one writer: wait for it to finish, or "
                "choose another --out directory"
            ) from err
        except OSError as err:
            os.close(fd)
            raise ExecutionError(f"{self.path}: cannot lock the run directory: {err}") from err
        with contextlib.suppress(OSError):  # the pid is for the message above only
            lock.write_text(f"{os.getpid()}\n", encoding="ascii")
        self._lock_fd = fd

    def close(self) -> None:
        """Release the lock (the kernel also does when the process dies)."""
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    def __enter__(self) -> RunDir:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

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
        """Start a new run directory, locked; refuses one that already holds a run."""
        run = cls(path)
        run._lock()
        try:
            run._refuse_taken()
            (run.path / runfolder.TRACES).mkdir(exist_ok=True)
            copies = {runfolder.CAMPAIGN_YAML: campaign_source, runfolder.RULES: rules_source}
            for name, source in copies.items():
                if source is not None:
                    atomic_write(run.path / name, read_regular(source))
            atomic_write_json(
                run.path / runfolder.CAMPAIGN_JSON,
                campaign_doc(campaign_digest, campaign_content, policy_sha256),
            )
        except BaseException:
            run.close()
            raise
        return run

    @classmethod
    def check_free(cls, path: str | Path) -> None:
        """Refuse a folder that already holds a run (:meth:`create` checks again, locked;
        the CLI checks first, before Ray starts).

        Raises:
            ExecutionError: ``path`` has a ``campaign.json``; when another process is writing
                that run, the message names it, as :meth:`create`'s does.
        """
        if (Path(path) / runfolder.CAMPAIGN_JSON).exists():
            with cls(Path(path)) as run:
                run._lock()  # refuses naming the writer when there is one
                run._refuse_taken()

    def _refuse_taken(self) -> None:
        if (self.path / runfolder.CAMPAIGN_JSON).exists():
            raise ExecutionError(
                f"{self.path} already holds a run (found {runfolder.CAMPAIGN_JSON}); pass --resume "
                "to continue it, or choose another --out directory"
            )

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
        if not (run.path / runfolder.CAMPAIGN_JSON).is_file():
            raise ExecutionError(
                f"cannot resume {run.path}: it has no {runfolder.CAMPAIGN_JSON}, so it is not a "
                "run directory (or the run never started)"
            )
        run._lock()
        try:
            run._check_resumable(campaign_digest, policy_sha256, rules_sha256)
            (run.path / runfolder.TRACES).mkdir(exist_ok=True)
        except BaseException:
            run.close()
            raise
        return run

    def _check_resumable(
        self, campaign_digest: str, policy_sha256: str | None, rules_sha256: str | None
    ) -> None:
        doc_path = self.path / runfolder.CAMPAIGN_JSON
        try:
            doc = RunRecord.model_validate_json(read_regular(doc_path))
        except OSError as err:
            raise ExecutionError(
                f"cannot resume {self.path}: cannot read {doc_path}: {err.strerror or err}"
            ) from err
        except ValidationError as err:
            raise ExecutionError(
                f"cannot resume {self.path}: {doc_path} is not a {RUN_FORMAT} record: "
                + summary(err, RunRecord)
            ) from err
        found = doc.digest
        if found != campaign_digest:
            raise ExecutionError(
                f"cannot resume {self.path}: it was written for campaign digest {found}, but the "
                f"campaign (with these overrides) has digest {campaign_digest}; resume with the "
                "same campaign file and --set values"
            )
        recorded = doc.policy.sha256
        if policy_sha256 is not None and recorded != policy_sha256:
            raise ExecutionError(
                f"cannot resume {self.path}: the policy has changed since the run started "
                f"(sha256 {recorded}, now {policy_sha256})"
            )
        rules = self.path / runfolder.RULES
        if rules_sha256 is not None and (not rules.is_file() or file_sha256(rules) != rules_sha256):
            raise ExecutionError(
                f"cannot resume {self.path}: the rule file has changed since the run started "
                f"(its copy {rules} differs from the campaign's rule file)"
            )

    # -- traces ---------------------------------------------------------------------------

    def trace_file(self, trace_id: str) -> str:
        return runfolder.trace_file(trace_id)

    def persist(self, result: RolloutResult) -> TraceRecord:
        """Write a rollout's attachments and trace atomically, then journal it: a completed
        rollout's, or a policy-failed one's partial trace (journaled with its failure).

        Raises:
            AttachmentError: the attached bytes are not those the trace's meta vouches for.
        """
        from harness.traces import write_parquet

        trace = result.trace
        if trace is None:
            raise ExecutionError(f"rollout {result.index} has no trace to archive")
        attachments = attachments_of(trace.meta, f"trace {trace.trace_id!r}")
        if set(attachments) != set(result.attached):
            raise TraceError(
                f"trace {trace.trace_id!r}: its meta lists attachments "
                f"{sorted(attachments)}, the result carries {sorted(result.attached)}"
            )
        for kind, att in attachments.items():
            write_attachment(self.path, att, result.attached[kind])
        rel = self.trace_file(trace.trace_id)
        path = self.path / rel
        write_parquet(trace, path)
        record = TraceRecord(
            index=result.index,
            seed=result.seed,
            trace_id=trace.trace_id,
            file=rel,
            sha256=file_sha256(path),
            digest=trace.digest(),
            attachments=attachments,
            failure=result.error if result.status is RolloutStatus.POLICY_FAILED else None,
            attempts=result.attempts,
        )
        append_durably(self.path / runfolder.JOURNAL, record.line())
        return record

    def archived(self, tasks: Iterable[RolloutTask]) -> dict[int, TraceRecord]:
        """The planned rollouts whose trace is safely archived (file + matching journal line),
        the policy-failed ones among them (``failure`` set)."""
        wanted = {t.index: t for t in tasks}
        journal = self.path / runfolder.JOURNAL
        found: dict[int, TraceRecord] = {}
        if not journal.exists():
            return found
        text = read_regular(journal, what="a journal").decode("utf-8", errors="replace")
        for line in text.splitlines():
            try:
                record = TraceRecord.model_validate_json(line)
            except ValueError:
                continue  # a line cut short by a kill: that trace is simply run again
            task = wanted.get(record.index)
            if task is None or task.seed != record.seed or task.trace_id != record.trace_id:
                continue
            path = self.path / record.file
            if (
                path.is_file()
                and file_sha256(path) == record.sha256
                and all(
                    a.path == attachment_path(record.trace_id, kind)
                    for kind, a in record.attachments.items()
                )
                and not any(problems(self.path, *item) for item in record.attachments.items())
            ):
                found[record.index] = record
        return found

    def keep_only(self, records: Mapping[int, TraceRecord]) -> list[str]:
        """Remove what the journal does not vouch for; returns the names removed.

        Called on resume with :meth:`archived`'s records: temporary files a killed write left
        (here and in ``traces/``) and trace files and attachment folders without a vouching
        journal line are deleted (a folder whole: a kill mid-copy leaves no half bag), and the
        journal is rewritten (atomically) with one line per vouched trace, so a line cut short
        by a kill cannot swallow the next one appended.
        """
        keep = {Path(r.file).name for r in records.values()}
        keep |= {Path(a.path).name for r in records.values() for a in r.attachments.values()}
        removed: list[str] = []
        traces = self.path / runfolder.TRACES
        for folder in (self.path, traces):
            if not folder.is_dir():
                continue
            for entry in sorted(folder.iterdir()):
                # compared by path: a run directory may itself be called "traces"
                stray = is_temporary(entry.name) or (folder == traces and entry.name not in keep)
                if stray and (folder == traces or not entry.is_dir()):
                    remove_entry(entry)
                    removed.append(str(entry.relative_to(self.path)))
        lines = [r.line() for _, r in sorted(records.items())]
        journal = self.path / runfolder.JOURNAL
        if journal.exists() or lines:
            atomic_write(journal, b"".join(lines))
        return removed

    def read_trace(self, record: TraceRecord, *, samples: int) -> Trace:
        """Read an archived trace back (of at most ``samples`` rows: ``read_parquet``),
        checking its data digest."""
        from harness.traces import read_parquet

        trace = read_parquet(self.path / record.file, samples=samples)
        if trace.digest() != record.digest:
            raise TraceError(
                f"{self.path / record.file}: trace data digest {trace.digest()} does not match "
                f"the journal's {record.digest}"
            )
        return trace

    # -- log and summary files ------------------------------------------------------------

    def log(self, message: str) -> None:
        """Append one timestamped line to ``run.log`` (wall clock to the millisecond: for
        people and the speed benchmark, not results)."""
        stamp = log_stamp(time.time())
        with (self.path / runfolder.LOG).open("a", encoding="utf-8") as fh:
            fh.write(f"{stamp} {message}\n")

    def write_manifest(self, records: Iterable[TraceRecord]) -> Path:
        path = self.path / runfolder.MANIFEST
        atomic_write_json(path, manifest_doc(records))
        return path

    def write_status(
        self,
        *,
        planned: int,
        completed: int,
        incomplete: Iterable[RolloutResult],
        outcome: str,
        policy_failed: Iterable[TraceRecord] = (),
    ) -> Path:
        path = self.path / runfolder.STATUS
        rows = [(r.index, r.seed, incomplete_reason(r)) for r in incomplete]
        failed = [(r.index, r.seed, r.failure or "") for r in policy_failed]
        doc = status_doc(
            planned=planned,
            completed=completed,
            incomplete=rows,
            outcome=outcome,
            policy_failed=failed,
        )
        atomic_write_json(path, doc)
        return path
