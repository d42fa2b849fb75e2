"""``rover-harness train``: the Designer's side, PPO on a backend with a reward it names."""

from __future__ import annotations

import argparse
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

from harness.cli._output import add_json_option, print_json, text_stream
from harness.errors import PolicyError

if TYPE_CHECKING:
    from harness.training import TrainConfig, TrainResult

_TURTLEBOT3 = "pybullet/turtlebot3-nav"


def _param(text: str) -> tuple[str, str | int | float | bool]:
    """Parse ``key=value`` with the value read as bool, int, float or string (in that order).

    >>> _param("w_alpha=0.5"), _param("layout=stage3"), _param("flag=true")
    (('w_alpha', 0.5), ('layout', 'stage3'), ('flag', True))
    """
    key, sep, raw = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"expected key=value, found {text!r}")
    if raw.lower() in ("true", "false"):
        return key, raw.lower() == "true"
    for kind in (int, float):
        try:
            return key, kind(raw)
        except ValueError:
            pass
    return key, raw


def _term(text: str) -> tuple[str, float]:
    """Parse ``term=number`` for a reward term.

    >>> _term("ang_change_weight=0.5")
    ('ang_change_weight', 0.5)
    """
    key, value = _param(text)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise argparse.ArgumentTypeError(f"expected term=number, found {text!r}")
    return key, float(value)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "train",
        help="train a PPO policy on a backend (with a reward it names)",
        description="Train PPO (Stable-Baselines3) with the pre or post reward and save an SB3 "
        "checkpoint; --init continues from a checkpoint (pre -> post retraining).",
    )
    p.add_argument(
        "--reward",
        help="a reward the env names, sent as its 'reward' parameter (the paper's backends: "
        "pre, post); default: none sent, the env's own reward",
    )
    p.add_argument("--seed", type=int, required=True, help="training seed (required)")
    p.add_argument(
        "--steps",
        type=int,
        required=True,
        help="environment steps to train for, rounded up to whole PPO rollouts (n_steps x n_envs)",
    )
    p.add_argument("--out", type=Path, required=True, help="checkpoint to write (.zip)")
    p.add_argument(
        "--init", type=Path, help="continue from this PPO checkpoint (default: a new policy)"
    )
    p.add_argument(
        "--layout",
        help="world layout (default: stage2 for turtlebot3-nav, else the backend's own)",
    )
    p.add_argument("--n-envs", type=int, default=4, help="parallel training environments")
    p.add_argument("--env", default="pybullet/turtlebot3-nav", help="backend registry name")
    p.add_argument(
        "--param",
        type=_param,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="extra backend parameter (repeatable), e.g. max_steps=800",
    )
    p.add_argument(
        "--reward-term",
        type=_term,
        action="append",
        default=[],
        metavar="TERM=VALUE",
        help="override one reward term of the preset (repeatable), e.g. ang_change_weight=0.5",
    )
    p.add_argument(
        "--lr",
        type=float,
        help="PPO learning rate (default: the preset's, or the --init checkpoint's)",
    )
    p.add_argument(
        "--ent-coef",
        type=float,
        help="PPO entropy bonus (default: the preset's, or the --init checkpoint's)",
    )
    p.add_argument(
        "--n-steps",
        type=int,
        help="PPO rollout length per env (default: the preset's, or the --init checkpoint's)",
    )
    p.add_argument(
        "--batch-size",
        type=int,
        help="PPO minibatch size (default: the preset's, or the --init checkpoint's)",
    )
    p.add_argument(
        "--n-epochs",
        type=int,
        help="PPO epochs per update (default: the preset's, or the --init checkpoint's)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_json_option(p, "the result (no progress bar)")
    p.set_defaults(handler=_handle)


def _handle(args: argparse.Namespace) -> int:
    from harness.training import TrainConfig, machine_summary, train

    if args.out.suffix != ".zip":
        raise PolicyError(f"train: expected --out to end in .zip, found {str(args.out)!r}")
    overrides = {
        "learning_rate": args.lr,
        "ent_coef": args.ent_coef,
        "n_steps": args.n_steps,
        "batch_size": args.batch_size,
        "n_epochs": args.n_epochs,
    }
    config = TrainConfig(
        reward=args.reward,
        seed=args.seed,
        steps=args.steps,
        out=args.out,
        init=args.init,
        layout=args.layout if args.layout or args.env != _TURTLEBOT3 else "stage2",
        n_envs=args.n_envs,
        env=args.env,
        reward_terms=dict(args.reward_term),
        env_params=dict(args.param),
        ppo_overrides={k: v for k, v in overrides.items() if v is not None},
    )
    stream = text_stream(args)
    result = train(
        config,
        progress=not (args.no_progress or args.json),
        announce=lambda line: print(line, file=stream),
    )
    machine = machine_summary()
    if args.json:
        return print_json("train", _document(config, result, machine), 0)
    print(result.summary())
    print(f"machine: {machine}")
    return 0


def _document(config: TrainConfig, result: TrainResult, machine: str) -> dict[str, object]:
    """``train --json``'s document (docs/json-output.md)."""
    return {
        "checkpoint": str(result.out),
        "sha256": result.digest,
        "env": config.env,
        "reward": config.reward,
        "reward_terms": dict(config.reward_terms),
        "init": None if config.init is None else str(config.init),
        "seed": config.seed,
        "steps_asked": config.steps,
        "steps": result.steps,
        "total_timesteps": result.total_timesteps,
        "n_envs": config.n_envs,
        "ppo": asdict(result.ppo),
        "episodes": result.episodes,
        "recent_outcomes": dict(sorted(result.recent_outcomes.items())),
        "elapsed_s": result.wall_seconds,
        "cpu_s": result.cpu_seconds,
        "machine": machine,
    }
