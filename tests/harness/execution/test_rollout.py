"""RolloutRunner on the real PyBullet TurtleBot3 backend with callable policies."""

from __future__ import annotations

import numpy as np
import pytest

from harness.execution import (
    PolicySource,
    RolloutRunner,
    RolloutStatus,
    RolloutTask,
    WorkerConfig,
    cut_units,
)
from harness.traces import Trace

pytestmark = pytest.mark.pybullet

BACKEND = "pybullet/turtlebot3-nav"
POLICIES = "tests.harness.execution.policies"


def config(policy: str = "seek_goal", batch: int = 4, max_steps: int = 80) -> WorkerConfig:
    return WorkerConfig(
        backend=BACKEND,
        params={"max_steps": max_steps},
        # code: each runner's policy runs in its sandboxed process
        policy=PolicySource("callable", None, {"target": f"{POLICIES}:{policy}"}, trust="code"),
        batch=batch,
    )


TASKS = [RolloutTask(i, 1000 + 17 * i) for i in range(6)]


@pytest.fixture(scope="module")
def runner() -> RolloutRunner:
    r = RolloutRunner(config())
    yield r
    r.close()


def digests(results: list) -> dict[int, str]:
    return {r.index: r.trace.digest() for r in results if r.trace is not None}


def test_runs_every_rollout_of_a_unit_into_a_trace(runner: RolloutRunner) -> None:
    results = [r for u in cut_units(TASKS, 4) for r in runner.run(u)]
    assert [r.index for r in results] == list(range(6))
    assert all(r.status is RolloutStatus.OK for r in results)
    tr = results[2].trace
    assert tr.trace_id == "rollout-00002"
    assert tr.meta["seed"] == TASKS[2].seed
    assert tr.meta["index"] == 2
    assert tr.meta["outcome"] in {"goal", "collision", "timeout"}
    assert tr.dt == pytest.approx(0.1)
    assert {"x", "y", "obstacle_dist", "goal_reached"} <= set(tr.signals)
    assert tr.units["x"] == "m"
    assert len(tr) == tr.meta["steps"] + 1 <= 81


def test_a_rollout_gives_the_same_trace_whoever_shares_its_unit(runner: RolloutRunner) -> None:
    full = digests([r for u in cut_units(TASKS, 4) for r in runner.run(u)])
    again = digests([r for u in cut_units(TASKS, 4) for r in runner.run(u)])
    # a resumed run keeps only the missing rollouts of a unit; the others become padding
    partial = digests(
        [r for u in cut_units([TASKS[1], TASKS[3], TASKS[5]], 4) for r in runner.run(u)]
    )
    assert full == again
    assert partial == {i: full[i] for i in (1, 3, 5)}


def test_a_bad_action_fails_that_rollout_only_naming_index_and_seed() -> None:
    r = RolloutRunner(config("bad_action"))
    try:
        results = r.run(cut_units(TASKS[:3], 4)[0])
    finally:
        r.close()
    status = {res.index: res.status for res in results}
    assert status == {0: RolloutStatus.OK, 1: RolloutStatus.POLICY_FAILED, 2: RolloutStatus.OK}
    err = results[1].error
    assert "rollout 1" in err
    assert f"seed {TASKS[1].seed}" in err
    assert "99" in err
    assert "outside the action space" in err


def test_a_policy_answering_the_wrong_batch_fails_every_rollout() -> None:
    r = RolloutRunner(config(), policy=_OneAction())
    try:
        results = r.run(cut_units(TASKS[:2], 4)[0])
    finally:
        r.close()
    assert [res.status for res in results] == [RolloutStatus.POLICY_FAILED] * 2
    assert "one action per observation row (4)" in results[0].error


class _OneAction:
    def reset(self, seed: object) -> None:
        del seed

    def predict(self, obs: np.ndarray) -> np.ndarray:
        return np.zeros(1, dtype=np.int64)


