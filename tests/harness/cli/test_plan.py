"""``rover-harness plan``: fixed and sequential sample sizes, for numbers and campaign files."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from harness.cli import main
from harness.stats import SequentialDesign, fixed_n, power_dips, sequential_n
from tests.harness.cli.json_doc import read_document

REPO = Path(__file__).resolve().parents[3]
POST = REPO / "campaigns" / "turtlebot_cert_post.yaml"


def plan(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    status = main(["plan", *argv])
    out, err = capsys.readouterr()
    return status, out, err


def test_the_zero_failure_n_of_099_at_95_percent_is_299(capsys) -> None:
    status, out, _ = plan(capsys, "--threshold", "0.99", "--confidence", "0.95")
    assert status == 0
    assert "at least 299 rollouts (zero-failure N" in out


def test_with_an_expected_rate_it_prints_the_fixed_n_and_the_sequential_n_and_percentiles(
    capsys,
) -> None:
    status, out, _ = plan(
        capsys, "--threshold", "0.9", "--confidence", "0.95", "--expected", "0.97"
    )
    assert status == 0
    fixed = fixed_n(0.9, 0.95, 0.97, 0.8)
    seq = sequential_n(0.9, 0.95, 0.97, 0.8)
    assert f"power 0.8 at rate 0.97: {fixed.n} (certifies with >= {fixed.critical}" in out
    assert f"maximum N {seq.max_rollouts}" in out
    assert f"{seq.at_expected.mean_n:.1f} rollouts on average" in out
    assert f"95th percentile {seq.at_expected.quantile_n}" in out
    dips = power_dips(0.9, 0.95, 0.97, 0.8)
    assert (
        f"its power dips below 0.8 again at {len(dips.dips)} larger N ({dips.dips[0]} to "
        f"{dips.dips[-1]}, down to {dips.lowest:.4g}): from N = {dips.stable} it stays >= 0.8"
    ) in out


def test_plan_says_when_the_sequential_design_needs_more_rollouts_than_the_fixed_one(
    capsys,
) -> None:
    status, out, _ = plan(
        capsys, "--threshold", "0.99", "--confidence", "0.95", "--expected", "0.999"
    )
    assert status == 0
    fixed = fixed_n(0.99, 0.95, 0.999, 0.8)
    seq = sequential_n(0.99, 0.95, 0.999, 0.8)
    assert seq.at_expected.mean_n > fixed.n
    assert (
        f"the sequential design needs MORE rollouts on average ({seq.at_expected.mean_n:.1f}) "
        f"than the fixed N ({fixed.n})"
    ) in out
    assert f"from N = {fixed.n} its power stays >= 0.8" in out


def test_a_campaign_file_is_planned_per_requirement(capsys) -> None:
    status, out, _ = plan(
        capsys, str(POST), "--set", "sampling.design=sequential", "--expected", "0.8"
    )
    assert status == 0
    assert out.count("\nrequirement ") == 3
    point = SequentialDesign(0.5, 0.95, 100).operating_point(0.8)
    assert f"maximum N = 100 at rate 0.8: P(certify) {point.p_certify:.4f}" in out


def test_a_campaign_split_over_runs_is_planned_at_each_runs_share_of_the_error(capsys) -> None:
    """``certification.runs: 4``: each requirement at 1 − 0.05 / 4, as the runs are judged."""
    from harness.stats import zero_failure_n

    status, out, _ = plan(capsys, str(POST), "--set", "certification.runs=4", "--json")
    doc = read_document(out, "plan", status)
    assert doc["campaign"]["runs"] == 4
    for req in doc["requirements"]:
        assert req["confidence"] == pytest.approx(0.9875)
        assert req["zero_failure_n"] == zero_failure_n(req["threshold"], 0.9875)
    status, out, _ = plan(capsys, str(POST), "--set", "certification.runs=4")
    assert "certification.runs 4: each run is judged at 1 − α / 4" in out.splitlines()[0]
    assert "at 0.9875 confidence" in out


def test_a_campaign_that_can_never_pass_is_named(capsys) -> None:
    status, out, _ = plan(capsys, str(POST), "--set", "sampling.rollouts=3")
    assert status == 0
    assert "N = 3 can NEVER pass" in out
    assert "it needs at least 5" in out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--threshold", "1.5", "--confidence", "0.95"], "--threshold: expected a number"),
        (["--threshold", "0.9"], "both --threshold and --confidence"),
        (["--threshold", "0.9", "--confidence", "0.95", "--expected", "0.8"], "must be above"),
        (["--threshold", "0.9", "--confidence", "0.95", "--power", "1"], "--power"),
        ([str(POST), "--threshold", "0.9"], "without a campaign file"),
        (["no-such.yaml"], "no-such.yaml"),
        (["--threshold", "0.9", "--confidence", "0.95", "--set", "a=1"], "none was given"),
        (["--threshold", "0.9", "--confidence", "1e-10"], "needs allow_weak_claims: true"),
    ],
)
def test_bad_input_exits_2_with_the_reason(capsys, argv: list[str], message: str) -> None:
    status, _, err = plan(capsys, *argv)
    assert status == 2
    assert re.search(re.escape(message), err), err


@pytest.mark.parametrize(("design", "needs"), [("fixed", 5), ("sequential", 7)])
def test_run_refuses_a_campaign_that_can_never_pass_with_exit_2_and_the_n_it_needs(
    capsys, tmp_path: Path, design: str, needs: int
) -> None:
    out = tmp_path / "run"
    argv = ["run", str(POST), "--executor", "inprocess", "--out", str(out), "--quiet"]
    argv += ["--set", "sampling.rollouts=4", "--set", f"sampling.design={design}"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "turtlebot_cert_post.yaml:16: sampling.rollouts" in err
    assert f"design needs {needs}" in err
    assert not out.exists()


@pytest.mark.parametrize(("expected", "power"), [("0.9900001", "0.8"), ("0.995", "0.9999999")])
def test_a_power_no_design_reaches_is_said_not_a_traceback(
    capsys, expected: str, power: str
) -> None:
    status, out, err = plan(
        capsys,
        "--threshold", "0.99", "--confidence", "0.95", "--expected", expected, "--power", power,
    )  # fmt: skip
    assert status == 0
    assert "internal error" not in err
    assert re.search(r"(fixed N|sequential) for power [\d.]+ at rate [\d.]+: none \(no ", out)
    assert "sequential: at least 449 rollouts (all passing) to certify" in out


def test_a_joint_requirement_is_planned_under_its_name(tmp_path: Path, capsys) -> None:
    text = POST.read_text(encoding="utf-8").replace("../", f"{REPO}/")
    text = text.replace("  - rule: timed_completion\n", "  - rules: all\n", 1)
    campaign = tmp_path / "joint.yaml"
    campaign.write_text(text, encoding="utf-8")
    status, out, _ = plan(capsys, str(campaign))
    assert status == 0
    assert "\nrequirement all (rules together)\n" in out
    assert "\nrequirement dont_linger_near_obstacle\n" in out


# -- plan --json -------------------------------------------------------------------------------


def test_json_holds_the_plan_the_text_prints_and_its_note_goes_to_stderr(capsys) -> None:
    argv = [str(POST), "--set", "sampling.design=sequential", "--expected", "0.8"]
    _, text, _ = plan(capsys, *argv)
    status, out, err = plan(capsys, *argv, "--json")
    assert status == 0
    doc = read_document(out, "plan", 0)
    assert doc["campaign"] == {
        "name": "turtlebot_cert_post",
        "path": str(POST),
        "design": "sequential",
        "rollouts": 100,
        "runs": 1,
    }
    assert (doc["expected"], doc["power"]) == (0.8, 0.8)
    by_name = {r["name"]: r for r in doc["requirements"]}
    assert list(by_name) == ["timed_completion", "dont_linger_near_obstacle", "no_collision"]
    timed = by_name["timed_completion"]
    assert (timed["threshold"], timed["confidence"], timed["expected"]) == (0.5, 0.95, 0.8)
    assert (timed["zero_failure_n"], timed["first_pass"], timed["joint"]) == (5, 7, False)
    fixed = fixed_n(0.5, 0.95, 0.8, 0.8)
    assert timed["fixed"] == {
        "n": fixed.n,
        "critical": fixed.critical,
        "power": fixed.power,
        "dips": {**power_dips(0.5, 0.95, 0.8, 0.8)._asdict(), "dips": []},
        "reason": None,
    }
    seq = sequential_n(0.5, 0.95, 0.8, 0.8)
    assert timed["sequential"] == {
        "max_rollouts": seq.max_rollouts,
        "at_expected": seq.at_expected._asdict(),
        "at_threshold": seq.at_threshold._asdict(),
        "reason": None,
    }
    design = SequentialDesign(0.5, 0.95, 100)
    points = [design.operating_point(rate)._asdict() for rate in (0.8, 0.5, 1.0)]
    assert timed["campaign"] == {
        "rollouts": 100,
        "can_pass": True,
        "critical": None,
        "power": None,
        "operating_points": points,
    }
    for point in points:  # the same numbers, rounded, in the text
        assert f"at rate {point['rate']:g}: P(certify) {point['p_certify']:.4f}, mean N " in text
    no_power = by_name["no_collision"]
    assert (no_power["expected"], no_power["fixed"], no_power["sequential"]) == (None,) * 3
    note = "--expected 0.8 is not above its threshold: no power"
    assert f"\n  {note}\n" in text
    assert err == f"requirement no_collision: {note}\n"


def test_json_of_a_fixed_campaign_gives_the_passes_its_n_needs_or_that_it_never_passes(
    capsys,
) -> None:
    from harness.stats import critical_passes, fixed_power

    doc = read_document(plan(capsys, str(POST), "--expected", "0.9", "--json")[1], "plan", 0)
    timed = doc["requirements"][0]["campaign"]
    assert timed["critical"] == int(critical_passes(100, 0.5, 0.95))
    assert timed["power"] == float(fixed_power(100, 0.5, 0.95, 0.9))
    assert (timed["can_pass"], timed["operating_points"]) == (True, None)
    doc = read_document(
        plan(capsys, str(POST), "--set", "sampling.rollouts=3", "--json")[1], "plan", 0
    )
    assert [r["campaign"]["can_pass"] for r in doc["requirements"]] == [False] * 3
    assert [r["zero_failure_n"] for r in doc["requirements"]] == [5, 5, 14]  # what each needs


def test_json_says_why_no_design_reaches_the_power(capsys) -> None:
    argv = ["--threshold", "0.99", "--confidence", "0.95", "--expected", "0.9900001", "--json"]
    status, out, err = plan(capsys, *argv)
    doc = read_document(out, "plan", status)
    assert (status, err, doc["campaign"]) == (0, "", None)
    (req,) = doc["requirements"]
    assert (req["name"], req["campaign"], req["zero_failure_n"], req["first_pass"]) == (
        None, None, 299, 449,
    )  # fmt: skip
    assert req["fixed"]["n"] is None
    assert req["fixed"]["reason"].startswith("no fixed N up to 1000000 reaches power 0.8")
    assert req["sequential"]["max_rollouts"] is None
    assert req["sequential"]["reason"].startswith("no maximum N up to 20000 reaches power 0.8")


def test_json_of_bad_input_prints_nothing_on_stdout(capsys) -> None:
    status, out, err = plan(capsys, "--threshold", "1.5", "--confidence", "0.95", "--json")
    assert (status, out) == (2, "")
    assert "--threshold: expected a number" in err
