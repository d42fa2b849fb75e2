"""harness.verdict._history: the earlier runs a verdict lists, read from unverified siblings."""

from __future__ import annotations

import base64
import hashlib
import json
from pathlib import Path

from harness.verdict import find_earlier_runs

POLICY = "a" * 64


def _sibling(root: Path, name: str, statement: object) -> bytes:
    payload = base64.b64encode(json.dumps(statement).encode()).decode()
    raw = json.dumps({"payload": payload}).encode()
    (root / name).mkdir(parents=True)
    (root / name / "verdict.json").write_bytes(raw)
    return raw


def _statement(campaign: str, outcome: object, issued_at: object, digest: object) -> object:
    return {
        "subject": [{"digest": {"sha256": POLICY}}, "not a subject"],
        "predicate": {
            "campaign": {"name": campaign, "digest": {"sha256": digest}},
            "outcome": outcome,
            "issued_at": issued_at,
        },
    }


def test_siblings_of_the_same_campaign_and_policy_are_listed_with_what_they_said(
    tmp_path: Path,
) -> None:
    good = _sibling(tmp_path, "a", _statement("c", "certified", "2026-12-15T13:37:00Z", "b" * 64))
    _sibling(tmp_path, "b", _statement("c", ["certified"], "yesterday", 7))  # odd values: None
    _sibling(tmp_path, "c", _statement("other", "certified", None, None))  # another campaign
    _sibling(tmp_path, "d", [])  # not a statement
    (tmp_path / "e").mkdir()
    (tmp_path / "e" / "verdict.json").write_text("not json")
    (tmp_path / "f").symlink_to(tmp_path / "a")  # a link could pass another run's verdict off
    (tmp_path / "run").mkdir()
    found = find_earlier_runs(tmp_path / "run", "c", POLICY)
    assert [e.model_dump(mode="json") for e in found] == [
        {
            "run": "a",
            "verdict": {"sha256": hashlib.sha256(good).hexdigest()},
            "outcome": "certified",
            "issued_at": "2026-12-15T13:37:00Z",
            "campaign_digest": "b" * 64,
        },
        {
            "run": "b",
            "verdict": {
                "sha256": hashlib.sha256((tmp_path / "b/verdict.json").read_bytes()).hexdigest()
            },
            "outcome": None,
            "issued_at": None,
            "campaign_digest": None,
        },
    ]
    assert find_earlier_runs(tmp_path / "run", "c", "0" * 64) == []  # another policy
