"""The report without a browser: decimation, what `run` leaves, `report` and `compare` as
commands (and as a hostile user would call them), verify beside a report."""

from __future__ import annotations

import itertools
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from harness.cli import main
from harness.report._decimate import decimate
from tests.harness.cli.json_doc import read_document
from tests.harness.report.conftest import read_json, statement


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.booleans(), min_size=2, max_size=3000),
    st.integers(min_value=2, max_value=200),
)
def test_decimation_keeps_every_violating_segment(flags: list[bool], max_points: int) -> None:
    mask = np.array(flags)
    keep = decimate(len(mask), [mask], max_points)
    assert keep[0] == 0
    assert keep[-1] == len(mask) - 1
    assert np.all(np.diff(keep) > 0)
    # Each decimated segment takes its first point's flag; redrawn at full resolution it
    # covers exactly the violating samples (segment j joins samples j and j+1).
    drawn = np.zeros(len(mask), dtype=bool)
    for a, b in itertools.pairwise(keep):
        drawn[a:b] = mask[a]
    drawn[-1] = mask[-1]
    assert np.array_equal(drawn[:-1], mask[:-1])


def test_decimation_thins_long_clean_paths() -> None:
    assert len(decimate(800, [np.zeros(800, dtype=bool)], 100)) <= 101


