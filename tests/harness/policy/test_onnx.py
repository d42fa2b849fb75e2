"""OnnxPolicy: what it refuses before a session is built, what it answers, and what a worker
running one imports; the shipped exports against SB3 and against the zips' campaign."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

from harness.errors import PolicyError
from harness.policy import ActionSpec, OnnxPolicy, load_policy
from harness.policy._protocol import RowGenerators, sample_categorical

ROOT = Path(__file__).resolve().parents[3]
MODELS = ROOT / "models"
TURTLEBOT = ActionSpec.discrete(5)
#: (shipped export, its zip, the campaign whose env it runs in)
SHIPPED = [
    ("turtlebot3_pre", "turtlebot_cert"),
    ("turtlebot3_post", "turtlebot_cert_post"),
    ("kart_pre", "kart_cert"),
    ("kart_post", "kart_cert_post"),
]


def weights(n_in: int = 26, n_out: int = 5, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n_out, n_in)).astype(np.float32), rng.normal(size=n_out).astype(
        np.float32
    )


def linear_model(
    n_in: int = 26, n_out: int = 5, *, batch: str | int = "batch", seed: int = 0
) -> onnx.ModelProto:
    """``obs (batch, n_in) -> obs @ W.T + b (batch, n_out)``: one Gemm."""
    w, b = weights(n_in, n_out, seed)
    graph = helper.make_graph(
        [helper.make_node("Gemm", ["obs", "W", "B"], ["out"], name="gemm", transB=1)],
        "linear",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, [batch, n_in])],
        [helper.make_tensor_value_info("out", TensorProto.FLOAT, [batch, n_out])],
        [numpy_helper.from_array(w, "W"), numpy_helper.from_array(b, "B")],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 20)])
    model.ir_version = 10
    return model


def save(model: onnx.ModelProto, path: Path) -> Path:
    onnx.save(model, str(path))
    return path


def refused(path: Path, match: str, **options: object) -> str:
    with pytest.raises(PolicyError, match=match) as err:
        OnnxPolicy(path, **options)  # type: ignore[arg-type]
    assert str(path) in str(err.value)  # every refusal names the file
    return str(err.value)


# ------------------------------------------------------------------------------- answers
def test_deterministic_actions_are_the_argmax_of_the_model_logits(tmp_path: Path) -> None:
    path = save(linear_model(), tmp_path / "m.onnx")
    policy = load_policy(
        "onnx", path, deterministic=True, action_spec=TURTLEBOT, observation_shape=(26,)
    )
    obs = np.random.default_rng(1).normal(size=(64, 26)).astype(np.float32)
    w, b = weights()
    actions = policy.predict(obs)
    assert actions.dtype == np.int64
    assert actions.tolist() == (obs.astype(np.float64) @ w.T + b).argmax(axis=1).tolist()
    assert policy.observation_shape == (26,)  # what preflight compares with the env


def test_sampling_uses_the_per_row_generators_as_torchscript_does(tmp_path: Path) -> None:
    path = save(linear_model(), tmp_path / "m.onnx")
    policy = OnnxPolicy(path, action_spec=TURTLEBOT)
    obs = np.random.default_rng(2).normal(size=(3, 26)).astype(np.float32) * 0.1
    policy.reset([7, 8, 9])
    batched = [policy.predict(obs) for _ in range(20)]
    for row, seed in enumerate((7, 8, 9)):  # row i alone, seeded s_i: the same stream
        policy.reset(seed)
        alone = [policy.predict(obs[row : row + 1])[0] for _ in range(20)]
        assert alone == [b[row] for b in batched]
    logits = policy.outputs(obs).astype(np.float64)
    z = np.exp(logits - logits.max(axis=1, keepdims=True))
    rng = RowGenerators()
    rng.reset([7, 8, 9])
    expected = sample_categorical(z / z.sum(axis=1, keepdims=True), rng.uniform(3, where="t"))
    assert batched[0].tolist() == expected.tolist()
    assert len({tuple(b) for b in batched}) > 1  # it samples, not argmax


def test_a_box_model_answers_its_actions_and_a_bad_one_is_refused(tmp_path: Path) -> None:
    path = save(linear_model(4, 2), tmp_path / "box.onnx")
    wide = ActionSpec.box([-1e9, -1e9], [1e9, 1e9])
    policy = OnnxPolicy(path, deterministic=True, action_spec=wide, observation_shape=(4,))
    obs = np.ones((3, 4), np.float32)
    w, b = weights(4, 2)
    np.testing.assert_allclose(policy.predict(obs), obs @ w.T + b, rtol=1e-6)
    narrow = OnnxPolicy(path, deterministic=True, action_spec=ActionSpec.box([0, 0], [1e-9, 1e-9]))
    with pytest.raises(PolicyError, match=r"box\.onnx: expected actions within .* at row 0"):
        narrow.predict(obs)
    refused(
        path, "no distribution to sample from: set policy.deterministic: true", action_spec=wide
    )


def test_without_the_env_spaces_a_matrix_output_reads_as_actions(tmp_path: Path) -> None:
    model = linear_model(4, 6)
    model.graph.node.append(helper.make_node("Reshape", ["out", "shape"], ["actions"]))
    model.graph.initializer.append(numpy_helper.from_array(np.array([-1, 2, 3]), "shape"))
    model.graph.ClearField("output")
    model.graph.output.append(
        helper.make_tensor_value_info("actions", TensorProto.FLOAT, ["batch", 2, 3])
    )
    policy = OnnxPolicy(save(model, tmp_path / "m.onnx"), deterministic=True)
    assert (policy.action_spec.kind, policy.action_spec.shape) == ("box", (2, 3))
    w, b = weights(4, 6)
    obs = np.ones((5, 4), np.float32)
    np.testing.assert_allclose(policy.predict(obs), (obs @ w.T + b).reshape(5, 2, 3), rtol=1e-6)


def test_non_finite_logits_are_refused_not_read_as_an_action(tmp_path: Path) -> None:
    policy = OnnxPolicy(save(linear_model(), tmp_path / "m.onnx"), deterministic=True)
    obs = np.zeros((2, 26), np.float32)
    obs[1, 0] = np.inf
    with pytest.raises(PolicyError, match=r"m\.onnx: the model's logits are not finite at row 1"):
        policy.predict(obs)
    with pytest.raises(PolicyError, match=r"expected a batch of observations of shape \(K, 26\)"):
        policy.predict(np.zeros((2, 25), np.float32))


def test_the_session_runs_on_cpu_with_one_thread_sequentially(tmp_path: Path) -> None:
    import onnxruntime as ort

    policy = OnnxPolicy(save(linear_model(), tmp_path / "m.onnx"))
    options = policy._session.get_session_options()
    assert policy._session.get_providers() == ["CPUExecutionProvider"]
    assert (options.intra_op_num_threads, options.inter_op_num_threads) == (1, 1)
    assert options.execution_mode == ort.ExecutionMode.ORT_SEQUENTIAL


# ---------------------------------------------------------------------------- refusals
def test_the_signature_must_match_the_env_spaces(tmp_path: Path) -> None:
    path = save(linear_model(), tmp_path / "m.onnx")
    refused(path, r"takes observations of shape \(26,\), but the env gives \(24,\)",
            observation_shape=(24,))  # fmt: skip
    refused(path, r"output has shape \(batch, 5\), but logits for the env's Discrete\(9\) have "
            r"shape \(batch, 9\)", action_spec=ActionSpec.discrete(9))  # fmt: skip
    box = ActionSpec.box([0.0, 0.0], [1.0, 1.0])
    refused(path, r"but actions for the env's Box\(shape=\(2,\)\)", action_spec=box)
    fixed = save(linear_model(batch=10), tmp_path / "fixed.onnx")
    refused(fixed, "the batch dimension is fixed at 10; export the model with a dynamic batch")
    ints = linear_model()
    ints.graph.input[0].type.tensor_type.elem_type = TensorProto.INT64
    refused(save(ints, tmp_path / "ints.onnx"), "input 'obs': expected float32, found int64")
    two = linear_model()
    two.graph.input.append(helper.make_tensor_value_info("h", TensorProto.FLOAT, ["batch", 4]))
    refused(save(two, tmp_path / "two.onnx"), r"one input .* found 2 input\(s\) and 1 output")
    free = linear_model()
    free.graph.input[0].type.tensor_type.shape.dim[1].dim_param = "n"
    refused(save(free, tmp_path / "free.onnx"), r"fixed sizes after the batch .* \(batch, \?\)")


def test_a_file_that_is_no_valid_model_is_refused(tmp_path: Path) -> None:
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"\xff" * 64)
    refused(junk, "expected an ONNX model, could not parse it")
    unknown = linear_model()
    unknown.graph.node[0].op_type = "NoSuchOp"
    refused(save(unknown, tmp_path / "unknown.onnx"), "not a valid ONNX model")
    refused(tmp_path / "missing.onnx", "expected a checkpoint file")
    huge = tmp_path / "huge.onnx"
    with huge.open("wb") as f:
        f.truncate(2**31)  # sparse: the size is refused before a byte is read
    refused(huge, "2,147,483,648 bytes is more than an ONNX model file may hold")


def test_custom_operator_domains_are_refused_wherever_they_are(tmp_path: Path) -> None:
    opset = linear_model()
    opset.opset_import.append(helper.make_opsetid("com.microsoft", 1))
    refused(save(opset, tmp_path / "opset.onnx"), "opset_import names domain 'com.microsoft'")

    node = linear_model()
    node.graph.node[0].domain = "ai.onnx.contrib"
    refused(
        save(node, tmp_path / "node.onnx"), "node 'gemm' \\(Gemm\\) uses domain 'ai.onnx.contrib'"
    )

    nested = linear_model()  # a custom node two subgraphs down: If > Loop body
    payload = helper.make_node("Payload", [], ["y"], name="payload", domain="evil.ops")
    inner = helper.make_graph([payload], "inner", [], [helper.make_tensor_value_info("y", 1, [1])])
    loop = helper.make_node("Loop", ["", ""], ["z"], name="loop", body=inner)
    then = helper.make_graph([loop], "then", [], [helper.make_tensor_value_info("z", 1, [1])])
    nested.graph.node.append(
        helper.make_node("If", ["c"], ["r"], name="if", then_branch=then, else_branch=then)
    )
    message = refused(save(nested, tmp_path / "nested.onnx"), "node 'payload' \\(Payload\\)")
    assert "custom operators are code" in message

    training = linear_model()
    training.training_info.add().algorithm.node.append(
        helper.make_node("Step", [], [], name="step", domain="ai.onnx.preview.training")
    )
    refused(save(training, tmp_path / "training.onnx"), "node 'step' \\(Step\\) uses domain")

    function = linear_model()
    function.functions.append(
        helper.make_function("evil.ops", "f", ["x"], ["y"], [], [helper.make_opsetid("", 20)])
    )
    refused(save(function, tmp_path / "function.onnx"), "function 'f' uses domain 'evil.ops'")


def external(model: onnx.ModelProto, location: str) -> onnx.ModelProto:
    """``W`` pointing at ``location`` (no data of its own)."""
    tensor = model.graph.initializer[0]
    onnx.external_data_helper.set_external_data(tensor, location=location)
    tensor.data_location = TensorProto.EXTERNAL
    tensor.ClearField("float_data")
    tensor.ClearField("raw_data")
    return model


def test_external_data_is_refused_and_a_location_outside_the_folder_named(tmp_path: Path) -> None:
    folder = tmp_path / "vendor"
    folder.mkdir()
    beside = folder / "beside.onnx"
    onnx.save(
        linear_model(), str(beside), save_as_external_data=True, location="weights.bin",
        size_threshold=0,
    )  # fmt: skip
    assert (folder / "weights.bin").is_file()
    refused(beside, "keeps its data in another file \\('weights.bin'\\); the verdict binds the "
            "sha256 of the model file alone")  # fmt: skip

    secret = tmp_path / "secret.bin"
    secret.write_bytes(bytes(26 * 5 * 4))
    (folder / "link.bin").symlink_to(secret)
    for name, location in [("up", "../secret.bin"), ("absolute", str(secret)),
                           ("link", "link.bin"), ("inner", "sub/../../secret.bin")]:  # fmt: skip
        path = save(external(linear_model(), location), folder / f"{name}.onnx")
        refused(path, f"keeps its data in {location!r}, which leaves the model's folder")


def test_the_session_is_built_from_the_checked_bytes(tmp_path: Path) -> None:
    """ONNX Runtime never opens a file itself: a model file replaced once the policy is built
    changes nothing, and no custom op library is registered anywhere in the package."""
    path = save(linear_model(seed=0), tmp_path / "m.onnx")
    policy = OnnxPolicy(path, deterministic=True)
    obs = np.random.default_rng(3).normal(size=(8, 26)).astype(np.float32)
    before = policy.outputs(obs)
    save(linear_model(seed=1), path)
    np.testing.assert_array_equal(policy.outputs(obs), before)
    sources = [p.read_text() for p in (ROOT / "harness").rglob("*.py")]
    assert not any("register_custom_ops_library(" in s for s in sources)


# ------------------------------------------------------------------------------ worker
def test_the_worker_checks_an_onnx_policy_against_its_env(tmp_path: Path) -> None:
    from harness.execution import PolicySource, RolloutRunner, WorkerConfig

    three = save(linear_model(26, 3), tmp_path / "three.onnx")
    config = WorkerConfig(
        "pybullet/turtlebot3-nav", {"max_steps": 20}, PolicySource("onnx", str(three)), batch=2
    )
    with pytest.raises(PolicyError, match=r"three\.onnx: .* the env's Discrete\(5\)"):
        RolloutRunner(config)


@pytest.mark.pybullet
@pytest.mark.parametrize("executor", ["inprocess", "ray"])
def test_run_refuses_a_model_that_does_not_fit_before_any_rollout(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], executor: str
) -> None:
    from harness.cli import main

    three = save(linear_model(26, 3), tmp_path / "three.onnx")
    custom = linear_model()
    custom.graph.node[0].domain = "vendor.ops"
    campaign = ROOT / "campaigns" / "turtlebot_cert_post_onnx.yaml"
    for model, message in [(three, "the env's Discrete(5)"), (save(custom, tmp_path / "c.onnx"),
                           "uses domain 'vendor.ops'")]:  # fmt: skip
        out = tmp_path / f"run-{model.stem}"
        argv = ["run", str(campaign), "--set", f"policy.path={model}", "--executor", executor]
        argv += ["--workers", "1", "--set", "sampling.rollouts=10", "--out", str(out), "--quiet"]
        argv += ["--set", "requirements[2].threshold=0.7"]  # what 10 rollouts can demonstrate
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert str(model) in err
        assert message in err
        assert not out.exists()


_WORKER = """
import json, sys
import harness.execution._ray_pool  # the module a Ray worker runs the runner from
from harness.cli import main
argv = ["run", sys.argv[1], "--executor", "inprocess", "--out", sys.argv[2], "--quiet"]
argv += ["--set", "sampling.rollouts=10", "--set", "scenario.params.max_steps=40"]
argv += ["--set", "requirements[2].threshold=0.7"]  # what 10 rollouts can demonstrate
status = main(argv)  # driver and worker in this one process: preflight, rollouts, verdict
heavy = sorted({m.split(".")[0] for m in sys.modules} & {"torch", "stable_baselines3"})
print(json.dumps({"status": status, "heavy": heavy}))
"""


@pytest.mark.pybullet
def test_a_worker_that_runs_an_onnx_policy_does_not_import_torch(tmp_path: Path) -> None:
    campaign = ROOT / "campaigns" / "turtlebot_cert_post_onnx.yaml"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run(
        [sys.executable, "-c", _WORKER, str(campaign), str(tmp_path / "run")],
        capture_output=True, text=True, check=True, cwd=tmp_path, env=env, timeout=300,
    )  # fmt: skip
    answer = json.loads(done.stdout.strip().splitlines()[-1])
    assert answer["heavy"] == []
    assert answer["status"] in (0, 1, 3)  # an outcome: the rollouts ran
    assert len(list((tmp_path / "run" / "traces").glob("*.parquet"))) == 10


# ---------------------------------------------------------------------- shipped exports
@pytest.mark.train
@pytest.mark.pybullet
@pytest.mark.parametrize(("name", "campaign"), SHIPPED, ids=[s[0] for s in SHIPPED])
def test_each_shipped_export_picks_sb3s_actions(name: str, campaign: str) -> None:
    """Re-derives what ``export-onnx`` printed for the shipped files (on fewer observations,
    drawn with another seed from the campaign's env)."""
    from stable_baselines3 import PPO

    from harness.campaign import load_campaign
    from harness.registry import make_env

    loaded = load_campaign(ROOT / "campaigns" / f"{campaign}.yaml")
    env = make_env(loaded.scenario.backend, dict(loaded.scenario.params))
    space, spec = env.observation_space, ActionSpec.from_space(env.action_space)
    env.close()
    space.seed(12345)
    obs = np.stack([space.sample() for _ in range(3000)]).astype(np.float32)
    policy = OnnxPolicy(
        MODELS / f"{name}.onnx", deterministic=True, action_spec=spec, observation_shape=space.shape
    )
    expected, _ = PPO.load(str(MODELS / f"{name}.zip"), device="cpu").predict(
        obs, deterministic=True
    )
    assert int((policy.predict(obs) == expected).sum()) == len(obs)


def test_the_readme_states_each_shipped_exports_sha256() -> None:
    from harness.policy import policy_digest

    readme = (MODELS / "README.md").read_text()
    for name, _ in SHIPPED:
        assert f"| `{name}.onnx` |" in readme
        assert policy_digest(MODELS / f"{name}.onnx") in readme


@pytest.mark.train
@pytest.mark.pybullet
@pytest.mark.ray
@pytest.mark.slow
def test_the_post_campaign_with_the_onnx_export_gives_the_zips_outcome(
    tmp_path: Path, ray_local: object
) -> None:
    """Same outcome, same satisfaction rates, and here bit-identical traces (the argmax of the
    float32 logits never fell on a near tie: benchmarks/campaign_speed.py --onnx measures it)."""
    from harness.campaign import load_campaign
    from harness.certification import run_campaign
    from harness.execution import RayExecutor
    from harness.verdict import Outcome, generate_keypair

    key = generate_keypair(tmp_path / "keys").private_path
    runs = {}
    for name in ("turtlebot_cert_post", "turtlebot_cert_post_onnx"):
        campaign = load_campaign(ROOT / "campaigns" / f"{name}.yaml")
        runs[name] = run_campaign(
            campaign, executor=RayExecutor(workers=2), out_dir=tmp_path / name, key=key
        )
    zip_run, onnx_run = runs.values()
    assert onnx_run.outcome == zip_run.outcome
    assert zip_run.outcome is Outcome.CERTIFIED
    assert onnx_run.requirements == zip_run.requirements  # k of n for every rule
    assert onnx_run.completed == zip_run.completed == 100
    for trace in sorted((tmp_path / "turtlebot_cert_post" / "traces").glob("*.parquet")):
        twin = tmp_path / "turtlebot_cert_post_onnx" / "traces" / trace.name
        assert twin.read_bytes() == trace.read_bytes()


def spinning_model() -> onnx.ModelProto:
    """The linear model plus a ``Loop`` of 10^12 additions added to every logit: a model that
    never answers (at about a microsecond an iteration, eleven days)."""
    model = linear_model()
    body = helper.make_graph(
        [
            helper.make_node("Identity", ["cond"], ["cond_out"]),
            helper.make_node("Add", ["v", "one"], ["v_out"]),
        ],
        "spin",
        [
            helper.make_tensor_value_info("i", TensorProto.INT64, []),
            helper.make_tensor_value_info("cond", TensorProto.BOOL, []),
            helper.make_tensor_value_info("v", TensorProto.FLOAT, []),
        ],
        [
            helper.make_tensor_value_info("cond_out", TensorProto.BOOL, []),
            helper.make_tensor_value_info("v_out", TensorProto.FLOAT, []),
        ],
        [numpy_helper.from_array(np.array(1.0, dtype=np.float32), "one")],
    )
    g = model.graph
    g.initializer.extend(
        [
            numpy_helper.from_array(np.array(10**12, dtype=np.int64), "trips"),
            numpy_helper.from_array(np.array(True), "keep"),
            numpy_helper.from_array(np.array(0.0, dtype=np.float32), "zero"),
        ]
    )
    g.node[0].output[0] = "linear"
    g.node.extend(
        [
            helper.make_node("Loop", ["trips", "keep", "zero"], ["spun"], body=body),
            helper.make_node("Add", ["linear", "spun"], ["out"]),
        ]
    )
    return model


def test_a_model_that_spins_past_its_deadline_is_stopped_and_fails(tmp_path: Path) -> None:
    import time

    policy = OnnxPolicy(save(spinning_model(), tmp_path / "spin.onnx"), deadline_s=0.5)
    obs = np.zeros((3, 26), dtype=np.float32)
    started = time.monotonic()
    with pytest.raises(PolicyError, match=r"spin\.onnx: no answer within the deadline of 0\.5 s"):
        policy.predict(obs)
    assert time.monotonic() - started < 30  # stopped, not run to its end
    policy.close()
    fast = OnnxPolicy(save(linear_model(), tmp_path / "fast.onnx"), deadline_s=0.5)
    assert fast.predict(obs).shape == (3,)  # a model that answers in time is untouched
    fast.close()
