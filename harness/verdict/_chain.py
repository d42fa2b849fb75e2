"""Append-only, hash-chained, signed JSON Lines: the run registry and the nightly ledger.

Every line is one DSSE envelope (canonical JSON, then ``\\n``) whose payload, of type
:data:`CHAIN_PAYLOAD_TYPE`, is the canonical JSON of::

    {"chain": KIND, "version": 1, "seq": N, "previous": SHA256, "body": {...}}

``seq`` counts lines from 1; ``previous`` is the sha256 (hex) of the bytes of line ``N - 1``
without its newline, 64 zeros on line 1. The signature binds each line to its place, so a line
dropped, duplicated or moved, or a changed body, breaks the chain at that place; a last line
cut short (no newline) is refused. Dropping the *last* lines whole leaves a shorter valid chain:
only a copy of a later line held elsewhere (a run folder's ``registration.jsonl``, a verdict
naming its registration) shows that. Writers append under an exclusive ``flock`` of the file,
after checking the whole chain, in one ``write`` on an ``O_APPEND`` descriptor.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import os
import stat
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from harness._files import canonical_json, check_regular, load_json
from harness.errors import HarnessError, VerificationError
from harness.verdict._dsse import read_envelope, sign_payload, verify_payload

if TYPE_CHECKING:
    from cryptography.hazmat.primitives.asymmetric.ed25519 import (
        Ed25519PrivateKey,
        Ed25519PublicKey,
    )

__all__ = [
    "CHAIN_PAYLOAD_TYPE",
    "CHAIN_VERSION",
    "GENESIS",
    "Chain",
    "ChainLine",
    "line_digest",
    "locked_chain",
    "read_chain",
    "verified_payload",
]

CHAIN_PAYLOAD_TYPE = "application/vnd.rover-harness.chain+json"
CHAIN_VERSION = 1
#: ``previous`` of the first line.
GENESIS = "0" * 64
#: Largest chain file read (a registry or ledger of many thousands of lines).
MAX_CHAIN_BYTES = 1 << 30


def line_digest(raw: bytes) -> str:
    """The digest the next line names: sha256 (hex) of a line's bytes without its newline."""
    return hashlib.sha256(raw.rstrip(b"\n")).hexdigest()


@dataclass(frozen=True)
class ChainLine:
    """One line that verified: its number, its digest, its body and its bytes."""

    seq: int
    digest: str
    body: Mapping[str, Any]
    raw: bytes


@dataclass(frozen=True)
class Chain:
    """What a chain file holds: the lines that verified in place, and every break.

    ``problems`` are ``(line number, why)``; a chain with one is INVALID as a whole: the lines
    after a break are still checked against their own predecessor, so that one break is
    reported once.
    """

    path: Path
    kind: str
    lines: tuple[ChainLine, ...]
    problems: tuple[tuple[int, str], ...]
    checked: int  #: physical lines read

    @property
    def valid(self) -> bool:
        return not self.problems

    @property
    def head(self) -> tuple[int, str]:
        """``(seq, digest)`` of the last line, ``(0, GENESIS)`` for an empty chain."""
        return (self.lines[-1].seq, self.lines[-1].digest) if self.lines else (0, GENESIS)

    def describe_problems(self) -> str:
        return "; ".join(f"line {n}: {why}" for n, why in self.problems)


def verified_payload(
    raw: bytes, kind: str, public_key: Ed25519PublicKey, where: str
) -> dict[str, Any]:
    """The payload of one line of chain ``kind``: its envelope, signature, type and keys checked
    (not its place in the chain).

    Raises:
        HarnessError: why the line is not one (a ``VerificationError`` or ``SignatureError``).
    """
    try:
        doc = load_json(raw)
    except RecursionError as err:
        raise VerificationError("nested too deeply to be a chain line") from err
    except ValueError as err:
        raise VerificationError(f"not JSON ({err})") from err
    if not isinstance(doc, dict):
        raise VerificationError("expected a DSSE envelope object")
    envelope = read_envelope(doc, source=where)
    if envelope.payloadType != CHAIN_PAYLOAD_TYPE:
        raise VerificationError(
            f"payload type {envelope.payloadType[:80]!r}, expected {CHAIN_PAYLOAD_TYPE!r} "
            "(a line of another format, or of an unchained ledger)"
        )
    verify_payload(envelope, public_key, source=where)
    try:
        payload = load_json(envelope.payload)
    except (ValueError, RecursionError) as err:
        raise VerificationError("the signed payload is not JSON") from err
    keys = {"chain", "version", "seq", "previous", "body"}
    if not isinstance(payload, dict) or set(payload) != keys:
        raise VerificationError(f"expected a payload with exactly the keys {sorted(keys)}")
    if payload["chain"] != kind or payload["version"] != CHAIN_VERSION:
        raise VerificationError(
            f"a line of chain {payload['chain']!r:.40} version {payload['version']!r:.10}, "
            f"expected {kind!r} version {CHAIN_VERSION}"
        )
    seq, body = payload["seq"], payload["body"]
    if isinstance(seq, bool) or not isinstance(seq, int) or not isinstance(body, dict):
        raise VerificationError("seq must be an integer and body an object")
    return payload


