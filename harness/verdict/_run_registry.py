"""The run registry: every run of a policy and claim, registered before its first rollout.

A run is a chance of a false certificate, so a claim's error ``α = 1 − confidence`` is spent
across every run of it (Bonferroni): run ``i`` spends ``αᵢ = α / R`` per requirement, where
``R`` is the campaign's ``certification.runs`` (default 1), and it may be CERTIFIED only if
``Σ αᵢ`` over every registered run of the same subject and claim, itself included, is at most
``α``. The claim a statement makes is then at level ``1 − Σ αᵢ``.

- **Subject and claim** (:func:`claim_digest`): the policy's digest, the requirements (rule,
  threshold, confidence), the rule file's digest and the scenario population (backend, params,
  sampling strategy and distributions): not the seed, the number of rollouts, the design, the
  run's name or folder, nor ``certification.runs`` (splitting differently is no new claim).
- **The experiment** (:func:`experiment_digest`): the claim, the seed, the number of rollouts,
  the design and the policy's options. On a backend that declares itself a deterministic
  simulator (``harness.registry.is_deterministic``) with a policy bound to its digest (not a
  remote one), a run of an experiment already registered reproduces its traces: it is listed,
  and spends nothing. On a real robot every run is a new draw.
- **The record** (``<key dir>/<key stem>.runs.jsonl`` by default): a chain (``_chain``) of
  ``register`` lines (written before the first rollout; runs later aborted, failed or
  INCONCLUSIVE stay) and ``outcome`` lines (written once a verdict is signed). A run folder
  holds a copy of its registration line (``registration.jsonl``); ``--resume`` of it does not
  register again.

Format: ``docs/verdict-format.md`` (the run registry).
"""

from __future__ import annotations

import hashlib
import secrets
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

from pydantic import ValidationError

from harness._files import canonical_json
from harness._validation import summary
from harness.campaign import Campaign, PolicyKind, Requirement
from harness.errors import HarnessError, VerificationError
from harness.verdict._chain import Chain, ChainLine, line_digest, locked_chain, read_chain
from harness.verdict._decide import (
    Outcome,
    RequirementResult,
    RequirementStatus,
    outcome_of,
)
from harness.verdict._statement import Digest, RegisteredRun, RegistryRecord, issued_now

if TYPE_CHECKING:
    from cryptography.hazmat.primitives.asymmetric.ed25519 import (
        Ed25519PrivateKey,
        Ed25519PublicKey,
    )

__all__ = [
    "REGISTRY_CHAIN",
    "REGISTRY_VERSION",
    "Registration",
    "check_registry_record",
    "claim_digest",
    "default_registry_path",
    "experiment_digest",
    "hold_for_spent_error",
    "judged_requirements",
    "read_registration_copy",
    "read_registry",
    "record_outcome",
    "register_run",
    "registry_reasons",
    "registry_record",
    "spent_note",
]

#: The chain kind of a registry file, and the version of its line bodies.
REGISTRY_CHAIN: Final = "rover-harness/run-registry"
REGISTRY_VERSION: Final = 1
#: Relative slack when comparing sums of α (floating point; the sums are of a few terms).
_SLACK = 1e-9


def read_registry(path: Path, public_key: Ed25519PublicKey) -> Chain:
    """Read and check a run registry (a missing file: no line).

    Raises:
        VerificationError: it cannot be read (a link, a special file, too large).
    """
    return read_chain(path, REGISTRY_CHAIN, public_key)


def default_registry_path(key: Path | None) -> Path:
    """``<key dir>/<key stem>.runs.jsonl`` beside the signing key (the per-user key's when
    ``key`` is ``None``): one registry per key, so every run signed by a key is in it.

    >>> default_registry_path(Path("/keys/lab.key"))
    PosixPath('/keys/lab.runs.jsonl')
    """
    from harness.verdict._keys import default_key_path

    key = default_key_path() if key is None else Path(key)
    return key.with_name(f"{key.stem}.runs.jsonl")


def judged_requirements(campaign: Campaign) -> tuple[Requirement, ...]:
    """The requirements as this run judges them: at confidence ``1 − α / R`` (``R`` the
    campaign's ``certification.runs``); the campaign's own when ``R`` is 1."""
    runs = campaign.certification.runs
    if runs == 1:
        return tuple(campaign.requirements)
    return tuple(
        r.model_copy(update={"confidence": 1.0 - (1.0 - r.confidence) / runs})
        for r in campaign.requirements
    )


def _budget(campaign_requirements: Sequence[Requirement]) -> dict[str, float]:
    return {r.name: 1.0 - r.confidence for r in campaign_requirements}


