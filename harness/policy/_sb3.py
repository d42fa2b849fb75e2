"""Stable-Baselines3 checkpoints (PPO, A2C, DQN).

A checkpoint is a zip: ``data`` (JSON; SB3 stores what JSON cannot hold, such as spaces,
schedules and buffers, as ``":serialized:"`` cloudpickle, which unpickling would run) and
``policy.pth`` (the policy's state dict). Under ``trust="data"`` (the default) the adapter reads
only the plain JSON fields and the state dict (``torch.load(weights_only=True)``), and builds the
policy with SB3's own classes (``ActorCriticPolicy`` for PPO and A2C, ``DQNPolicy`` for DQN):
nothing of the file is unpickled. Under ``trust="code"`` SB3's own ``load`` reads it.
"""

from __future__ import annotations

import io
import json
import math
import re
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from harness._files import load_json
from harness._lazy import require
from harness.errors import PolicyError
from harness.policy._protocol import (
    ActionSpec,
    RowGenerators,
    Seeded,
    check_obs,
    existing,
    limit_threads,
    sample_categorical,
)

#: Stable-Baselines3 algorithms the SB3 adapter can run (discrete or box actions).
SB3_ALGOS = ("A2C", "DQN", "PPO")

#: The largest ``data`` and ``policy.pth`` members read (an MLP policy is far smaller).
_MEMBER_LIMIT = {"data": 64 << 20, "policy.pth": 512 << 20}

#: The policy class SB3 writes for each algorithm's ``MlpPolicy``: module, class.
_POLICY_CLASS = {
    "PPO": ("stable_baselines3.common.policies", "ActorCriticPolicy"),
    "A2C": ("stable_baselines3.common.policies", "ActorCriticPolicy"),
    "DQN": ("stable_baselines3.dqn.policies", "DQNPolicy"),
}

#: ``torch.nn`` activations without parameters or arguments, read from ``activation_fn``.
_ACTIVATIONS = frozenset(
    {
        "CELU", "ELU", "GELU", "Hardsigmoid", "Hardswish", "Hardtanh", "Identity", "LeakyReLU",
        "LogSigmoid", "Mish", "ReLU", "ReLU6", "SELU", "SiLU", "Sigmoid", "Softplus", "Softsign",
        "Tanh", "Tanhshrink",
    }
)  # fmt: skip

#: ``policy_kwargs`` entries that leave the actions of a loaded MLP policy on a float Box
#: unchanged: training's (the weights replace what ``ortho_init`` and ``log_std_init``
#: initialise) and image normalisation. ``use_sde`` and its options are refused when set.
_INERT = ("log_std_init", "normalize_images", "optimizer_class", "optimizer_kwargs")
_INERT_ACTOR_CRITIC = ("ortho_init", "share_features_extractor", "use_sde", "full_std", "use_expln")

_FLATTEN = "<class 'stable_baselines3.common.torch_layers.FlattenExtractor'>"


def _refuse(path: Path, field: str, why: str) -> PolicyError:
    return PolicyError(
        f"{path}: data field {field!r} {why}; the harness reads an SB3 checkpoint as data and "
        f"never unpickles it. Export the policy on the designer's side "
        f"(`rover-harness export-onnx {path} --out MODEL.onnx`, then policy.kind: onnx), or set "
        "policy.trust: code to load it with SB3 in a sandbox"
    )


def _member(path: Path, name: str) -> bytes:
    """The bytes of one member of a checkpoint zip (at most ``_MEMBER_LIMIT``)."""
    limit = _MEMBER_LIMIT[name]
    try:
        with zipfile.ZipFile(path) as zf, zf.open(name) as member:
            raw = member.read(limit + 1)
    except (zipfile.BadZipFile, KeyError, OSError, RuntimeError, ValueError, zlib.error) as err:
        raise PolicyError(
            f"{path}: expected a Stable-Baselines3 checkpoint (zip with a {name!r} member), "
            f"found an unreadable file ({err})"
        ) from err
    if len(raw) > limit:
        raise PolicyError(f"{path}: member {name!r} is larger than {limit >> 20} MB")
    return raw


def _data(path: Path) -> dict[str, Any]:
    """The JSON of a checkpoint's ``data`` member (``":serialized:"`` values left encoded)."""
    try:
        data = load_json(_member(path, "data"))
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as err:
        raise PolicyError(
            f"{path}: expected a Stable-Baselines3 checkpoint (zip with a JSON 'data' member), "
            f"found an unreadable file ({err})"
        ) from err
    if not isinstance(data, dict):
        raise PolicyError(f"{path}: expected a JSON object in 'data', found {type(data).__name__}")
    return data


