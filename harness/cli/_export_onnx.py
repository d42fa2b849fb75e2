"""``rover-harness export-onnx``: the Designer's side, an SB3 checkpoint's deterministic actor
as an ONNX model (``policy.kind: onnx``), checked against SB3 before it is written.

The checkpoint is loaded with SB3's own loader: this command is for whoever trained the model
and trusts its zip, never for a vendor's file (the harness itself reads zips as data only).
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from harness._files import atomic_write
from harness.cli._output import add_json_option, print_json, text_stream
from harness.errors import PolicyError

#: Observations checked per batch (SB3's ``predict`` and the ONNX session on the same rows).
_CHUNK = 1000

#: How far a Box action of the ONNX model may lie from SB3's (float32 arithmetic in another
#: order): absolute, plus the same relative to the action's size.
BOX_TOLERANCE = 1e-5


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "export-onnx",
        help="export an SB3 checkpoint's deterministic actor as ONNX, checked against SB3",
        description="Export the deterministic actor of a Stable-Baselines3 checkpoint (PPO and "
        "A2C: mlp_extractor.forward_actor + action_net, giving logits for a Discrete action "
        "space or the clipped action for a Box; DQN: q_net, giving Q-values) as an ONNX model "
        "for policy.kind: onnx. Before writing it, ONNX Runtime must pick the same action as "
        "SB3's predict(deterministic=True) on every one of --observations observations drawn "
        "(seeded) from the campaign's env observation space, or the checkpoint's own; exit 1 "
        "and no file written if any differs. Loads the zip with SB3's loader (it unpickles): "
        "only for a checkpoint you trust.",
    )
    p.add_argument(
        "model", type=Path, metavar="MODEL", help="SB3 checkpoint, a .zip (PPO, A2C, DQN)"
    )
    p.add_argument("--out", type=Path, required=True, metavar="MODEL.onnx", help="file to write")
    p.add_argument(
        "--campaign",
        type=Path,
        help="draw the observations from this campaign's env (its spaces must be the model's); "
        "default: the checkpoint's observation space",
    )
    p.add_argument("--observations", type=int, default=10_000, help="observations to compare on")
    p.add_argument("--seed", type=int, default=0, help="seed of the observations drawn")
    add_json_option(p)
    p.set_defaults(handler=_handle)


def _handle(args: argparse.Namespace) -> int:
    model_path: Path = args.model
    out: Path = args.out
    if model_path.suffix != ".zip" or not model_path.is_file():
        raise PolicyError(
            f"export-onnx: expected an SB3 checkpoint (.zip), found {str(model_path)!r}"
        )
    if out.suffix != ".onnx":
        raise PolicyError(f"export-onnx: expected --out to end in .onnx, found {str(out)!r}")
    if not out.parent.is_dir():
        raise PolicyError(f"export-onnx: --out: the folder {str(out.parent)!r} does not exist")
    if args.observations < 1:
        raise PolicyError(f"export-onnx: expected --observations >= 1, found {args.observations}")
    model = _load_sb3(model_path)
    space = _observation_space(model, model_path, args.campaign)
    from harness.policy import ActionSpec, OnnxPolicy, policy_digest

    spec = ActionSpec.from_space(model.action_space)
    actor, output = _actor(model, model_path, spec)
    shape = tuple(int(n) for n in model.observation_space.shape)
    space.seed(args.seed)
    obs = np.stack([space.sample() for _ in range(args.observations)]).astype(np.float32)
    stream = text_stream(args)
    handle, name = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent)
    os.close(handle)
    partial = Path(name)
    try:
        _export(actor, shape, output, partial)
        onnx_policy = OnnxPolicy(
            partial, deterministic=True, action_spec=spec, observation_shape=shape
        )
        equal, worst = _agreement(model, onnx_policy, obs, spec)
        n = len(obs)
        where = "the campaign's env" if args.campaign else "the checkpoint's observation space"
        if spec.kind == "discrete":
            said = (
                f"{equal}/{n} actions equal (observations from {where}, seed {args.seed})\n"
                f"largest logit difference: {worst:.3g}"
            )
        else:
            said = (
                f"{equal}/{n} actions equal within {BOX_TOLERANCE:g} (observations from {where}, "
                f"seed {args.seed}); largest difference: {worst:.3g}"
            )
        if not args.json:
            print(said)
        written = equal == n
        if written:
            atomic_write(out, partial.read_bytes())  # never over a device, FIFO or symlink
        else:
            print(f"{n - equal} action(s) differ from SB3's: {out} was not written", file=stream)
    finally:
        partial.unlink(missing_ok=True)
    digest = policy_digest(out) if written else None
    if args.json:
        doc = {
            "model": str(model_path),
            "out": str(out),
            "written": written,
            "sha256": digest,
            "output": output,
            "action_spec": str(spec),
            "observations": n,
            "observations_from": "campaign" if args.campaign else "checkpoint",
            "campaign": None if args.campaign is None else str(args.campaign),
            "seed": args.seed,
            "equal": equal,
            "tolerance": BOX_TOLERANCE if spec.kind == "box" else None,
            "largest_difference": worst if math.isfinite(worst) else None,
        }
        return print_json("export-onnx", doc, 0 if written else 1)
    if not written:
        return 1
    print(f"wrote {out} ({output} of {spec}, sha256 {digest})")
    return 0


def _load_sb3(path: Path) -> Any:
    from harness._lazy import require
    from harness.policy import SB3_ALGOS, sb3_algo_of

    algo = sb3_algo_of(path)
    if algo not in SB3_ALGOS:
        raise PolicyError(
            f"{path}: expected a checkpoint of {', '.join(SB3_ALGOS)}, found one of {algo!r}"
        )
    sb3 = require("stable_baselines3", "export", "export-onnx")
    try:
        return getattr(sb3, algo).load(str(path), device="cpu")
    except Exception as err:  # SB3 raises whatever its unpickling hits
        raise PolicyError(f"{path}: could not load as {algo}: {err}") from err


def _observation_space(model: Any, path: Path, campaign_path: Path | None) -> Any:
    """The space the observations are drawn from: the campaign's env's, else the model's."""
    space = model.observation_space
    if type(space).__name__ != "Box":
        raise PolicyError(f"{path}: expected a Box observation space, found {space}")
    if campaign_path is None:
        return space
    from harness.campaign import load_campaign
    from harness.policy import ActionSpec
    from harness.registry import make_env

    campaign = load_campaign(campaign_path)
    env = make_env(campaign.scenario.backend, dict(campaign.scenario.params))
    try:
        found: Any = env.observation_space
        actions: Any = env.action_space
    finally:
        env.close()
    if found.shape != space.shape:
        raise PolicyError(
            f"{path}: the model takes observations of shape {space.shape}, but "
            f"{campaign_path}'s env gives {found.shape}"
        )
    if ActionSpec.from_space(actions) != ActionSpec.from_space(model.action_space):
        raise PolicyError(
            f"{path}: the model acts in {model.action_space}, but {campaign_path}'s env "
            f"in {actions}"
        )
    return found


