"""Train the Designer's PPO policies that the harness then certifies as black boxes.

ROVER's loop is Regulator evaluates -> Designer changes the reward -> retrain -> evaluate again.
This module is the Designer's side: PPO (Stable-Baselines3) on a backend with a reward the
backend names (the paper's backends: ``pre`` or ``post``), from scratch or continuing from a
checkpoint (the paper's post model is the pre model retrained with the post reward). A user's
env (an entry point, or a factory ``module:attr``) receives the reward's name as its ``reward``
parameter and refuses a name it does not know (``docs/your-own-env.md``).

Runs are as deterministic as SB3 allows on CPU: one torch thread, ``seed`` given to PPO (which
seeds python, numpy, torch and the environments), environments created in a fixed order.
"""

from __future__ import annotations

import os
import platform
import time
from collections import Counter, deque
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from harness._files import atomic_write
from harness._lazy import require
from harness.errors import PolicyError

__all__ = ["PPOSettings", "TrainConfig", "TrainResult", "machine_summary", "train"]

ParamValue = str | int | float | bool


@dataclass(frozen=True)
class PPOSettings:
    """PPO hyper-parameters; small network so a checkpoint stays well under 2 MB."""

    net_arch: tuple[int, ...] = (64, 64)
    learning_rate: float = 3e-4
    n_steps: int = 512
    batch_size: int = 256
    n_epochs: int = 5
    gamma: float = 0.99
    gae_lambda: float = 0.95
    ent_coef: float = 0.01
    clip_range: float = 0.2


@dataclass(frozen=True)
class TrainConfig:
    """One training run.

    Attributes:
        reward: a reward the backend names, sent as its ``reward`` parameter (``None``: none
            is sent, the backend's default). The paper's backends name ``"pre"`` and
            ``"post"``: for the TurtleBot3 R_yaw + R_obstacle + R_terminal, post adding R_alpha
            and a heavier obstacle term; for the kart circuit R_cp + R_motion + R_road +
            R_time, post R_cp + R_motion + up R_road + up R_speed (``backends._racing``; the
            same for Super Mario Kart).
        seed: seeds PPO, its environments and torch.
        steps: environment steps to train for (summed over ``n_envs``).
        out: where the SB3 checkpoint (``.zip``) is written.
        init: continue training this checkpoint instead of starting from scratch.
        layout: the backend's world layout (``None``: the backend's default).
        n_envs: environments stepped side by side.
        env: registry name of the backend.
        reward_terms: overrides of single reward terms on top of the ``reward`` preset (e.g.
            ``ang_change_weight``), sent to the backend as ``{"preset": reward, **terms}``.
        env_params: further backend parameters (e.g. ``max_steps``), passed through unchanged.
        ppo_overrides: PPO hyper-parameters to change from :class:`PPOSettings`' defaults. With
            ``init`` the checkpoint's settings are kept except these, of which only
            ``learning_rate``, ``ent_coef`` and ``n_epochs`` may change mid-training.
    """

    reward: str | None
    seed: int
    steps: int
    out: Path
    init: Path | None = None
    layout: str | None = "stage2"
    n_envs: int = 4
    env: str = "pybullet/turtlebot3-nav"
    reward_terms: Mapping[str, float] = field(default_factory=dict)
    env_params: Mapping[str, ParamValue] = field(default_factory=dict)
    ppo_overrides: Mapping[str, float | int] = field(default_factory=dict)

    def ppo(self) -> PPOSettings:
        """The settings of a new model: the defaults with ``ppo_overrides`` applied."""
        unknown = sorted(set(self.ppo_overrides) - {f.name for f in fields(PPOSettings)})
        if unknown:
            raise PolicyError(
                f"training: unknown PPO setting(s) {unknown}; "
                f"expected some of {[f.name for f in fields(PPOSettings)]}"
            )
        overrides: dict[str, Any] = dict(self.ppo_overrides)
        return replace(PPOSettings(), **overrides)

    def backend_params(self) -> dict[str, object]:
        """The parameters every training environment is made with.

        >>> TrainConfig("post", 0, 10, Path("x.zip"), reward_terms={"obstacle_scale": 3.0}
        ...             ).backend_params()["reward"]
        {'preset': 'post', 'obstacle_scale': 3.0}
        """
        reward: object = (
            {"preset": self.reward, **self.reward_terms} if self.reward_terms else self.reward
        )
        layout = {} if self.layout is None else {"layout": self.layout}
        return {**self.env_params, **layout, **({} if reward is None else {"reward": reward})}


