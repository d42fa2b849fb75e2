"""Ed25519 signing keys: generate, store (private key never world-readable), load.

Keys are PEM files: the private key PKCS#8 (``rover.key``, mode 0600), the public key
SubjectPublicKeyInfo (``rover.pub``) — readable by cosign and openssl.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from harness._files import atomic_write, read_regular
from harness.errors import KeyFileError

__all__ = [
    "PRIVATE_KEY_NAME",
    "PUBLIC_KEY_NAME",
    "DefaultKey",
    "KeyPair",
    "default_key_path",
    "generate_keypair",
    "load_or_create_default_key",
    "load_private_key",
    "load_public_key",
    "write_private_key",
    "write_public_key",
]

PRIVATE_KEY_NAME = "rover.key"
PUBLIC_KEY_NAME = "rover.pub"


class KeyPair(NamedTuple):
    private_path: Path
    public_path: Path


class DefaultKey(NamedTuple):
    """The per-user signing key, and whether this call created it."""

    key: Ed25519PrivateKey
    created: bool


def _private_pem(key: Ed25519PrivateKey) -> bytes:
    return key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )


def _public_pem(key: Ed25519PublicKey) -> bytes:
    return key.public_bytes(
        serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo
    )


def write_private_key(path: Path, key: Ed25519PrivateKey, *, force: bool = False) -> None:
    """Write a private key file created 0600 from the start (O_EXCL; never briefly readable).

    With ``force`` an existing file is replaced atomically by a fresh 0600 file.
    """
    data = _private_pem(key)
    try:
        atomic_write(path, data, mode=0o600, exclusive=not force)
    except FileExistsError as err:
        raise KeyFileError(f"{path}: a key already exists; pass force to replace it") from err
    except OSError as err:
        raise KeyFileError(f"{path}: cannot write private key: {err.strerror or err}") from err


def write_public_key(path: Path, key: Ed25519PublicKey) -> None:
    """Write a public key PEM atomically (0666 less the umask, like any file the user creates)."""
    try:
        atomic_write(path, _public_pem(key))
    except OSError as err:
        raise KeyFileError(f"{path}: cannot write public key: {err.strerror or err}") from err


def generate_keypair(directory: str | Path, *, force: bool = False) -> KeyPair:
    """Generate an Ed25519 pair as ``DIR/rover.key`` and ``DIR/rover.pub``.

    Raises:
        KeyFileError: when either file exists (and ``force`` is false) or cannot be written.
    """
    folder = Path(directory).expanduser()
    try:
        folder.mkdir(parents=True, exist_ok=True, mode=0o700)
    except OSError as err:
        raise KeyFileError(f"{folder}: cannot create key folder: {err.strerror}") from err
    pair = KeyPair(folder / PRIVATE_KEY_NAME, folder / PUBLIC_KEY_NAME)
    existing = [str(p) for p in pair if p.exists()]
    if existing and not force:
        raise KeyFileError(
            f"{' and '.join(existing)} already exist{'s' if len(existing) == 1 else ''}; "
            "refusing to overwrite keys (use --force to replace them)"
        )
    key = Ed25519PrivateKey.generate()
    write_private_key(pair.private_path, key, force=force)
    write_public_key(pair.public_path, key.public_key())
    return pair


def _read(path: Path, what: str) -> bytes:
    try:
        return read_regular(path, what=what)
    except OSError as err:
        raise KeyFileError(f"{path}: cannot read {what}: {err.strerror}") from err


def load_private_key(path: str | Path) -> Ed25519PrivateKey:
    """Load an unencrypted PEM (PKCS#8) Ed25519 private key."""
    p = Path(path).expanduser()
    data = _read(p, "private key")
    try:
        key = serialization.load_pem_private_key(data, password=None)
    except TypeError as err:
        raise KeyFileError(f"{p}: encrypted private keys are not supported") from err
    except ValueError as err:
        raise KeyFileError(f"{p}: expected a PEM private key, found unreadable data") from err
    if not isinstance(key, Ed25519PrivateKey):
        raise KeyFileError(f"{p}: expected an Ed25519 key, found {type(key).__name__}")
    return key


def load_public_key(path: str | Path) -> Ed25519PublicKey:
    """Load a PEM Ed25519 public key (a private key file gives its public half)."""
    p = Path(path).expanduser()
    data = _read(p, "public key")
    if b"PRIVATE KEY" in data:
        return load_private_key(p).public_key()
    try:
        key = serialization.load_pem_public_key(data)
    except ValueError as err:
        raise KeyFileError(f"{p}: expected a PEM public key, found unreadable data") from err
    if not isinstance(key, Ed25519PublicKey):
        raise KeyFileError(f"{p}: expected an Ed25519 key, found {type(key).__name__}")
    return key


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
    try:
        p.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    except OSError as err:
        raise KeyFileError(f"{p.parent}: cannot create key folder: {err.strerror}") from err
    key = Ed25519PrivateKey.generate()
    write_private_key(p, key)
    write_public_key(p.with_name(PUBLIC_KEY_NAME), key.public_key())
    return DefaultKey(key, created=True)
