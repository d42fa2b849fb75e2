"""``rover-harness verify RUN_DIR_OR_VERDICT --key PUBLIC_KEY``: check a signed verdict.

A verdict on its own is checked for its signature, its schema and its self-consistency (the
outcome must follow from its counts, the campaign from its embedded campaign file). A run
directory (or a ``verdict.json`` inside one) is checked in full: every file, every rule
re-evaluated from the archived traces, and with ``--replay K`` K rollouts chosen at random here
re-run and compared bit for bit.

Exit status: 0 valid (and every ``--require-*`` met), 1 invalid or a requirement not met,
2 unusable input (no such target, a bad key file, bad options). With ``--json`` the same checks
print one document (docs/json-output.md), the invalid ones too.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from harness._text import printable
from harness.cli._options import add_trust_policy_code_option
from harness.cli._output import add_json_option, print_json, text_stream
from harness.errors import VerificationError

if TYPE_CHECKING:
    from harness.certification import Replay
    from harness.verdict import Chain, RegistryRecord, RunVerification, VerifiedStatement

EXIT_VALID = 0
EXIT_INVALID = 1

#: Simulator and policy libraries whose versions ``verify`` prints (when the verdict has them).
LIBRARIES = ("pybullet", "gymnasium", "torch", "stable-baselines3", "stable-retro", "eclipse-zenoh")

_OUTCOMES = ("certified", "not_certified", "inconclusive")


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "verify",
        help="verify a signed verdict and, with its run directory, re-evaluate the archive",
        description=(
            "Check a verdict's signature, schema and consistency; with the run directory, every "
            "file of the archive and every rule re-evaluated; with --replay K, K rollouts re-run "
            "bit for bit. Exit status: 0 valid, 1 invalid (or a --require-* not met), "
            "2 unusable input."
        ),
    )
    p.add_argument("target", metavar="TARGET", type=Path, help="run directory, or a verdict.json")
    p.add_argument("--key", type=Path, required=True, help="Ed25519 public key (PEM)")
    p.add_argument(
        "--replay",
        type=int,
        default=0,
        metavar="K",
        help="re-run K archived rollouts chosen at random and require bit-identical traces",
    )
    p.add_argument(
        "--policy",
        type=Path,
        default=None,
        help="the policy checkpoint (checked against the subject; needed by --replay for files)",
    )
    p.add_argument(
        "--require-outcome",
        choices=_OUTCOMES,
        default=None,
        help="exit 1 unless the valid verdict has this outcome (a CI gate)",
    )
    p.add_argument(
        "--require-code",
        default=None,
        metavar="DIGEST",
        help="exit 1 unless the verdict's code digest is DIGEST (rover-harness provenance)",
    )
    p.add_argument(
        "--registry",
        type=Path,
        default=None,
        metavar="PATH",
        help="the run registry: check its chain and signatures, and that the verdict lists "
        "the runs of its claim it holds up to this run",
    )
    add_trust_policy_code_option(p)
    add_json_option(p, "the verification")
    p.set_defaults(handler=_handle)


def _run_dir_of(target: Path) -> Path | None:
    """The run directory behind ``target``: a folder, or the folder of a ``verdict.json``
    that holds any file of a run (a partly deleted run is still a run, and invalid)."""
    from harness._runfolder import VERDICT as VERDICT_FILE
    from harness.verdict import RUN_FILES

    if target.is_dir():
        if not (target / VERDICT_FILE).is_file():
            raise VerificationError(f"{target}: not a run directory (it has no {VERDICT_FILE})")
        return target
    folder = target.parent
    if target.name == VERDICT_FILE and any((folder / n.rstrip("/")).exists() for n in RUN_FILES):
        return folder
    return None


def _replay(
    run_dir: Path, vs: VerifiedStatement, k: int, policy: Path | None, args: argparse.Namespace
) -> list[Replay]:
    """Re-run ``k`` archived rollouts chosen with this process's own randomness."""
    import secrets

    from harness.certification import Replayer

    indices = sorted(secrets.SystemRandom().sample([t.index for t in vs.archived], k))
    replayer = Replayer(
        run_dir,
        vs,
        policy_path=policy,
        trust_policy_code=args.trust_policy_code,
        sandbox=not args.unsandboxed,
    )
    try:
        results = replayer.replay_all(indices)
    finally:
        replayer.close()
    print(
        f"        replayed rollouts {', '.join(map(str, indices))} (chosen here at random)",
        file=text_stream(args),
    )
    return results


