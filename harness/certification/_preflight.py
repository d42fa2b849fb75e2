"""Checks a campaign passes before any run folder or worker exists.

Everything that can be known wrong before the first rollout is checked here, in the driver, so
that a bad input costs seconds and leaves nothing behind: the signing key (missing, a public
key, garbage), the scenario's backend and parameters, the rules' signals and units against what
the backend records, the ``sampling.vary`` keys against the reset options the backend
declares (``reset_options``), the policy (file, algorithm, observation shape) loaded exactly as
a worker will load it and called once where it will run (the worker, or the sandbox's child)
on the scenario's first observation, the scenario population the backend declares
(``harness.campaign.declared_population``), and the code of a backend outside the harness
(``harness.registry.env_code``), which the verdict binds.

An env declares the options its ``reset(options=...)`` reads in a ``reset_options`` attribute
(any collection of names; a property is fine): a ``sampling.vary`` key outside it is refused,
naming the key and the options. An env that declares none gets a warning (in ``run.log`` and on
the terminal): its varied keys are passed on unchecked.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from harness.errors import BackendConfigError, CampaignError, HarnessError, PolicyError

if TYPE_CHECKING:
    from harness.campaign import Campaign, ScenarioPopulation
    from harness.execution import Executor, WorkerConfig
    from harness.registry import EnvCode
    from harness.rules import RuleSet

__all__ = ["Preflight", "preflight"]


@dataclass(frozen=True)
class Preflight:
    """What the checks established: the policy's subject digest (the verdict names it), the
    scenario population the backend declares (``None``: it declares none), the code of a
    backend outside the harness (``None`` for the harness's own), and warnings for ``run.log``
    and the terminal."""

    policy_sha256: str
    population: ScenarioPopulation | None = None
    env_code: EnvCode | None = None
    warnings: tuple[str, ...] = ()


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
        CampaignError: the backend refuses the scenario parameters or a ``sampling.vary`` key
            (or does not declare it in ``reset_options``), or a rule's signal is not recorded
            by the backend (or in another unit), or a backend outside the harness cannot be
            digested; the message names the file, line and key.
        PolicyError: the policy cannot be loaded as the workers will load it, expects
            observations of another shape than the backend's, or fails on its first
            observation (a callable written for one observation instead of a batch).
    """
    if key is not None:
        from harness.verdict import load_private_key

        load_private_key(key)
    env = _scenario_env(campaign)
    try:
        env_code = _env_code(campaign)
        _check_signals(campaign, ruleset, env)
        warnings, observation = _check_vary(campaign, env)
        policy_sha256 = _check_policy(campaign, config, env, executor, observation)
        population = _population(campaign, env)
    finally:
        env.close()
    return Preflight(policy_sha256, population, env_code, tuple(warnings))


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


def _env_code(campaign: Campaign) -> EnvCode | None:
    from harness.registry import env_code

    try:
        return env_code(campaign.scenario.backend)
    except BackendConfigError as err:
        raise CampaignError(f"{_where(campaign, 'scenario.backend')}: {err}") from err


def reset_options(env: Any) -> frozenset[str] | None:
    """The reset options ``env`` (or the env it wraps) declares, ``None`` when it declares none.

    Raises:
        CampaignError: ``reset_options`` is not a collection of strings.
    """
    for holder in (env, getattr(env, "unwrapped", None)):
        declared = getattr(holder, "reset_options", None)
        if declared is None:
            continue
        if isinstance(declared, str | bytes) or not all(isinstance(k, str) for k in declared):
            raise CampaignError(
                f"{type(holder).__name__}.reset_options: expected a collection of option "
                f"names, found {declared!r:.80}"
            )
        return frozenset(declared)
    return None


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


def _check_vary(campaign: Campaign, env: Any) -> tuple[list[str], np.ndarray | None]:
    """Check the varied keys against the env's ``reset_options`` (refused when it declares
    them, a warning when it does not), then reset once with the first rollout's varied
    parameters: the backend refuses impossible values the way it would in every worker.
    Returns the warnings and the first observation.

    Not for a backend that drives a real robot (its env holds a ``transport`` link): a reset
    would move the robot, so there the first reset in a worker refuses unknown keys.
    """
    from harness._validation import suggest

    plan = campaign.plan()
    keys = sorted({str(k) for spec in plan for k in spec.params})
    declared = reset_options(env)
    backend = campaign.scenario.backend
    warnings = []
    if declared is not None:
        for name in keys:
            if name not in declared:
                close = suggest(name, sorted(declared))
                raise CampaignError(
                    f"{_where(campaign, f'sampling.vary.{name}')}: sampling.vary.{name}: "
                    f"backend {backend!r} has no reset option {name!r}"
                    + (f" (did you mean {close!r}?)" if close else "")
                    + f"; it declares {sorted(declared) or 'none'} (reset_options)"
                )
    elif keys:
        warnings.append(
            f"backend {backend!r} declares no reset_options, so sampling.vary keys {keys} "
            "reach its reset(options=...) unchecked: a key it does not read varies nothing "
            "(declare them: docs/your-own-env.md)"
        )
    unwrapped = getattr(env, "unwrapped", env)
    if not plan or getattr(unwrapped, "transport", None) is not None:
        return warnings, None
    first = plan[0]
    try:
        observation, _ = env.reset(seed=int(first.seed), options=dict(first.params))
    except BackendConfigError as err:
        key = "sampling.vary" if "sampling.vary" in campaign.locations else "sampling"
        raise CampaignError(
            f"{_where(campaign, key)}: {key}: backend {campaign.scenario.backend!r} refuses "
            f"the varied parameters of rollout 0 ({dict(first.params)}): {err}"
        ) from err
    return warnings, np.asarray(observation)


def _population(campaign: Campaign, env: Any) -> ScenarioPopulation | None:
    """The population the backend declares for the campaign's varied parameters."""
    from harness.campaign import declared_population

    try:
        return declared_population(env, campaign.sampling.vary)
    except BackendConfigError as err:
        raise CampaignError(
            f"{_where(campaign, 'scenario')}: backend {campaign.scenario.backend!r}: {err}"
        ) from err


def _check_policy(
    campaign: Campaign,
    config: WorkerConfig,
    env: Any,
    executor: Executor,
    observation: np.ndarray | None,
) -> str:
    """Load the policy as a worker will and return its digest: in a worker already started
    for the campaign, else in a child process unless the campaign runs in this one (or the
    policy is a plain callable, loaded here). Where its rollouts will run (that worker, that
    child, or this process for the in-process executor) it is also called on ``observation``
    (when there is one); a callable loaded here for workers that are not started yet is not
    called here, where it never runs otherwise."""
    from harness.execution import check_worker_policy, load_worker_policy, probe_policy
    from harness.verdict import policy_subject

    digest = str(policy_subject(campaign).sha256)
    space = getattr(env, "observation_space", None)
    found = getattr(space, "shape", None)
    if observation is not None and found is not None and observation.shape != tuple(found):
        observation = None  # the shape check below names the mismatch
    try:  # a worker already loading it for this campaign answers (Executor.prepare)
        wanted = executor.policy_shape(config, observation)
        answered = True
    except LookupError:
        answered = False
    if answered:
        pass
    elif executor.name != "inprocess" and config.policy.kind != "callable":
        wanted = check_worker_policy(config.policy, observation)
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
        if observation is not None and executor.name == "inprocess":
            probe_policy(loaded, observation, config.policy.kind)  # where its rollouts run
    if wanted is not None and found is not None and tuple(wanted) != tuple(found):
        raise PolicyError(
            f"{_where(campaign, 'policy')}: policy: expects observations of shape "
            f"{tuple(wanted)}, but backend {campaign.scenario.backend!r} gives {tuple(found)}"
        )
    return digest
