"""harness.campaign._schema: the committed JSON Schema is the export, and it means what we load."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import pytest
import yaml
from campaign_cases import GOOD

from harness.campaign import campaign_json_schema, campaign_json_schema_text

COMMITTED = Path(__file__).parents[3] / "campaigns" / "schema" / "campaign.schema.json"


def test_committed_schema_equals_the_export() -> None:
    # Regenerate: see the docstring of harness.campaign.campaign_json_schema_text.
    assert COMMITTED.read_text(encoding="utf-8") == campaign_json_schema_text()


def test_schema_lists_every_top_level_key_and_rejects_others() -> None:
    schema = campaign_json_schema()
    keys = set(yaml.safe_load(GOOD))
    assert keys <= set(schema["properties"])
    assert schema["additionalProperties"] is False
    assert set(schema["required"]) == keys - {"execution"}
    assert json.loads(json.dumps(schema)) == schema


def _validator() -> jsonschema.Draft202012Validator:
    schema = campaign_json_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


@pytest.mark.parametrize(
    "path", sorted((Path(__file__).parents[3] / "campaigns").glob("*.yaml")), ids=lambda p: p.name
)
def test_committed_campaigns_validate_against_the_schema(path: Path) -> None:
    _validator().validate(yaml.safe_load(path.read_text(encoding="utf-8")))


def test_schema_agrees_with_the_loader_on_good_and_bad_documents() -> None:
    validator = _validator()
    good = yaml.safe_load(GOOD)
    validator.validate(good)
    for bad in (
        {**good, "samplng": {}},
        {**good, "schema": 2},
        {**good, "policy": {"kind": "sb4", "path": "x"}},
        {**good, "sampling": {**good["sampling"], "rollouts": 0}},
        {**good, "sampling": {**good["sampling"], "vary": {"x": {}}}},
        {**good, "requirements": []},
        {**good, "execution": {"workers": 0}},
    ):
        assert not validator.is_valid(bad), bad
