"""harness.training: short real PPO runs on the PyBullet TurtleBot3 backend."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from harness.errors import PolicyError
from harness.policy import SB3Policy, policy_digest
from harness.training import TrainConfig, train

pytestmark = [pytest.mark.train, pytest.mark.pybullet]

#: Small enough for a test: two PPO rollouts of 2 x 64 steps.
TINY = {"n_steps": 64, "batch_size": 64, "n_epochs": 1}


def _config(out: Path, **kw) -> TrainConfig:
    base = {
        "reward": "pre",
        "seed": 5,
        "steps": 256,
        "out": out,
        "n_envs": 2,
        "ppo_overrides": TINY,
    }
    return TrainConfig(**{**base, **kw})


def _weights(path: Path) -> dict[str, np.ndarray]:
    import stable_baselines3 as sb3

    model = sb3.PPO.load(str(path), device="cpu")
    return {k: v.numpy().copy() for k, v in model.policy.state_dict().items()}


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("train") / "tiny.zip"
    return train(_config(out), progress=False)


def test_train_writes_a_loadable_small_checkpoint(trained):
    assert trained.out.is_file()
    assert trained.out.stat().st_size < 2_000_000
    assert trained.digest == policy_digest(trained.out)
    assert trained.total_timesteps == trained.steps == 256
    assert trained.wall_seconds > 0
    assert trained.cpu_seconds > 0
    assert not list(trained.out.parent.glob(".*partial*"))
    policy = SB3Policy(trained.out)
    assert policy.algo == "PPO"
    assert policy.observation_shape == (26,)
    assert policy.action_spec.n == 5
    assert str(trained.out) in trained.summary()


def test_same_seed_gives_the_same_weights(trained, tmp_path):
    again = train(_config(tmp_path / "again.zip"), progress=False)
    ours, theirs = _weights(trained.out), _weights(again.out)
    assert ours.keys() == theirs.keys()
    for key in ours:
        np.testing.assert_array_equal(ours[key], theirs[key], err_msg=key)


def test_init_continues_with_the_post_reward(trained, tmp_path):
    post = train(
        _config(
            tmp_path / "post.zip",
            reward="post",
            init=trained.out,
            steps=128,
            n_envs=1,
            ppo_overrides={"ent_coef": 0.0},
        ),
        progress=False,
    )
    assert post.total_timesteps == 256 + 128
    assert post.steps == 128
    assert trained.ppo == _config(trained.out).ppo()  # read back from the model: as asked
    assert post.ppo == replace(trained.ppo, ent_coef=0.0)  # the checkpoint's, retuned
    before, after = _weights(trained.out), _weights(post.out)
    assert any(not np.array_equal(before[k], after[k]) for k in before)


def test_post_reward_terms_reach_the_backend(tmp_path):
    cfg = _config(tmp_path / "x.zip", reward="post", reward_terms={"ang_change_weight": 1.0})
    assert cfg.backend_params()["reward"] == {"preset": "post", "ang_change_weight": 1.0}


def test_continuing_can_retune_only_some_settings(trained, tmp_path):
    cfg = _config(tmp_path / "x.zip", init=trained.out, ppo_overrides={"n_steps": 32})
    with pytest.raises(PolicyError, match=r"\['n_steps'\] cannot change when continuing"):
        train(cfg, progress=False)
    with pytest.raises(PolicyError, match=r"unknown PPO setting\(s\) \['gama'\]"):
        _config(tmp_path / "x.zip", ppo_overrides={"gama": 0.9}).ppo()


def test_bad_requests_are_policy_errors(trained, tmp_path):
    with pytest.raises(PolicyError, match=r"expected steps >= 1"):
        train(_config(tmp_path / "x.zip", steps=0), progress=False)
    with pytest.raises(PolicyError, match=r"expected a seed in 0\.\.2\*\*32-1, found -1"):
        train(_config(tmp_path / "x.zip", seed=-1), progress=False)
    with pytest.raises(PolicyError, match=r"\['layout'\] are set by the config's own fields"):
        train(_config(tmp_path / "x.zip", env_params={"layout": "empty"}), progress=False)
    with pytest.raises(PolicyError, match=r"expected a PPO checkpoint to continue from .*none"):
        train(_config(tmp_path / "x.zip", init=tmp_path / "missing.zip"), progress=False)


def test_a_backend_with_one_env_per_process_trains_in_subprocesses(trained, tmp_path, monkeypatch):
    # stable-retro's rule (one emulator per process), applied to a backend that runs here: the
    # envs are built in their own processes, and the run is the same as in one process
    from harness import registry

    real = registry.resolve("pybullet/turtlebot3-nav")
    limited = real._replace(envs_per_process=1)
    monkeypatch.setattr(registry, "resolve", lambda name: limited)
    import stable_baselines3.common.vec_env as vec_env

    kinds: list[str] = []
    original = vec_env.SubprocVecEnv.__init__

    def spy(self, *args, **kwargs):
        kinds.append("subprocess")
        original(self, *args, **kwargs)

    monkeypatch.setattr(vec_env.SubprocVecEnv, "__init__", spy)
    result = train(_config(tmp_path / "sub.zip"), progress=False)
    assert kinds == ["subprocess"]
    same = _weights(result.out)
    for name, value in _weights(trained.out).items():
        np.testing.assert_array_equal(same[name], value)
