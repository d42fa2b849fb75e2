"""DSSE envelopes: sign a payload together with its type, verify without trusting the parser.

The signature covers the pre-authentication encoding (PAE) of the payload type and body, so a
verifier never interprets bytes it has not authenticated:
``PAE(type, body) = "DSSEv1" SP len(type) SP type SP len(body) SP body`` (ASCII decimal lengths).
"""

from __future__ import annotations

import base64
import binascii
import hashlib
from typing import Annotated, Any

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey
from cryptography.hazmat.primitives.serialization import Encoding, PublicFormat
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    PlainSerializer,
    ValidationError,
)

from harness._validation import summary
from harness.errors import SignatureError, VerificationError

__all__ = [
    "IN_TOTO_PAYLOAD_TYPE",
    "Envelope",
    "Signature",
    "b64decode",
    "keyid",
    "pae",
    "read_envelope",
    "sign_payload",
    "verify_payload",
]

#: DSSE payload type of an in-toto Statement.
IN_TOTO_PAYLOAD_TYPE = "application/vnd.in-toto+json"


def pae(payload_type: str, payload: bytes) -> bytes:
    """DSSE v1 pre-authentication encoding.

    >>> pae("http://example.com/HelloWorld", b"hello world")
    b'DSSEv1 29 http://example.com/HelloWorld 11 hello world'
    """
    kind = payload_type.encode("utf-8")
    return b"DSSEv1 %d %s %d %s" % (len(kind), kind, len(payload), payload)


def keyid(public_key: Ed25519PublicKey) -> str:
    """Key hint: sha256 (hex) of the raw 32-byte Ed25519 public key."""
    raw = public_key.public_bytes(Encoding.Raw, PublicFormat.Raw)
    return hashlib.sha256(raw).hexdigest()


def b64decode(text: object) -> bytes:
    """Decode base64 in the one encoding we write: standard alphabet, with padding.

    Each byte string has exactly one such text, so no changed character (``+`` for ``-``,
    dropped padding, stray bits in the last character) decodes to the same bytes. (DSSE lets
    producers choose URL-safe or unpadded encodings; we refuse them, so that a verdict has one
    form and every change of its bytes is a change.)

    >>> b64decode("aGk+")
    b'hi>'
    >>> b64decode("aGk-")
    Traceback (most recent call last):
    ...
    harness.errors.VerificationError: expected standard padded base64, found 'aGk-'
    """
    try:
        data = base64.b64decode(text, validate=True) if isinstance(text, str) else None
    except (binascii.Error, ValueError):  # a character outside the alphabet, bad padding
        data = None
    if data is None or base64.b64encode(data).decode("ascii") != text:
        raise VerificationError(f"expected standard padded base64, found {str(text)[:40]!r}")
    return data


#: Bytes held decoded, written as standard padded base64 (and read only in that form).
_Base64 = Annotated[
    bytes,
    BeforeValidator(lambda text: text if isinstance(text, bytes) else b64decode(text)),
    PlainSerializer(lambda data: base64.b64encode(data).decode("ascii"), return_type=str),
]


class Signature(BaseModel):
    """One signature of an envelope; ``keyid`` is only a hint."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    keyid: str = ""
    sig: _Base64


class Envelope(BaseModel):
    """A DSSE envelope: the payload, its type and one signature or more.

    As JSON: ``payload`` and each ``sig`` are base64 (standard alphabet, padded).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    payload: _Base64
    payloadType: str
    signatures: Annotated[tuple[Signature, ...], Field(min_length=1)]


def read_envelope(data: Any, *, source: str = "envelope") -> Envelope:
    """Parse an envelope strictly: exactly the DSSE keys, base64 fields, one signature or more.

    Raises:
        VerificationError: naming the key that is wrong.
    """
    try:
        return Envelope.model_validate(data)
    except ValidationError as err:
        raise VerificationError(f"{source}: envelope: {summary(err, Envelope)}") from err


def sign_payload(payload_type: str, payload: bytes, private_key: Ed25519PrivateKey) -> Envelope:
    """Sign ``payload`` (Ed25519 over its PAE) into a one-signature envelope."""
    signed = private_key.sign(pae(payload_type, payload))
    sig = Signature(keyid=keyid(private_key.public_key()), sig=signed)
    return Envelope(payload=payload, payloadType=payload_type, signatures=(sig,))


def verify_payload(envelope: Envelope, public_key: Ed25519PublicKey, *, source: str) -> str:
    """Check that ``public_key`` signed the envelope; returns the key's id.

    Signatures hinting at another key are skipped; one hinting at this key (or at none) must be
    valid, and at least one must be.

    Raises:
        SignatureError: with the reason (no signature by this key, or an invalid one).
    """
    mine = keyid(public_key)
    message = pae(envelope.payloadType, envelope.payload)
    candidates = [s for s in envelope.signatures if s.keyid in ("", mine)]
    if not candidates:
        hints = ", ".join(s.keyid[:16] for s in envelope.signatures)
        raise SignatureError(
            f"{source}: no signature by key {mine[:16]}…; the envelope is signed by {hints}"
        )
    for sig in candidates:
        try:
            public_key.verify(sig.sig, message)
        except InvalidSignature as err:
            raise SignatureError(
                f"{source}: invalid signature for key {mine[:16]}…: the payload, its type or "
                "the signature were changed after signing, or another key signed it"
            ) from err
    return mine
