"""A hostile SB3 zip: pickled fields whose unpickling runs a payload (it writes a marker file).

Read as data, the zip's pickled fields are never decoded: no process of ``run`` (in process or
on Ray), ``nightly``, the pytest plugin, ``replay`` or ``verify --replay`` runs the payload. A zip
whose weights need a pickled field to be understood is refused with exit 2, naming the field.
"""

from __future__ import annotations

import base64
import json
import pickle
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from harness.cli import main
from harness.nightly import read_ledger
from harness.policy import load_policy, policy_digest
from harness.verdict import generate_keypair, load_public_key

pytestmark = [pytest.mark.train, pytest.mark.pybullet]

pytest_plugins = ["pytester"]

ROOT = Path(__file__).resolve().parents[3]
CLEAN = ROOT / "models" / "turtlebot3_post.zip"
CAMPAIGN = ROOT / "campaigns" / "turtlebot_cert_post.yaml"
SMALL = ["--set", "sampling.rollouts=2", "--set", "scenario.params.max_steps=30"]
SMALL += [f"--set=requirements[{i}].threshold=0.05" for i in (0, 1, 2)]  # 2 rollouts can pass


class _Payload:
    """Unpickled, writes ``marker``: what a vendor's code would do instead (read the key...)."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[object, ...]]:
        return (Path.write_text, (self.marker, "the payload ran"))


def _hostile(out: Path, field: str, marker: Path, *, keep_plain: bool = True) -> Path:
    """A copy of the post model whose ``data[field]`` is the payload, cloudpickled as SB3 stores
    it (its plain fields beside it kept, or dropped)."""
    payload = base64.b64encode(pickle.dumps(_Payload(marker), protocol=4)).decode()
    with zipfile.ZipFile(CLEAN) as zin, zipfile.ZipFile(out, "w") as zout:
        for item in zin.infolist():
            raw = zin.read(item.filename)
            if item.filename == "data":
                data = json.loads(raw)
                entry = data[field] if keep_plain else {":type:": data[field][":type:"]}
                data[field] = {**entry, ":serialized:": payload}
                raw = json.dumps(data).encode()
            zout.writestr(item, raw)
    return out


def _hostile_weights(out: Path, marker: Path) -> Path:
    """A copy of the post model whose ``policy.pth`` pickles the payload beside the weights."""
    import io

    import torch

    with zipfile.ZipFile(CLEAN) as zin:
        weights = torch.load(io.BytesIO(zin.read("policy.pth")), weights_only=True)
        buffer = io.BytesIO()
        torch.save({**weights, "extra": _Payload(marker)}, buffer)
        with zipfile.ZipFile(out, "w") as zout:
            for item in zin.infolist():
                raw = (
                    buffer.getvalue() if item.filename == "policy.pth" else zin.read(item.filename)
                )
                zout.writestr(item, raw)
    return out


@pytest.fixture(scope="module")
def zips(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, Path]]:
    """Each hostile zip with the marker its payload writes; each payload checked to run when
    unpickled (as SB3's ``load`` would), then its marker removed."""
    folder = tmp_path_factory.mktemp("hostile")
    made = {}
    for name, field in (("ep_info", "ep_info_buffer"), ("obs_space", "observation_space")):
        marker = folder / f"{name}.ran"
        made[name] = (_hostile(folder / f"{name}.zip", field, marker), marker)
    marker = folder / "bare_space.ran"
    bare = _hostile(folder / "bare_space.zip", "observation_space", marker, keep_plain=False)
    made["bare_space"] = (bare, marker)
    marker = folder / "weights.ran"
    made["weights"] = (_hostile_weights(folder / "weights.zip", marker), marker)
    for path, marker in made.values():
        with zipfile.ZipFile(path) as zf:
            if path.stem == "weights":
                import torch

                torch.load(zf.open("policy.pth"), weights_only=False)
            else:
                field = "ep_info_buffer" if path.stem == "ep_info" else "observation_space"
                pickle.loads(base64.b64decode(json.loads(zf.read("data"))[field][":serialized:"]))
        assert marker.read_text() == "the payload ran"
        marker.unlink()
    return made


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory):
    return generate_keypair(tmp_path_factory.mktemp("keys"))


def _ran(zips: dict[str, tuple[Path, Path]]) -> list[str]:
    return [name for name, (_, marker) in zips.items() if marker.exists()]


def test_loading_as_data_reads_the_weights_and_never_the_pickled_fields(zips, observations):
    clean = load_policy("sb3", CLEAN, deterministic=True).predict(observations)
    for name in ("ep_info", "obs_space"):
        policy = load_policy("sb3", zips[name][0], deterministic=True)
        np.testing.assert_array_equal(policy.predict(observations), clean)
    assert _ran(zips) == []