#: The document's keys read from the verified statement (``null`` when the target is invalid).
_STATEMENT_KEYS = (
    "outcome",
    "requirements",
    "claim_level",
    "issued_at",
    "keyid",
    "rollouts",
    "code",
    "libraries",
    "policy",
    "env",
    "population",
    "registry",
)


def _statement_doc(vs: VerifiedStatement) -> dict[str, Any]:
    """What the verdict claims, and on what evidence and code: the values ``verify`` prints
    (as text, and as the ``--json`` document's :data:`_STATEMENT_KEYS`)."""
    from harness.provenance import code_identity
    from harness.verdict import spent_note

    p = vs.predicate
    packages = p.environment.packages
    rows = [*vs.archived, *vs.incomplete]
    record = p.registry
    doc = {
        "outcome": vs.outcome.value,
        "requirements": [r.model_dump(mode="json", exclude={"passed"}) for r in vs.requirements],
        "claim_level": min(r.confidence for r in vs.requirements),
        "issued_at": p.issued_at,
        "keyid": vs.keyid,
        "rollouts": {
            "planned": p.rollouts.planned,
            "complete": len(vs.traces),
            "policy_failed": len(vs.policy_failed),
            "incomplete": len(vs.incomplete),
            "incomplete_by_cause": dict(p.rollouts.incomplete_by_cause),
            "retried": [
                {"index": i, "attempts": n}
                for i, n in sorted((r.index, r.attempts) for r in rows if r.attempts != 1)
            ],
            "batch": p.execution.batch,
        },
        "code": {
            **p.code.model_dump(mode="json"),
            "is_running_code": code_identity().digest == p.code.digest,
        },
        "libraries": {n: packages[n] for n in LIBRARIES if packages.get(n)},
        "policy": {
            "kind": p.policy.kind.value,
            "name": p.policy.name,
            "sha256": p.policy.digest.sha256,
            "trust": p.policy.trust.value,
            "sandboxed": p.policy.sandboxed,
            "bound": p.policy.bound,
        },
        "env": _env_check(vs),
        "population": None if p.population is None else p.population.model_dump(mode="json"),
        "registry": (
            None
            if record is None
            else {**record.model_dump(mode="json"), "note": spent_note(record)}
        ),
    }
    assert tuple(doc) == _STATEMENT_KEYS
    return doc


def _warn(warnings: list[str], text: str) -> str:
    """``text`` kept as one of the document's ``warnings``, and its WARNING line."""
    warnings.append(text)
    return f"WARNING {text}"