@pytest.mark.pybullet
def test_run_writes_the_report_lists_it_unsigned_and_verify_ignores_it(
    edge_run: Path, key: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert (edge_run / "report.html").stat().st_size > 10_000
    assert read_json(edge_run / "manifest.json")["unsigned"] == ["report.html"]
    assert "wrote report.html" in (edge_run / "run.log").read_text()
    pub = str(key.with_suffix(".pub"))
    assert main(["verify", str(edge_run), "--key", pub]) == 0
    copy = edge_run.parent / "tampered"
    shutil.copytree(edge_run, copy)
    (copy / "report.html").write_text("<html>anything</html>")
    assert main(["verify", str(copy), "--key", pub]) == 0  # a view, not evidence
    metrics = json.loads((copy / "metrics.json").read_text())
    metrics["outcomes"]["goal"] += 1
    (copy / "metrics.json").write_text(json.dumps(metrics, indent=2, sort_keys=True) + "\n")
    assert main(["verify", str(copy), "--key", pub]) == 1  # outcome counts are signed
    capsys.readouterr()


@pytest.mark.pybullet
def test_report_rebuilds_the_page_from_the_archive_alone(
    edge_run: Path, tmp_path: Path, key: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    copy = tmp_path / "copy"
    shutil.copytree(edge_run, copy)
    (copy / "report.html").unlink()
    pub = str(key.with_suffix(".pub"))
    assert main(["report", str(copy), "--key", pub]) == 0
    rebuilt = (copy / "report.html").read_text()
    assert rebuilt == (edge_run / "report.html").read_text().replace(str(edge_run), str(copy))
    assert "wrote" in capsys.readouterr().out


@pytest.mark.pybullet
def test_a_report_that_cannot_be_written_does_not_fail_the_run(
    tmp_path: Path, key: Path, caplog: pytest.LogCaptureFixture
) -> None:
    from harness.campaign import load_campaign
    from harness.certification import run_campaign
    from harness.execution import InProcessExecutor
    from tests.harness.execution.conftest import write_campaign

    out = tmp_path / "run"

    class InTheWay:
        """Puts a folder where the page goes once the run folder exists (a fresh --out must
        be empty, so it cannot be there before)."""

        def start(self, **_: object) -> None:
            (out / "report.html").mkdir()

        def update(self, *_: object) -> None: ...

        def stop(self) -> None: ...

    campaign = load_campaign(write_campaign(tmp_path, rollouts=2))
    result = run_campaign(
        campaign, executor=InProcessExecutor(), out_dir=out, key=key, progress=InTheWay()
    )
    assert result.completed == 2
    assert (out / "verdict.json").is_file()
    assert "report.html not written" in (out / "run.log").read_text()
    assert "report.html not written" in caplog.text  # and on the terminal


@pytest.mark.pybullet
def test_run_says_on_the_terminal_that_the_report_was_not_written(
    tmp_path: Path, key: Path
) -> None:
    import subprocess
    import sys

    from tests.harness.execution.conftest import wait_until, write_campaign

    campaign = write_campaign(tmp_path, policy="slow_seek_goal", min_satisfaction=0.05, rollouts=2)
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "harness", "run", str(campaign), "--executor", "inprocess"]
    cmd += ["--out", str(out), "--key", str(key), "--quiet"]
    root = Path(__file__).resolve().parents[3]
    # a folder in the way of the page, put there once the run folder exists (a fresh --out is
    # empty); the rollouts (5 ms a step) and the signing take far longer than that
    with subprocess.Popen(cmd, cwd=root, stdout=subprocess.PIPE, stderr=subprocess.PIPE) as p:
        wait_until(lambda: (out / "campaign.json").is_file(), "the run folder")
        (out / "report.html").mkdir()
        _, err = p.communicate(timeout=300)
    stderr = err.decode()
    assert p.returncode == 0, stderr  # the outcome (certified), not the page
    assert "report.html not written" in stderr
    assert "rover-harness report" in stderr
    assert (out / "verdict.json").is_file()


def test_report_refuses_what_is_not_a_run_directory(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["report", str(tmp_path / "missing")]) == 2
    assert "no such run directory" in capsys.readouterr().err
    assert main(["report", str(tmp_path)]) == 2
    assert "verdict.json: missing" in capsys.readouterr().err
    (tmp_path / "verdict.json").write_text("{not json")
    assert main(["report", str(tmp_path)]) == 2
    assert "verdict.json: invalid JSON at line 1" in capsys.readouterr().err


@pytest.mark.pybullet
def test_report_into_a_read_only_folder_says_so(
    edge_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import os

    if os.geteuid() == 0:
        target = Path("/proc/rover-report.html")  # not writable even for root
    else:
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o500)
        target = ro / "report.html"
    assert main(["report", str(edge_run), "--out", str(target)]) == 2
    assert "cannot write the report" in capsys.readouterr().err


@pytest.mark.pybullet
def test_compare_refuses_different_rule_files_and_says_what_differs(
    edge_run: Path,
    pair_runs: tuple[Path, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    a, _ = pair_runs
    page = tmp_path / "c.html"
    assert main(["compare", str(a), str(edge_run), "--out", str(page)]) == 2
    err = capsys.readouterr().err
    assert "different rule files" in err
    assert "only in B: never_fires, past_end_always, past_end_eventually" in err
    assert not page.exists()
    argv = ["compare", str(a), str(edge_run), "--out", str(page), "--allow-different-rules"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "rule files differ: only in B" in out
    assert "never_fires" not in page.read_text().split('id="change"')[1].split("</table>")[0]


@pytest.mark.pybullet
def test_compare_prints_the_change_per_rule_and_metric(
    pair_runs: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a, b = pair_runs
    assert main(["compare", str(a), str(b), "--out", str(tmp_path / "c.html")]) == 0
    out = capsys.readouterr().out
    ma, mb = read_json(a / "metrics.json"), read_json(b / "metrics.json")
    for rid in ma["rules"]:
        assert rid in out
    sat = mb["rules"]["dont_linger_near_obstacle"]["satisfaction"]
    sat -= ma["rules"]["dont_linger_near_obstacle"]["satisfaction"]
    assert f"{100 * sat:+.1f} pp" in out


def test_every_template_file_ships_as_package_data() -> None:
    import fnmatch
    import tomllib

    root = Path(__file__).resolve().parents[3]
    globs = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"][
        "package-data"
    ]["harness.report"]
    for f in (root / "harness" / "report" / "templates").iterdir():
        assert any(fnmatch.fnmatch(f"templates/{f.name}", g) for g in globs), f.name


@pytest.mark.pybullet
def test_report_never_replaces_a_device_or_a_folder(
    edge_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import stat

    targets = [tmp_path]
    if Path("/dev/full").exists() and stat.S_ISCHR(Path("/dev/full").stat().st_mode):
        targets.append(Path("/dev/full"))
    for target in targets:
        assert main(["report", str(edge_run), "--out", str(target)]) == 2
        assert "exists and is not a regular file" in capsys.readouterr().err
    assert tmp_path.is_dir()
    if len(targets) == 2:
        assert stat.S_ISCHR(Path("/dev/full").stat().st_mode)


@pytest.mark.pybullet
def test_a_run_folders_page_is_never_written_through_a_symlink(
    edge_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A run folder from elsewhere may hold report.html -> any file: refused, the file kept;
    a --out the user names that is a symlink is written through."""
    run = tmp_path / "run"
    shutil.copytree(edge_run, run)
    elsewhere = tmp_path / "elsewhere.txt"
    elsewhere.write_text("not a page\n")
    (run / "report.html").unlink(missing_ok=True)
    (run / "report.html").symlink_to(elsewhere)
    assert main(["report", str(run)]) == 2
    err = capsys.readouterr().err
    assert "report.html: cannot write the report: it is a symlink" in err
    assert str(elsewhere) in err
    assert elsewhere.read_text() == "not a page\n"
    assert (run / "report.html").is_symlink()
    link = tmp_path / "latest.html"
    link.symlink_to(elsewhere)
    assert main(["report", str(run), "--out", str(link)]) == 0
    assert link.is_symlink()
    assert "<!DOCTYPE html>" in elsewhere.read_text()


@pytest.mark.pybullet
def test_the_same_run_gives_the_same_page_bytes(
    pair_runs: tuple[Path, Path], tmp_path: Path
) -> None:
    import subprocess
    import sys

    pages = []
    for name in ("one.html", "two.html"):
        out = tmp_path / name
        cmd = [sys.executable, "-m", "harness", "report", str(pair_runs[0]), "--out", str(out)]
        subprocess.run(cmd, check=True, capture_output=True)
        pages.append(out.read_bytes())
    assert pages[0] == pages[1]
    assert len(pages[0]) > 10_000
    assert b"http://" not in pages[0].replace(b"http://www.w3.org/", b"")  # nothing to fetch


def test_a_joint_requirement_decides_its_rules_and_links_the_rollouts_violating_either() -> None:
    """A rule only in ``rules: [a, b]`` is required with the joint row (never "informative"),
    and the joint requirement's counterexamples are the rollouts violating a or b, worst
    (lowest robustness over a and b) first."""
    from types import SimpleNamespace

    from harness.report._load import RolloutView
    from harness.report._page import counterexamples, requirement_rows, role_label, rules_of

    rho = [{"a": 1.0, "b": 1.0}, {"a": -0.2, "b": 0.5}, {"a": 0.3, "b": -0.7}, {"a": 1, "b": 1}]
    rollouts = [
        RolloutView(i, 100 + i, f"rollout-{i:05d}", "goal", 10, {}, rho=r,
                    satisfied={k: v > 0 for k, v in r.items()})
        for i, r in enumerate(rho)
    ]  # fmt: skip
    joint = {"rule": "a & b", "rules": ["a", "b"], "threshold": 0.9, "confidence": 0.95}
    own_c = {"rule": "c", "threshold": 0.8, "confidence": 0.95}
    every = {"rule": "all", "rules": "all", "threshold": 0.5, "confidence": 0.95}
    run = SimpleNamespace(
        ruleset=SimpleNamespace(ids=("a", "b", "c", "d")),
        predicate={"requirements": [joint, own_c, every]},
        complete=rollouts,
        policy_failed=[],
        path=Path("runs/x"),
    )
    rows = requirement_rows(run)  # type: ignore[arg-type]
    assert rows == {"a": joint, "b": joint, "c": own_c, "d": every}
    assert role_label(rows["a"]) == "required jointly as a & b (θ 0.9, 95 %)"
    assert role_label(rows["c"]) == "required (θ 0.8, 95 %)"
    assert rules_of(run, every) == ("a", "b", "c", "d")  # type: ignore[arg-type]
    listed = counterexamples(run, rules_of(run, joint))  # type: ignore[arg-type]
    assert [(c["rollout"].index, c["rho"]) for c in listed] == [(2, -0.7), (1, -0.2)]
    assert listed[0]["replay"] == "rover-harness replay runs/x 2"


# -- report --json and compare --json ------------------------------------------------------------


@pytest.mark.pybullet
def test_report_json_gives_the_page_its_size_and_the_signature(
    edge_run: Path, tmp_path: Path, key: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    page = tmp_path / "page.html"
    pub = str(key.with_suffix(".pub"))
    assert main(["report", str(edge_run), "--out", str(page), "--key", pub, "--json"]) == 0
    out, err = capsys.readouterr()
    doc = read_document(out, "report", 0)
    assert err == ""
    assert (doc["page"], doc["bytes"]) == (str(page), page.stat().st_size)
    assert doc["signature"]["status"] == "verified"
    assert "DSSE signature" in doc["signature"]["detail"]


def test_report_json_of_what_is_not_a_run_directory_prints_nothing_on_stdout(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["report", str(tmp_path / "missing"), "--json"]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert "no such run directory" in err


@pytest.mark.pybullet
def test_compare_json_holds_the_change_per_rule_and_the_paired_test(
    pair_runs: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from harness.report import exact_mcnemar
    from harness.report._compare import METRICS

    a, b = pair_runs
    page = tmp_path / "c.html"
    assert main(["compare", str(a), str(b), "--out", str(page), "--json"]) == 0
    out, err = capsys.readouterr()
    doc = read_document(out, "compare", 0)
    assert err == ""
    assert doc["page"] == str(page)
    assert page.stat().st_size > 10_000
    ma, mb = read_json(a / "metrics.json"), read_json(b / "metrics.json")
    assert (doc["a"]["path"], doc["b"]["path"]) == (str(a), str(b))
    assert doc["a"]["outcome"] == statement(a)["outcome"]
    assert doc["a"]["completed"] == sum(ma["outcomes"].values())
    assert doc["differences"] == []
    assert doc["pairing"]["paired"] is True
    assert sorted(r["rule"] for r in doc["rules"]) == sorted(ma["rules"])
    undefined = 0
    for row in doc["rules"]:
        for metric, cell in row["metrics"].items():  # the values of metrics.json, null as null
            was, now = ma["rules"][row["rule"]][metric], mb["rules"][row["rule"]][metric]
            delta = None if was is None or now is None else now - was
            assert (cell["a"], cell["b"], cell["delta"]) == (was, now, delta)
            undefined += cell["delta"] is None
        test = row["paired_test"]
        assert test["pairs"] == doc["a"]["completed"]
        assert test["p"] == exact_mcnemar(test["a_only"], test["b_only"])
    assert undefined  # an AVRV with no violation, at least
    assert list(doc["rules"][0]["metrics"]) == [key for key, _, _ in METRICS]
    required = {r["rule"]: r for r in statement(b)["requirements"] if "rule" in r}
    for row in doc["rules"]:
        want = required.get(row["rule"])
        got = row["requirement_b"]
        same = None if want is None else {k: want[k] for k in ("threshold", "confidence", "status")}
        assert got == (None if same is None else {**same, "joint": None})  # each rule alone


@pytest.mark.pybullet
def test_compare_json_of_different_rule_files_prints_nothing_on_stdout(
    edge_run: Path, pair_runs: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    page = tmp_path / "c.html"
    argv = ["compare", str(pair_runs[0]), str(edge_run), "--out", str(page), "--json"]
    assert main(argv) == 2
    out, err = capsys.readouterr()
    assert (out, page.exists()) == ("", False)
    assert "different rule files" in err
    assert main([*argv, "--allow-different-rules"]) == 0
    doc = read_document(capsys.readouterr().out, "compare", 0)
    assert any(d.startswith("only in B: never_fires") for d in doc["differences"])
    assert "never_fires" not in [r["rule"] for r in doc["rules"]]


@pytest.mark.pybullet
def test_compare_json_of_a_run_folder_holding_nan_and_infinity_gives_null(
    pair_runs: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A run folder from elsewhere is read unverified: NaN or Infinity in its metrics.json or
    its statement is null in the document, not an internal error."""
    import base64

    a, b = pair_runs
    rule = "dont_linger_near_obstacle"  # the campaign's requirement
    hostile = tmp_path / "hostile"
    shutil.copytree(b, hostile)
    metrics = read_json(hostile / "metrics.json")
    metrics["rules"][rule]["mean"] = float("nan")
    metrics["rules"][rule]["trv"] = float("inf")
    (hostile / "metrics.json").write_text(json.dumps(metrics))
    envelope = read_json(hostile / "verdict.json")
    st = json.loads(base64.b64decode(envelope["payload"]))
    row = next(r for r in st["predicate"]["requirements"] if r.get("rule") == rule)
    row["threshold"] = float("nan")
    envelope["payload"] = base64.b64encode(json.dumps(st).encode()).decode()
    (hostile / "verdict.json").write_text(json.dumps(envelope))
    argv = ["compare", str(a), str(hostile), "--out", str(tmp_path / "c.html"), "--json"]
    assert main(argv) == 0
    doc = read_document(capsys.readouterr().out, "compare", 0)
    row_doc = next(r for r in doc["rules"] if r["rule"] == rule)
    assert (row_doc["metrics"]["mean"]["b"], row_doc["metrics"]["mean"]["delta"]) == (None, None)
    assert row_doc["metrics"]["trv"]["b"] is None
    assert row_doc["metrics"]["mean"]["a"] == read_json(a / "metrics.json")["rules"][rule]["mean"]
    assert row_doc["requirement_b"]["threshold"] is None