def claim_digest(content: Mapping[str, Any], policy_sha256: str, rules_sha256: str) -> str:
    """The subject and claim, from a campaign's content (``model_dump(mode="json")``, as the
    statement embeds it), the policy's digest and the rule file's."""
    sampling = content.get("sampling", {})
    policy = content.get("policy", {})
    claim = {
        "version": REGISTRY_VERSION,
        "policy": policy_sha256,
        # a callable's digest is its whole package's: the function is part of the subject
        "callable": policy.get("target") if policy.get("kind") == "callable" else None,
        "requirements": [
            [r.get("rule"), r.get("min_satisfaction"), r.get("confidence")]
            for r in content.get("requirements", [])
        ],
        "rules": rules_sha256,
        "scenario": content.get("scenario"),
        "population": {"strategy": sampling.get("strategy"), "vary": sampling.get("vary")},
    }
    return hashlib.sha256(canonical_json(claim)).hexdigest()


def experiment_digest(content: Mapping[str, Any], claim: str) -> str:
    """What a re-run must repeat to reproduce a run on a deterministic simulator: the claim,
    the seed, the number of rollouts, the design and the policy's options."""
    sampling = content.get("sampling", {})
    policy = {k: v for k, v in content.get("policy", {}).items() if k != "path"}
    experiment = {
        "claim": claim,
        "seed": sampling.get("seed"),
        "rollouts": sampling.get("rollouts"),
        "design": sampling.get("design"),
        "policy": policy,
    }
    return hashlib.sha256(canonical_json(experiment)).hexdigest()


def _repeatable(campaign: Campaign) -> bool:
    from harness.registry import is_deterministic

    return is_deterministic(campaign.scenario.backend) and (
        campaign.policy.kind is not PolicyKind.REMOTE
    )


@dataclass(frozen=True)
class Registration:
    """This run's registration: its id, its line (as in the registry) and where the registry is."""

    run: str
    line: ChainLine
    path: Path
    new: bool  #: registered by this invocation (``False``: a resumed run's earlier line)


def _register_body(campaign: Campaign, run: str, claim: str, folder: Path) -> dict[str, Any]:
    content = campaign.model_dump(mode="json")
    runs = campaign.certification.runs
    return {
        "kind": "register",
        "version": REGISTRY_VERSION,
        "run": run,
        "claim": claim,
        "experiment": experiment_digest(content, claim),
        "repeatable": _repeatable(campaign),
        "runs": runs,
        "alpha": {rule: budget / runs for rule, budget in _budget(campaign.requirements).items()},
        "budget": _budget(campaign.requirements),
        "registered_at": issued_now(),
        "campaign": campaign.name,
        "folder": str(Path(folder).absolute()),
    }


def read_registration_copy(data: bytes, public_key: Ed25519PublicKey) -> ChainLine | None:
    """A run folder's ``registration.jsonl``: its one line, if it is a registration signed by
    ``public_key`` (the folder is not trusted: anything else is ``None``)."""
    from harness.verdict._chain import verified_payload

    raw = data.rstrip(b"\n")
    if not raw or b"\n" in raw:
        return None
    try:
        payload = verified_payload(raw, REGISTRY_CHAIN, public_key, "registration.jsonl")
    except HarnessError:
        return None
    body = payload["body"]
    if body.get("kind") != "register" or not isinstance(body.get("run"), str):
        return None
    return ChainLine(payload["seq"], line_digest(raw), body, raw)


def register_run(
    path: Path,
    private_key: Ed25519PrivateKey,
    campaign: Campaign,
    *,
    policy_sha256: str,
    rules_sha256: str,
    folder: Path,
    copy: bytes | None = None,
) -> Registration:
    """Register a run before its first rollout (under the registry's lock).

    ``copy`` is the run folder's ``registration.jsonl`` when the run is resumed: when the
    registry holds that very line, for this claim, experiment and folder, the run is the
    registered one and nothing is appended.

    Raises:
        VerificationError: the registry is not a regular file or its chain is broken.
    """
    content = campaign.model_dump(mode="json")
    claim = claim_digest(content, policy_sha256, rules_sha256)
    earlier = None if copy is None else read_registration_copy(copy, private_key.public_key())
    with locked_chain(path, REGISTRY_CHAIN, private_key) as chain:
        if earlier is not None:
            body = earlier.body
            same = (
                body.get("claim") == claim
                and body.get("experiment") == experiment_digest(content, claim)
                and body.get("folder") == str(Path(folder).absolute())
            )
            if same and any(line.digest == earlier.digest for line in chain.chain.lines):
                return Registration(str(body["run"]), earlier, Path(path), new=False)
        run = secrets.token_hex(8)
        line = chain.append(_register_body(campaign, run, claim, folder))
    return Registration(run, line, Path(path), new=True)


