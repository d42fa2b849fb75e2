"""``serve-policy`` + ``policy.kind: remote`` end to end: the shipped post policy certified over
loopback gRPC on Ray with 2 workers, and servers killed mid-run, late or answering garbage."""

from __future__ import annotations

import hashlib
import json
import re
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from harness.campaign import load_campaign
from harness.certification import run_campaign
from harness.cli import main
from harness.execution import InProcessExecutor, RayExecutor
from harness.policy import ActionSpec, ModelClaim, PolicyServer, load_policy, policy_digest
from harness.verdict import Outcome, generate_keypair, read_unverified

pytestmark = [pytest.mark.pybullet, pytest.mark.train, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[3]
MODEL = REPO / "models" / "turtlebot3_post.zip"
CAMPAIGN = REPO / "campaigns" / "turtlebot_cert_post.yaml"
LOCAL_POLICY = (
    "  kind: sb3\n  algo: PPO\n  path: ../models/turtlebot3_post.zip\n  deterministic: true\n"
)


def campaign_file(folder: Path, policy: str, *, rollouts: int = 6, max_steps: int = 80) -> Path:
    """campaigns/turtlebot_cert_post.yaml, smaller, with ``policy`` as its policy block."""
    text = CAMPAIGN.read_text(encoding="utf-8")
    assert LOCAL_POLICY in text
    text = text.replace(LOCAL_POLICY, policy)
    text = text.replace("../specs/", f"{REPO}/specs/")
    text = text.replace("rollouts: 100", f"rollouts: {rollouts}")
    text = text.replace("max_steps: 800", f"max_steps: {max_steps}")
    text = text.replace("threshold: 0.8", "threshold: 0.5")  # what 6 rollouts can demonstrate
    text = text.replace("batch: 10 ", "batch: 2 ")
    path = folder / "campaign.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def remote(address: str, extra: str = "") -> str:
    return f"  kind: remote\n  endpoint: {address}\n{extra}"


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory) -> Any:
    return generate_keypair(tmp_path_factory.mktemp("keys"))


def start_server(*args: str) -> tuple[subprocess.Popen[str], str]:
    """``rover-harness serve-policy`` in a process of its own, and the address it printed."""
    argv = [sys.executable, "-m", "harness", "serve-policy", *args, "--listen", "127.0.0.1:0"]
    server = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True, cwd=REPO)
    assert server.stdout is not None
    for line in server.stdout:  # blocks until the server says it listens (or exits)
        found = re.fullmatch(r"listening on (127\.0\.0\.1:\d+)\n", line)
        if found:
            return server, found.group(1)
    raise AssertionError(f"serve-policy exited with {stop(server)} before listening")


def stop(server: subprocess.Popen[str], *, kill: bool = False) -> int:
    """End a ``serve-policy`` process; its exit status."""
    server.kill() if kill else server.terminate()
    status = server.wait(timeout=60)
    assert server.stdout is not None
    server.stdout.close()
    return status


@pytest.fixture(scope="module")
def served() -> Iterator[str]:
    server, address = start_server(str(MODEL), "--deterministic")
    yield address
    assert stop(server) == 0


@pytest.fixture(scope="module")
def local_run(tmp_path_factory: pytest.TempPathFactory, keys: Any) -> Any:
    folder = tmp_path_factory.mktemp("local")
    campaign = load_campaign(campaign_file(folder, LOCAL_POLICY.replace("../", f"{REPO}/")))
    return run_campaign(
        campaign, executor=InProcessExecutor(), out_dir=folder / "run", key=keys.private_path
    )


@pytest.fixture(scope="module")
def remote_run(
    tmp_path_factory: pytest.TempPathFactory, keys: Any, served: str, ray_local: Any
) -> Any:
    folder = tmp_path_factory.mktemp("remote")
    campaign = load_campaign(campaign_file(folder, remote(served)))
    return run_campaign(
        campaign, executor=RayExecutor(workers=2), out_dir=folder / "run", key=keys.private_path
    )


def manifest(run_dir: Path) -> list[dict[str, Any]]:
    return list(json.loads((run_dir / "manifest.json").read_text())["traces"])


