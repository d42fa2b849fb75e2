"""What a signed statement must satisfy on its own, whether or not its run directory is there.

A signature proves who signed, not that what was signed is coherent; a verifier re-derives what
the signer derived and refuses any statement whose parts disagree:

- the digests it states about its own content (campaign, campaign source, rules, traces);
- the effective campaign, re-derived from the embedded campaign file and ``--set`` overrides,
  against the embedded content, its digest, and every section that repeats part of it
  (scenario, policy kind, rule file and weights, sampling, batch, requirements), and the
  population (what the env declared, combined with that campaign's ``sampling``);
- coverage: trace indices, policy-failed indices and incomplete indices partition ``0..N-1``
  (N planned rollouts), each with the seed the root seed derives and the trace id its index
  names; each incomplete rollout's cause the one its reason names, counted per cause;
- the requirements: ``n`` the number of complete and policy-failed rollouts, ``k`` the
  embedded metrics' count, and status, lower bound and outcome what ``decide`` gives for
  those counts, held undecided where the registry block says the claim's error is spent;
- the registry block: the claim digest the statement gives, this run's α, the sums.
"""

from __future__ import annotations

import hashlib
import math
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from harness._files import canonical_json
from harness.campaign import (
    ScenarioDraw,
    ScenarioPopulation,
    parse_campaign,
    population_record,
    rollout_seeds,
)
from harness.errors import CampaignError, VerificationError
from harness.verdict._decide import RequirementResult, RequirementStatus, decide
from harness.verdict._run_registry import (
    check_registry_record,
    hold_for_spent_error,
    judged_requirements,
)
from harness.verdict._sequential import check_design_record
from harness.verdict._statement import (
    IncompleteRollout,
    PolicyFailedRollout,
    VerifiedStatement,
    incomplete_by_cause,
    trace_manifest_digest,
)

if TYPE_CHECKING:
    from harness.campaign import Campaign

__all__ = ["check_statement", "rederive_campaign", "trace_id_of"]


def trace_id_of(index: int) -> str:
    """The trace id a rollout's plan index gives it (``harness.execution.RolloutTask``).

    >>> trace_id_of(7)
    'rollout-00007'
    """
    return f"rollout-{index:05d}"


def rederive_campaign(vs: VerifiedStatement, where: Path | None = None) -> Campaign:
    """The effective campaign from the embedded campaign file and overrides.

    ``where`` is the file's place (a run directory's ``campaign.yaml``): relative paths resolve
    against its folder. By default the current directory.

    Raises:
        VerificationError: the embedded file or its overrides do not load.
    """
    source = (where or Path.cwd() / "campaign.yaml").absolute()
    record = vs.predicate.campaign
    text = record.source.text
    try:
        return parse_campaign(
            text, source=source, overrides=record.overrides, source_bytes=text.encode("utf-8")
        )
    except CampaignError as err:
        raise VerificationError(
            f"the campaign file embedded in the verdict does not load with its overrides: {err}"
        ) from err


def _digests(vs: VerifiedStatement) -> list[str]:
    p = vs.predicate
    reasons = []
    if trace_manifest_digest(vs.traces) != p.traces.digest.sha256:
        reasons.append("traces.digest does not match the listed trace entries")
    if hashlib.sha256(canonical_json(p.campaign.content)).hexdigest() != p.campaign.digest.sha256:
        reasons.append("campaign.digest does not match the embedded campaign content")
    source = p.campaign.source
    if hashlib.sha256(source.text.encode("utf-8")).hexdigest() != source.sha256:
        reasons.append("campaign.source.sha256 does not match the embedded campaign file")
    if hashlib.sha256(p.rules.text.encode("utf-8")).hexdigest() != p.rules.digest.sha256:
        reasons.append("rules.digest does not match the embedded rule text")
    sampling = p.sampling
    if sampling.seeds != tuple(rollout_seeds(sampling.seed, sampling.rollouts)):
        reasons.append("sampling.seeds are not the seeds the root seed derives")
    return reasons