def test_a_backend_without_a_batched_env_runs_k_single_envs_in_lockstep() -> None:
    from harness.registry import make_env, register_backend, unregister_backend
    from tests.harness.execution.policies import seek_goal

    register_backend("test/single-nav", "backends.pybullet:make_env", replace=True)
    try:
        cfg = WorkerConfig("test/single-nav", {"max_steps": 80}, config().policy, batch=4)
        runner = RolloutRunner(cfg)
        got = digests(runner.run(cut_units(TASKS[:3], 4)[0]))
        runner.close()
        env = make_env("test/single-nav", {"max_steps": 80})
    finally:
        unregister_backend("test/single-nav")
    by_hand = {}
    for task in TASKS[:3]:  # the plain gymnasium loop, one rollout at a time
        obs, info = env.reset(seed=task.seed)
        rows, done = [info["signals"]], False
        while not done:
            obs, _r, term, trunc, info = env.step(int(seek_goal(obs[None])[0]))
            rows.append(info["signals"])
            done = term or trunc
        signals = {k: [row[k] for row in rows] for k in rows[0]}
        by_hand[task.index] = Trace("x", signals, dt=env.dt).digest()
    env.close()
    assert got == by_hand


def test_a_nan_signal_fails_that_rollout_only_naming_index_seed_and_signal() -> None:
    from harness.registry import register_backend, unregister_backend

    register_backend("test/nan-nav", "tests.harness.execution.nan_backend:make_env", replace=True)
    try:
        cfg = WorkerConfig("test/nan-nav", {"max_steps": 40}, config().policy, batch=2)
        runner = RolloutRunner(cfg)
        tasks = [RolloutTask(0, 10), RolloutTask(1, 11)]
        results = runner.run(cut_units(tasks, 2)[0])
        runner.close()
    finally:
        unregister_backend("test/nan-nav")
    assert [r.status for r in results] == [RolloutStatus.OK, RolloutStatus.ERROR]
    assert results[1].error == (
        "rollout 1 (seed 11): step 5: signal 'obstacle_dist' is nan (not finite)"
    )


@pytest.mark.train
def test_a_worker_refuses_a_checkpoint_other_than_the_certified_one(tmp_path) -> None:
    """On a cluster each node loads the policy from its own disk: other bytes are refused."""
    import shutil
    from pathlib import Path

    from harness.errors import PolicyError
    from harness.execution import PolicySource
    from harness.execution._rollout import load_worker_policy
    from harness.policy import policy_digest

    models = Path(__file__).resolve().parents[3] / "models"
    here = tmp_path / "policy.zip"
    shutil.copy(models / "turtlebot3_pre.zip", here)
    certified = policy_digest(models / "turtlebot3_pre.zip")
    assert load_worker_policy(PolicySource("sb3", str(here), sha256=certified)) is not None
    shutil.copy(models / "turtlebot3_post.zip", here)  # this node holds another version
    with pytest.raises(PolicyError, match=f"but the campaign certifies {certified}"):
        load_worker_policy(PolicySource("sb3", str(here), sha256=certified))


@pytest.mark.train
def test_the_policy_check_loads_the_checkpoint_in_a_process_of_its_own(tmp_path) -> None:
    from pathlib import Path

    from harness.errors import PolicyError
    from harness.execution._rollout import check_worker_policy
    from harness.execution._types import PolicySource

    model = Path(__file__).resolve().parents[3] / "models" / "turtlebot3_pre.zip"
    source = PolicySource("sb3", str(model), {"algo": "PPO", "deterministic": True})
    assert check_worker_policy(source) == (26,)
    with pytest.raises(PolicyError, match="expected a DQN checkpoint, found one written by PPO"):
        check_worker_policy(PolicySource("sb3", str(model), {"algo": "DQN"}))
    (tmp_path / "junk.zip").write_bytes(b"not a zip")
    with pytest.raises(PolicyError, match=r"junk\.zip"):
        check_worker_policy(PolicySource("sb3", str(tmp_path / "junk.zip")))


def test_the_policy_check_calls_the_policy_on_the_observation_in_its_process(tmp_path) -> None:
    """With an observation, the child that loads the policy also calls it there, in the
    callable's sandbox, on batches of that observation (``probe_policy``): a callable written
    for one observation is refused with the batch contract."""
    from harness.errors import PolicyError
    from harness.execution._rollout import check_worker_policy
    from harness.execution._types import PolicySource
    from harness.policy import package_digest

    pkg = tmp_path / "single"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(
        "def act(obs):\n    error, velocity, margin = obs\n    return 1\n"
    )
    source = PolicySource(
        "callable", str(pkg), {"target": "single:act"}, package_digest(pkg), trust="code"
    )
    obs = np.array([0.5, -0.1, 1.2], dtype=np.float32)
    with pytest.raises(PolicyError, match=r"callable policies get a batch of shape \(K, obs_dim\)"):
        check_worker_policy(source, obs)