@pytest.mark.ray
def test_the_served_post_policy_gives_the_local_policys_traces_and_outcome(
    local_run: Any, remote_run: Any, served: str
) -> None:
    assert remote_run.completed == remote_run.planned == 6
    assert manifest(remote_run.run_dir) == manifest(local_run.run_dir)  # bit-identical traces
    assert remote_run.outcome is local_run.outcome
    statement = read_unverified(remote_run.verdict_path)
    policy = statement.predicate.policy
    assert policy.bound is False
    claimed = policy_digest(MODEL)  # the reference server claims the served file's digest
    assert policy.name == f"remote {served} (claims turtlebot3_post.zip, sha256 {claimed})"
    # the subject's digest is its name's, no file's: never a verdict on the claimed checkpoint
    assert policy.digest.sha256 == hashlib.sha256(policy.name.encode()).hexdigest()
    assert [s.sha256 for s in statement.subjects] == [policy.digest.sha256]
    document = json.loads((remote_run.run_dir / "verdict.json").read_text())
    assert document["payloadType"] == "application/vnd.in-toto+json"


@pytest.mark.ray
def test_verify_says_the_remote_policy_is_not_bound_and_replays_refuse(
    remote_run: Any, keys: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    run_dir = str(remote_run.run_dir)
    assert main(["verify", run_dir, "--key", str(keys.public_path)]) == 0
    out = capsys.readouterr().out
    assert "WARNING the policy is NOT BOUND to a digest: remote 127.0.0.1:" in out
    assert main(["verify", run_dir, "--key", str(keys.public_path), "--policy", str(MODEL)]) == 1
    assert "is not the verdict's subject" in capsys.readouterr().out
    assert main(["verify", run_dir, "--key", str(keys.public_path), "--replay", "1"]) == 2
    err = capsys.readouterr().err
    assert "cannot replay: the policy is remote 127.0.0.1:" in err
    assert "bound to no digest" in err
    assert main(["replay", run_dir, "0", "--key", str(keys.public_path)]) == 2
    assert "cannot replay" in capsys.readouterr().err


def test_a_server_unreachable_before_the_run_is_refused_at_preflight(
    tmp_path: Path, keys: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    server, address = start_server(str(MODEL))
    stop(server)
    campaign = campaign_file(tmp_path, remote(address))
    argv = ["run", str(campaign), "--executor", "inprocess", "--out", str(tmp_path / "run")]
    assert main([*argv, "--key", str(keys.private_path), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"remote policy {address}: Describe: the server is unavailable" in err
    assert not (tmp_path / "run").exists()


class KillOnFirstTrace:
    """A progress display that runs ``kill`` once the first trace is archived, noting which
    traces were archived by then."""

    def __init__(self, kill: Callable[[], None]) -> None:
        self.kill = kill
        self.archived_before: list[int] = []
        self.killed = False

    def start(self, **_: Any) -> None:
        pass

    def update(self, result: Any, rules: Sequence[Any]) -> None:
        if result.complete and not self.killed:
            self.archived_before.append(result.index)
            self.kill()
            self.killed = True

    def stop(self) -> None:
        pass


def check_accounted(result: Any, address: str, what: str) -> None:
    """Every planned rollout is in the verdict: archived (its file there) or listed, failed by
    the policy with a reason naming the endpoint and ``what``."""
    statement = read_unverified(result.verdict_path)
    rollouts = statement.predicate.rollouts
    failed = rollouts.policy_failed  # the policy's own failures: they count against it
    assert rollouts.complete + len(failed) == rollouts.planned == result.planned
    assert rollouts.complete >= 1
    assert not rollouts.incomplete
    assert failed
    for row in failed:
        assert f"remote policy {address}:" in row.reason, row.reason
        assert what in row.reason, row.reason
    files = {p.stem for p in (result.run_dir / "traces").glob("*.parquet")}
    assert files == {t["trace_id"] for t in manifest(result.run_dir)}
    assert result.outcome is not Outcome.CERTIFIED


@pytest.mark.ray
def test_a_server_killed_mid_run_fails_the_rest_and_loses_no_trace(
    tmp_path: Path, keys: Any, ray_local: Any
) -> None:
    server, address = start_server(str(MODEL), "--deterministic")
    try:
        campaign = load_campaign(campaign_file(tmp_path, remote(address), rollouts=12))
        progress = KillOnFirstTrace(server.kill)
        result = run_campaign(
            campaign,
            executor=RayExecutor(workers=2),
            out_dir=tmp_path / "run",
            key=keys.private_path,
            progress=progress,
        )
    finally:
        stop(server, kill=True)
    assert progress.killed
    check_accounted(result, address, "the server is unavailable")
    archived = {t["index"] for t in manifest(result.run_dir)}
    assert set(progress.archived_before) <= archived


class After:
    """The shipped policy, which from its ``calls``-th predict on answers ``answer(actions)``
    (one per server session: one per harness worker)."""

    def __init__(self, calls: int, answer: Callable[[np.ndarray], np.ndarray]) -> None:
        self._policy = load_policy("sb3", MODEL, deterministic=True)
        self.observation_shape = self._policy.observation_shape
        self.action_spec = self._policy.action_spec
        self._left = calls
        self._answer = answer

    def reset(self, seed: Any) -> None:
        self._policy.reset(seed)

    def predict(self, obs: np.ndarray) -> np.ndarray:
        actions = self._policy.predict(obs)
        self._left -= 1
        return actions if self._left > 0 else self._answer(actions)


@pytest.mark.ray
@pytest.mark.parametrize(
    ("answer", "what"),
    [
        ("late", "no answer within the deadline of 1 s"),
        ("nan", "Act: expected actions in Discrete(5) (integers 0..4), found nan"),
        ("outside", "Act: expected actions in Discrete(5) (integers 0..4), found 7"),
    ],
)
def test_a_late_or_garbage_answer_fails_the_batch_and_loses_no_trace(
    tmp_path: Path, keys: Any, ray_local: Any, answer: str, what: str
) -> None:
    released = threading.Event()
    answers: dict[str, Callable[[np.ndarray], np.ndarray]] = {
        "late": lambda a: a if released.wait() else a * 0,  # wait() answers True once set
        "nan": lambda a: a * np.nan,
        "outside": lambda a: a * 0 + 7,
    }
    server = PolicyServer(
        lambda: After(100, answers[answer]),  # each worker's first unit (80 steps) completes
        ModelClaim(MODEL.name, policy_digest(MODEL)),
        "127.0.0.1:0",
    )
    server.start()
    try:
        campaign = load_campaign(
            campaign_file(tmp_path, remote(server.address, "  deadline_s: 1\n"))
        )
        result = run_campaign(
            campaign,
            executor=RayExecutor(workers=2),
            out_dir=tmp_path / "run",
            key=keys.private_path,
        )
    finally:
        released.set()
        server.stop(0)
    check_accounted(result, server.address, what)


class Stating:
    """The shipped policy, stating ``observation_shape`` and ``action_spec`` as its spaces."""

    def __init__(self, observation_shape: tuple[int, ...], action_spec: ActionSpec) -> None:
        self._policy = load_policy("sb3", MODEL, deterministic=True)
        self.observation_shape = observation_shape
        self.action_spec = action_spec
        self.reset = self._policy.reset
        self.predict = self._policy.predict


@pytest.mark.parametrize(
    ("executor", "shape", "spec", "message"),
    [
        pytest.param(
            "ray",
            (26,),
            ActionSpec.discrete(3),
            "the server answers in Discrete(3) (3), the env takes Discrete(5)",
            marks=pytest.mark.ray,
        ),
        (
            "inprocess",
            (24,),
            ActionSpec.discrete(5),
            "the server takes observations of shape (24,), the env gives (26,)",
        ),
    ],
)
def test_a_server_describing_other_spaces_is_refused_at_preflight(
    tmp_path: Path,
    keys: Any,
    request: pytest.FixtureRequest,
    capsys: pytest.CaptureFixture[str],
    executor: str,
    shape: tuple[int, ...],
    spec: ActionSpec,
    message: str,
) -> None:
    if executor == "ray":
        request.getfixturevalue("ray_local")
    server = PolicyServer(
        lambda: Stating(shape, spec), ModelClaim("m.zip", "ab" * 32), "127.0.0.1:0"
    )
    server.start()
    try:
        campaign = campaign_file(tmp_path, remote(server.address))
        argv = ["run", str(campaign), "--executor", executor, "--out", str(tmp_path / "run")]
        assert main([*argv, "--key", str(keys.private_path), "--quiet"]) == 2
    finally:
        server.stop(0)
    err = capsys.readouterr().err
    assert message in err
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["README.md"], "README.md: cannot tell its format from the suffix; pass --kind"),
        ([str(MODEL), "--tls-cert", str(MODEL)], "--tls-cert and --tls-key: give both, or neither"),
        (
            [str(MODEL), "--token-env", "ROVER_NO_SUCH_VARIABLE"],
            "ROVER_NO_SUCH_VARIABLE is not set",
        ),
    ],
)
def test_serve_policy_refuses_bad_arguments_with_exit_2(
    args: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["serve-policy", *args, "--listen", "127.0.0.1:0"]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("listen", ["127.0.0.1:99999", "127.0.0.1", ":5000", "127.0.0.1:x"])
def test_serve_policy_refuses_an_address_that_is_not_host_port(
    listen: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["serve-policy", str(MODEL), "--listen", listen]) == 2
    err = capsys.readouterr().err
    assert f"--listen: expected HOST:PORT with a port 0..65535, found {listen!r}" in err
