"""harness.verdict._dsse: PAE, base64 leniency without ambiguity, signing and key hints."""

from __future__ import annotations

import base64
import hashlib
import re

import pytest
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from cryptography.hazmat.primitives.serialization import Encoding, PublicFormat

from harness.errors import SignatureError, VerificationError
from harness.verdict import IN_TOTO_PAYLOAD_TYPE, keyid, pae, read_envelope
from harness.verdict._dsse import Signature, b64decode, sign_payload, verify_payload


def test_pae_matches_the_dsse_test_vector() -> None:
    assert pae("http://example.com/HelloWorld", b"hello world") == (
        b"DSSEv1 29 http://example.com/HelloWorld 11 hello world"
    )
    assert pae("t", b"") == b"DSSEv1 1 t 0 "
    assert pae("é", b"\x00") == b"DSSEv1 2 \xc3\xa9 1 \x00"  # byte lengths, not characters


@pytest.mark.parametrize("data", [b"", b"a", b"ab", b"abc", bytes(range(256)), b"\xfb\xff\xbf"])
def test_only_the_one_encoding_we_write_decodes(data: bytes) -> None:
    std = base64.b64encode(data).decode()
    assert b64decode(std) == data
    url = base64.urlsafe_b64encode(data).decode()
    for other in {url, std.rstrip("="), url.rstrip("=")} - {std}:
        with pytest.raises(VerificationError):
            b64decode(other)


@pytest.mark.parametrize("text", ["aGk=x", "a", "aGk==", "aGl=", "a\nGk", "aG*k", 12])
def test_malformed_or_non_canonical_base64_is_refused(text: object) -> None:
    with pytest.raises(VerificationError):
        b64decode(text)


def test_sign_and_verify_round_trip_and_reasons() -> None:
    key = Ed25519PrivateKey.generate()
    env = sign_payload(IN_TOTO_PAYLOAD_TYPE, b'{"a":1}', key)
    raw = key.public_key().public_bytes(Encoding.Raw, PublicFormat.Raw)
    assert env.signatures[0].keyid == keyid(key.public_key()) == hashlib.sha256(raw).hexdigest()
    again = read_envelope(env.model_dump(mode="json"))
    assert again == env
    assert verify_payload(again, key.public_key(), source="e") == env.signatures[0].keyid
    with pytest.raises(SignatureError, match="no signature by key"):
        verify_payload(env, Ed25519PrivateKey.generate().public_key(), source="e")
    anonymous = env.model_copy(update={"signatures": (Signature(sig=env.signatures[0].sig),)})
    verify_payload(anonymous, key.public_key(), source="e")  # an empty keyid is only no hint
    forged = env.model_copy(update={"payload": b'{"a":2}'})
    with pytest.raises(SignatureError, match="invalid signature"):
        verify_payload(forged, key.public_key(), source="e")
    retyped = env.model_copy(update={"payloadType": "application/json"})
    with pytest.raises(SignatureError):  # the type is inside the signed PAE
        verify_payload(retyped, key.public_key(), source="e")


@pytest.mark.parametrize(
    ("mutate", "fragment"),
    [
        (lambda d: d.pop("payload"), "payload: required key is missing"),
        (lambda d: d.update(extra=1), "extra: unknown key 'extra'; expected one of payload,"),
        (
            lambda d: d.update(signatures=[]),
            "signatures: expected a list with at least 1 item",
        ),
        (lambda d: d.update(payloadType=3), "payloadType: expected a valid string, found 3"),
        (lambda d: d.update(payload="eA"), "payload: expected standard padded base64"),
        (lambda d: d["signatures"][0].pop("sig"), "signatures[0].sig: required key is missing"),
        (lambda d: d["signatures"][0].update(keyid=5), "signatures[0].keyid: expected a valid"),
        (lambda d: d.update(signatures={}), "signatures: expected a valid list, found {}"),
    ],
)
def test_malformed_envelopes(mutate, fragment: str) -> None:  # type: ignore[no-untyped-def]
    data = sign_payload("t", b"x", Ed25519PrivateKey.generate()).model_dump(mode="json")
    mutate(data)
    with pytest.raises(VerificationError, match=re.escape(f"where: envelope: {fragment}")):
        read_envelope(data, source="where")