@dataclass(frozen=True)
class TrainResult:
    """What a run produced and what it cost.

    Attributes:
        out: the checkpoint written.
        digest: its sha256, as a verdict would name it.
        total_timesteps: steps the model has seen in all (including those of ``init``).
        steps: steps of this run (``config.steps`` rounded up to whole PPO rollouts).
        episodes: episodes finished in this run.
        recent_outcomes: outcome counts (goal/collision/timeout) over the last 100 episodes.
        wall_seconds: wall-clock time of ``learn``.
        cpu_seconds: CPU time of this process during ``learn``.
        ppo: the PPO hyper-parameters it trained with, read from the model (with ``init``: the
            checkpoint's, retuned as asked).
    """

    out: Path
    digest: str
    total_timesteps: int
    steps: int
    episodes: int
    recent_outcomes: Mapping[str, int]
    wall_seconds: float
    cpu_seconds: float
    ppo: PPOSettings

    def summary(self) -> str:
        """One line for the log and for ``docs/reproduction.md``."""
        outcomes = ", ".join(f"{k} {v}" for k, v in sorted(self.recent_outcomes.items()))
        return (
            f"{self.out}: {self.steps} steps ({self.total_timesteps} in all), "
            f"{self.episodes} episodes, last 100: {outcomes or 'none'}; "
            f"{self.wall_seconds:.0f} s wall, {self.cpu_seconds:.0f} s CPU; "
            f"sha256 {self.digest[:12]}"
        )


def machine_summary() -> str:
    """Where a run happened, for the reproduction notes."""
    torch = require("torch", "train")
    sb3 = require("stable_baselines3", "train")
    return (
        f"{platform.platform()}, {os.cpu_count()} CPUs ({platform.processor() or 'unknown'}), "
        f"python {platform.python_version()}, torch {torch.__version__}, "
        f"stable-baselines3 {sb3.__version__}"
    )


def _make_vec_env(config: TrainConfig) -> Any:
    """The training envs, in this process; or one per subprocess when the backend allows fewer
    envs per process than ``n_envs`` (stable-retro: one emulator per process)."""
    vec_env = require("stable_baselines3.common.vec_env", "train", "training")
    from harness.registry import envs_per_process, make_env

    params = config.backend_params()
    env_name = config.env
    factories: list[Callable[[], Any]] = [
        lambda: make_env(env_name, dict(params)) for _ in range(config.n_envs)
    ]
    limit = envs_per_process(config.env)
    if limit is not None and config.n_envs > limit:
        # build (and release) one here first: a bad parameter or a missing ROM is then this
        # process's clear error rather than a dead subprocess
        make_env(env_name, dict(params)).close()
        return vec_env.SubprocVecEnv(factories, start_method="spawn")
    return vec_env.DummyVecEnv(factories)


def _outcome_callback(window: int = 100) -> Any:
    callbacks = require("stable_baselines3.common.callbacks", "train", "training")

    class OutcomeCounter(callbacks.BaseCallback):  # type: ignore[misc, name-defined]
        """Counts finished episodes and the outcomes of the most recent ones."""

        def __init__(self) -> None:
            super().__init__(verbose=0)
            self.episodes = 0
            self.recent: deque[str] = deque(maxlen=window)

        def _on_step(self) -> bool:
            for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
                if done:
                    self.episodes += 1
                    self.recent.append(str(info.get("outcome", "unknown")))
            return True

    return OutcomeCounter()


def _settings_of(model: Any) -> PPOSettings:
    """The hyper-parameters ``model`` trains with: a schedule's (learning rate, clip range)
    value where it starts; ``net_arch`` the actor's layers."""
    arch = model.policy.net_arch
    layers = arch["pi"] if isinstance(arch, dict) else arch
    return PPOSettings(
        net_arch=tuple(int(n) for n in layers),
        learning_rate=float(model.lr_schedule(1.0)),
        n_steps=int(model.n_steps),
        batch_size=int(model.batch_size),
        n_epochs=int(model.n_epochs),
        gamma=float(model.gamma),
        gae_lambda=float(model.gae_lambda),
        ent_coef=float(model.ent_coef),
        clip_range=float(model.clip_range(1.0)),
    )


