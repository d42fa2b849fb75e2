"""File helpers of the verdict layer: the harness's atomic write, with this layer's errors."""

from __future__ import annotations

from pathlib import Path

from harness import _files
from harness._files import file_sha256
from harness.errors import VerificationError

__all__ = ["atomic_write", "file_sha256"]


def atomic_write(
    path: Path,
    data: bytes,
    *,
    mode: int | None = None,
    what: str,
    error: type[VerificationError],
) -> None:
    """:func:`harness._files.atomic_write`, an ``OSError`` re-raised as ``error`` naming ``what``.

    ``mode`` ``None`` respects the umask (verdicts, public keys); private keys pass 0o600.
    """
    try:
        _files.atomic_write(path, data, mode=mode)
    except OSError as err:
        raise error(f"{path}: cannot write {what}: {err.strerror or err}") from err