def _actor(model: Any, path: Path, spec: Any) -> tuple[Any, str]:
    """The deterministic actor as a torch module on float32 observations, and what it gives."""
    import torch

    policy = model.policy.to("cpu").eval()
    if type(model).__name__ == "DQN":

        class QValues(torch.nn.Module):
            def __init__(self) -> None:
                super().__init__()
                self.policy = policy

            def forward(self, obs: torch.Tensor) -> torch.Tensor:
                return self.policy.q_net(obs)  # type: ignore[no-any-return]

        return QValues().eval(), "q_values"
    if getattr(policy, "squash_output", False):
        raise PolicyError(f"{path}: a policy with squashed outputs (gSDE) is not exported")
    distribution = type(getattr(policy, "action_dist", None)).__name__
    wanted = {"discrete": "CategoricalDistribution", "box": "DiagGaussianDistribution"}[spec.kind]
    if distribution != wanted:
        raise PolicyError(
            f"{path}: expected a {wanted} for {spec}, found {distribution}: not exported"
        )
    bounds = [np.asarray(b, np.float32).reshape(spec.shape or (0,)) for b in (spec.low, spec.high)]
    low, high = (torch.as_tensor(b) for b in bounds) if spec.kind == "box" else (None, None)

    class Actor(torch.nn.Module):
        """``predict(deterministic=True)`` up to its last step: logits (their argmax is the
        action) for a Discrete space, the mean clipped to the bounds for a Box."""

        def __init__(self) -> None:
            super().__init__()
            self.policy = policy

        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            features = self.policy.extract_features(obs, self.policy.pi_features_extractor)
            out = self.policy.action_net(self.policy.mlp_extractor.forward_actor(features))
            if spec.kind == "box":
                out = torch.clamp(out, low, high)
            return out  # type: ignore[no-any-return]

    return Actor().eval(), "logits" if spec.kind == "discrete" else "actions"


