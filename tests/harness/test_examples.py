"""The shipped campaigns, rule files and checkpoints work from an installed wheel, by name."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from harness.errors import CampaignError
from harness.examples import campaign_path, copy_examples, shipped_campaign, shipped_campaigns

ROOT = Path(__file__).resolve().parents[2]


def test_every_campaign_of_the_checkout_is_shipped() -> None:
    assert set(shipped_campaigns()) == {p.stem for p in (ROOT / "campaigns").glob("*.yaml")}


def test_a_bare_name_is_a_shipped_campaign_and_a_path_stays_a_path(tmp_path: Path) -> None:
    assert campaign_path("turtlebot_cert") == shipped_campaign("turtlebot_cert.yaml")
    assert campaign_path(tmp_path / "x.yaml") == tmp_path / "x.yaml"  # missing: the loader says so
    with pytest.raises(
        CampaignError, match=r"no shipped campaign of that name; shipped: .*\bturtlebot_cert\b"
    ):
        campaign_path("turtlebot_certt")


def test_copied_examples_keep_their_relative_references(tmp_path: Path) -> None:
    from harness.campaign import load_campaign

    written = copy_examples(tmp_path)
    assert {p.parent.name for p in written} >= {"campaigns", "specs", "models"}
    campaign = load_campaign(tmp_path / "campaigns" / "turtlebot_cert.yaml")
    assert campaign.policy.path is not None
    assert Path(campaign.policy.path).is_file()
    assert tmp_path in Path(campaign.policy.path).parents
    with pytest.raises(CampaignError, match="pass --force"):
        copy_examples(tmp_path)
    assert copy_examples(tmp_path, force=True) == written


@pytest.mark.slow
@pytest.mark.pybullet
def test_a_wheel_runs_a_shipped_campaign_by_name_outside_the_checkout(tmp_path: Path) -> None:
    wheels = tmp_path / "wheels"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
         "-w", str(wheels), str(ROOT)],
        check=True, capture_output=True, timeout=300,
    )  # fmt: skip
    (wheel,) = wheels.glob("rover_harness-*.whl")
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as zf:
        names = zf.namelist()
        zf.extractall(site)
    for shipped in ("campaigns/turtlebot_cert.yaml", "specs/turtlebot3.yaml",
                    "models/turtlebot3_pre.zip"):  # fmt: skip
        assert f"harness/examples/{shipped}" in names
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": str(site), "XDG_CONFIG_HOME": str(tmp_path / "cfg")}
    run = [sys.executable, "-P", "-m", "harness", "run", "turtlebot_cert",
           "--executor", "inprocess",
           "--set", "sampling.rollouts=2", "--set", "scenario.params.max_steps=30",
           # two rollouts can demonstrate at most 0.22 at 95 % (`run` refuses more)
           "--set", "requirements[0].threshold=0.2",
           "--set", "requirements[1].threshold=0.2",
           "--set", "requirements[2].threshold=0.2",
           "--out", "r", "--json"]  # fmt: skip
    done = subprocess.run(run, cwd=elsewhere, env=env, capture_output=True, text=True, timeout=300)
    result = json.loads(done.stdout)
    assert done.returncode == result["exit_status"], done.stderr
    assert result["planned"] == result["completed"] == 2
    assert (elsewhere / "r" / "verdict.json").is_file()
    where = subprocess.run(
        [sys.executable, "-c", "import harness.examples as e; print(e.examples_root())"],
        cwd=elsewhere, env=env, capture_output=True, text=True, check=True, timeout=60,
    )  # fmt: skip
    assert Path(where.stdout.strip()) == site / "harness" / "examples"  # the wheel's, not ours


# -- examples --json ---------------------------------------------------------------------------


def test_examples_list_json_names_every_shipped_campaign(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from harness.cli import main
    from harness.examples import examples_root
    from tests.harness.cli.json_doc import read_document

    assert main(["examples", "--list", "--json"]) == 0
    out, err = capsys.readouterr()
    doc = read_document(out, "examples", 0)
    assert err == ""
    assert (doc["source"], doc["dest"], doc["copied"]) == (str(examples_root()), None, None)
    shipped = [{"name": n, "path": str(p)} for n, p in shipped_campaigns().items()]
    assert doc["campaigns"] == shipped
    assert all(Path(c["path"]).is_file() for c in doc["campaigns"])


def test_examples_json_lists_the_files_it_copied_and_the_campaigns_to_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from harness.cli import main
    from tests.harness.cli.json_doc import read_document

    dest = tmp_path / "ex"
    assert main(["examples", str(dest), "--json"]) == 0
    out, err = capsys.readouterr()
    doc = read_document(out, "examples", 0)
    assert err == ""
    assert doc["dest"] == str(dest)
    on_disk = sorted(str(p) for p in dest.rglob("*") if p.is_file())
    assert sorted(doc["copied"]) == on_disk
    names = [c["name"] for c in doc["campaigns"]]
    assert names == list(shipped_campaigns())
    for c in doc["campaigns"]:
        assert c["path"] == str(dest / "campaigns" / f"{c['name']}.yaml")
        assert c["path"] in doc["copied"]
    assert main(["examples", str(dest), "--json"]) == 2  # already there, without --force
    out, err = capsys.readouterr()
    assert (out, "pass --force" in err) == ("", True)
    assert main(["examples", "--json"]) == 2  # no folder and no --list
    assert capsys.readouterr().out == ""
