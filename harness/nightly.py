"""Scheduled (nightly) certification of policy checkpoints, and the ledger that remembers it.

A scheduler (cron, a systemd timer, a CI schedule) runs ``rover-harness nightly`` every night.
It looks at the checkpoints in a folder and certifies each one the **ledger** holds no verdict
for *under tonight's conditions*: a ledger line counts only when it was issued for the same
checkpoint bytes, the same effective campaign, the same rule file and the same code
(:class:`CertificationKey`), so changing the rules, the sample size or the harness re-certifies
every checkpoint. The ledger is a JSON Lines file of DSSE envelopes (``*.intoto.jsonl``), one per
verdict, chained (each line signs the digest of the one before: a dropped, duplicated or moved
line breaks it); every line is verified with the public key whenever it is read.

A night that dies (SIGKILL, a full disk) leaves a run directory without a ledger line: the next
night resumes it, or starts it again when it cannot be resumed. A checkpoint that cannot be
certified (a corrupt file) is reported as an error and the others are still certified.

The checkpoint folder is the vendor's: the night reads only regular files inside it, never what
a symbolic link there points to, and certifies a copy of each checkpoint in a folder of its own
(``OUT/checkpoints/<sha256>/<name>``), so the bytes it hashed are the bytes that run. A file name
is a value, never YAML text (``policy.path`` is set as a structured override); the night's line,
the ledger and the statement name the same file and sha256, and a name that no verdict can
record (not UTF-8) is refused.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import re
import stat
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from enum import Enum
from pathlib import Path, PurePath
from typing import TYPE_CHECKING, Any

from harness._files import atomic_write, load_json, read_regular
from harness._runfolder import is_run_folder
from harness._text import printable
from harness.errors import (
    CampaignError,
    ExecutionError,
    HarnessError,
    PolicyError,
    VerificationError,
)

if TYPE_CHECKING:
    from cryptography.hazmat.primitives.asymmetric.ed25519 import (
        Ed25519PrivateKey,
        Ed25519PublicKey,
    )

    from harness.campaign import Campaign
    from harness.execution import Executor
    from harness.verdict import VerifiedStatement

__all__ = [
    "LEDGER_CHAIN",
    "CertificationKey",
    "CheckpointOrder",
    "CheckpointState",
    "LedgerEntry",
    "LedgerLines",
    "NightlyResult",
    "Regression",
    "RequirementLine",
    "append_to_ledger",
    "campaign_key_digest",
    "certify_new",
    "overall_exit_status",
    "read_ledger",
    "read_ledger_lines",
    "regressions",
    "requirement_lines",
    "shown_name",
    "unmet",
]


def shown_name(name: str) -> str:
    r"""A checkpoint's file name as the night and the ledger print it: a Python string literal,
    so that no quote, ``#``, newline or control character in a name can break a line or pass
    for another; a name that is not UTF-8 is the literal of its bytes.

    >>> print(shown_name("x.zip #.zip"), shown_name("two\nlines.zip"), shown_name("b\udcff.zip"))
    'x.zip #.zip' 'two\nlines.zip' b'b\xff.zip'
    """
    return repr(name) if _is_utf8(name) else repr(os.fsencode(name))


def _is_utf8(name: str) -> bool:
    """Whether a file name (``os.fsdecode``'d) was valid UTF-8, i.e. holds no surrogates."""
    try:
        name.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def campaign_key_digest(content: Mapping[str, Any]) -> str:
    """sha256 of the effective campaign without ``policy.path``: the checkpoint is named by its
    bytes in the key, so moving or renaming it does not re-certify it.

    >>> a = {"name": "x", "policy": {"kind": "sb3", "path": "/a/c.zip"}}
    >>> b = {"name": "x", "policy": {"kind": "sb3", "path": "/b/renamed.zip"}}
    >>> campaign_key_digest(a) == campaign_key_digest(b)
    True
    """
    from harness._files import canonical_json

    doc = json.loads(json.dumps(content))
    if isinstance(doc.get("policy"), dict):
        doc["policy"].pop("path", None)
    return hashlib.sha256(canonical_json(doc)).hexdigest()


@dataclass(frozen=True)
class CertificationKey:
    """Everything that decides a verdict: a ledger line counts for tonight only if all match.

    ``code`` is ``None`` for a verdict that does not name its code (such a line never matches);
    ``env`` is the digest of a backend outside the harness (``harness.registry.env_code``),
    ``None`` for the harness's own backends.
    """

    policy_sha256: str
    campaign: str
    rules_sha256: str
    code: str | None
    env: str | None = None

    def short(self) -> str:
        """Eight hex digits naming the key (in run folder names)."""
        parts = (self.policy_sha256, self.campaign, self.rules_sha256, self.code or "")
        text = "\n".join((*parts, self.env) if self.env is not None else parts)
        return hashlib.sha256(text.encode("utf-8")).hexdigest()[:8]

    def differences(self, other: CertificationKey) -> list[str]:
        """What differs from ``other`` (for "re-certifying because ..." lines)."""
        names = ("policy_sha256", "campaign", "rules_sha256", "code", "env")
        labels = {"policy_sha256": "checkpoint", "rules_sha256": "rules"}
        return [labels.get(n, n) for n in names if getattr(self, n) != getattr(other, n)]


@dataclass(frozen=True)
class RequirementLine:
    """One requirement of a ledger verdict, as the ledger commands print it."""

    rule: str
    k: int
    n: int
    threshold: float
    confidence: float
    lower_bound: float
    status: str

    @property
    def rate(self) -> float:
        return self.k / self.n if self.n else 0.0

    def describe(self) -> str:
        return (
            f"{self.rule} {self.k}/{self.n} lower bound {self.lower_bound:.3f} at "
            f"{self.confidence:.0%} vs {self.threshold:g}: {self.status}"
        )


def requirement_lines(results: Sequence[Any]) -> tuple[RequirementLine, ...]:
    """``harness.verdict.RequirementResult`` values as ledger lines."""
    return tuple(
        RequirementLine(
            r.rule, r.k, r.n, r.threshold, r.confidence, r.lower_bound, str(r.status.value)
        )
        for r in results
    )


def unmet(lines: Sequence[RequirementLine]) -> str:
    """The requirements that did not pass, one clause each ("" when all passed)."""
    return "; ".join(r.describe() for r in lines if r.status != "passed")


@dataclass(frozen=True)
class LedgerEntry:
    """One verified line of the ledger."""

    line: int
    policy: str
    policy_sha256: str
    outcome: str
    campaign_name: str
    campaign_digest: str
    key: CertificationKey
    issued_at: str | None
    requirements: tuple[RequirementLine, ...]
    payload_sha256: str
    #: the verdict's run registry account: its weakest claim level ``1 − Σα`` and how many runs
    #: of the claim were registered up to it (``None``: a verdict without a registry block)
    claim_level: float | None = None
    registered_runs: int | None = None

    def registry_text(self) -> str:
        if self.claim_level is None or self.registered_runs is None:
            return "no run registry record"
        return f"claim level {self.claim_level:.4g} ({self.registered_runs} registered run(s))"


def _entry(number: int, vs: VerifiedStatement, payload: bytes) -> list[LedgerEntry]:
    p = vs.predicate
    reqs = requirement_lines(vs.requirements)
    record = p.registry
    level = None if record is None else min(record.claim_confidence.values(), default=None)
    return [
        LedgerEntry(
            line=number,
            policy=s.name,
            policy_sha256=s.sha256,
            outcome=str(vs.outcome.name),
            campaign_name=p.campaign.name,
            campaign_digest=p.campaign.digest.sha256,
            key=CertificationKey(
                s.sha256,
                campaign_key_digest(p.campaign.content),
                p.rules.digest.sha256,
                p.code.digest,
                None if p.env_code is None else p.env_code.digest.sha256,
            ),
            issued_at=p.issued_at,
            requirements=reqs,
            payload_sha256=hashlib.sha256(payload).hexdigest(),
            claim_level=level,
            registered_runs=None if record is None else len(record.registered),
        )
        for s in vs.subjects
    ]


#: The chain kind of a ledger file (``harness.verdict`` chain: each line names the one before).
LEDGER_CHAIN = "rover-harness/nightly-ledger"


@dataclass(frozen=True)
class LedgerLines:
    """Every line of a ledger, checked: ``lines`` holds each line's entries, or why it is
    INVALID (a verdict that does not verify, a break of the chain); ``checked`` counts them."""

    lines: list[tuple[int, list[LedgerEntry] | str]]
    checked: int

    @property
    def invalid(self) -> list[tuple[int, str]]:
        return [(n, why) for n, why in self.lines if isinstance(why, str)]


def read_ledger_lines(path: Path, public_key: Ed25519PublicKey) -> LedgerLines:
    """Every line of the ledger: its entries, or why it is INVALID.

    A ledger is a chain (``harness.verdict.read_chain``): a line dropped, duplicated or moved,
    or a last line cut short, is INVALID where it breaks the chain; each line holds one verdict
    envelope, verified too. A ledger of unchained lines (plain verdict envelopes, as nightly
    wrote them before) is refused line by line: it cannot show a dropped or duplicated line.

    Raises:
        VerificationError: the ledger cannot be read (not a regular file, too large).
    """
    from harness.verdict import read_chain, read_envelope, verify_envelope

    chain = read_chain(path, LEDGER_CHAIN, public_key, what="a ledger")
    out: list[tuple[int, list[LedgerEntry] | str]] = [
        (number, f"breaks the chain: {why}") for number, why in chain.problems
    ]
    for line in chain.lines:
        doc = line.body.get("verdict")
        try:
            if not isinstance(doc, dict):  # verify_envelope would take a string for a path
                raise VerificationError("expected a DSSE envelope object")
            vs = verify_envelope(doc, public_key)
            payload = read_envelope(doc, source=f"{path}:{line.seq}").payload
        except (ValueError, HarnessError) as err:  # signature and statement errors
            out.append((line.seq, f"not a valid verdict: {err}"))
            continue
        out.append((line.seq, _entry(line.seq, vs, payload)))
    out.sort(key=lambda item: item[0])
    return LedgerLines(out, chain.checked)


def read_ledger(path: Path, public_key: Ed25519PublicKey) -> list[LedgerEntry]:
    """Read and verify every line of the ledger (a missing or empty ledger is an empty history).

    Raises:
        VerificationError: a line is INVALID (names the line).
    """
    entries: list[LedgerEntry] = []
    for number, found in read_ledger_lines(path, public_key).lines:
        if isinstance(found, str):
            raise VerificationError(f"{path}:{number}: {found}")
        entries.extend(found)
    return entries


def append_to_ledger(path: Path, verdict: Path, private_key: Ed25519PrivateKey) -> int:
    """Append one verdict envelope as the ledger's next line (chained, signed, under the
    ledger's lock, in one ``write``) and return its line number; a broken ledger is never
    extended."""
    from harness.verdict import locked_chain

    envelope = load_json(read_regular(verdict, what="a verdict"))
    path.parent.mkdir(parents=True, exist_ok=True)
    with locked_chain(path, LEDGER_CHAIN, private_key, what="a ledger") as ledger:
        return ledger.append({"verdict": envelope}).seq


# -- regressions ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Regression:
    """A checkpoint doing worse on a requirement than the one certified before it."""

    campaign: str
    rule: str
    before: LedgerEntry
    after: LedgerEntry
    was: RequirementLine
    now: RequirementLine

    def describe(self) -> str:
        change = (
            f"{self.was.status} -> {self.now.status}" if self.was.status != self.now.status else ""
        )
        return (
            f"regression in {self.campaign!r} on {self.rule}: {shown_name(self.after.policy)} "
            f"(line {self.after.line}) {self.now.k}/{self.now.n} = {self.now.rate:.1%}, its "
            f"predecessor {shown_name(self.before.policy)} (line {self.before.line}) {self.was.k}/"
            f"{self.was.n} = {self.was.rate:.1%}" + (f" ({change})" if change else "")
        )


def regressions(entries: Sequence[LedgerEntry]) -> list[Regression]:
    """Each newer checkpoint (in ledger order, per campaign name) against its predecessor.

    A requirement regresses when its status gets worse (passed to undecided or failed) or its
    satisfaction rate k/n drops. A rate drop alone may be sampling noise: the message gives both
    k/n so a reader can judge; a status change is the outcome itself changing.
    """
    rank = {"passed": 0, "undecided": 1, "failed": 2}
    found: list[Regression] = []
    latest: dict[str, LedgerEntry] = {}
    for entry in entries:
        before = latest.get(entry.campaign_name)
        if before is not None and before.policy_sha256 != entry.policy_sha256:
            was_by_rule = {r.rule: r for r in before.requirements}
            for now in entry.requirements:
                was = was_by_rule.get(now.rule)
                if was is None:
                    continue
                worse = rank.get(now.status, 1) > rank.get(was.status, 1)
                if worse or now.rate < was.rate:
                    found.append(Regression(entry.campaign_name, now.rule, before, entry, was, now))
        latest[entry.campaign_name] = entry
    return found


# -- a night ---------------------------------------------------------------------------------


class CheckpointState(Enum):
    """What tonight did with a checkpoint."""

    RUN_TONIGHT = "run tonight"
    ALREADY_IN_LEDGER = "already in the ledger"
    WOULD_CERTIFY = "would certify"  #: ``--dry-run``
    ERROR = "error"


@dataclass(frozen=True)
class NightlyResult:
    """One checkpoint of the night: its newest outcome (tonight's or the ledger's) or an error.

    ``sha256`` is ``None`` for a file the night refused to read (a symbolic link).
    """

    checkpoint: Path
    sha256: str | None
    state: CheckpointState
    outcome: str | None  #: CERTIFIED / NOT_CERTIFIED / INCONCLUSIVE; None for an error or dry run
    run_dir: Path | None
    detail: str  #: failed requirements, the error, or what changed since the ledger's verdict
    ledger_line: int | None = None  #: the ledger line holding ``outcome``

    @property
    def exit_status(self) -> int:
        if self.state is CheckpointState.ERROR:
            return 2
        return {"CERTIFIED": 0, "NOT_CERTIFIED": 1, "INCONCLUSIVE": 3}.get(self.outcome or "", 0)

    def line(self) -> str:
        """The per-checkpoint line the job prints."""
        name = shown_name(self.checkpoint.name)
        head = f"{name} (sha256 {self.sha256[:12]}): " if self.sha256 else f"{name}: "
        if self.state is CheckpointState.ERROR:
            return head + f"ERROR: {self.detail}"
        if self.state is CheckpointState.WOULD_CERTIFY:
            return head + f"would certify ({self.detail})"
        where = f" [{self.run_dir}]" if self.run_dir is not None else ""
        tail = f"; {self.detail}" if self.detail else ""
        return head + f"{self.outcome} ({self.state.value}){tail}{where}"


@dataclass(frozen=True)
class _Checkpoint:
    """A file of the checkpoint folder: its sha256, or why the night does not read it."""

    path: Path  #: in the folder as given (links not resolved)
    relative: tuple[str, ...]  #: the path's parts below the folder
    sha256: str | None
    refused: str | None = None


def _open_inside(directory: Path, relative: Sequence[str]) -> int:
    """A read-only descriptor of the regular file ``directory/relative``, opened one part at
    a time without following a symbolic link at any of them.

    Raises:
        OSError: a part is a symbolic link (``ELOOP``), the file is not a regular file, or it
            cannot be opened.
    """
    fd = os.open(directory, os.O_RDONLY | os.O_DIRECTORY)
    try:
        for part in relative[:-1]:
            inner = os.open(part, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW, dir_fd=fd)
            os.close(fd)
            fd = inner
        found = os.open(relative[-1], os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK, dir_fd=fd)
    finally:
        os.close(fd)
    if not stat.S_ISREG(os.fstat(found).st_mode):
        os.close(found)
        raise OSError(errno.EINVAL, "not a regular file")
    return found


def _read_inside(directory: Path, relative: Sequence[str]) -> bytes:
    with os.fdopen(_open_inside(directory, relative), "rb") as fh:
        return fh.read()


def _sha256_inside(directory: Path, relative: Sequence[str]) -> str:
    with os.fdopen(_open_inside(directory, relative), "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def _link_in(directory: Path, relative: Sequence[str]) -> str | None:
    """``LINK -> TARGET`` for the first symbolic link on ``directory/relative``, if one is
    there (``LINK`` relative to ``directory``)."""
    for depth in range(1, len(relative) + 1):
        here = directory.joinpath(*relative[:depth])
        if here.is_symlink():
            return f"{printable(os.path.join(*relative[:depth]))} -> {printable(os.readlink(here))}"
    return None


class CheckpointOrder(Enum):
    """The order a night certifies its checkpoints in, which is the order of their ledger lines
    (and so what a regression is measured against)."""

    NATURAL = "natural"  #: by name, runs of digits compared as numbers: step_9000 < step_10000
    NAME = "name"  #: by name, character by character
    MTIME = "mtime"  #: oldest modification time first (ties by natural name)


def _natural_key(name: str) -> tuple[tuple[int, int | str], ...]:
    """A sort key comparing runs of digits as numbers and the rest as text.

    >>> sorted(["step_10000.zip", "step_9000.zip", "step_900.zip"], key=_natural_key)
    ['step_900.zip', 'step_9000.zip', 'step_10000.zip']
    """
    return tuple(
        (0, int(part)) if part.isdigit() else (1, part) for part in re.split(r"(\d+)", name) if part
    )


def _in_order(paths: list[Path], directory: Path, order: CheckpointOrder) -> list[Path]:
    by_name = sorted(paths, key=lambda p: p.relative_to(directory).as_posix())
    if order is CheckpointOrder.NAME:
        return by_name
    by_natural = sorted(by_name, key=lambda p: _natural_key(p.relative_to(directory).as_posix()))
    if order is CheckpointOrder.NATURAL:
        return by_natural
    return sorted(by_natural, key=lambda p: p.lstat().st_mtime_ns)


def _checkpoints(
    directory: Path, pattern: str, order: CheckpointOrder = CheckpointOrder.NATURAL
) -> list[_Checkpoint]:
    """Each regular file matching ``pattern`` in ``directory``, in ``order``, one per content,
    and each entry the night refuses: a symbolic link (to anywhere), a FIFO, device or socket,
    or a name that is not UTF-8."""
    if not directory.is_dir():
        raise CampaignError(f"--checkpoints: expected a folder, found none at {directory}")
    if not pattern or PurePath(pattern).is_absolute() or ".." in PurePath(pattern).parts:
        raise CampaignError(
            f"--pattern {pattern!r}: expected a pattern of files inside the checkpoint folder"
        )
    directory = directory.resolve()
    seen: set[str] = set()
    found: list[_Checkpoint] = []
    for path in _in_order(list(directory.glob(pattern)), directory, order):
        checkpoint = _look_at(directory, path)
        if checkpoint is None:
            continue  # a folder
        if checkpoint.sha256 is None:
            found.append(checkpoint)
        elif checkpoint.sha256 not in seen:
            seen.add(checkpoint.sha256)
            found.append(checkpoint)
    return found


_LINK = (
    "a symbolic link ({}); the night certifies only regular files inside the checkpoint "
    "folder and never follows a link from it"
)


_KINDS = {
    stat.S_IFIFO: "a FIFO",
    stat.S_IFCHR: "a character device",
    stat.S_IFBLK: "a block device",
    stat.S_IFSOCK: "a socket",
}


def _look_at(directory: Path, path: Path) -> _Checkpoint | None:
    """``path`` (in ``directory``) hashed, refused (a link, a FIFO, a device, a socket, a name
    that is not UTF-8), or ``None`` for a folder."""
    relative = path.relative_to(directory).parts
    link = _link_in(directory, relative)
    if link is not None:
        return _Checkpoint(path, relative, None, _LINK.format(link))
    mode = path.lstat().st_mode
    if stat.S_ISDIR(mode):
        return None
    if not stat.S_ISREG(mode):
        why = (
            f"{_KINDS.get(stat.S_IFMT(mode), 'a special file')}, not a regular file; the night "
            "certifies only regular files and reads nothing else"
        )
        return _Checkpoint(path, relative, None, why)
    if not all(_is_utf8(part) for part in relative):
        why = (
            "the file name is not UTF-8, so no verdict can name it faithfully (a verdict names "
            "its subject in Unicode text); rename the file"
        )
        return _Checkpoint(path, relative, None, why)
    try:
        return _Checkpoint(path, relative, _sha256_inside(directory, relative))
    except OSError as err:  # replaced meanwhile
        why = _LINK.format("replaced") if err.errno == errno.ELOOP else f"cannot read: {err}"
        return _Checkpoint(path, relative, None, why)


def _stage(checkpoints: Path, found: _Checkpoint, staged: Path) -> None:
    """Copy the checkpoint to ``staged`` (the night's own folder) and check it is still the
    bytes the night hashed; a copy already there with those bytes is kept.

    Raises:
        PolicyError: the file changed since the night hashed it, or became a link.
        OSError: it cannot be read, or the copy cannot be written.
    """
    from harness.verdict import file_sha256

    if staged.is_file() and not staged.is_symlink() and file_sha256(staged) == found.sha256:
        return
    try:
        data = _read_inside(checkpoints, found.relative)
    except OSError as err:
        if err.errno == errno.ELOOP:
            raise PolicyError("became a symbolic link while the night read it") from err
        raise
    if hashlib.sha256(data).hexdigest() != found.sha256:
        raise PolicyError(
            "changed while the night read it (its sha256 is no longer the one listed); "
            "it is certified the next night"
        )
    staged.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(staged, data)


def _run_dir_stem(stem: str) -> str:
    """A checkpoint's stem as part of a run folder name: letters, digits and ``._+-`` kept,
    any other character ``_`` (the run's verdict names the checkpoint itself)."""
    return re.sub(r"[^A-Za-z0-9._+-]", "_", stem)[:100]


class _NightExecutor:
    """The night's one executor, made for the first checkpoint that runs and held (``with``)
    for the others: a local Ray instance starts once and its workers load each next checkpoint
    in place, instead of starting and stopping for each. After a run that failed for the
    executor's sake (no worker could start) the next checkpoint gets a new one."""

    def __init__(self, make: Callable[[Campaign], Executor]) -> None:
        self._make = make
        self._executor: Executor | None = None
        self._stack = contextlib.ExitStack()

    def get(self, campaign: Campaign) -> Executor:
        if self._executor is None:
            self._executor = self._stack.enter_context(self._make(campaign))
        return self._executor

    def discard(self) -> None:
        """Release the executor (and the Ray instance it holds); the next :meth:`get` makes one."""
        self._executor = None
        self._stack.close()


@dataclass(frozen=True)
class _Night:
    campaign_path: Path
    checkpoints: Path
    ledger: Path
    out_root: Path
    key: Path
    overrides: tuple[str, ...]
    executors: _NightExecutor
    announce: Callable[[str], None]
    code: str
    sandbox: bool = True
    registry: Path | None = None


def _key_of(campaign: Campaign, sha256: str, code: str) -> CertificationKey:
    from harness.registry import env_code
    from harness.verdict import file_sha256

    rules = file_sha256(campaign.specs.file)
    env = env_code(campaign.scenario.backend)
    return CertificationKey(
        sha256,
        campaign_key_digest(campaign.model_dump(mode="json")),
        rules,
        code,
        None if env is None else env.digest,
    )


def _run_one(night: _Night, campaign: Campaign, run_dir: Path) -> Any:
    """Run (or resume) one checkpoint's campaign into ``run_dir``."""
    from harness.certification import run_campaign

    executor = night.executors.get(campaign)
    if is_run_folder(run_dir):
        try:
            night.announce(f"  resuming the run a previous night left in {run_dir}")
            return run_campaign(
                campaign,
                executor=executor,
                out_dir=run_dir,
                key=night.key,
                resume=True,
                sandbox=night.sandbox,
                registry=night.registry,
            )
        except ExecutionError as err:
            if "being written by another process" in str(err):
                raise
            aside = run_dir.with_name(f"{run_dir.name}.unusable-{time.strftime('%Y%m%dT%H%M%SZ')}")
            night.announce(f"  cannot resume ({err}); moved it to {aside}, starting again")
            run_dir.rename(aside)
    return run_campaign(
        campaign,
        executor=executor,
        out_dir=run_dir,
        key=night.key,
        sandbox=night.sandbox,
        registry=night.registry,
    )


def _certify_one(
    night: _Night,
    found: _Checkpoint,
    seen: Mapping[CertificationKey, LedgerEntry],
    by_policy: Mapping[str, LedgerEntry],
    *,
    dry_run: bool,
    force: bool,
) -> NightlyResult:
    from harness.campaign import load_campaign

    path, sha256 = found.path, found.sha256
    if sha256 is None:
        return NightlyResult(path, None, CheckpointState.ERROR, None, None, found.refused or "")
    staged = (night.out_root / "checkpoints" / sha256 / path.name).absolute()
    campaign = load_campaign(
        night.campaign_path, night.overrides, values={("policy", "path"): str(staged)}
    )
    key = _key_of(campaign, sha256, night.code)
    known = seen.get(key)
    if known is not None and not force:
        detail = unmet(known.requirements)
        return NightlyResult(
            path,
            sha256,
            CheckpointState.ALREADY_IN_LEDGER,
            known.outcome,
            None,
            f"ledger line {known.line}" + (f": {detail}" if detail else ""),
            known.line,
        )
    previous = by_policy.get(sha256)
    why = (
        "new checkpoint"
        if previous is None
        else (
            "changed since ledger line "
            f"{previous.line}: {', '.join(key.differences(previous.key)) or 'forced'}"
        )
    )
    if force and known is not None:
        why = f"--force (ledger line {known.line} holds {known.outcome})"
    if dry_run:
        return NightlyResult(path, sha256, CheckpointState.WOULD_CERTIFY, None, None, why)
    run_dir = night.out_root / f"{_run_dir_stem(path.stem)}-{sha256[:12]}-{key.short()}"
    if force and known is not None:
        run_dir = run_dir.with_name(f"{run_dir.name}-{time.strftime('%Y%m%dT%H%M%SZ')}")
    night.announce(
        f"certifying {shown_name(path.name)} (sha256 {sha256[:12]}; {why}) into {run_dir}"
    )
    _stage(night.checkpoints, found, staged)
    result = _run_one(night, campaign, run_dir)
    _check_subject(night, result.verdict_path, path.name, sha256)
    from harness.verdict import load_private_key

    line = append_to_ledger(night.ledger, result.verdict_path, load_private_key(night.key))
    outcome = str(result.outcome.name)
    return NightlyResult(
        path,
        sha256,
        CheckpointState.RUN_TONIGHT,
        outcome,
        run_dir,
        unmet(requirement_lines(result.requirements)),
        line,
    )


def _check_subject(night: _Night, verdict: Path, name: str, sha256: str) -> None:
    """The signed verdict must name the checkpoint the night certified, by name and sha256.

    Raises:
        VerificationError: it names another file (then it is not appended to the ledger).
    """
    from harness.verdict import load_private_key, verify_envelope

    vs = verify_envelope(verdict, load_private_key(night.key).public_key())
    named = [(s.name, s.sha256) for s in vs.subjects]
    if named != [(name, sha256)]:
        raise VerificationError(
            f"{verdict}: names {named!r}, not the checkpoint certified ({name!r}, {sha256}); "
            "it is not added to the ledger"
        )


def certify_new(
    campaign_path: Path,
    checkpoints: Path,
    *,
    ledger: Path,
    out_root: Path,
    key: Path,
    pattern: str = "*.zip",
    order: CheckpointOrder = CheckpointOrder.NATURAL,
    overrides: Sequence[str] = (),
    make_executor: Callable[[Campaign], Executor],
    announce: Callable[[str], None] = print,
    dry_run: bool = False,
    force: bool = False,
    sandbox: bool = True,
    registry: Path | None = None,
) -> list[NightlyResult]:
    """Certify every checkpoint the ledger holds no verdict for under tonight's conditions.

    Args:
        campaign_path: the campaign to certify with (its ``policy.path`` is replaced).
        checkpoints: the folder checkpoints appear in; each one certified is first copied to
            ``out_root/checkpoints/<sha256>/<name>``, which the run's ``policy.path`` names.
        ledger: the JSON Lines file of verdicts.
        out_root: run directories go to ``out_root/<stem>-<sha256[:12]>-<key>``.
        key: Ed25519 private key signing the verdicts (its public half verifies the ledger).
        pattern: glob of checkpoint files within ``checkpoints``.
        order: the order the checkpoints are certified in, and so their ledger lines.
        overrides: ``--set`` overrides applied to the campaign before the policy path.
        make_executor: builds the night's executor, for the first checkpoint that runs (a
            local Ray instance stays up for all of them; a new one follows a failed start).
        announce: where progress lines go.
        dry_run: say what would be certified, run nothing.
        force: certify every checkpoint again, even those the ledger holds.
        sandbox: run a ``trust: code`` policy in its sandbox (``False``: ``--unsandboxed``).
        registry: the run registry each run is registered in (default beside ``key``).

    Returns:
        One result per distinct checkpoint, in ``order``: tonight's outcome, the ledger's
        outcome for a checkpoint already certified under the same key, or the error that kept
        it from being certified (the other checkpoints are certified all the same), such as a
        symbolic link in ``checkpoints`` (never followed) or a file name that is not UTF-8.

    Raises:
        CampaignError: the checkpoint folder is missing, ``pattern`` leaves it, or the
            campaign itself is malformed.
        VerificationError: a ledger line does not verify with ``key``.
    """
    from harness.provenance import code_identity
    from harness.verdict import load_private_key

    public = load_private_key(key).public_key()
    seen_entries = read_ledger(ledger, public)
    seen = {e.key: e for e in seen_entries}  # the latest line per key wins
    by_policy = {e.policy_sha256: e for e in seen_entries}
    found = _checkpoints(checkpoints, pattern, order)
    executors = _NightExecutor(make_executor)
    night = _Night(
        campaign_path,
        checkpoints.resolve(),
        ledger,
        out_root,
        key,
        tuple(overrides),
        executors,
        announce,
        code_identity().digest,
        sandbox,
        registry,
    )
    announce(
        f"{len(seen_entries)} verdicts in {ledger}; {len(found)} checkpoints in {checkpoints}, "
        f"in {order.value} order"
    )
    results: list[NightlyResult] = []
    try:
        for checkpoint in found:
            try:
                result = _certify_one(
                    night, checkpoint, seen, by_policy, dry_run=dry_run, force=force
                )
            except CampaignError:
                raise  # the campaign, its rules or its backend are wrong: so for every one
            except (HarnessError, OSError) as err:
                if isinstance(err, ExecutionError):
                    executors.discard()  # the next checkpoint starts from a new executor
                name = checkpoint.path.name
                text = str(err).replace(name, printable(name))  # a newline in it stays one line
                reason = printable(text.splitlines()[0]) if text else type(err).__name__
                result = NightlyResult(
                    checkpoint.path, checkpoint.sha256, CheckpointState.ERROR, None, None, reason
                )
            announce(f"  {result.line()}")
            results.append(result)
    finally:
        executors.discard()
    return results


def overall_exit_status(results: Sequence[NightlyResult]) -> int:
    """The newest state of every checkpoint: 1 if any is NOT_CERTIFIED, else 2 if any could not
    be certified (an error), else 3 if any is INCONCLUSIVE, else 0 (also for none at all)."""
    statuses = {r.exit_status for r in results}
    for status in (1, 2, 3):
        if status in statuses:
            return status
    return 0
