"""``rover-harness verify RUN_DIR_OR_VERDICT --key PUBLIC_KEY``: check a signed verdict.

A verdict on its own is checked for its signature, its schema and its self-consistency (the
outcome must follow from its counts, the campaign from its embedded campaign file). A run
directory (or a ``verdict.json`` inside one) is checked in full: every file, every rule
re-evaluated from the archived traces, and with ``--replay K`` K rollouts chosen at random here
re-run and compared bit for bit.

Exit status: 0 valid (and every ``--require-*`` met), 1 invalid or a requirement not met,
2 unusable input (no such target, a bad key file, bad options).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from harness._text import printable
from harness.cli._options import add_trust_policy_code_option
from harness.errors import VerificationError

if TYPE_CHECKING:
    from harness.verdict import RegistryRecord, RunVerification, VerifiedStatement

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
) -> list[str]:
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
    print(f"        replayed rollouts {', '.join(map(str, indices))} (chosen here at random)")
    return [
        f"replay of rollout {r.index} (seed {r.seed}, slot {r.slot}): {r.difference}"
        for r in results
        if not r.identical
    ]


def _describe(vs: VerifiedStatement) -> list[str]:
    """What the verdict claims, and on what evidence and code."""
    from harness.campaign import population_claim
    from harness.provenance import code_identity

    p = vs.predicate
    code = p.code
    here = (
        "" if code_identity().digest == code.digest else "NOT "
    ) + "the code running this verify"
    dirty = {True: "dirty checkout", False: "clean checkout", None: "not a git checkout"}
    packages = p.environment.packages
    libs = ", ".join(f"{n} {packages[n]}" for n in LIBRARIES if packages.get(n)) or "none"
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
    lines += _retries(vs)
    lines.extend(_env_lines(vs))
    if not p.policy.sandboxed:
        lines.append(
            "WARNING the policy's code ran without a sandbox (--unsandboxed): it could read "
            "what the harness could, the signing key included"
        )
    for r in vs.requirements:
        together = {"all": " (every rule together)"}.get(str(r.rules), " (together)")
        together = "" if r.rules is None else together
        lines.append(
            f"  {r.status.value:9} {r.rule}{together}: {r.k}/{r.n} satisfied, lower bound "
            f"{r.lower_bound:.4f} at confidence {r.confidence:g} vs threshold {r.threshold:g}"
        )
    level = min(r.confidence for r in vs.requirements)
    lines.append(
        f"claim level {level:g} (the weakest confidence): a false CERTIFIED has probability at "
        f"most {1 - level:.3g}; the bounds are not simultaneous (together only at 1 - Σα)"
    )
    lines.append(population_claim(p.population))
    if not p.policy.bound:
        lines.append(
            f"WARNING the policy is NOT BOUND to a digest: {p.policy.name}: what its server "
            "claimed; only its observed actions are evidence (in the traces)"
        )
    if p.campaign.content.get("allow_weak_claims"):
        lines.append("WARNING the campaign allows weak claims (allow_weak_claims: true)")
    lines += _registered(p.registry)
    return lines


def _retries(vs: VerifiedStatement) -> list[str]:
    """The incomplete rollouts per cause, and the rollouts that took more than one attempt."""
    lines = []
    causes = vs.predicate.rollouts.incomplete_by_cause
    if causes:
        lines.append("  incomplete by cause: " + ", ".join(f"{c} {n}" for c, n in causes.items()))
    rows = [*vs.archived, *vs.incomplete]
    retried = sorted((r.index, r.attempts) for r in rows if r.attempts != 1)
    if retried:
        shown = ", ".join(f"{i} ({n})" for i, n in retried[:10])
        more = f" … ({len(retried)} in all)" if len(retried) > 10 else ""
        lines.append(f"  attempts other than 1, by rollout: {shown}{more}")
    return lines


def _registered(record: RegistryRecord | None) -> list[str]:
    """The registered runs of this policy and claim, and the claim level they leave."""
    from harness.verdict import spent_note

    if record is None:
        return ["WARNING no run registry record: other runs of this claim are not accounted for"]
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
    note = spent_note(record)
    if note:
        lines.append(f"WARNING {note}")
    return lines


def _registry_reasons(args: argparse.Namespace, vs: VerifiedStatement | None) -> list[str]:
    """With ``--registry PATH``: its chain, its signatures (by ``--key``), and the statement's
    list of registered runs against it."""
    from harness.verdict import load_public_key, read_registry, registry_reasons

    if args.registry is None or vs is None:
        return []
    if vs.predicate.registry is None:
        return [f"--registry {args.registry}: the verdict has no registry record"]
    chain = read_registry(args.registry, load_public_key(args.key))
    if chain.checked == 0:
        return [f"--registry {args.registry}: no such registry, or it is empty"]
    reasons = registry_reasons(chain, vs.predicate.registry)
    if not reasons:
        print(
            f"registry {args.registry}: {chain.checked} lines checked, chain and signatures "
            "valid; the verdict's registered runs match it"
        )
    return reasons


def _env_lines(vs: VerifiedStatement) -> list[str]:
    """The env the verdict binds (a backend outside the harness), compared with the code of
    that package installed here (found and hashed without importing it)."""
    from harness.errors import BackendConfigError
    from harness.registry import env_code

    env = vs.predicate.env_code
    if env is None:
        return []
    dist = "no distribution" if env.distribution is None else f"{env.distribution} {env.version}"
    said = f"env {env.factory} (package {env.package}, {dist}): sha256 {env.digest.sha256}"
    try:
        here = env_code(env.backend, env.factory)
    except BackendConfigError as err:
        return [f"{said}; WARNING its installed code cannot be hashed here: {err}"]
    if here is None:
        return [f"{said}; NOT CHECKED: package {env.package} is not installed here"]
    if here.digest != env.digest.sha256:
        return [
            f"{said}; WARNING the package installed here differs (sha256 {here.digest}): "
            "the certified env is not the one installed"
        ]
    return [f"{said}; the package installed here matches"]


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
    target: Path, report: RunVerification, extra: Sequence[str], args: argparse.Namespace, what: str
) -> int:
    reasons = [*report.reasons, *extra]
    if reasons or report.statement is None:
        print(f"INVALID {printable(str(target))}")
        for reason in reasons:
            print(f"  {printable(reason)}")
        return EXIT_INVALID
    vs = report.statement
    print(f"VALID   {printable(str(target))}: outcome {vs.outcome.value}, {what}")
    for line in _describe(vs):
        print(f"        {printable(line)}")
    unmet = _requirements(args, vs)
    for line in unmet:
        print(f"NOT MET {printable(line)}")
    return EXIT_INVALID if unmet else EXIT_VALID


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
    if run_dir is None:
        if args.replay:
            raise VerificationError(f"--replay needs the run directory; {target} is a lone verdict")
        report = verify_verdict(target, public_key)
        what = "signature, schema and consistency only: no archive beside the verdict"
        lone = _policy_reasons(report, args.policy) + _registry_reasons(args, report.statement)
        return _report(target, report, lone, args, what)
    report = verify_run_dir(run_dir, public_key, reevaluate=reevaluate_run, policy_path=args.policy)
    vs = report.statement
    extra: list[str] = _registry_reasons(args, vs) if report.ok else []
    if report.ok and vs is not None and args.replay:
        k = min(args.replay, len(vs.archived))
        try:
            extra += _replay(run_dir, vs, k, args.policy, args)
        except VerificationError as err:
            extra += [f"replay: {err}"]
    what = f"{len(vs.traces) if vs else 0} traces re-evaluated"
    status = _report(run_dir, report, extra, args, what)
    for name in unvouched_files(run_dir):
        shown = printable(str(run_dir / name))
        print(f"WARNING {shown}: not a file of the run; nothing vouches for it")
    if report.ok and vs is not None:
        from harness.certification import identical_rollouts

        for note in identical_rollouts(run_dir, vs):
            print(f"note    {printable(note)}")
    return status
