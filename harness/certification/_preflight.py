"""Checks a campaign passes before any run folder or worker exists.

Everything that can be known wrong before the first rollout is checked here, in the driver, so
that a bad input costs seconds and leaves nothing behind: the signing key (missing, a public
key, garbage), the scenario's backend and parameters, the rules' signals and units against what
the backend records, the ``sampling.vary`` keys against the backend's reset options, the
policy (file, algorithm, observation shape) loaded exactly as a worker will load it, and the
scenario population the backend declares (``harness.campaign.declared_population``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from harness.errors import BackendConfigError, CampaignError, HarnessError, PolicyError

if TYPE_CHECKING:
    from harness.campaign import Campaign, ScenarioPopulation
    from harness.execution import Executor, WorkerConfig
    from harness.rules import RuleSet

__all__ = ["Preflight", "preflight"]


@dataclass(frozen=True)
class Preflight:
    """What the checks established: the policy's subject digest (the verdict names it) and
    the scenario population the backend declares (``None``: it declares none)."""

    policy_sha256: str
    population: ScenarioPopulation | None = None


def preflight(
    campaign: Campaign,
    ruleset: RuleSet,
    config: WorkerConfig,
    key: Path | None,
    executor: Executor,
) -> Preflight:
    """Check the key, scenario, rules, varied parameters and policy of ``campaign`` (the
    policy as one of ``executor``'s workers loaded it, when it has one started for ``config``).

    Raises:
        KeyFileError: ``key`` is missing, not a private key, or not Ed25519.
        CampaignError: the backend refuses the scenario parameters or a ``sampling.vary`` key,
            or a rule's signal is not recorded by the backend (or in another unit); the message
            names the file, line and key.
        PolicyError: the policy cannot be loaded as the workers will load it, or expects
            observations of another shape than the backend's.
    """
    if key is not None:
        from harness.verdict import load_private_key

        load_private_key(key)
    env = _scenario_env(campaign)
    try:
        _check_signals(campaign, ruleset, env)
        _check_vary(campaign, env)
        policy_sha256 = _check_policy(campaign, config, env, executor)
        population = _population(campaign, env)
    finally:
        env.close()
    return Preflight(policy_sha256, population)


def _where(campaign: Campaign, key: str) -> str:
    line = campaign.locations.get(key)
    return f"{campaign.source}:{line}" if line else str(campaign.source)


def _scenario_env(campaign: Campaign) -> Any:
    """The scenario's backend, built once here, so a bad name or parameter names its line."""
    from harness.registry import make_env

    try:
        return make_env(campaign.scenario.backend, dict(campaign.scenario.params))
    except BackendConfigError as err:
        key = "scenario.params" if "scenario.params" in campaign.locations else "scenario"
        raise CampaignError(f"{_where(campaign, key)}: {key}: {err}") from err


def _units(env: Any) -> dict[str, str] | None:
    for holder in (env, getattr(env, "unwrapped", None)):
        units = getattr(holder, "signal_units", None)
        if units is not None:
            return dict(units)
    return None


def _check_signals(campaign: Campaign, ruleset: RuleSet, env: Any) -> None:
    """Every signal a rule reads is one the backend records, in the unit the rule declares."""
    recorded = _units(env)
    if recorded is None:
        return  # a backend without declared units: the streaming verifier names what is missing
    problems = []
    for rule in ruleset.rules:
        for signal, unit in sorted(rule.signals.items()):
            if signal not in recorded:
                problems.append(
                    f"{ruleset.source}: rule {rule.id!r}: signal {signal!r} is not recorded by "
                    f"backend {campaign.scenario.backend!r} (it records "
                    f"{', '.join(sorted(recorded))})"
                )
            elif recorded[signal] != unit:
                problems.append(
                    f"{ruleset.source}: rule {rule.id!r}: signal {signal!r} is declared in "
                    f"{unit!r}, but backend {campaign.scenario.backend!r} records it in "
                    f"{recorded[signal]!r}"
                )
    if problems:
        raise CampaignError("\n".join(problems))


def _check_vary(campaign: Campaign, env: Any) -> None:
    """Reset once with the first rollout's varied parameters: the backend refuses unknown
    keys (and impossible values) the way it would in every worker.

    Not for a backend that drives a real robot (its env holds a ``transport`` link): a reset
    would move the robot, so there the first reset in a worker refuses unknown keys.
    """
    plan = campaign.plan()
    unwrapped = getattr(env, "unwrapped", env)
    if not plan or getattr(unwrapped, "transport", None) is not None:
        return
    first = plan[0]
    try:
        env.reset(seed=int(first.seed), options=dict(first.params))
    except BackendConfigError as err:
        key = "sampling.vary" if "sampling.vary" in campaign.locations else "sampling"
        raise CampaignError(
            f"{_where(campaign, key)}: {key}: backend {campaign.scenario.backend!r} refuses "
            f"the varied parameters of rollout 0 ({dict(first.params)}): {err}"
        ) from err


def _population(campaign: Campaign, env: Any) -> ScenarioPopulation | None:
    """The population the backend declares for the campaign's varied parameters."""
    from harness.campaign import declared_population

    try:
        return declared_population(env, campaign.sampling.vary)
    except BackendConfigError as err:
        raise CampaignError(
            f"{_where(campaign, 'scenario')}: backend {campaign.scenario.backend!r}: {err}"
        ) from err


def _check_policy(campaign: Campaign, config: WorkerConfig, env: Any, executor: Executor) -> str:
    """Load the policy as a worker will and return its digest: in a child process unless the
    campaign runs in this one (or the policy is a plain callable)."""
    from harness.execution import check_worker_policy, load_worker_policy
    from harness.verdict import policy_subject

    digest = str(policy_subject(campaign).sha256)
    try:  # a worker already loading it for this campaign answers (Executor.prepare)
        wanted = executor.policy_shape(config)
        answered = True
    except LookupError:
        answered = False
    if answered:
        pass
    elif executor.name != "inprocess" and config.policy.kind != "callable":
        wanted = check_worker_policy(config.policy)
    else:
        try:
            spaces = {
                "observation_space": getattr(env, "observation_space", None),
                "action_space": getattr(env, "action_space", None),
            }
            loaded = load_worker_policy(config.policy, **spaces)
            wanted = getattr(loaded, "observation_shape", None)
        except HarnessError:
            raise
        except Exception as err:  # a callable's module failing on import, say
            raise PolicyError(f"policy: cannot load {config.policy.kind} policy: {err!r}") from err
    space = getattr(env, "observation_space", None)
    found = getattr(space, "shape", None)
    if wanted is not None and found is not None and tuple(wanted) != tuple(found):
        raise PolicyError(
            f"{_where(campaign, 'policy')}: policy: expects observations of shape "
            f"{tuple(wanted)}, but backend {campaign.scenario.backend!r} gives {tuple(found)}"
        )
    return digest
