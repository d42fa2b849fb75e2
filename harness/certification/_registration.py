"""A run's place in the run registry: registered before its first rollout, its outcome after.

``harness.verdict``'s registry module holds the rule (the error each run spends, which runs
repeat one another); this is the run's side: where the registry is, the run folder's copy of
the registration line, the outcome line once the verdict is signed.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from harness import _runfolder as runfolder

if TYPE_CHECKING:
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

    from harness.campaign import Campaign
    from harness.execution import RunDir
    from harness.verdict import Outcome, Registration

__all__ = ["RunSigner", "record_run_outcome", "register_for_run"]


@dataclass(frozen=True)
class RunSigner:
    """The key a run signs with, and the run's registration in the registry of that key."""

    key: Path | None  #: the key file given (``None``: the per-user default key)
    private_key: Ed25519PrivateKey
    new_key: Path | None  #: the per-user default key, when this run created it
    registration: Registration


def signing_key(key: Path | None) -> tuple[Ed25519PrivateKey, Path | None]:
    """The private key a run signs with, and the per-user key's path when this call created it."""
    from harness.verdict import default_key_path, load_or_create_default_key, load_private_key

    if key is not None:
        return load_private_key(key), None
    loaded = load_or_create_default_key()
    return loaded.key, (default_key_path() if loaded.created else None)


def register_for_run(
    campaign: Campaign,
    run: RunDir,
    *,
    key: Path | None,
    registry: Path | None,
    policy_sha256: str,
    resume: bool,
) -> RunSigner:
    """Register the run (a resumed run whose folder holds its registration is not registered
    again) and write the folder's copy of the line, before any rollout runs.

    Raises:
        VerificationError: the registry cannot be used (a link, a broken chain).
        KeyFileError: ``key`` is not a usable private key.
    """
    from harness.verdict import default_registry_path, register_run

    private_key, new_key = signing_key(key)
    copy = None
    if resume:
        with contextlib.suppress(OSError):
            copy = run.folder.read(runfolder.REGISTRATION, max_bytes=1 << 16, what="a registration")
    registration = register_run(
        registry if registry is not None else default_registry_path(key),
        private_key,
        campaign,
        policy_sha256=policy_sha256,
        rules_sha256=run.folder.sha256(runfolder.RULES),
        folder=run.path,
        copy=copy,
    )
    if registration.new:
        run.folder.write(runfolder.REGISTRATION, registration.line.raw + b"\n")
        run.log(
            f"registered as run {registration.run} in {registration.path} "
            f"(line {registration.line.seq})"
        )
    else:
        run.log(f"resumed run {registration.run}, registered in {registration.path}")
    return RunSigner(key, private_key, new_key, registration)


def record_run_outcome(run: RunDir, signer: RunSigner, outcome: Outcome) -> None:
    """Append the signed outcome to the registry; a failure is logged (the verdict stands)."""
    from harness.errors import HarnessError
    from harness.verdict import record_outcome

    registration = signer.registration
    try:
        record_outcome(registration.path, signer.private_key, registration.run, outcome)
    except (HarnessError, OSError) as err:
        run.log(f"could not record the outcome in the run registry {registration.path}: {err}")