def _campaign(vs: VerifiedStatement, where: Path | None) -> list[str]:
    """The embedded campaign file, with the overrides, must give everything the verdict says."""
    try:
        campaign = rederive_campaign(vs, where)
    except VerificationError as err:
        return [str(err)]
    p = vs.predicate
    reasons = []
    if (
        campaign.model_dump(mode="json") != p.campaign.content
        or campaign.digest != p.campaign.digest.sha256
    ):
        reasons.append(
            "campaign.content is not the campaign the embedded campaign file and overrides "
            f"give (digest {campaign.digest}, verdict says {p.campaign.digest.sha256})"
        )
    sampling = campaign.sampling
    given: dict[str, tuple[Any, Any]] = {
        "campaign.name": (p.campaign.name, campaign.name),
        "scenario": (p.scenario.model_dump(mode="json"), campaign.scenario.model_dump(mode="json")),
        "policy.kind": (p.policy.kind, campaign.policy.kind),
        "rules.file": (p.rules.file, campaign.specs.file_text),
        "rules.weights": (p.rules.weights, dict(campaign.specs.weights)),
        "sampling.strategy": (p.sampling.strategy, sampling.strategy.value),
        "sampling.rollouts": (p.sampling.rollouts, sampling.rollouts),
        "sampling.seed": (p.sampling.seed, sampling.seed),
        "requirements": (
            [(r.rule, r.rules, r.threshold, r.confidence) for r in vs.requirements],
            [
                (r.name, r.rules, r.min_satisfaction, r.confidence)
                for r in judged_requirements(campaign)
            ],
        ),
    }
    if p.env_code is not None:
        given["env_code.backend"] = (p.env_code.backend, campaign.scenario.backend)
    if campaign.execution.batch is not None:
        given["execution.batch"] = (p.execution.batch, campaign.execution.batch)
    if p.population is not None:  # absent only from statements signed before it was recorded
        env_part = p.population.varies if p.population.declared else ()
        declared = ScenarioPopulation(
            draws=tuple(
                ScenarioDraw(name=v.name, kind=v.kind, values=v.values, description=v.description)
                for v in env_part
                if v.by == "env"
            ),
            fixed=p.population.fixed,
        )
        want_population = population_record(sampling, declared if p.population.declared else None)
        given["population"] = (p.population, want_population)
    for key, (got, want) in given.items():
        if got != want:
            reasons.append(f"{key}: the verdict says {got!r:.80}, the campaign gives {want!r:.80}")
    if campaign.policy.kind.value == "callable":
        name = campaign.policy.target
        if all(s.name != name for s in vs.subjects):
            reasons.append(f"subject: expected the callable policy {name!r}")
    elif campaign.policy.path is not None and all(
        s.name != campaign.policy.path.name for s in vs.subjects
    ):
        reasons.append(f"subject: expected the policy file {campaign.policy.path.name!r}")
    policy = (p.policy.name, p.policy.digest)
    if all((s.name, s.digest) != policy for s in vs.subjects):
        reasons.append("policy: names a policy that is not the statement's subject")
    return reasons


def _coverage(vs: VerifiedStatement) -> list[str]:
    """Traces and incomplete rollouts must be exactly the planned ones, each with its seed."""
    p = vs.predicate
    planned, seeds = p.sampling.rollouts, p.sampling.seeds
    reasons = []
    if p.rollouts.planned != planned:
        reasons.append(f"rollouts.planned is {p.rollouts.planned}, sampling.rollouts is {planned}")
    if p.design is not None:  # a sequential run's evidence is the first τ rollouts of the plan
        tau = p.design.stopping_time
        if not tau <= planned:
            return [*reasons, f"design.stopping_time {tau!r} is not within 1..{planned}"]
        planned = tau
    if p.rollouts.complete != len(vs.traces):
        reasons.append(
            f"rollouts.complete is {p.rollouts.complete}, but {len(vs.traces)} traces are listed"
        )
    indices = [t.index for t in vs.archived] + [r.index for r in vs.incomplete]
    duplicated = sorted(i for i, n in Counter(indices).items() if n > 1)
    missing = sorted(set(range(planned)) - set(indices))
    unplanned = sorted(set(indices) - set(range(planned)))
    for what, items in (
        ("listed twice", duplicated),
        ("neither archived nor listed as incomplete", missing),
        ("outside the plan", unplanned),
    ):
        if items:
            reasons.append(f"rollouts {_span(items)} of the {planned} planned are {what}")
    for t in vs.archived:
        if t.trace_id != trace_id_of(t.index):
            reasons.append(f"trace {t.trace_id!r}: rollout {t.index} is {trace_id_of(t.index)!r}")
    rows: Sequence[IncompleteRollout | PolicyFailedRollout]
    for what, rows in (("incomplete", vs.incomplete), ("policy-failed", vs.policy_failed)):
        for r in rows:
            if 0 <= r.index < len(seeds) and r.seed != seeds[r.index]:
                reasons.append(
                    f"{what} rollout {r.index}: seed {r.seed}, the plan gives {seeds[r.index]}"
                )
    for r in vs.incomplete:
        if r.cause is not None and r.reason.partition(":")[0] != r.cause:
            reasons.append(
                f"incomplete rollout {r.index}: cause {r.cause}, reason {r.reason!r:.80}"
            )
    if any(r.cause is None for r in vs.incomplete) and p.rollouts.incomplete_by_cause:
        reasons.append("rollouts.incomplete_by_cause: some incomplete rollouts have no cause")
    if p.rollouts.incomplete_by_cause != incomplete_by_cause(vs.incomplete):
        reasons.append(
            f"rollouts.incomplete_by_cause is {p.rollouts.incomplete_by_cause}, the incomplete "
            f"rollouts listed give {incomplete_by_cause(vs.incomplete)}"
        )
    return reasons


