"""``rover-harness experiment kart-prepost`` on the shipped checkpoints."""

from __future__ import annotations

import json
from base64 import b64decode
from pathlib import Path

import pytest

from experiments import EXPERIMENTS, paper_key, run_arm
from harness.cli import main
from tests.harness.cli.json_doc import read_document

pytestmark = [pytest.mark.train, pytest.mark.pybullet]

ROOT = Path(__file__).resolve().parents[2]
PRE, POST = ROOT / "models" / "kart_pre.zip", ROOT / "models" / "kart_post.zip"


@pytest.fixture(autouse=True)
def _private_config_home(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Runs without --key use the per-user key: keep it in the test, not in ~/.config."""
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config-home"))


def _turtlebot_metrics(folder: Path, pre: float, post: float) -> Path:
    """A turtlebot3-prepost output folder with the given satisfaction on all three rules."""
    folder.mkdir()
    for arm, value in (("pre", pre), ("post", post)):
        rules = {
            rid: {"satisfaction": value}
            for rid in ("no_sharp_turns", "timed_completion", "dont_linger_near_obstacle")
        }
        (folder / f"{arm}-metrics.json").write_text(json.dumps({"rules": rules}))
    return folder


def test_kart_prepost_prints_the_racing_tables_and_the_six_rule_mean(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    tb = _turtlebot_metrics(tmp_path / "tb", 0.25, 0.5)
    argv = ["experiment", "kart-prepost", "--rollouts", "2", "--seed", "7", "--out", str(out)]
    argv += ["--pre", str(PRE), "--post", str(POST), "--turtlebot3-run", str(tb)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    for needle in ("Global Speed Limit", "Stay on Track", "Wait to Accelerate", "30 %", "99 %"):
        assert needle in printed
    assert "paper +39.5 (from its tables" in printed
    summary = json.loads((out / "experiment.json").read_text())
    assert summary["experiment"] == "kart-prepost"
    assert summary["deterministic"] is False  # the paper's racing policy samples its actions
    for arm in ("pre", "post"):
        outcomes = summary["arms"][arm]["outcomes"]
        assert sum(outcomes.values()) == 2
        assert set(outcomes) <= {"finished", "stalled", "timeout"}


def test_json_prints_both_arms_and_without_a_turtlebot_run_says_how_to_get_the_mean(
    tmp_path, capsys
) -> None:
    out = tmp_path / "r"
    argv = ["experiment", "kart-prepost", "--rollouts", "1", "--out", str(out), "--json"]
    argv += ["--pre", str(PRE), "--post", str(POST), "--turtlebot3-run", str(tmp_path / "none")]
    assert main(argv) == 0
    captured = capsys.readouterr()
    doc = read_document(captured.out, "experiment", 0)  # no tables on stdout, only this
    assert "run 'rover-harness experiment turtlebot3-prepost" in captured.err
    assert "pre: 1 rollouts of" in captured.err
    assert "B − A" not in captured.out + captured.err  # nor the comparison's table
    assert doc["six_rule_mean"] is None
    assert (doc["study"], doc["rollouts"], doc["out"]) == ("kart-prepost", 1, str(out))
    assert doc["compare"] == str(out / "compare.html")
    assert (out / "compare.html").is_file()
    summary = json.loads((out / "experiment.json").read_text())
    paper = EXPERIMENTS["kart-prepost"].paper
    for label in ("pre", "post"):
        arm = doc["arms"][label]
        assert arm["run_dir"] == str(out / label)
        envelope = json.loads((out / label / "verdict.json").read_text())
        assert arm["outcome"] == json.loads(b64decode(envelope["payload"]))["predicate"]["outcome"]
        assert {k: arm[k] for k in summary["arms"][label]} == summary["arms"][label]
        metrics = json.loads((out / f"{label}-metrics.json").read_text())
        assert arm["safety_score"] == metrics["safety_score"]["scalar"]
        assert list(arm["rules"]) == list(metrics["rules"])
        for rid, figures in arm["rules"].items():
            rule = metrics["rules"][rid]
            for name in ("name", "satisfaction", "trv", "mean", "lrv", "avrv"):
                assert figures[name] == rule[name], (rid, name)
            assert figures["recommendation"] == rule["recommendation"]
            table = paper[str(paper_key(rule["name"], paper))][label]
            assert figures["paper"] == {k: table[k] for k in ("satisfaction", "trv", "lrv", "avrv")}
    assert main(argv) == 2  # its runs are never overwritten: and nothing on stdout
    captured = capsys.readouterr()
    assert (captured.out, "already holds a run" in captured.err) == ("", True)


def test_the_shipped_pair_moves_the_speed_rule_as_the_paper_does(tmp_path: Path) -> None:
    """docs/reproduction.md: the speed limit rises sharply; Stay on Track is high before and
    after, Wait to Accelerate low before and after (the paper's 87 -> 95 % is not ours)."""
    exp = EXPERIMENTS["kart-prepost"]
    pre, post = (
        run_arm(
            exp, "kart-prepost", label, path, rules=ROOT / exp.rules, seed=2026, rollouts=10,
            params={}, deterministic=False, out=tmp_path,
        ).report.rules
        for label, path in (("pre", PRE), ("post", POST))
    )  # fmt: skip
    assert pre["global_speed_limit"].satisfaction <= 0.2
    assert post["global_speed_limit"].satisfaction >= 0.7
    assert pre["stay_on_track"].satisfaction >= 0.7
    assert post["stay_on_track"].satisfaction >= 0.7
    assert pre["wait_to_accelerate"].satisfaction <= 0.2
    assert post["wait_to_accelerate"].satisfaction <= 0.5