def sb3_algo_of(path: str | Path) -> str:
    """Name the SB3 algorithm that wrote a checkpoint, from the plain fields of its ``data``.

    PPO and A2C share a policy class; PPO's checkpoints also carry ``clip_range``.
    """
    data = _data(existing(path, "sb3 policy"))
    policy_class = data.get("policy_class")
    module = str(policy_class.get("__module__", "")) if isinstance(policy_class, dict) else ""
    if module.startswith("stable_baselines3.common."):
        return "PPO" if "clip_range" in data else "A2C"
    parts = module.split(".")
    return parts[1].upper() if len(parts) > 2 and parts[0] == "stable_baselines3" else module


def _printed_array(path: Path, field: str, text: Any, dtype: Any, shape: tuple[int, ...]) -> Any:
    """The array numpy printed as ``text`` (``str`` of a float array, as SB3 stores a Box's
    bounds), refused unless that text names exactly one array: numpy prints at most 8
    fractional digits, which for some float32 values names several."""
    tokens = str(text).replace("[", " ").replace("]", " ").split()
    if len(tokens) != math.prod(shape) or "..." in tokens:
        raise _refuse(path, field, f"holds {len(tokens)} printed values for shape {shape}")
    try:
        with np.errstate(over="ignore"):  # a value past the dtype's range does not print back
            values = np.array([float(t) for t in tokens], dtype=dtype)
    except ValueError as err:
        raise _refuse(path, field, f"is not a printed array ({err})") from err

    def printed(array: Any) -> list[str]:
        return str(array.reshape(shape)).replace("[", " ").replace("]", " ").split()

    with np.printoptions(precision=8, floatmode="maxprec", threshold=1000, sign="-", legacy=False):
        ambiguous = printed(values) != tokens or bool(np.isnan(values).any())
        for i in range(values.size):
            for towards in (-np.inf, np.inf):
                other = values.copy()
                other[i] = np.nextafter(values[i], values.dtype.type(towards))
                ambiguous = ambiguous or (other[i] != values[i] and printed(other) == tokens)
    if ambiguous:
        raise _refuse(path, field, "is printed too coarsely to name its float values exactly")
    return values.reshape(shape)


def _space(path: Path, data: dict[str, Any], field: str, size: int) -> Any:
    """A gymnasium ``Box`` or ``Discrete`` from the plain fields SB3 writes beside a pickled
    space (``dtype``, ``_shape``, ``n``, ``start``, ``low``, ``high``), of ``size`` elements (or
    actions): what the weights take in or give out. An observation Box's bounds are not read: an
    MLP on a float Box does not use them."""
    spaces = require("gymnasium.spaces", "train", "loading an SB3 policy")
    entry = data.get(field)
    if not isinstance(entry, dict):
        raise _refuse(path, field, "is missing")
    end = "first layer takes" if field == "observation_space" else "last layer gives"
    fits = f"but the {end} {size} values in policy.pth"
    kind = entry.get(":type:")
    if kind == "<class 'gymnasium.spaces.discrete.Discrete'>" and field == "action_space":
        n, start = str(entry.get("n")), str(entry.get("start"))
        if not re.fullmatch(r"[1-9][0-9]{0,17}", n) or start != "0":
            raise _refuse(path, field, f"names Discrete(n={n!r}, start={start!r})")
        if int(n) != size:
            raise PolicyError(f"{path}: {field} is Discrete({n}), {fits}")
        return spaces.Discrete(int(n))
    if kind != "<class 'gymnasium.spaces.box.Box'>":
        raise _refuse(path, field, f"is a pickled {kind}, of which no plain fields are read")
    shape, dtype = entry.get("_shape"), entry.get("dtype")
    if (
        not isinstance(shape, list)
        or not shape
        or not all(isinstance(d, int) and not isinstance(d, bool) and d > 0 for d in shape)
    ):
        raise _refuse(path, f"{field}._shape", f"is {shape!r}, not a list of sizes")
    if dtype not in ("float32", "float64"):
        raise _refuse(path, f"{field}.dtype", f"is {dtype!r}, not float32 or float64")
    if math.prod(shape) != size:
        raise PolicyError(f"{path}: {field} has shape {tuple(shape)}, {fits}")
    if field == "observation_space":
        return spaces.Box(-np.inf, np.inf, tuple(shape), np.dtype(dtype))
    low, high = (
        _printed_array(path, f"{field}.{end}", entry.get(end), np.dtype(dtype), tuple(shape))
        for end in ("low", "high")
    )
    return spaces.Box(low, high, tuple(shape), np.dtype(dtype))