def _span(items: Sequence[int]) -> str:
    shown = ", ".join(map(str, items[:8]))
    return shown + (f" … ({len(items)} in all)" if len(items) > 8 else "")


def _decision(vs: VerifiedStatement) -> list[str]:
    """Counts, bounds, statuses and the outcome must follow from each other."""
    reasons = []
    complete = len(vs.traces) + len(vs.policy_failed)  # a policy failure counts, as a violation
    report = vs.predicate.metrics.report
    rules = report.get("rules") if isinstance(report.get("rules"), Mapping) else {}
    if report.get("policy_failed", 0) != len(vs.policy_failed):
        reasons.append(
            f"rollouts.policy_failed lists {len(vs.policy_failed)} rollouts, the embedded "
            f"metrics count {report.get('policy_failed', 0)!r}"
        )
    for r in vs.requirements:
        if r.n != complete:
            reasons.append(
                f"requirement {r.rule!r}: n={r.n}, but {complete} rollouts completed or were "
                "failed by the policy"
            )
        if r.rules is None:
            m = rules.get(r.rule) if isinstance(rules, Mapping) else None
        else:
            m = _joint_metrics(report, r, rules)
        if isinstance(m, Mapping) and (m.get("satisfied"), m.get("n")) != (r.k, r.n):
            reasons.append(
                f"requirement {r.rule!r}: k={r.k}, n={r.n}, but the embedded metrics give "
                f"{m.get('satisfied')}/{m.get('n')}"
            )
        elif complete and not isinstance(m, Mapping):
            reasons.append(f"requirement {r.rule!r}: the embedded metrics have no such rule")
        if r.passed is not (r.status is RequirementStatus.PASSED):
            reasons.append(f"requirement {r.rule!r}: passed disagrees with its status")
    try:
        reqs = [r.requirement for r in vs.requirements]
    except ValueError as err:
        return [*reasons, f"requirements cannot be re-decided: {err}"]
    counts = {r.rule: (r.k, r.n) for r in vs.requirements}
    design = vs.predicate.design
    if design is not None:
        reasons += check_design_record(reqs, design, vs.predicate.sampling.rollouts)
    try:
        results, outcome = decide(reqs, counts, incomplete=len(vs.incomplete), design=design)
        results, outcome = hold_for_spent_error(results, vs.predicate.registry, len(vs.incomplete))
    except VerificationError as err:
        return [*reasons, f"requirements cannot be re-decided: {err}"]
    for got, want in zip(vs.requirements, results, strict=True):
        if got.status is not want.status or not math.isclose(
            got.lower_bound, want.lower_bound, rel_tol=1e-9, abs_tol=1e-12
        ):
            reasons.append(
                f"requirement {got.rule!r}: recorded {got.status.value} with lower bound "
                f"{got.lower_bound}, but k={got.k}, n={got.n} give {want.status.value} "
                f"with {want.lower_bound}"
            )
    if outcome is not vs.outcome:
        reasons.append(
            f"outcome {vs.outcome.value} does not follow from the requirements ({outcome.value})"
        )
    return reasons


def _joint_metrics(
    report: Mapping[str, Any], result: RequirementResult, rules: object
) -> Mapping[str, Any] | None:
    """The embedded metrics' entry of a joint requirement, when it covers the rules the
    requirement names (``all``: every rule of the embedded metrics)."""
    joint = report.get("joint")
    m = joint.get(result.rule) if isinstance(joint, Mapping) else None
    if not isinstance(m, Mapping) or not isinstance(rules, Mapping):
        return None
    want = set(rules) if result.rules == "all" else set(result.rules or ())
    got = m.get("rules")
    if not isinstance(got, list) or not all(isinstance(r, str) for r in got):
        return None
    return m if len(got) == len(want) and set(got) == want else None


def check_statement(vs: VerifiedStatement, *, where: Path | None = None) -> list[str]:
    """Every reason the statement is not self-consistent (empty when it is).

    Args:
        vs: a statement whose signature and schema checked out.
        where: the run directory's ``campaign.yaml``, when there is one.
    """
    return _digests(vs) + _campaign(vs, where) + _coverage(vs) + _decision(vs) + _registry(vs)


def _registry(vs: VerifiedStatement) -> list[str]:
    """The registry block must follow from the statement (its claim digest, this run's α, the
    sums); whether it matches the registry itself is ``verify --registry``'s to check."""
    p = vs.predicate
    if p.registry is None:
        return []
    return check_registry_record(
        p.registry, p.campaign.content, p.policy.digest.sha256, p.rules.digest.sha256
    )
