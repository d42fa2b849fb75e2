"""Signed certification verdicts: in-toto statements in DSSE envelopes, Ed25519 keys, checks.

A finished campaign becomes a :class:`Statement` (``build_statement``) whose predicate records
the campaign, rules, seeds, environment, metrics, requirement results, outcome and the trace
archive's digest; ``sign_statement`` wraps it in a DSSE envelope written as ``verdict.json``.
``verify_envelope`` checks a verdict, ``verify_run_dir`` the archive behind it. Format:
``docs/verdict-format.md``.
"""

from harness._files import file_sha256
from harness.verdict._chain import Chain, ChainLine, locked_chain, read_chain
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
from harness.verdict._keys import (
    default_key_path,
    generate_keypair,
    load_or_create_default_key,
    load_private_key,
    load_public_key,
)
from harness.verdict._run_registry import (
    Registration,
    check_registry_record,
    claim_digest,
    default_registry_path,
    hold_for_spent_error,
    judged_requirements,
    read_registry,
    record_outcome,
    register_run,
    registry_reasons,
    registry_record,
    spent_note,
)
from harness.verdict._sequential import DesignRecord, DesignRequirement, Prior
from harness.verdict._sign import sign_statement, write_verdict
from harness.verdict._statement import (
    PREDICATE_TYPE,
    STATEMENT_TYPE,
    Digest,
    Environment,
    IncompleteRollout,
    PolicyFailedRollout,
    Predicate,
    RegisteredRun,
    RegistryRecord,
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
    "Chain",
    "ChainLine",
    "DesignRecord",
    "DesignRequirement",
    "Digest",
    "Envelope",
    "Environment",
    "IncompleteRollout",
    "Outcome",
    "PolicyFailedRollout",
    "Predicate",
    "Prior",
    "RegisteredRun",
    "Registration",
    "RegistryRecord",
    "RequirementResult",
    "RequirementStatus",
    "RunVerification",
    "SignedTrace",
    "Statement",
    "VerifiedStatement",
    "build_statement",
    "check_registry_record",
    "claim_digest",
    "collect_environment",
    "decide",
    "default_key_path",
    "default_registry_path",
    "exit_status",
    "file_sha256",
    "generate_keypair",
    "git_commit",
    "hold_for_spent_error",
    "judged_requirements",
    "keyid",
    "load_or_create_default_key",
    "load_private_key",
    "load_public_key",
    "locked_chain",
    "lower_bound",
    "outcome_of",
    "pae",
    "policy_subject",
    "read_chain",
    "read_envelope",
    "read_registry",
    "read_unverified",
    "record_outcome",
    "rederive_campaign",
    "register_run",
    "registry_reasons",
    "registry_record",
    "sign_statement",
    "spent_note",
    "trace_id_of",
    "trace_manifest_digest",
    "trace_path",
    "verify_envelope",
    "verify_run_dir",
    "verify_verdict",
    "write_verdict",
]