def _check(path: Path, kind: str, data: bytes, public_key: Ed25519PublicKey) -> Chain:
    lines: list[ChainLine] = []
    problems: list[tuple[int, str]] = []
    pieces = data.split(b"\n")
    tail = pieces.pop()  # b"" when the file ends with a newline
    previous, seq = GENESIS, 0
    for number, raw in enumerate(pieces, start=1):
        digest = line_digest(raw)
        try:
            if not raw.strip():
                raise VerificationError("a blank line")
            payload = verified_payload(raw, kind, public_key, f"{path}:{number}")
        except HarnessError as err:
            problems.append((number, str(err)))
            previous, seq = digest, seq + 1
            continue
        if payload["previous"] != previous:
            problems.append(
                (
                    number,
                    "does not follow the line before it (its previous digest is "
                    f"{str(payload['previous'])[:16]}…, the line before is {previous[:16]}…): "
                    "a line was dropped, duplicated or moved here",
                )
            )
        elif payload["seq"] != seq + 1:
            problems.append((number, f"is numbered {payload['seq']}, expected {seq + 1}"))
        else:
            lines.append(ChainLine(payload["seq"], digest, payload["body"], raw))
        previous, seq = digest, payload["seq"]
    checked = len(pieces)
    if tail:
        checked += 1
        problems.append((checked, "cut short (no newline at the end): the file was truncated"))
    return Chain(path, kind, tuple(lines), tuple(problems), checked)


def _read_fd(fd: int) -> bytes:
    size = os.fstat(fd).st_size
    if size > MAX_CHAIN_BYTES:
        raise VerificationError(f"larger than {MAX_CHAIN_BYTES} bytes")
    os.lseek(fd, 0, os.SEEK_SET)
    chunks, total = [], 0
    while chunk := os.read(fd, 1 << 20):
        chunks.append(chunk)
        total += len(chunk)
        if total > MAX_CHAIN_BYTES:
            raise VerificationError(f"larger than {MAX_CHAIN_BYTES} bytes")
    return b"".join(chunks)


def _open(path: Path, *, write: bool, what: str) -> int:
    """Open the chain file: to read, a link to a regular file is followed (the file named); to
    append, never a link. Anything but a regular file (a device, a FIFO) is refused."""
    flags = os.O_RDWR | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW if write else os.O_RDONLY
    try:
        if not write:
            check_regular(path, max_bytes=MAX_CHAIN_BYTES, what=what)
        fd = os.open(path, flags | os.O_NONBLOCK | os.O_CLOEXEC, 0o644)
    except OSError as err:
        if err.errno == errno.ELOOP:
            raise VerificationError(f"{path}: a symbolic link, never written through") from err
        raise VerificationError(f"{path}: cannot open {what}: {err.strerror or err}") from err
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise VerificationError(f"{path}: expected {what} to be a regular file")
    return fd


def read_chain(
    path: Path, kind: str, public_key: Ed25519PublicKey, *, what: str = "a chain file"
) -> Chain:
    """Read and check every line of the chain file ``path`` (a missing file: no line).

    Raises:
        VerificationError: the file cannot be read (a link, a special file, too large).
    """
    path = Path(path)
    if not os.path.lexists(path):
        return Chain(path, kind, (), (), 0)
    fd = _open(path, write=False, what=what)
    try:
        fcntl.flock(fd, fcntl.LOCK_SH)
        try:
            return _check(path, kind, _read_fd(fd), public_key)
        except VerificationError as err:
            raise VerificationError(f"{path}: {err}") from err
    finally:
        os.close(fd)


class _Appender:
    """A chain opened for appending under its lock (:func:`locked_chain`)."""

    def __init__(self, fd: int, chain: Chain, private_key: Ed25519PrivateKey) -> None:
        self._fd = fd
        self.chain = chain
        self._key = private_key

    def append(self, body: Mapping[str, Any]) -> ChainLine:
        """Sign ``body`` as the next line and append it (fsynced)."""
        seq, previous = self.chain.head
        payload = {
            "chain": self.chain.kind,
            "version": CHAIN_VERSION,
            "seq": seq + 1,
            "previous": previous,
            "body": dict(body),
        }
        envelope = sign_payload(CHAIN_PAYLOAD_TYPE, canonical_json(payload), self._key)
        raw = canonical_json(envelope.model_dump(mode="json"))
        data = raw + b"\n"
        written = 0
        while written < len(data):
            written += os.write(self._fd, data[written:])
        os.fsync(self._fd)
        line = ChainLine(seq + 1, line_digest(raw), dict(body), raw)
        self.chain = Chain(
            self.chain.path,
            self.chain.kind,
            (*self.chain.lines, line),
            (),
            self.chain.checked + 1,
        )
        return line


@contextlib.contextmanager
def locked_chain(
    path: Path, kind: str, private_key: Ed25519PrivateKey, *, what: str = "a chain file"
) -> Iterator[_Appender]:
    """The chain at ``path`` (created when missing), checked and held under an exclusive lock.

    Raises:
        VerificationError: the file is not a regular file, or its chain is broken (a broken
            chain is never extended: what is appended must rest on a whole history).
    """
    path = Path(path)
    new = not os.path.lexists(path)
    if new:
        path.parent.mkdir(parents=True, exist_ok=True)
    fd = _open(path, write=True, what=what)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        try:
            chain = _check(path, kind, _read_fd(fd), private_key.public_key())
        except VerificationError as err:
            raise VerificationError(f"{path}: {err}") from err
        if not chain.valid:
            raise VerificationError(
                f"{path}: the chain is broken, nothing is appended to it: "
                f"{chain.describe_problems()}"
            )
        if new:
            with contextlib.suppress(OSError):
                dfd = os.open(path.parent, os.O_RDONLY)
                try:
                    os.fsync(dfd)
                finally:
                    os.close(dfd)
        yield _Appender(fd, chain, private_key)
    finally:
        os.close(fd)
