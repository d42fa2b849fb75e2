"""Earlier verdicts of the same campaign and policy: re-running until something passes shows.

Re-running a campaign with new seeds until it reads CERTIFIED breaks the guarantee of every
single run (each is a new chance of a false certificate). A verdict therefore records the other
verdicts of the same campaign name and policy that it finds beside its own run directory (the
same output root) when it is signed. They are read, not verified: the list is evidence of what
was there, and each entry names the verdict file's sha256 so it can be checked on its own.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import json
import re
from pathlib import Path
from typing import Any

from harness import _runfolder as runfolder
from harness._files import read_regular
from harness.verdict._statement import Digest, EarlierRun

__all__ = ["EarlierRun", "find_earlier_runs"]


def _read_verdict(path: Path) -> bytes | None:
    """The bytes of a sibling's verdict file; ``None`` for a link, a special file, none."""
    if path.is_symlink():  # a link could name any run's verdict as this one's
        return None
    try:
        return read_regular(path, what="a verdict")
    except OSError:
        return None


def _predicate(raw: bytes) -> tuple[dict[str, Any], list[Any]] | None:
    try:
        envelope = json.loads(raw)
        statement = json.loads(base64.b64decode(envelope["payload"], validate=True))
        predicate, subjects = statement["predicate"], statement["subject"]
    except (ValueError, KeyError, TypeError, binascii.Error):
        return None
    if not isinstance(predicate, dict) or not isinstance(subjects, list):
        return None
    return predicate, subjects


_OUTCOMES = ("certified", "not_certified", "inconclusive")
_SHA256 = re.compile(r"[0-9a-f]{64}")
_TIME = re.compile(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ")


def _text(value: object, pattern: re.Pattern[str]) -> str | None:
    """``value`` when it is a string of the expected form (these are unverified documents)."""
    return value if isinstance(value, str) and pattern.fullmatch(value) else None


def find_earlier_runs(run_dir: Path, campaign_name: str, policy_sha256: str) -> list[EarlierRun]:
    """Verdicts in the folders beside ``run_dir`` with the same campaign name and policy.

    >>> find_earlier_runs(Path("/nonexistent/run"), "x", "0" * 64)
    []
    """
    run = Path(run_dir).absolute()
    root = run.parent
    try:
        siblings = sorted(p for p in root.iterdir() if p.name != run.name)
    except OSError:
        return []
    found = []
    for folder in siblings:
        if folder.is_symlink() or not folder.is_dir():
            continue
        raw = _read_verdict(folder / runfolder.VERDICT)
        parsed = None if raw is None else _predicate(raw)
        if raw is None or parsed is None:
            continue
        predicate, subjects = parsed
        campaign = predicate.get("campaign")
        campaign = campaign if isinstance(campaign, dict) else {}
        shas = {
            s.get("digest", {}).get("sha256")
            for s in subjects
            if isinstance(s, dict) and isinstance(s.get("digest"), dict)
        }
        if campaign.get("name") != campaign_name or policy_sha256 not in shas:
            continue
        digest = campaign.get("digest")
        found.append(
            EarlierRun(
                run=folder.name,
                verdict=Digest(sha256=hashlib.sha256(raw).hexdigest()),
                outcome=o if (o := predicate.get("outcome")) in _OUTCOMES else None,
                issued_at=_text(predicate.get("issued_at"), _TIME),
                campaign_digest=(
                    _text(digest.get("sha256"), _SHA256) if isinstance(digest, dict) else None
                ),
            )
        )
    return found