def record_outcome(
    path: Path, private_key: Ed25519PrivateKey, run: str, outcome: Outcome
) -> ChainLine:
    """Append what a registered run's signed verdict said."""
    with locked_chain(path, REGISTRY_CHAIN, private_key) as chain:
        return chain.append(
            {
                "kind": "outcome",
                "version": REGISTRY_VERSION,
                "run": run,
                "outcome": outcome.value,
                "at": issued_now(),
            }
        )


def _float_map(value: object) -> dict[str, float]:
    if not isinstance(value, dict):
        return {}
    return {str(k): float(v) for k, v in value.items() if isinstance(v, int | float)}


def _runs_of_claim(lines: Sequence[ChainLine], claim: str) -> list[RegisteredRun]:
    """The registered runs of ``claim`` among ``lines``, in order, each with whether it spends
    and the outcome the lines record for it."""
    outcomes = {
        str(line.body.get("run")): str(line.body.get("outcome"))
        for line in lines
        if line.body.get("kind") == "outcome"
        and line.body.get("outcome") in ("certified", "not_certified", "inconclusive")
    }
    seen: set[str] = set()
    runs = []
    for line in lines:
        body = line.body
        if body.get("kind") != "register" or body.get("claim") != claim:
            continue
        experiment = str(body.get("experiment"))
        repeat = body.get("repeatable") is True and experiment in seen
        if body.get("repeatable") is True:
            seen.add(experiment)
        run = str(body.get("run"))
        try:
            registered = RegisteredRun(
                run=run,
                registered_at=str(body.get("registered_at")),
                experiment=experiment,
                alpha=_float_map(body.get("alpha")),
                spends=not repeat,
                outcome=outcomes.get(run),  # type: ignore[arg-type]
            )
        except ValidationError as err:
            raise VerificationError(
                f"run registry line {line.seq}: not a registration this harness reads: "
                f"{summary(err, RegisteredRun)}"
            ) from err
        runs.append(registered)
    return runs


def _spent(runs: Sequence[RegisteredRun], rules: Sequence[str]) -> dict[str, float]:
    """What the last of ``runs`` is judged with: ``Σ α`` of the spending runs up to it or, when
    it repeats an experiment (it spends nothing), up to the spending run it repeats: a repeat
    is the same draw, judged as that run was."""
    upto = len(runs)
    if runs and not runs[-1].spends:
        repeated = runs[-1].experiment
        same = [i for i, r in enumerate(runs) if r.spends and r.experiment == repeated]
        upto = 1 + same[0] if same else upto
    return {rule: sum(r.alpha.get(rule, 0.0) for r in runs[:upto] if r.spends) for rule in rules}


def registry_record(chain: Chain, registration: Registration, campaign: Campaign) -> RegistryRecord:
    """The statement's ``registry`` block: every run of this claim registered up to this one
    (outcomes as the registry knows them now), the error they spent and the claim's level.

    Raises:
        VerificationError: the chain is broken, or does not hold this run's registration.
    """
    if not chain.valid:
        raise VerificationError(
            f"{chain.path}: the run registry is broken: {chain.describe_problems()}"
        )
    at = next((i for i, ln in enumerate(chain.lines) if ln.digest == registration.line.digest), -1)
    if at < 0:
        raise VerificationError(
            f"{chain.path}: the run registry no longer holds this run's registration "
            f"(run {registration.run}): it was replaced or cut short"
        )
    body = registration.line.body
    claim = str(body["claim"])
    upto = [*chain.lines[: at + 1]]
    outcomes = [ln for ln in chain.lines[at + 1 :] if ln.body.get("kind") == "outcome"]
    runs = _runs_of_claim([*upto, *outcomes], claim)
    budget = _budget(campaign.requirements)
    spent = _spent(runs, list(budget))
    return RegistryRecord(
        version=REGISTRY_VERSION,
        claim=Digest(sha256=claim),
        run=registration.run,
        line=Digest(sha256=registration.line.digest),
        runs=campaign.certification.runs,
        budget=budget,
        registered=tuple(runs),
        spent=spent,
        claim_confidence={rule: 1.0 - spent[rule] for rule in budget},
    )


def _over(record: RegistryRecord, rule: str) -> bool:
    budget = record.budget.get(rule, 0.0)
    return record.spent.get(rule, 0.0) > budget * (1.0 + _SLACK)


