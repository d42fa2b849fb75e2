"""Black-box policies: observations in, actions out.

To the harness a policy is only :class:`Policy`: ``predict`` on a batch of observations and
``reset`` to re-seed it before a rollout. Each format is one module: ``_sb3`` (Stable-Baselines3
checkpoints read as data), ``_onnx`` (ONNX models), ``_remote`` (a policy served over gRPC), and
the formats that are code (``_torchscript``, ``_callable``, a full SB3 load), which run only under
``trust: code`` in a sandbox (``_sandbox``). ``_load`` builds one from a campaign's policy block.

Torch, ONNX Runtime and gRPC are imported only when an adapter that needs them is built.
"""

from harness.policy._callable import (
    CallablePolicy,
    SplitPackageError,
    callable_root,
    module_root,
    package_digest,
)
from harness.policy._load import load_policy, policy_digest
from harness.policy._onnx import ONNX_OUTPUT_KEY, OnnxPolicy
from harness.policy._protocol import ActionSpec, Policy, Seed
from harness.policy._remote import ModelClaim, PolicyServer, RemotePolicy, remote_claim
from harness.policy._sb3 import SB3_ALGOS, SB3Policy, sb3_algo_of
from harness.policy._torchscript import TorchScriptPolicy

__all__ = [
    "ONNX_OUTPUT_KEY",
    "SB3_ALGOS",
    "ActionSpec",
    "CallablePolicy",
    "ModelClaim",
    "OnnxPolicy",
    "Policy",
    "PolicyServer",
    "RemotePolicy",
    "SB3Policy",
    "Seed",
    "SplitPackageError",
    "TorchScriptPolicy",
    "callable_root",
    "load_policy",
    "module_root",
    "package_digest",
    "policy_digest",
    "remote_claim",
    "sb3_algo_of",
]
