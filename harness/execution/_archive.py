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
import stat
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Final, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from harness import _runfolder as runfolder
from harness._files import MAX_TRACE_BYTES, NotRegularFileError, is_temporary, read_regular
from harness._runfolder import UNSIGNED_FILES, RunFolder
from harness._validation import summary
from harness.errors import ExecutionError, TraceError
from harness.execution._attachments import (
    Attachment,
    Kind,
    attachment_path,
    attachments_of,
    problems,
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
    run: RunFolder, manifest: object, traces: Iterable[str], where: str
) -> tuple[list[str], set[str]]:
    """Check every attachment ``manifest.json`` lists against the files; ``verify`` calls it.

    Args:
        run: the run directory, open.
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
            reasons += problems(run, kind, att)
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
    """A run directory being written (or resumed); every file of it is written, read and
    removed through its :class:`~harness._runfolder.RunFolder` (``folder``)."""

    def __init__(self, path: Path, folder: RunFolder | None = None) -> None:
        """An existing run directory at ``path`` (held open: ``folder``, opened if not given);
        :meth:`create` and :meth:`open_for_resume` start or continue one, locked."""
        self.path = Path(path)
        self.folder = folder if folder is not None else RunFolder.open(path)
        self._lock_fd: int | None = None

    # -- the one-writer lock --------------------------------------------------------------

    def _lock(self) -> None:
        """Take the run directory's lock (creating ``.lock``), or refuse naming its holder."""
        try:
            # read-only: a file held open for writing would keep the file system from being
            # remounted read-only (the pid is written through a second, short-lived descriptor)
            fd = self.folder.open_lock()
        except OSError as err:
            raise ExecutionError(
                f"{self.path}: cannot create {runfolder.LOCK}: {err.strerror or err}"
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
            self.folder.overwrite(runfolder.LOCK, f"{os.getpid()}\n".encode("ascii"))
        self._lock_fd = fd

    def close(self) -> None:
        """Release the lock (the kernel also does when the process dies) and the folder."""
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None
        self.folder.close()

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
        """Start a new run directory, locked, in a new or empty folder (:meth:`check_free`)."""
        cls.check_free(path)
        run = cls(path, _open_folder(path, create=True))
        try:
            run._lock()
            run._refuse_taken()
            run.folder.mkdir(runfolder.TRACES)
            copies = {runfolder.CAMPAIGN_YAML: campaign_source, runfolder.RULES: rules_source}
            for name, source in copies.items():
                if source is not None:
                    run.folder.write(name, read_regular(source))
            run.folder.write_json(
                runfolder.CAMPAIGN_JSON,
                campaign_doc(campaign_digest, campaign_content, policy_sha256),
            )
        except BaseException:
            run.close()
            raise
        return run

    @classmethod
    def check_free(cls, path: str | Path) -> None:
        """Refuse a folder a new run cannot start in, before anything is written in it
        (:meth:`create` checks again; the CLI checks first, before Ray starts).

        A new run starts in a new folder, an empty one, or one a start left before its
        ``campaign.json`` (nothing but ``.lock``, an empty ``traces/``, ``campaign.yaml``,
        ``rules.yaml``). A folder holding a run is refused (``--resume`` continues it), and so
        is any other folder (the user's own files are never written over) or file.

        Raises:
            ExecutionError: the folder cannot take a new run; when another process is writing
                the run there, the message names it, as :meth:`create`'s does.
        """
        target = Path(path)
        if not os.path.lexists(target):
            return
        with cls(target, _open_folder(target)) as run:
            found = run.folder.foreign_entry()
            if found is None and runfolder.CAMPAIGN_JSON in run.folder.listdir():
                run._lock()  # refuses naming the writer when there is one
                run._refuse_taken()
            found = found or _not_a_start(run.folder)
            if found is not None:
                raise ExecutionError(
                    f"{target}: cannot start a run there: {found}; --out must be a new or "
                    "empty folder (or, with --resume, a run folder), and nothing was written"
                )

    def _refuse_taken(self) -> None:
        if runfolder.CAMPAIGN_JSON in self.folder.listdir():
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
        keeps the campaign digest (same paths) but would change what the traces mean. A run
        folder whose own entries include a link, FIFO or device is refused before anything is
        written (``traces`` a link to another folder: resuming would write and delete there).
        """
        if not runfolder.is_run_folder(path):
            raise ExecutionError(
                f"cannot resume {path}: it has no {runfolder.CAMPAIGN_JSON}, so it is not a "
                "run directory (or the run never started)"
            )
        run = cls(path, _open_folder(path))
        try:
            found = run.folder.foreign_entry()
            if found is not None:
                raise ExecutionError(
                    f"cannot resume {run.path}: {found}; the harness never follows a run "
                    "folder's entries out of it, so nothing was changed: put the folder's own "
                    "files back in their place, or start a new run"
                )
            run._lock()
            run._check_resumable(campaign_digest, policy_sha256, rules_sha256)
            run.folder.mkdir(runfolder.TRACES)
        except BaseException:
            run.close()
            raise
        return run

    def _check_resumable(
        self, campaign_digest: str, policy_sha256: str | None, rules_sha256: str | None
    ) -> None:
        doc_path = self.path / runfolder.CAMPAIGN_JSON
        try:
            doc = RunRecord.model_validate_json(self.folder.read(runfolder.CAMPAIGN_JSON))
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
        rules = runfolder.RULES
        if rules_sha256 is not None and (
            not self.folder.is_file(rules) or self.folder.sha256(rules) != rules_sha256
        ):
            raise ExecutionError(
                f"cannot resume {self.path}: the rule file has changed since the run started "
                f"(its copy {self.path / rules} differs from the campaign's rule file)"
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
        from harness.traces import parquet_bytes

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
            write_attachment(self.folder, att, result.attached[kind])
        rel = self.trace_file(trace.trace_id)
        self.folder.write(rel, parquet_bytes(trace))
        record = TraceRecord(
            index=result.index,
            seed=result.seed,
            trace_id=trace.trace_id,
            file=rel,
            sha256=self.folder.sha256(rel),
            digest=trace.digest(),
            attachments=attachments,
            failure=result.error if result.status is RolloutStatus.POLICY_FAILED else None,
            attempts=result.attempts,
        )
        self.folder.append(runfolder.JOURNAL, record.line())
        return record

    def archived(self, tasks: Iterable[RolloutTask]) -> dict[int, TraceRecord]:
        """The planned rollouts whose trace is safely archived (file + matching journal line),
        the policy-failed ones among them (``failure`` set)."""
        wanted = {t.index: t for t in tasks}
        found: dict[int, TraceRecord] = {}
        if not self.folder.is_file(runfolder.JOURNAL):
            return found
        raw = self.folder.read(runfolder.JOURNAL, what="a journal")
        for line in raw.decode("utf-8", errors="replace").splitlines():
            try:
                record = TraceRecord.model_validate_json(line)
            except ValueError:
                continue  # a line cut short by a kill: that trace is simply run again
            task = wanted.get(record.index)
            if task is None or task.seed != record.seed or task.trace_id != record.trace_id:
                continue
            if (
                record.file == self.trace_file(record.trace_id)
                and self.folder.is_file(record.file)
                and self.folder.sha256(record.file) == record.sha256
                and all(
                    a.path == attachment_path(record.trace_id, kind)
                    for kind, a in record.attachments.items()
                )
                and not any(problems(self.folder, *item) for item in record.attachments.items())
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
        keep = {r.file for r in records.values()}
        keep |= {a.path for r in records.values() for a in r.attachments.values()}
        removed: list[str] = []
        for name in self.folder.listdir():
            st = self.folder.stat(name)
            if is_temporary(name) and st is not None and not stat.S_ISDIR(st.st_mode):
                self.folder.remove(name)
                removed.append(name)
        for name in self.folder.listdir(runfolder.TRACES):
            entry = f"{runfolder.TRACES}/{name}"
            if is_temporary(name) or entry not in keep:
                self.folder.remove(entry)
                removed.append(entry)
        lines = [r.line() for _, r in sorted(records.items())]
        if self.folder.is_file(runfolder.JOURNAL) or lines:
            self.folder.write(runfolder.JOURNAL, b"".join(lines))
        return removed

    def read_trace(self, record: TraceRecord, *, samples: int) -> Trace:
        """Read an archived trace back (of at most ``samples`` rows: ``read_parquet``),
        checking its data digest."""
        from harness.traces import read_parquet

        path = self.path / record.file
        data = self.folder.read(record.file, max_bytes=MAX_TRACE_BYTES, what="a trace")
        trace = read_parquet(path, data, samples=samples)
        if trace.digest() != record.digest:
            raise TraceError(
                f"{path}: trace data digest {trace.digest()} does not match the journal's "
                f"{record.digest}"
            )
        return trace

    # -- log and summary files ------------------------------------------------------------

    def log(self, message: str) -> None:
        """Append one timestamped line to ``run.log`` (wall clock to the millisecond: for
        people and the speed benchmark, not results)."""
        stamp = log_stamp(time.time())
        self.folder.append(runfolder.LOG, f"{stamp} {message}\n".encode())

    def write_manifest(self, records: Iterable[TraceRecord]) -> Path:
        return self.folder.write_json(runfolder.MANIFEST, manifest_doc(records))

    def write_status(
        self,
        *,
        planned: int,
        completed: int,
        incomplete: Iterable[RolloutResult],
        outcome: str,
        policy_failed: Iterable[TraceRecord] = (),
    ) -> Path:
        rows = [(r.index, r.seed, incomplete_reason(r)) for r in incomplete]
        failed = [(r.index, r.seed, r.failure or "") for r in policy_failed]
        doc = status_doc(
            planned=planned,
            completed=completed,
            incomplete=rows,
            outcome=outcome,
            policy_failed=failed,
        )
        return self.folder.write_json(runfolder.STATUS, doc)


def _open_folder(path: str | Path, *, create: bool = False) -> RunFolder:
    """:meth:`RunFolder.open`, its refusals as :class:`ExecutionError`."""
    try:
        return RunFolder.open(path, create=create)
    except NotRegularFileError as err:  # a file or a device
        raise ExecutionError(
            f"{path}: cannot use it as a run directory: {err.strerror}; --out must be a "
            "new or empty folder (or, with --resume, a run folder)"
        ) from err
    except OSError as err:
        what = "create" if create else "open"
        raise ExecutionError(
            f"{path}: cannot {what} the run directory: {err.strerror or err}"
        ) from err


#: What a start leaves before it writes ``campaign.json`` (a start killed then may start again).
_START = frozenset((runfolder.LOCK, runfolder.TRACES, runfolder.CAMPAIGN_YAML, runfolder.RULES))


def _not_a_start(folder: RunFolder) -> str | None:
    """Why ``folder`` is neither empty nor left by a start (its other entries), or ``None``."""
    others = [n for n in folder.listdir() if n not in _START and not is_temporary(n)]
    others += [f"{runfolder.TRACES}/{n}" for n in _traces_of(folder)]
    if not others:
        return None
    shown = ", ".join(others[:5]) + (f" and {len(others) - 5} more" if len(others) > 5 else "")
    return f"the folder is not empty and holds no run (it holds {shown})"


def _traces_of(folder: RunFolder) -> list[str]:
    return folder.listdir(runfolder.TRACES) if runfolder.TRACES in folder.listdir() else []