def _describe(
    vs: VerifiedStatement, doc: dict[str, Any] | None = None, warnings: list[str] | None = None
) -> list[str]:
    """The lines of ``doc``'s values (:func:`_statement_doc` of ``vs``, computed when not
    given); each WARNING among them is also added to ``warnings``."""
    from harness.campaign import population_claim

    doc = _statement_doc(vs) if doc is None else doc
    warnings = [] if warnings is None else warnings
    p = vs.predicate
    code = p.code
    here = ("" if doc["code"]["is_running_code"] else "NOT ") + "the code running this verify"
    dirty = {True: "dirty checkout", False: "clean checkout", None: "not a git checkout"}
    libs = ", ".join(f"{n} {v}" for n, v in doc["libraries"].items()) or "none"
    lines = [
        f"issued {p.issued_at}, signed by key {vs.keyid[:16]}",
        f"code {code.digest} ({code.files} files, commit {code.git_commit}, "
        f"{dirty[code.dirty]}; {here}); libraries: {libs}",
        f"rollouts: {p.rollouts.planned} planned, {len(vs.traces)} complete, "
        + (f"{len(vs.policy_failed)} failed by the policy, " if vs.policy_failed else "")
        + f"{len(vs.incomplete)} incomplete; batch {p.execution.batch}",
        f"policy {p.policy.kind.value} {p.policy.name}: trust {p.policy.trust.value}"
        + ("" if p.policy.sandboxed else ", sandboxed false"),
    ]
    lines += _retries(doc["rollouts"])
    lines += _env_lines(doc["env"], warnings)
    if not p.policy.sandboxed:
        lines.append(
            _warn(
                warnings,
                "the policy's code ran without a sandbox (--unsandboxed): it could read what "
                "the harness could, the signing key included",
            )
        )
    for r in vs.requirements:
        together = {"all": " (every rule together)"}.get(str(r.rules), " (together)")
        together = "" if r.rules is None else together
        lines.append(
            f"  {r.status.value:9} {r.rule}{together}: {r.k}/{r.n} satisfied, lower bound "
            f"{r.lower_bound:.4f} at confidence {r.confidence:g} vs threshold {r.threshold:g}"
        )
    level = doc["claim_level"]
    lines.append(
        f"claim level {level:g} (the weakest confidence): a false CERTIFIED has probability at "
        f"most {1 - level:.3g}; the bounds are not simultaneous (together only at 1 - Σα)"
    )
    lines.append(population_claim(p.population))
    if not p.policy.bound:
        lines.append(
            _warn(
                warnings,
                f"the policy is NOT BOUND to a digest: {p.policy.name}: what its server claimed; "
                "only its observed actions are evidence (in the traces)",
            )
        )
    if p.campaign.content.get("allow_weak_claims"):
        lines.append(_warn(warnings, "the campaign allows weak claims (allow_weak_claims: true)"))
    note = None if doc["registry"] is None else doc["registry"]["note"]
    lines += _registered(p.registry, note, warnings)
    return lines


def _retries(rollouts: dict[str, Any]) -> list[str]:
    """The incomplete rollouts per cause, and the rollouts that took more than one attempt."""
    lines = []
    causes = rollouts["incomplete_by_cause"]
    if causes:
        lines.append("  incomplete by cause: " + ", ".join(f"{c} {n}" for c, n in causes.items()))
    retried = [(r["index"], r["attempts"]) for r in rollouts["retried"]]
    if retried:
        shown = ", ".join(f"{i} ({n})" for i, n in retried[:10])
        more = f" … ({len(retried)} in all)" if len(retried) > 10 else ""
        lines.append(f"  attempts other than 1, by rollout: {shown}{more}")
    return lines


def _registered(record: RegistryRecord | None, note: str | None, warnings: list[str]) -> list[str]:
    """The registered runs of this policy and claim, the claim level they leave, and ``note``
    (:func:`harness.verdict.spent_note`) as a warning."""
    if record is None:
        return [
            _warn(
                warnings, "no run registry record: other runs of this claim are not accounted for"
            )
        ]
    spending = [r for r in record.registered if r.spends]
    levels = ", ".join(f"{rule} {level:.6g}" for rule, level in record.claim_confidence.items())
    lines = [
        f"registry: run {record.run}; {len(record.registered)} registered run(s) of this policy "
        f"and claim (claim {record.claim.sha256[:16]}…), {len(spending)} spending error, "
        f"certification.runs {record.runs}; claim level 1 − Σα: {levels}"
    ]
    for r in record.registered:
        spent = ", ".join(f"{rule} {a:.4g}" for rule, a in r.alpha.items())
        lines.append(
            f"  run {r.run} registered {r.registered_at}: α {spent}"
            + ("" if r.spends else " (a repeat on a deterministic simulator: spends nothing)")
            + (
                "; this run"
                if r.run == record.run
                else f"; outcome {r.outcome or 'not recorded (aborted, or running)'}"
            )
        )
    if note:
        lines.append(_warn(warnings, note))
    return lines