def _activation(path: Path, text: Any, default: str) -> Any:
    """The ``torch.nn`` activation class named by the plain text of ``activation_fn``."""
    torch = require("torch", "train", "loading an SB3 policy")
    if text is None:
        return getattr(torch.nn, default)
    found = re.fullmatch(r"<class 'torch\.nn\.modules\.\w+\.(\w+)'>", str(text))
    name = found.group(1) if found else ""
    if (
        name not in _ACTIVATIONS
        or str(text) != f"<class '{getattr(torch.nn, name).__module__}.{name}'>"
    ):
        raise _refuse(
            path, "policy_kwargs.activation_fn", f"is {text!r}, not a standard torch.nn activation"
        )
    return getattr(torch.nn, name)


def _architecture(path: Path, data: dict[str, Any], algo: str) -> dict[str, Any]:
    """The policy's constructor arguments from the plain fields of ``policy_kwargs``."""
    kwargs = data.get("policy_kwargs") or {}
    if not isinstance(kwargs, dict) or kwargs.get(":type:", "<class 'dict'>") != "<class 'dict'>":
        raise _refuse(path, "policy_kwargs", "is not a dict")
    kwargs = {k: v for k, v in kwargs.items() if k not in (":type:", ":serialized:")}
    actor_critic = algo != "DQN"
    known = ("net_arch", "activation_fn", "features_extractor_class", "features_extractor_kwargs")
    for key in kwargs:
        if key not in (*known, *_INERT, *(_INERT_ACTOR_CRITIC if actor_critic else ())):
            raise _refuse(path, f"policy_kwargs.{key}", "is not read as data")
    if kwargs.get("features_extractor_class", _FLATTEN) != _FLATTEN or kwargs.get(
        "features_extractor_kwargs"
    ):
        raise _refuse(path, "policy_kwargs.features_extractor_class", "is not SB3's flatten")
    if data.get("use_sde") or kwargs.get("use_sde"):
        raise _refuse(path, "use_sde", "is set: gSDE policies are not read as data")
    net_arch = kwargs.get("net_arch")
    widths = (net_arch or {}).values() if isinstance(net_arch, dict) else [net_arch or []]
    if not all(
        isinstance(w, list) and all(isinstance(n, int) and not isinstance(n, bool) for n in w)
        for w in widths
    ) or (isinstance(net_arch, dict) and set(net_arch) - {"pi", "vf"}):
        raise _refuse(path, "policy_kwargs.net_arch", f"is {net_arch!r}, not MlpPolicy's layers")
    arch: dict[str, Any] = {
        "activation_fn": _activation(
            path, kwargs.get("activation_fn"), "Tanh" if actor_critic else "ReLU"
        ),
        "optimizer_class": _NoOptimizer,  # the policy predicts; no optimizer state is loaded
    }
    if actor_critic:  # SB3's default, and a list means the same layers for both
        net_arch = [64, 64] if net_arch is None else net_arch
        both = net_arch if isinstance(net_arch, dict) else {"pi": net_arch, "vf": net_arch}
        arch["net_arch"] = {"pi": both.get("pi", []), "vf": both.get("vf", [])}
        arch["ortho_init"] = False  # the weights replace the initialisation
    else:
        arch["net_arch"] = [64, 64] if net_arch is None else net_arch
    return arch


def _widths(weights: dict[str, Any], *prefixes: str) -> list[int]:
    """The widths the linear layers of a state dict (each ``prefix.weight`` or the
    ``prefix.<index>.weight`` of an ``nn.Sequential``, in order) map through, input first."""
    layers: list[tuple[int, int]] = []
    for prefix in prefixes:
        found = {}
        for key, tensor in weights.items():
            match = re.fullmatch(rf"{re.escape(prefix)}(?:\.(\d+))?\.weight", key)
            if match and tensor.dim() == 2:
                found[int(match.group(1) or 0)] = (int(tensor.shape[0]), int(tensor.shape[1]))
        layers += [found[i] for i in sorted(found)]
    return [layers[0][1], *(out for out, _ in layers)] if layers else []


class _NoOptimizer:
    """The optimizer given to a policy built to predict: building any torch optimizer imports
    ``torch._dynamo`` (about a second), and prediction never touches it."""

    def __init__(self, params: Any, **kwargs: Any) -> None:
        del params, kwargs


