"""harness.campaign._model.Requirement: one rule, or several rules together (joint requirements)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import jsonschema
import pytest
import yaml
from campaign_cases import GOOD, writer

from harness.campaign import Requirement, campaign_json_schema, load_campaign
from harness.errors import CampaignError

ONE_RULE = "  - {rule: timed_completion, threshold: 0.5, confidence: 0.95}\n"


@pytest.fixture
def write(tmp_path: Path) -> Callable[..., Path]:
    return writer(tmp_path / "campaigns")


def joint(write: Callable[..., Path], line: str) -> Path:
    """GOOD with ``line`` for its first requirement and no weights."""
    return write(GOOD.replace(ONE_RULE, line).replace("  weights: {timed_completion: 3}\n", ""))


class _Rule:
    def __init__(self, rule_id: str) -> None:
        self.id = rule_id


class _Rules:
    def __init__(self, *ids: str) -> None:
        self.rules = tuple(_Rule(i) for i in ids)


RULES = _Rules("timed_completion", "no_collision", "no_sharp_turns")


def test_a_list_of_rules_is_one_requirement_named_by_its_rules(write) -> None:
    c = load_campaign(
        joint(write, "  - {rules: [timed_completion, no_sharp_turns], min_satisfaction: 0.8}\n")
    )
    req = c.requirements[0]
    assert (req.joint, req.rule, req.rules) == (True, None, ("timed_completion", "no_sharp_turns"))
    assert req.name == "timed_completion & no_sharp_turns"
    assert req.rule_ids(["no_collision", "timed_completion"]) == req.rules
    assert c.model_dump(mode="json")["requirements"][0] == {
        "rules": ["timed_completion", "no_sharp_turns"],
        "min_satisfaction": 0.8,
        "confidence": 0.95,
    }
    c.check_against(RULES)  # type: ignore[arg-type]


def test_rules_all_stands_for_every_rule_of_the_rule_file_in_its_order(write) -> None:
    c = load_campaign(joint(write, "  - {rules: all, min_satisfaction: 0.8}\n"))
    req = c.requirements[0]
    assert (req.name, req.rules) == ("all", "all")
    assert req.rule_ids(["b", "a", "c"]) == ("b", "a", "c")
    assert c.model_dump(mode="json")["requirements"][0]["rules"] == "all"


def test_a_one_rule_requirement_is_dumped_as_before(write) -> None:
    """Existing campaigns keep their effective content, so their digest and verdicts."""
    c = load_campaign(write(GOOD))
    assert [list(r) for r in c.model_dump(mode="json")["requirements"]] == [
        ["rule", "min_satisfaction", "confidence"],
        ["rule", "min_satisfaction", "confidence"],
    ]
    assert [r.name for r in c.requirements] == ["timed_completion", "no_collision"]
    assert not any(r.joint for r in c.requirements)


BAD = [
    ("{min_satisfaction: 0.5}", ["c.yaml:18:", "requirements[0]", "found neither"]),
    ("{rule: a, rules: all, min_satisfaction: 0.5}", ["requirements[0]", "found both"]),
    ("{rules: [no_collision], min_satisfaction: 0.5}", ["two rules or more", "rule: ID"]),
    ("{rules: [], min_satisfaction: 0.5}", ["two rules or more"]),
    ("{rules: [a, b, a], min_satisfaction: 0.5}", ["rule 'a' is listed twice"]),
    ("{rules: any, min_satisfaction: 0.5}", ["requirements[0].rules", "'all'"]),
    ("{rules: a & b, min_satisfaction: 0.5}", ["requirements[0].rules"]),
    (
        "{rules: [no_sharp_turns, no_collision], min_satisfaction: 0.5}\n"
        "  - {rules: [no_collision, no_sharp_turns], min_satisfaction: 0.9}",
        [
            "c.yaml:19:",
            "requirements[1].rules",
            "no_collision & no_sharp_turns",
            "together are already required by requirements[0] (line 18)",
        ],
    ),
]


@pytest.mark.parametrize(("line", "fragments"), BAD)
def test_a_malformed_joint_requirement_is_refused_naming_its_key(write, line, fragments) -> None:
    with pytest.raises(CampaignError) as err:
        load_campaign(joint(write, f"  - {line}\n"))
    for fragment in fragments:
        assert fragment in str(err.value)


def test_each_rule_of_a_list_must_exist_in_the_rule_file(write) -> None:
    c = load_campaign(
        joint(write, "  - {rules: [timed_completion, no_sharp_turn], min_satisfaction: 0.8}\n")
    )
    with pytest.raises(CampaignError) as err:
        c.check_against(RULES)  # type: ignore[arg-type]
    assert "requirements[0].rules[1]: expected a rule id defined in" in str(err.value)
    assert "did you mean 'no_sharp_turns'?" in str(err.value)


def test_all_cannot_be_confused_with_a_rule_named_all(write) -> None:
    c = load_campaign(joint(write, "  - {rules: all, min_satisfaction: 0.8}\n"))
    with pytest.raises(CampaignError, match="named like the rule 'all'"):
        c.check_against(_Rules("all", "no_collision"))  # type: ignore[arg-type]
    c = load_campaign(joint(write, "  - {rule: all, min_satisfaction: 0.8}\n"))
    c.check_against(_Rules("all", "no_collision"))  # type: ignore[arg-type]  # the rule 'all'
    with pytest.raises(CampaignError, match="for every rule together write rules: all"):
        c.check_against(RULES)  # type: ignore[arg-type]


def test_all_and_the_list_of_every_rule_are_the_same_requirement(write) -> None:
    text = "  - {rules: all, min_satisfaction: 0.8}\n"
    text += "  - {rules: [a, no_collision, b], min_satisfaction: 0.9}\n"
    c = load_campaign(joint(write, text))
    c.check_against(_Rules("a", "b", "no_collision", "c"))  # type: ignore[arg-type]
    with pytest.raises(CampaignError, match=r"requirements\[1\]\.rules: the same rules together"):
        c.check_against(_Rules("b", "a", "no_collision"))  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "requirement",
    [
        {"rule": "a", "threshold": 0.5},
        {"rules": ["a", "b"], "threshold": 0.5},
        {"rules": "all", "threshold": 0.5, "confidence": 0.9},
        {"threshold": 0.5},
        {"rule": "a", "rules": "all", "threshold": 0.5},
        {"rules": ["a"], "threshold": 0.5},
        {"rules": ["a", "a"], "threshold": 0.5},
        {"rules": [], "threshold": 0.5},
        {"rules": "any", "threshold": 0.5},
        {"rules": ["a", ""], "threshold": 0.5},
        {"rule": "", "threshold": 0.5},
        {"rule": None, "threshold": 0.5},
        {"rules": None, "rule": "a", "threshold": 0.5},
    ],
    ids=json.dumps,
)
def test_the_schema_and_the_model_agree_on_a_requirement(requirement: dict) -> None:
    campaign = yaml.safe_load(GOOD)
    campaign["requirements"] = [requirement]
    schema_says = jsonschema.Draft202012Validator(campaign_json_schema()).is_valid(campaign)
    try:
        Requirement.model_validate(requirement)
        model_says = True
    except ValueError:
        model_says = False
    assert schema_says is model_says
