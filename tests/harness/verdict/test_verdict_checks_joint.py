"""harness.verdict._checks: a joint requirement's count is looked up in the embedded metrics,
which a forger controls; what is not a list of rule ids is no entry, never a crash."""

from __future__ import annotations

import pytest

from harness.verdict import RequirementResult
from harness.verdict._checks import _joint_metrics

RULES = {"a": {}, "b": {}, "c": {}}


def result(rules: object) -> RequirementResult:
    name = "all" if rules == "all" else " & ".join(rules)  # type: ignore[arg-type]
    return RequirementResult.model_validate(
        {"rule": name, "rules": rules, "threshold": 0.9, "confidence": 0.95, "k": 3, "n": 4,
         "lower_bound": 0.1, "passed": False, "status": "failed"}
    )  # fmt: skip


@pytest.mark.parametrize(
    ("rules", "entry", "found"),
    [
        (["a", "b"], {"rules": ["b", "a"], "satisfied": 3, "n": 4}, True),
        ("all", {"rules": ["c", "a", "b"], "satisfied": 3, "n": 4}, True),
        ("all", {"rules": ["a", "b"]}, False),
        (["a", "b"], {"rules": ["a", "b", "b"]}, False),
        (["a", "b"], {"rules": [["a"], "b"]}, False),
        (["a", "b"], {"rules": "a & b"}, False),
        (["a", "b"], ["a", "b"], False),
    ],
)
def test_the_embedded_joint_entry_must_name_the_requirements_rules(rules, entry, found) -> None:
    r = result(rules)
    report = {"joint": {r.rule: entry}}
    assert (_joint_metrics(report, r, RULES) is entry) is found
    assert _joint_metrics({"joint": [entry]}, r, RULES) is None
