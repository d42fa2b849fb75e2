"""Certification: a campaign end to end — plan, execute, verify as traces arrive, sign.

This layer sits above :mod:`harness.execution` (which runs rollouts and knows nothing of
campaigns or verdicts) and :mod:`harness.verdict` (statements, signatures): it turns a loaded
campaign into work units, feeds the streaming verifier, archives the traces, decides the
requirements and signs the verdict; and it re-evaluates an archived run for ``verify``.
"""

from harness.certification._executor import make_executor
from harness.certification._reevaluate import identical_rollouts, reevaluate_run
from harness.certification._replay import Replay, Replayer, first_difference
from harness.certification._run import (
    DEFAULT_BATCH,
    Progress,
    RunResult,
    default_run_dir,
    effective_batch,
    run_campaign,
    worker_config,
)
from harness.certification._sequential import check_can_pass

__all__ = [
    "DEFAULT_BATCH",
    "Progress",
    "Replay",
    "Replayer",
    "RunResult",
    "check_can_pass",
    "default_run_dir",
    "effective_batch",
    "first_difference",
    "identical_rollouts",
    "make_executor",
    "reevaluate_run",
    "run_campaign",
    "worker_config",
]
