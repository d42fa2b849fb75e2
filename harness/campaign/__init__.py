"""Campaign files: what to certify, how to sample rollouts, which requirements must hold.

A campaign file (YAML, ``schema: 1``, see ``docs/campaign-format.md``) is validated into a frozen
:class:`Campaign` (pydantic models that are both the file format and the values the harness
uses); :meth:`Campaign.plan` expands it into the rollouts to run.
"""

from harness.campaign._load import format_key_path, load_campaign, parse_campaign, parse_override
from harness.campaign._model import (
    MIN_CONFIDENCE,
    SCHEMA_VERSION,
    Campaign,
    Certification,
    Execution,
    PolicyKind,
    PolicySpec,
    Requirement,
    Scenario,
    SpecsRef,
    Trust,
    campaign_json_schema,
    campaign_json_schema_text,
)
from harness.campaign._population import (
    PopulationRecord,
    ScenarioDraw,
    ScenarioPopulation,
    Varied,
    declared_population,
    describe_population,
    population_claim,
    population_record,
)
from harness.campaign._sampling import (
    MAX_ROLLOUTS,
    Choice,
    Design,
    Distribution,
    Grid,
    ParamValue,
    RolloutSpec,
    Sampling,
    Strategy,
    Uniform,
    plan_rollouts,
    rollout_seeds,
)

__all__ = [
    "MAX_ROLLOUTS",
    "MIN_CONFIDENCE",
    "SCHEMA_VERSION",
    "Campaign",
    "Certification",
    "Choice",
    "Design",
    "Distribution",
    "Execution",
    "Grid",
    "ParamValue",
    "PolicyKind",
    "PolicySpec",
    "PopulationRecord",
    "Requirement",
    "RolloutSpec",
    "Sampling",
    "Scenario",
    "ScenarioDraw",
    "ScenarioPopulation",
    "SpecsRef",
    "Strategy",
    "Trust",
    "Uniform",
    "Varied",
    "campaign_json_schema",
    "campaign_json_schema_text",
    "declared_population",
    "describe_population",
    "format_key_path",
    "load_campaign",
    "parse_campaign",
    "parse_override",
    "plan_rollouts",
    "population_claim",
    "population_record",
    "rollout_seeds",
]
