"""Ed25519 signing keys: generate, store (private key never world-readable), load.

Keys are PEM files: the private key PKCS#8 (``rover.key``, mode 0600), the public key
SubjectPublicKeyInfo (``rover.pub``) — readable by cosign and openssl.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey
from cryptography.hazmat.primitives.serialization import (
    Encoding,
    NoEncryption,
    PrivateFormat,
    PublicFormat,
    load_pem_private_key,
    load_pem_public_key,
)

from harness._files import atomic_write, read_regular
from harness.errors import KeyFileError

__all__ = [
    "DefaultKey",
    "KeyPair",
    "default_key_path",
    "generate_keypair",
    "load_or_create_default_key",
    "load_private_key",
    "load_public_key",
]

#: Largest key file read: a PEM Ed25519 key is about 120 bytes.
MAX_KEY_BYTES = 64 << 10

PRIVATE_KEY_NAME = "rover.key"
PUBLIC_KEY_NAME = "rover.pub"


class KeyPair(NamedTuple):
    private_path: Path
    public_path: Path


class DefaultKey(NamedTuple):
    """The per-user signing key, and whether this call created it."""

    key: Ed25519PrivateKey
    created: bool


def _create(pair: KeyPair, *, force: bool = False) -> Ed25519PrivateKey:
    """A new key written as ``pair``, creating their folder (mode 0700).

    The private key file is created 0600 from the start (never briefly readable) and replaces
    a file only with ``force``, atomically; the public key file is 0666 less the umask, like
    any file the user creates.
    """
    private, public = pair
    try:
        private.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    except OSError as err:
        raise KeyFileError(f"{private.parent}: cannot create key folder: {err.strerror}") from err
    key = Ed25519PrivateKey.generate()
    pem = key.private_bytes(Encoding.PEM, PrivateFormat.PKCS8, NoEncryption())
    try:
        atomic_write(private, pem, mode=0o600, exclusive=not force)
    except FileExistsError as err:
        raise KeyFileError(f"{private}: a key already exists; pass force to replace it") from err
    except OSError as err:
        raise KeyFileError(f"{private}: cannot write private key: {err.strerror or err}") from err
    try:
        atomic_write(
            public, key.public_key().public_bytes(Encoding.PEM, PublicFormat.SubjectPublicKeyInfo)
        )
    except OSError as err:
        raise KeyFileError(f"{public}: cannot write public key: {err.strerror or err}") from err
    return key


def generate_keypair(directory: str | Path, *, force: bool = False) -> KeyPair:
    """Generate an Ed25519 pair as ``DIR/rover.key`` and ``DIR/rover.pub``.

    Raises:
        KeyFileError: when either file exists (and ``force`` is false) or cannot be written.
    """
    folder = Path(directory).expanduser()
    pair = KeyPair(folder / PRIVATE_KEY_NAME, folder / PUBLIC_KEY_NAME)
    existing = [str(p) for p in pair if p.exists()]
    if existing and not force:
        raise KeyFileError(
            f"{' and '.join(existing)} already exist{'s' if len(existing) == 1 else ''}; "
            "refusing to overwrite keys (use --force to replace them)"
        )
    _create(pair, force=force)
    return pair


def _load(path: str | Path, what: str) -> Ed25519PrivateKey | Ed25519PublicKey:
    """The key of a PEM file: a private key when ``what`` says so or the file holds one."""
    p = Path(path).expanduser()
    try:
        data = read_regular(p, max_bytes=MAX_KEY_BYTES, what=what)
    except OSError as err:
        raise KeyFileError(f"{p}: cannot read {what}: {err.strerror}") from err
    if b"PRIVATE KEY" in data:
        what = "private key"
    try:
        key: object = (
            load_pem_private_key(data, password=None)
            if what == "private key"
            else load_pem_public_key(data)
        )
    except TypeError as err:
        raise KeyFileError(f"{p}: encrypted private keys are not supported") from err
    except ValueError as err:
        raise KeyFileError(f"{p}: expected a PEM {what}, found unreadable data") from err
    if not isinstance(key, Ed25519PrivateKey | Ed25519PublicKey):
        raise KeyFileError(f"{p}: expected an Ed25519 key, found {type(key).__name__}")
    return key


def load_private_key(path: str | Path) -> Ed25519PrivateKey:
    """Load an unencrypted PEM (PKCS#8) Ed25519 private key."""
    key = _load(path, "private key")
    assert isinstance(key, Ed25519PrivateKey)  # read with the private-key loader
    return key


def load_public_key(path: str | Path) -> Ed25519PublicKey:
    """Load a PEM Ed25519 public key (a private key file gives its public half)."""
    key = _load(path, "public key")
    return key.public_key() if isinstance(key, Ed25519PrivateKey) else key


def default_key_path() -> Path:
    """The per-user signing key: ``$XDG_CONFIG_HOME/rover-harness/rover.key``.

    Falls back to ``~/.config/rover-harness/rover.key`` when ``XDG_CONFIG_HOME`` is unset.
    """
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "rover-harness" / PRIVATE_KEY_NAME


def load_or_create_default_key(path: str | Path | None = None) -> DefaultKey:
    """Load the per-user key, creating it (and ``rover.pub`` beside it) on first use."""
    p = Path(path).expanduser() if path is not None else default_key_path()
    if p.exists():
        return DefaultKey(load_private_key(p), created=False)
    return DefaultKey(_create(KeyPair(p, p.with_name(PUBLIC_KEY_NAME))), created=True)