def _registry_reasons(
    args: argparse.Namespace, vs: VerifiedStatement | None
) -> tuple[list[str], Chain | None]:
    """With ``--registry PATH``: its chain, its signatures (by ``--key``), and the statement's
    list of registered runs against it; the reasons it fails, and the chain when it was read."""
    from harness.verdict import load_public_key, read_registry, registry_reasons

    if args.registry is None or vs is None:
        return [], None
    if vs.predicate.registry is None:
        return [f"--registry {args.registry}: the verdict has no registry record"], None
    chain = read_registry(args.registry, load_public_key(args.key))
    if chain.checked == 0:
        return [f"--registry {args.registry}: no such registry, or it is empty"], chain
    reasons = registry_reasons(chain, vs.predicate.registry)
    if not reasons:
        print(
            f"registry {printable(str(args.registry))}: {chain.checked} lines checked, chain and "
            "signatures valid; the verdict's registered runs match it",
            file=text_stream(args),
        )
    return reasons, chain


def _env_check(vs: VerifiedStatement) -> dict[str, Any] | None:
    """The env the verdict binds (a backend outside the harness), compared with the code of
    that package installed here (found and hashed without importing it): ``installed`` is
    ``matches``, ``differs``, ``not_installed`` or ``unreadable`` (``error`` says why)."""
    from harness.errors import BackendConfigError
    from harness.registry import env_code

    env = vs.predicate.env_code
    if env is None:
        return None
    doc: dict[str, Any] = {
        "backend": env.backend,
        "factory": env.factory,
        "package": env.package,
        "distribution": env.distribution,
        "version": env.version,
        "sha256": env.digest.sha256,
        "installed": "unreadable",
        "installed_sha256": None,
        "error": None,
    }
    try:
        here = env_code(env.backend, env.factory)
    except BackendConfigError as err:
        return {**doc, "error": str(err)}
    if here is None:
        return {**doc, "installed": "not_installed"}
    same = here.digest == env.digest.sha256
    return {**doc, "installed": "matches" if same else "differs", "installed_sha256": here.digest}


def _env_lines(env: dict[str, Any] | None, warnings: list[str]) -> list[str]:
    """The line of :func:`_env_check`'s comparison (none without an env record)."""
    if env is None:
        return []
    name, version = env["distribution"], env["version"]
    dist = "no distribution" if name is None else f"{name} {version}"
    said = f"env {env['factory']} (package {env['package']}, {dist}): sha256 {env['sha256']}"
    if env["installed"] == "not_installed":
        return [f"{said}; NOT CHECKED: package {env['package']} is not installed here"]
    if env["installed"] == "matches":
        return [f"{said}; the package installed here matches"]
    if env["installed"] == "differs":
        why = (
            f"the package installed here differs (sha256 {env['installed_sha256']}): the "
            "certified env is not the one installed"
        )
    else:
        why = f"its installed code cannot be hashed here: {env['error']}"
    warnings.append(f"env {env['factory']}: {why}")
    return [f"{said}; WARNING {why}"]


def _policy_reasons(report: RunVerification, policy: Path | None) -> list[str]:
    """With ``--policy`` (a checkpoint, or a callable's package), its digest must be a subject
    (also for a lone verdict)."""
    from harness.policy import package_digest

    if policy is None or report.statement is None:
        return []
    try:
        digest = package_digest(policy)
    except OSError as err:
        raise VerificationError(f"{policy}: cannot read the policy: {err.strerror}") from err
    if all(s.sha256 != digest for s in report.statement.subjects):
        return [f"{policy}: sha256 {digest} is not the verdict's subject"]
    return []


def _requirements(args: argparse.Namespace, vs: VerifiedStatement) -> list[str]:
    unmet = []
    if args.require_outcome is not None and vs.outcome.value != args.require_outcome:
        unmet.append(f"--require-outcome {args.require_outcome}: the outcome is {vs.outcome.value}")
    code = vs.predicate.code.digest
    if args.require_code is not None and code != args.require_code:
        unmet.append(f"--require-code {args.require_code}: the code digest is {code}")
    return unmet