def hold_for_spent_error(
    results: Sequence[RequirementResult], record: RegistryRecord | None, incomplete: int
) -> tuple[tuple[RequirementResult, ...], Outcome]:
    """The spending rule: a requirement that passed while its claim's error is spent (``Σ αᵢ``
    of the registered runs above ``α``) is undecided; the outcome follows (INCONCLUSIVE)."""
    held = tuple(
        r.model_copy(update={"status": RequirementStatus.UNDECIDED, "passed": False})
        if record is not None and r.status is RequirementStatus.PASSED and _over(record, r.rule)
        else r
        for r in results
    )
    return held, outcome_of([r.status for r in held], incomplete)


def spent_note(record: RegistryRecord) -> str | None:
    """Why a run's outcome was held at INCONCLUSIVE by the spending rule, and what to do."""
    over = [rule for rule in record.budget if _over(record, rule)]
    if not over:
        return None
    earlier = [r for r in record.registered[:-1] if r.spends]
    return (
        f"the error of this claim ({', '.join(over)}: α {record.budget[over[0]]:g}) is spent by "
        f"{len(earlier)} earlier registered run(s) of the same policy and claim "
        f"({', '.join(r.run for r in earlier[:5])}{' …' if len(earlier) > 5 else ''}): this run "
        "cannot certify it. Resume an aborted run instead (--resume), declare "
        "`certification: {runs: R}` before the first run to split the error over R runs, or "
        "certify a new policy (a new subject)"
    )


def check_registry_record(
    record: RegistryRecord, content: Mapping[str, Any], policy_sha256: str, rules_sha256: str
) -> list[str]:
    """Every reason a statement's ``registry`` block does not follow from the statement."""
    reasons = []
    claim = claim_digest(content, policy_sha256, rules_sha256)
    if record.claim.sha256 != claim:
        reasons.append(f"registry.claim is {record.claim.sha256}, the statement gives {claim}")
    runs = content.get("certification", {}).get("runs", 1)
    if record.runs != runs:
        reasons.append(f"registry.runs is {record.runs}, the campaign's certification.runs {runs}")
    budget = _budget([Requirement.model_validate(r) for r in content["requirements"]])
    if record.budget != budget:
        reasons.append(f"registry.budget is {record.budget}, the requirements give {budget}")
    if not record.registered or record.registered[-1].run != record.run:
        reasons.append("registry.registered must end with this run")
    else:
        mine = record.registered[-1].alpha
        want = {rule: b / runs for rule, b in budget.items()}
        if mine.keys() != want.keys() or any(
            abs(mine[k] - want[k]) > _SLACK * want[k] for k in want
        ):
            reasons.append(f"registry: this run spends {mine}, α / runs is {want}")
    if len({r.run for r in record.registered}) != len(record.registered):
        reasons.append("registry.registered lists a run twice")
    spent = _spent(record.registered, list(budget))
    for rule in budget:
        if abs(record.spent.get(rule, -1.0) - spent[rule]) > _SLACK:
            reasons.append(f"registry.spent[{rule}] is not the sum of the spending runs' α")
        level = record.claim_confidence.get(rule, -1.0)
        if abs(level - (1.0 - spent[rule])) > _SLACK:
            reasons.append(f"registry.claim_confidence[{rule}] is not 1 − spent")
    return reasons


def registry_reasons(chain: Chain, record: RegistryRecord) -> list[str]:
    """Every way a statement's list of registered runs disagrees with the registry ``chain``
    (read and checked with the verifier's key) up to this run's registration."""
    if not chain.valid:
        return [f"{chain.path}: the run registry is INVALID: {chain.describe_problems()}"]
    at = next((i for i, ln in enumerate(chain.lines) if ln.digest == record.line.sha256), -1)
    if at < 0:
        return [
            f"{chain.path}: holds no registration line {record.line.sha256[:16]}… (run "
            f"{record.run}): another registry, or this run's line was removed"
        ]
    later_outcomes = [ln for ln in chain.lines[at + 1 :] if ln.body.get("kind") == "outcome"]
    try:
        want = _runs_of_claim([*chain.lines[: at + 1], *later_outcomes], record.claim.sha256)
    except VerificationError as err:
        return [f"{chain.path}: {err}"]
    got = record.registered
    reasons = []
    if [r.model_copy(update={"outcome": None}) for r in got] != [
        r.model_copy(update={"outcome": None}) for r in want
    ]:
        reasons.append(
            f"{chain.path}: the statement lists {len(got)} registered run(s) of this claim "
            f"({', '.join(r.run for r in got)}), the registry {len(want)} up to this run "
            f"({', '.join(r.run for r in want)})"
        )
    else:
        for g, w in zip(got, want, strict=True):
            if g.outcome is not None and g.outcome != w.outcome:
                reasons.append(
                    f"run {g.run}: the statement says {g.outcome}, the registry {w.outcome}"
                )
    return reasons