def _weights(path: Path, algo: str, device: str) -> dict[str, Any]:
    """The state dict in ``policy.pth``, read by torch's restricted unpickler (tensors and
    plain containers only)."""
    torch = require("torch", "train", "loading an SB3 policy")
    try:
        weights = torch.load(
            io.BytesIO(_member(path, "policy.pth")), map_location=device, weights_only=True
        )
    except Exception as err:  # torch raises what its restricted unpickler refuses
        raise PolicyError(
            f"{path}: could not load as {algo}: policy.pth is not a plain state dict of tensors "
            f"(torch's restricted unpickler refused it: {err})"
        ) from err
    if not isinstance(weights, dict) or not all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in weights.items()
    ):
        raise PolicyError(f"{path}: policy.pth is not a state dict of named tensors")
    return weights


def _policy_from_data(path: Path, algo: str, device: str) -> tuple[Any, float]:
    """SB3's policy object and its exploration rate, built from a checkpoint's plain fields and
    its weights: nothing in the file is unpickled."""
    data = _data(path)
    module, name = _POLICY_CLASS[algo]
    policy_class = data.get("policy_class")
    if not isinstance(policy_class, dict) or not (
        policy_class.get("__module__") == module
        and re.fullmatch(
            rf"<function {name}\.__init__ at 0x[0-9a-f]+>", str(policy_class.get("__init__"))
        )
    ):
        raise _refuse(path, "policy_class", f"is not SB3's {name} ({module})")
    weights = _weights(path, algo, device)
    # the widths the weights map through, which bound every size the plain fields may declare
    if algo == "DQN":
        found = {"q_net": _widths(weights, "q_net.q_net")}
    else:
        found = {
            "policy": _widths(weights, "mlp_extractor.policy_net", "action_net"),
            "value": _widths(weights, "mlp_extractor.value_net", "value_net"),
        }
    widths = next(iter(found.values()))
    if len(widths) < 2:
        raise PolicyError(f"{path}: policy.pth holds none of the layers of SB3's {name}")
    observation_space = _space(path, data, "observation_space", widths[0])
    action_space = _space(path, data, "action_space", widths[-1])
    if algo == "DQN" and type(action_space).__name__ != "Discrete":
        raise PolicyError(f"{path}: expected a discrete DQN, found {action_space}")
    exploration = data.get("exploration_rate", 0.0) if algo == "DQN" else 0.0
    if not isinstance(exploration, int | float) or isinstance(exploration, bool):
        raise _refuse(path, "exploration_rate", f"is {exploration!r}, not a number")
    arch = _architecture(path, data, algo)
    layers = arch["net_arch"]
    if algo == "DQN":
        declared = {"q_net": [widths[0], *layers, widths[-1]]}
    else:
        declared = {
            "policy": [widths[0], *layers["pi"], widths[-1]],
            "value": [widths[0], *layers["vf"], 1],
        }
    misfit = (
        f"{path}: policy.pth does not fit the {name} its plain fields describe (observations "
        f"{observation_space.shape}, net_arch {layers}, actions {action_space}, activation "
        f"{arch['activation_fn'].__name__})"
    )
    if found != declared:
        raise PolicyError(f"{misfit}: its layers map {found}, the fields say {declared}")
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.dqn.policies import DQNPolicy

    build = DQNPolicy if algo == "DQN" else ActorCriticPolicy
    policy = build(observation_space, action_space, lambda _: 0.0, **arch)
    try:
        policy.load_state_dict(weights, strict=True)
    except (RuntimeError, TypeError, ValueError) as err:  # torch names the key that misfits
        raise PolicyError(f"{misfit}: {err}") from err
    return policy.to(device), float(exploration)


def _policy_from_sb3(path: Path, algo: str, device: str) -> tuple[Any, float]:
    """SB3's policy object and exploration rate by SB3's own ``load``, which unpickles the
    checkpoint's serialized fields (``trust: code`` only)."""
    sb3 = require("stable_baselines3", "train", "loading an SB3 policy")
    try:
        model = getattr(sb3, algo).load(str(path), device=device)
    except Exception as err:  # SB3 raises whatever its unpickling hits
        raise PolicyError(f"{path}: could not load as {algo}: {err}") from err
    return model.policy, float(getattr(model, "exploration_rate", 0.0))


