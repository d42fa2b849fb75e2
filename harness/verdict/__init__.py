"""Signed certification verdicts: in-toto statements in DSSE envelopes, Ed25519 keys, checks.

A finished campaign becomes a :class:`Statement` (``build_statement``) whose predicate records
the campaign, rules, seeds, environment, metrics, requirement results, outcome and the trace
archive's digest; ``sign_statement`` wraps it in a DSSE envelope written as ``verdict.json``.
``verify_envelope`` checks a verdict, ``verify_run_dir`` the archive behind it. Format:
``docs/verdict-format.md``.
"""

from harness._files import file_sha256
from harness.verdict._checks import rederive_campaign, trace_id_of
from harness.verdict._decide import (
    Outcome,
    RequirementResult,
    RequirementStatus,
    decide,
    exit_status,
    lower_bound,
    outcome_of,
)
from harness.verdict._dsse import IN_TOTO_PAYLOAD_TYPE, Envelope, keyid, pae, read_envelope
from harness.verdict._history import find_earlier_runs
from harness.verdict._keys import (
    default_key_path,
    generate_keypair,
    load_or_create_default_key,
    load_private_key,
    load_public_key,
)
from harness.verdict._sequential import DesignRecord, DesignRequirement, Prior
from harness.verdict._sign import sign_statement, write_verdict
from harness.verdict._statement import (
    PREDICATE_TYPE,
    STATEMENT_TYPE,
    Digest,
    EnvCodeRecord,
    Environment,
    IncompleteRollout,
    PolicyFailedRollout,
    Predicate,
    SignedTrace,
    Statement,
    VerifiedStatement,
    build_statement,
    collect_environment,
    git_commit,
    policy_subject,
    trace_manifest_digest,
)
from harness.verdict._verify import (
    RUN_FILES,
    RunVerification,
    read_unverified,
    trace_path,
    verify_envelope,
    verify_run_dir,
    verify_verdict,
)

__all__ = [
    "IN_TOTO_PAYLOAD_TYPE",
    "PREDICATE_TYPE",
    "RUN_FILES",
    "STATEMENT_TYPE",
    "DesignRecord",
    "DesignRequirement",
    "Digest",
    "EnvCodeRecord",
    "Envelope",
    "Environment",
    "IncompleteRollout",
    "Outcome",
    "PolicyFailedRollout",
    "Predicate",
    "Prior",
    "RequirementResult",
    "RequirementStatus",
    "RunVerification",
    "SignedTrace",
    "Statement",
    "VerifiedStatement",
    "build_statement",
    "collect_environment",
    "decide",
    "default_key_path",
    "exit_status",
    "file_sha256",
    "find_earlier_runs",
    "generate_keypair",
    "git_commit",
    "keyid",
    "load_or_create_default_key",
    "load_private_key",
    "load_public_key",
    "lower_bound",
    "outcome_of",
    "pae",
    "policy_subject",
    "read_envelope",
    "read_unverified",
    "rederive_campaign",
    "sign_statement",
    "trace_id_of",
    "trace_manifest_digest",
    "trace_path",
    "verify_envelope",
    "verify_run_dir",
    "verify_verdict",
    "write_verdict",
]