def _report(
    args: argparse.Namespace,
    shown: Path,
    report: RunVerification,
    reasons: Sequence[str],
    what: str,
    warnings: list[str],
) -> tuple[dict[str, Any] | None, list[str]]:
    """Print the verdict's check (VALID or INVALID and why; without ``--json``) and return the
    document's statement part (:func:`_statement_doc`; ``None`` when invalid) and the
    ``--require-*`` not met. Warnings are added to ``warnings`` (and, under ``--json``, printed
    on standard error)."""
    vs = report.statement
    if reasons or vs is None:
        if not args.json:
            print(f"INVALID {printable(str(shown))}")
            for reason in reasons:
                print(f"  {printable(reason)}")
        return None, []
    doc = _statement_doc(vs)
    lines = _describe(vs, doc, warnings)
    unmet = _requirements(args, vs)
    if args.json:
        for warning in warnings:
            print(f"WARNING {printable(warning)}", file=text_stream(args))
        return doc, unmet
    print(f"VALID   {printable(str(shown))}: outcome {vs.outcome.value}, {what}")
    for line in lines:
        print(f"        {printable(line)}")
    for line in unmet:
        print(f"NOT MET {printable(line)}")
    return doc, unmet


def _handle(args: argparse.Namespace) -> int:
    from harness._runfolder import unvouched_files
    from harness.certification import reevaluate_run
    from harness.verdict import load_public_key, verify_run_dir, verify_verdict

    target: Path = args.target
    if not target.exists():
        raise VerificationError(f"{target}: no such run directory or verdict file")
    if args.replay < 0:
        raise VerificationError(f"--replay: expected a count >= 0, found {args.replay}")
    public_key = load_public_key(args.key)  # a bad key file is bad input (exit 2)
    run_dir = _run_dir_of(target)
    out = text_stream(args)
    replayed: list[Replay] = []
    if run_dir is None:
        if args.replay:
            raise VerificationError(f"--replay needs the run directory; {target} is a lone verdict")
        report = verify_verdict(target, public_key)
        reasons = [*report.reasons, *_policy_reasons(report, args.policy)]
        registry, chain = _registry_reasons(args, report.statement)
        reasons += registry
        what = "signature, schema and consistency only: no archive beside the verdict"
    else:
        report = verify_run_dir(
            run_dir, public_key, reevaluate=reevaluate_run, policy_path=args.policy
        )
        vs = report.statement
        reasons = list(report.reasons)
        registry, chain = _registry_reasons(args, vs) if report.ok else ([], None)
        reasons += registry
        if report.ok and vs is not None and args.replay:
            k = min(args.replay, len(vs.archived))
            try:
                replayed = _replay(run_dir, vs, k, args.policy, args)
            except VerificationError as err:
                reasons += [f"replay: {err}"]
            reasons += [
                f"replay of rollout {r.index} (seed {r.seed}, slot {r.slot}): {r.difference}"
                for r in replayed
                if not r.identical
            ]
        what = f"{len(vs.traces) if vs else 0} traces re-evaluated"
    warnings: list[str] = []
    statement, unmet = _report(args, run_dir or target, report, reasons, what, warnings)
    valid = statement is not None
    notes: list[str] = []
    if run_dir is not None:
        for name in unvouched_files(run_dir):
            warnings.append(f"{run_dir / name}: not a file of the run; nothing vouches for it")
            print(f"WARNING {printable(warnings[-1])}", file=out)
        if report.ok and report.statement is not None:
            from harness.certification import identical_rollouts

            notes = identical_rollouts(run_dir, report.statement)
        for note in notes:
            print(f"note    {printable(note)}", file=out)
    status = EXIT_VALID if valid and not unmet else EXIT_INVALID
    if not args.json:
        return status
    found = dict.fromkeys(_STATEMENT_KEYS) if statement is None else statement
    doc = {
        "valid": valid,
        "outcome": found.pop("outcome"),
        "target": str(target),
        "run_dir": None if run_dir is None else str(run_dir),
        "checked": "verdict" if run_dir is None else "run",
        "traces_reevaluated": (
            None if run_dir is None or statement is None else statement["rollouts"]["complete"]
        ),
        "reasons": reasons,
        "unmet": unmet,
        **found,
        "registry_chain": (
            None
            if chain is None or not valid
            else {"path": str(args.registry), "lines_checked": chain.checked}
        ),
        "replayed": [
            {
                "index": r.index,
                "seed": r.seed,
                "slot": r.slot,
                "identical": r.identical,
                "difference": r.difference,
            }
            for r in replayed
        ],
        "warnings": warnings,
        "notes": notes,
    }
    return print_json("verify", doc, status)