class SB3Policy(Seeded):
    """A Stable-Baselines3 checkpoint (PPO, A2C or DQN with SB3's ``MlpPolicy``) run on CPU,
    one torch thread, answering what SB3's ``predict`` answers.

    Args:
        path: the ``.zip`` written by ``model.save``.
        algo: ``"PPO"``, ``"A2C"`` or ``"DQN"``; ``None`` reads it from the checkpoint.
        deterministic: take the mode of the action distribution (greedy for DQN) instead of
            sampling from the adapter's own per-row generators.
        trust: ``"data"`` reads the plain JSON fields and the weights only, and refuses a
            checkpoint that cannot be understood without a pickled field; ``"code"`` loads it
            with SB3's ``load`` (which unpickles: only in the sandbox, see ``load_code_policy``).
        device: torch device; the harness runs on CPU.
        threads: torch intra-op threads for this process (1 per rollout worker).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        algo: str | None = None,
        deterministic: bool = False,
        trust: str = "data",
        device: str = "cpu",
        threads: int = 1,
    ) -> None:
        self.path = existing(path, "sb3 policy")
        found = sb3_algo_of(self.path)
        wanted = (algo or found).upper()
        if wanted not in SB3_ALGOS:
            raise PolicyError(
                f"{self.path}: expected one of the algorithms {', '.join(SB3_ALGOS)}, "
                f"found {wanted!r}"
            )
        compatible = {"PPO": {"PPO", "A2C"}, "A2C": {"PPO", "A2C"}, "DQN": {"DQN"}}[wanted]
        if found not in compatible:
            raise PolicyError(
                f"{self.path}: expected a {wanted} checkpoint, found one written by {found}"
            )
        if trust not in ("data", "code"):
            raise PolicyError(f"{self.path}: expected trust 'data' or 'code', found {trust!r}")
        self.algo = wanted
        self.deterministic = deterministic
        self._torch = limit_threads(threads)
        load = _policy_from_data if trust == "data" else _policy_from_sb3
        self._policy, self._exploration = load(self.path, wanted, device)
        self._policy.set_training_mode(False)
        self._device = self._policy.device
        self.observation_shape: tuple[int, ...] = tuple(self._policy.observation_space.shape)
        self.action_spec = ActionSpec.from_space(self._policy.action_space)
        if wanted == "DQN" and self.action_spec.kind != "discrete":
            raise PolicyError(f"{self.path}: expected a discrete DQN, found {self.action_spec}")
        self._rng = RowGenerators()

    def __repr__(self) -> str:
        mode = "deterministic" if self.deterministic else "stochastic"
        return f"SB3Policy({str(self.path)!r}, algo={self.algo!r}, {mode})"

    def predict(self, obs: np.ndarray) -> np.ndarray:
        where = str(self.path)
        obs = check_obs(obs, self.observation_shape, where)
        k = obs.shape[0]
        torch = self._torch
        policy = self._policy
        with torch.no_grad():
            tensor = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=self._device)
            if self.algo == "DQN":
                actions = self._predict_dqn(policy, tensor, k, where)
            else:
                actions = self._predict_actor_critic(policy, tensor, k, where)
        return self.action_spec.check(actions, where=where, rows=k)

    def _predict_dqn(self, policy: Any, tensor: Any, k: int, where: str) -> np.ndarray:
        greedy = policy.q_net(tensor).argmax(dim=1).cpu().numpy()
        if self.deterministic:
            return np.asarray(greedy)
        explore = self._rng.uniform(k, where=where) < self._exploration
        random = np.array([g.integers(self.action_spec.n) for g in self._rng.rows(k, where=where)])
        return np.where(explore, random, greedy)

    def _predict_actor_critic(self, policy: Any, tensor: Any, k: int, where: str) -> np.ndarray:
        dist = policy.get_distribution(tensor)
        if self.deterministic:
            actions = dist.mode().cpu().numpy()
        else:
            kind = type(dist).__name__
            if kind == "CategoricalDistribution":
                probs = dist.distribution.probs.cpu().numpy().astype(np.float64)
                actions = sample_categorical(probs, self._rng.uniform(k, where=where))
            elif kind == "DiagGaussianDistribution":
                mean = dist.distribution.mean.cpu().numpy().astype(np.float64)
                std = dist.distribution.stddev.cpu().numpy().astype(np.float64)
                actions = mean + std * self._rng.normal(k, mean.shape[1:], where=where)
            else:
                raise PolicyError(
                    f"{where}: stochastic sampling supports categorical and diagonal-Gaussian "
                    f"policies, found {kind}; load it with deterministic=True"
                )
        if self.action_spec.kind == "box":  # as SB3's predict does for unsquashed policies
            actions = np.clip(actions, self.action_spec.low, self.action_spec.high)
        return np.asarray(actions)