@pytest.fixture(scope="module")
def runs(zips, keys, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """``rover-harness run`` of the ep_info zip in process, and of the obs_space zip on Ray
    with 2 workers (a subprocess: the CLI starts its own local Ray)."""
    folder = tmp_path_factory.mktemp("runs")
    key = str(keys.private_path)
    inprocess = folder / "inprocess"
    argv = ["run", str(CAMPAIGN), "--executor", "inprocess", "--out", str(inprocess)]
    argv += ["--key", key, "--set", f"policy.path={zips['ep_info'][0]}", "--quiet", *SMALL]
    assert main(argv) in (0, 1)  # a verdict, certified or not: the weights alone sufficed
    on_ray = folder / "ray"
    cmd = [sys.executable, "-m", "harness", "run", str(CAMPAIGN), "--executor", "ray"]
    cmd += ["--workers", "2", "--out", str(on_ray), "--key", key]
    cmd += ["--set", f"policy.path={zips['obs_space'][0]}", "--quiet", *SMALL]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode in (0, 1), done.stderr
    return {"inprocess": inprocess, "ray": on_ray}


@pytest.mark.ray
def test_run_in_process_and_on_ray_never_runs_the_payload(runs, zips):
    for run, name in ((runs["inprocess"], "ep_info"), (runs["ray"], "obs_space")):
        envelope = json.loads((run / "verdict.json").read_text())
        statement = json.loads(base64.b64decode(envelope["payload"]))
        policy = statement["predicate"]["policy"]  # the signed verdict names the hostile zip
        assert policy["digest"]["sha256"] == policy_digest(zips[name][0])
        assert "trust" not in policy  # read as data, the default
        assert len(list((run / "traces").iterdir())) == 2
    assert _ran(zips) == []


@pytest.mark.ray
@pytest.mark.parametrize("which", ["inprocess", "ray"])
def test_replay_and_verify_replay_of_the_run_never_run_the_payload(runs, zips, keys, which, capsys):
    run, public = runs[which], str(keys.public_path)
    assert main(["replay", str(run), "0", "--key", public]) == 0
    assert "the replay is bit-identical to the archive" in capsys.readouterr().out
    assert main(["verify", str(run), "--key", public, "--replay", "1"]) == 0
    assert _ran(zips) == []


def test_nightly_never_runs_the_payload(zips, keys, tmp_path):
    checkpoints = tmp_path / "checkpoints"
    checkpoints.mkdir()
    for name in ("ep_info", "obs_space"):
        shutil.copy(zips[name][0], checkpoints / f"{name}.zip")
    argv = ["nightly", str(CAMPAIGN), "--checkpoints", str(checkpoints), "--executor", "inprocess"]
    argv += ["--ledger", str(tmp_path / "ledger.jsonl"), "--out", str(tmp_path / "runs")]
    argv += ["--key", str(keys.private_path), *SMALL]
    assert main(argv) in (0, 1)
    entries = read_ledger(tmp_path / "ledger.jsonl", load_public_key(keys.private_path))
    assert sorted(Path(e.policy).name for e in entries) == ["ep_info.zip", "obs_space.zip"]
    assert _ran(zips) == []


def test_the_pytest_plugin_never_runs_the_payload(zips, pytester: pytest.Pytester):
    (pytester.path / "c.yaml").write_text(
        f"""
schema: 1
name: hostile
policy: {{kind: sb3, algo: PPO, path: "{zips["ep_info"][0]}", deterministic: true}}
scenario: {{backend: pybullet/turtlebot3-nav, params: {{layout: stage2, max_steps: 30}}}}
sampling: {{rollouts: 2, seed: 7}}
specs: {{file: {ROOT / "specs" / "turtlebot3.yaml"}}}
requirements:
  - {{rule: timed_completion, min_satisfaction: 0.1}}
execution: {{workers: 1, rollout_timeout_s: 60, retries: 0}}
"""
    )
    pytester.makepyfile(
        test_cert="""
        def test_certified(rover):
            assert rover.certify("c.yaml").completed == 2
        """
    )
    pytester.runpytest_subprocess("--rover-executor", "inprocess").assert_outcomes(passed=1)
    assert _ran(zips) == []


@pytest.mark.parametrize(
    ("name", "named"),
    [("bare_space", "'observation_space._shape'"), ("weights", "policy.pth")],
)
def test_a_zip_not_understood_without_its_pickles_exits_2_naming_the_field(
    zips, keys, tmp_path, capsys, name, named
):
    path, _ = zips[name]
    argv = ["run", str(CAMPAIGN), "--executor", "inprocess", "--out", str(tmp_path / "run")]
    argv += ["--key", str(keys.private_path), "--set", f"policy.path={path}", *SMALL]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert str(path) in err
    assert named in err
    assert not (tmp_path / "run").exists()
    assert _ran(zips) == []