def _export(actor: Any, shape: tuple[int, ...], output: str, path: Path) -> None:
    """Write ``actor`` as one ONNX file (no external data) with a dynamic batch dimension."""
    import logging
    import warnings

    import torch

    from harness._lazy import require
    from harness.policy import ONNX_OUTPUT_KEY

    batch = torch.export.Dim("batch")
    example = torch.zeros((2, *shape), dtype=torch.float32)
    logger = logging.getLogger("torch.onnx")
    level = logger.level
    logger.setLevel(logging.ERROR)  # it logs, as warnings, the optional packages it skips
    try:
        with warnings.catch_warnings():  # and warns about deprecations of torch's own
            warnings.simplefilter("ignore")
            torch.onnx.export(
                actor,
                (example,),
                str(path),
                dynamo=True,
                dynamic_shapes=({0: batch},),
                input_names=["obs"],
                output_names=[output],
                external_data=False,
                verbose=False,
            )
    except Exception as err:  # torch.onnx.errors.* and what tracing the actor raises
        raise PolicyError(f"export-onnx: torch could not export the actor: {err}") from err
    finally:
        logger.setLevel(level)
    onnx = require("onnx", "onnx", "export-onnx")
    model = onnx.load(str(path))
    graph = model.graph
    for item in [*graph.node, *graph.input, *graph.output, *graph.value_info, *graph.initializer]:
        del item.metadata_props[:]  # torch's provenance: source paths and line numbers
    onnx.helper.set_model_props(model, {ONNX_OUTPUT_KEY: output})
    onnx.save(model, str(path))


def _agreement(model: Any, onnx_policy: Any, obs: np.ndarray, spec: Any) -> tuple[int, float]:
    """How many observations get the same action from both, and the largest difference of the
    ONNX model's raw output from torch's (logits) or of the actions (Box)."""
    import torch

    equal, worst = 0, 0.0
    for start in range(0, len(obs), _CHUNK):
        rows = obs[start : start + _CHUNK]
        theirs, _state = model.predict(rows, deterministic=True)
        ours = onnx_policy.predict(rows)
        if spec.kind == "discrete":
            equal += int(np.sum(np.asarray(theirs).reshape(-1) == ours))
            raw = onnx_policy.outputs(rows)
            with torch.no_grad():
                reference = _reference_scores(model, torch.as_tensor(rows))
            worst = max(worst, float(np.abs(raw - reference).max()))
        else:
            theirs = np.asarray(theirs, dtype=np.float64).reshape(ours.shape)
            gap = np.abs(ours - theirs)
            close = gap <= BOX_TOLERANCE * (1.0 + np.abs(theirs))
            equal += int(close.reshape(len(rows), -1).all(axis=1).sum())
            worst = max(worst, float(gap.max()))
    return equal, worst


def _reference_scores(model: Any, obs: Any) -> np.ndarray:
    policy = model.policy
    if type(model).__name__ == "DQN":
        return np.asarray(policy.q_net(obs).numpy())
    features = policy.extract_features(obs, policy.pi_features_extractor)
    return np.asarray(policy.action_net(policy.mlp_extractor.forward_actor(features)).numpy())
