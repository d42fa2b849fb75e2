"""``rover-harness experiment turtlebot3-prepost`` on the shipped checkpoints (few rollouts)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from experiments import EXPERIMENTS, paper_key, shipped
from harness.cli import main
from harness.traces import read_traces

pytestmark = [pytest.mark.train, pytest.mark.pybullet]

ROOT = Path(__file__).resolve().parents[2]
PRE, POST = ROOT / "models" / "turtlebot3_pre.zip", ROOT / "models" / "turtlebot3_post.zip"
RULES = ROOT / "specs" / "turtlebot3_paper.yaml"
PAPER = EXPERIMENTS["turtlebot3-prepost"].paper


@pytest.fixture(autouse=True)
def _private_config_home(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Runs without --key use the per-user key: keep it in the test, not in ~/.config."""
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config-home"))


def test_prepost_prints_both_arms_beside_the_paper(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["experiment", "turtlebot3-prepost", "--rollouts", "3", "--seed", "7"]
    argv += ["--out", str(out), "--pre", str(PRE), "--post", str(POST), "--rules", str(RULES)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    summary = json.loads((out / "experiment.json").read_text())
    pre, post = (json.loads((out / f"{a}-metrics.json").read_text()) for a in ("pre", "post"))
    for rid, rule in pre["rules"].items():  # each row: our two measured rates, then the paper's
        paper = PAPER[str(paper_key(rule["name"], PAPER))]
        rates = (pre["rules"][rid]["satisfaction"], post["rules"][rid]["satisfaction"])
        ours = [f"{100 * r:.0f} %" for r in rates]
        cells = ours + [f"{paper[a]['satisfaction']:.0f} %" for a in ("pre", "post")]  # in %
        block = printed.split(f"{rule['name']} ({rid}):", 1)[1]
        row = next(line for line in block.splitlines() if line.startswith("  satisfaction "))
        assert row.split()[1:] == " ".join(cells).split(), row
    assert summary["rollouts"] == 3
    assert summary["arms"]["pre"]["sha256"] != summary["arms"]["post"]["sha256"]
    for arm in ("pre", "post"):
        metrics = json.loads((out / f"{arm}-metrics.json").read_text())
        assert metrics["n_traces"] == 3
        assert sum(summary["arms"][arm]["outcomes"].values()) == 3
        assert summary["arms"][arm]["steps"] >= 3
        run = out / arm  # kept: a signed run with its report
        assert len(list((run / "traces").glob("*.parquet"))) == 3
        assert (run / "report.html").is_file()
        assert json.loads((run / "metrics.json").read_text())["outcomes"]["error"] == 0
        assert (run / "metrics.json").read_bytes() == (out / f"{arm}-metrics.json").read_bytes()
    # both arms ran the same seeds, hence the same goals (the first goal distance is the goal's)
    first = [read_traces(sorted((out / a / "traces").glob("*.parquet"))) for a in ("pre", "post")]
    assert [t.meta["seed"] for t in first[0]] == [t.meta["seed"] for t in first[1]]
    assert [t.signals["goal_dist"][0] for t in first[0]] == [
        t.signals["goal_dist"][0] for t in first[1]
    ]
    assert (out / "compare.html").is_file()
    assert "B − A" in printed
    pub = Path(os.environ["XDG_CONFIG_HOME"]) / "rover-harness" / "rover.pub"
    assert main(["verify", str(out / "pre"), "--key", str(pub)]) == 0
    assert main(["experiment", *argv[1:]]) == 2  # its runs are never overwritten
    assert "already holds a run" in capsys.readouterr().err


def test_paper_rows_are_found_by_rule_name():
    names = ("No Sharp Turns", "Timed Completion", "Don't Linger")
    assert [paper_key(n, PAPER) for n in names] == [
        "sharp",
        "timed",
        "linger",
    ]


def test_bad_rollout_count_is_a_usage_error(capsys):
    assert main(["experiment", "turtlebot3-prepost", "--rollouts", "0"]) == 2
    assert "expected --rollouts >= 1" in capsys.readouterr().err
    assert main(["experiment", "turtlebot3-prepost", "--rollouts", "0", "--json"]) == 2
    captured = capsys.readouterr()
    assert (captured.out, "expected --rollouts >= 1" in captured.err) == ("", True)


def test_the_experiments_default_to_the_shipped_files_wherever_they_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # no specs/ or models/ here
    for exp in EXPERIMENTS.values():
        for path in (exp.rules, exp.pre, exp.post):
            assert shipped(path).is_file(), path
            assert not Path(path).is_file()
