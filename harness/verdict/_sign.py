"""Sign a statement into a DSSE envelope and write it as the run's ``verdict.json``."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from harness._files import atomic_write, canonical_json, render_json
from harness.errors import VerificationError
from harness.verdict._dsse import IN_TOTO_PAYLOAD_TYPE, Envelope, sign_payload
from harness.verdict._keys import load_private_key
from harness.verdict._statement import Statement

__all__ = ["sign_statement", "write_verdict"]


def sign_statement(
    statement: Statement | Mapping[str, Any], private_key: Ed25519PrivateKey | str | Path
) -> Envelope:
    """Sign the canonical JSON of ``statement`` (DSSE, Ed25519) into an envelope.

    A mapping is signed as it is (tests and tools re-sign edited statements).
    """
    key = (
        private_key if isinstance(private_key, Ed25519PrivateKey) else load_private_key(private_key)
    )
    body = statement.to_document() if isinstance(statement, Statement) else dict(statement)
    try:
        payload = canonical_json(body)
    except (TypeError, ValueError) as err:
        raise VerificationError(f"the statement is not plain finite JSON: {err}") from err
    return sign_payload(IN_TOTO_PAYLOAD_TYPE, payload, key)


def write_verdict(path: str | Path, envelope: Envelope) -> Path:
    """Write the envelope as indented JSON, atomically (a reader sees the old file or the new)."""
    target = Path(path)
    data = render_json(envelope.model_dump(mode="json"))
    try:
        atomic_write(target, data)
    except OSError as err:
        raise VerificationError(f"{target}: cannot write verdict: {err.strerror or err}") from err
    return target