#: Settings that can change when training continues from a checkpoint.
RETUNABLE = ("learning_rate", "ent_coef", "n_epochs")


def _retune(model: Any, overrides: Mapping[str, float | int]) -> None:
    fixed = sorted(set(overrides) - set(RETUNABLE))
    if fixed:
        raise PolicyError(
            f"training: {fixed} cannot change when continuing from a checkpoint; "
            f"expected only some of {list(RETUNABLE)}"
        )
    for name, value in overrides.items():
        setattr(model, name, int(value) if name == "n_epochs" else float(value))
    if "learning_rate" in overrides:
        model._setup_lr_schedule()  # SB3 reads the rate through its schedule


def train(
    config: TrainConfig,
    *,
    progress: bool = True,
    announce: Callable[[str], None] = lambda line: None,
) -> TrainResult:
    """Train PPO as ``config`` says and save the checkpoint atomically at ``config.out``.

    PPO learns from whole rollouts of ``n_steps`` per env: ``config.steps`` is rounded up to a
    multiple of ``n_steps * n_envs``, and ``announce`` is told so before training starts (the
    progress bar counts the rounded steps)."""
    if not 0 <= config.seed < 2**32:  # what SB3 (numpy's legacy seeding) accepts
        raise PolicyError(f"training: expected a seed in 0..2**32-1, found {config.seed}")
    if config.steps < 1 or config.n_envs < 1:
        raise PolicyError(
            f"training: expected steps >= 1 and n_envs >= 1, found {config.steps}, {config.n_envs}"
        )
    clash = sorted({"layout", "reward"} & set(config.env_params))
    if clash:
        raise PolicyError(
            f"training: {clash} are set by the config's own fields (layout, reward, "
            f"reward_terms), expected them out of env_params"
        )
    if config.reward is not None and not (isinstance(config.reward, str) and config.reward):
        raise PolicyError(f"training: expected a reward name, found {config.reward!r}")
    if config.reward is None and config.reward_terms:
        raise PolicyError("training: reward_terms change a reward preset; name one (reward)")
    torch = require("torch", "train", "training")
    sb3 = require("stable_baselines3", "train", "training")
    from harness.policy import policy_digest, sb3_algo_of

    torch.set_num_threads(1)
    env = _make_vec_env(config)
    try:
        if config.init is not None:
            if not Path(config.init).is_file() or sb3_algo_of(config.init) != "PPO":
                raise PolicyError(
                    f"training: expected a PPO checkpoint to continue from at {config.init}, "
                    f"found {'none' if not Path(config.init).is_file() else 'another algorithm'}"
                )
            model = sb3.PPO.load(str(config.init), env=env, device="cpu")
            model.set_random_seed(config.seed)
            model._last_obs = None  # start from fresh episodes, keep the step count
            _retune(model, config.ppo_overrides)
        else:
            settings = asdict(config.ppo())
            net_arch = list(settings.pop("net_arch"))
            model = sb3.PPO(
                "MlpPolicy",
                env,
                **settings,
                policy_kwargs={"net_arch": net_arch},
                seed=config.seed,
                device="cpu",
                verbose=0,
            )
        counter = _outcome_callback()
        start = int(model.num_timesteps) if config.init is not None else 0
        rollout = int(model.n_steps) * config.n_envs
        steps = -(-config.steps // rollout) * rollout
        if steps != config.steps:
            announce(
                f"training {steps} steps: PPO learns from whole rollouts of n_steps "
                f"{model.n_steps} x n_envs {config.n_envs} = {rollout} steps, so --steps "
                f"{config.steps} is rounded up"
            )
        wall0, cpu0 = time.perf_counter(), time.process_time()
        model.learn(
            total_timesteps=steps,
            callback=counter,
            progress_bar=progress,
            reset_num_timesteps=config.init is None,
        )
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        out = Path(config.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(out, model.save)
    finally:
        env.close()
    return TrainResult(
        out=out,
        digest=policy_digest(out),
        total_timesteps=int(model.num_timesteps),
        steps=int(model.num_timesteps) - start,
        episodes=counter.episodes,
        recent_outcomes=dict(Counter(counter.recent)),
        wall_seconds=wall,
        cpu_seconds=cpu,
        ppo=_settings_of(model),
    )
