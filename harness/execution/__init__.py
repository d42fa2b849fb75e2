"""Execution: run a campaign's rollouts (in process or on Ray) and verify them as they arrive.

The engine cuts the campaign's plan into fixed work units of ``batch`` consecutive rollouts;
a worker runs a unit's rollouts side by side with one batched policy call per step. Units depend
on the plan alone, so traces, metrics and outcome are the same whatever the executor or the
number of workers. See ``docs/run-output.md`` for the run directory a run leaves.

Ray is imported only when the Ray executor runs.
"""

from harness.execution._archive import (
    RunDir,
    TraceRecord,
    campaign_doc,
    check_attachments,
    incomplete_reason,
    manifest_doc,
    status_doc,
)
from harness.execution._attachments import (
    Attachment,
    attachments_of,
    folder_digest,
)
from harness.execution._inprocess import InProcessExecutor
from harness.execution._ray import RayExecutor
from harness.execution._ray_start import check_address
from harness.execution._rollout import (
    RolloutRunner,
    check_worker_policy,
    load_worker_policy,
    probe_policy,
    worker_batch,
)
from harness.execution._types import (
    Executor,
    PolicySource,
    RolloutResult,
    RolloutStatus,
    RolloutTask,
    WorkerConfig,
    WorkUnit,
    cut_units,
)
from harness.execution._verifier import RuleProgress, StreamingVerifier

__all__ = [
    "Attachment",
    "Executor",
    "InProcessExecutor",
    "PolicySource",
    "RayExecutor",
    "RolloutResult",
    "RolloutRunner",
    "RolloutStatus",
    "RolloutTask",
    "RuleProgress",
    "RunDir",
    "StreamingVerifier",
    "TraceRecord",
    "WorkUnit",
    "WorkerConfig",
    "attachments_of",
    "campaign_doc",
    "check_address",
    "check_attachments",
    "check_worker_policy",
    "cut_units",
    "folder_digest",
    "incomplete_reason",
    "load_worker_policy",
    "manifest_doc",
    "probe_policy",
    "status_doc",
    "worker_batch",
]
