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
import re
from pathlib import Path
from typing import Any

from harness import _runfolder as runfolder
from harness._files import load_json, read_regular
from harness.verdict._statement import Digest, EarlierRun

__all__ = ["EarlierRun", "find_earlier_runs"]


_OUTCOMES = ("certified", "not_certified", "inconclusive")
_SHA256 = re.compile(r"[0-9a-f]{64}")
_TIME = re.compile(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ")


def _statement(folder: Path) -> tuple[bytes, dict[str, Any]] | None:
    """A sibling folder's verdict bytes and statement; ``None`` for a link (it could name any
    run's verdict as this one's), a special file, or no readable statement."""
    path = folder / runfolder.VERDICT
    if folder.is_symlink() or not folder.is_dir() or path.is_symlink():
        return None
    try:
        raw = read_regular(path, what="a verdict")
        statement = load_json(base64.b64decode(load_json(raw)["payload"], validate=True))
    except (OSError, ValueError, KeyError, TypeError, binascii.Error):
        return None
    return (raw, statement) if isinstance(statement, dict) else None


def _at(doc: object, *keys: str) -> object:
    """The value at ``keys`` in nested JSON objects; ``None`` where one is missing."""
    for key in keys:
        doc = doc.get(key) if isinstance(doc, dict) else None
    return doc


def _text(value: object, pattern: re.Pattern[str]) -> str | None:
    """``value`` when it is a string of the expected form (these are unverified documents)."""
    return value if isinstance(value, str) and pattern.fullmatch(value) else None


def find_earlier_runs(run_dir: Path, campaign_name: str, policy_sha256: str) -> list[EarlierRun]:
    """Verdicts in the folders beside ``run_dir`` with the same campaign name and policy.

    >>> find_earlier_runs(Path("/nonexistent/run"), "x", "0" * 64)
    []
    """
    run = Path(run_dir).absolute()
    try:
        siblings = sorted(p for p in run.parent.iterdir() if p.name != run.name)
    except OSError:
        return []
    found = []
    for folder in siblings:
        read = _statement(folder)
        if read is None:
            continue
        raw, statement = read
        predicate, subjects = statement.get("predicate"), statement.get("subject")
        if not isinstance(predicate, dict) or not isinstance(subjects, list):
            continue
        shas = {_text(_at(s, "digest", "sha256"), _SHA256) for s in subjects}
        if _at(predicate, "campaign", "name") != campaign_name or policy_sha256 not in shas:
            continue
        outcome = predicate.get("outcome")
        found.append(
            EarlierRun(
                run=folder.name,
                verdict=Digest(sha256=hashlib.sha256(raw).hexdigest()),
                outcome=outcome if outcome in _OUTCOMES else None,
                issued_at=_text(predicate.get("issued_at"), _TIME),
                campaign_digest=_text(_at(predicate, "campaign", "digest", "sha256"), _SHA256),
            )
        )
    return found
