"""Why a rollout is incomplete is a status of its own: a lost robot link is not a backend error."""

from __future__ import annotations

from dataclasses import replace

import pytest

from harness.execution import InProcessExecutor, RolloutStatus, RolloutTask, cut_units
from harness.registry import register_backend, unregister_backend
from tests.harness.execution.conftest import Collector, worker_config

pytestmark = pytest.mark.pybullet


def test_a_lost_robot_link_is_its_own_cause_and_is_not_retried() -> None:
    register_backend("test/link-lost", "tests.harness.execution.flaky_backend:make_link_losing_env")
    try:
        out = Collector()
        InProcessExecutor().run(
            replace(worker_config(max_steps=20), backend="test/link-lost"),
            cut_units([RolloutTask(i, 11 + i) for i in range(2)], 2),
            retries=2,
            timeout_s=None,
            on_result=out.on_result,
            log=out.log,
        )
    finally:
        unregister_backend("test/link-lost")
    assert [(r.status, r.attempts) for r in out.results] == [(RolloutStatus.LINK_LOST, 1)] * 2
    assert all("step 3: tb3: the link is lost" in str(r.error) for r in out.results)
    assert all(r.incomplete for r in out.results)


def test_every_status_but_ok_and_policy_failed_is_an_incomplete_cause_of_the_verdict() -> None:
    from typing import get_args

    from harness.verdict import IncompleteCause

    incomplete = {s.value for s in RolloutStatus} - {"ok", "policy_failed"}
    assert set(get_args(IncompleteCause)) == incomplete
