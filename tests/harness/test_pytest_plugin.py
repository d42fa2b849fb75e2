"""The pytest plugin, exercised through pytester on the real metrics and execution engine."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

pytest_plugins = ["pytester"]

ROOT = Path(__file__).resolve().parents[2]
RULES = ROOT / "specs" / "turtlebot3.yaml"
TRACES = sorted((ROOT / "examples" / "traces" / "turtlebot3").glob("*.csv"))

STRAIGHT = """
import numpy as np

def act(obs):
    return np.full(len(obs), 2, dtype=np.int64)  # action 2: no turn

CALLS = [0]

def explode(obs):
    # past the pre-flight's two calls (which a policy failing on the scenario's first
    # observation does not pass), every call of its process raises
    CALLS[0] += 1
    if CALLS[0] > 2:
        raise RuntimeError("policy exploded")
    return act(obs)
"""


def _campaign(name: str = "plugin-smoke", target: str = "straight:act", extra: str = "") -> str:
    return f"""
schema: 1
name: {name}
policy: {{kind: callable, target: "{target}", trust: code}}
scenario: {{backend: pybullet/turtlebot3-nav, params: {{layout: empty, max_steps: 40}}}}
sampling: {{rollouts: 3, seed: 7}}
specs: {{file: {RULES}}}
requirements:
  - {{rule: no_sharp_turns, min_satisfaction: 0.1}}
  - {{rule: timed_completion, min_satisfaction: 0.9}}
execution: {{workers: 1, rollout_timeout_s: 60, retries: 0}}
{extra}"""


def _expected(rule_id: str) -> tuple[int, int]:
    from harness.metrics import compute_metrics, evaluate
    from harness.rules import load_rules
    from harness.traces import read_traces

    ruleset = load_rules(RULES)
    rm = compute_metrics(ruleset, evaluate(ruleset, read_traces(TRACES))).rules[rule_id]
    return rm.satisfied, rm.n


def test_assert_satisfaction_passes_and_fails_with_the_counts(pytester: pytest.Pytester) -> None:
    k, n = _expected("dont_linger_near_obstacle")
    assert n > 0
    pytester.makepyfile(
        test_claims=f"""
        TRACES = {[str(p) for p in TRACES]!r}

        def test_point_claim_holds(rover):
            report = rover.evaluate({str(RULES)!r}, TRACES)
            rover.assert_satisfaction(
                report, "dont_linger_near_obstacle", at_least={k / n!r}, bound="point"
            )

        def test_statistical_claim_is_stricter(rover):
            report = rover.evaluate({str(RULES)!r}, TRACES)
            # the observed rate itself is never reached by the lower confidence bound
            rover.assert_satisfaction(report, "dont_linger_near_obstacle", at_least={k / n!r})
        """
    )
    result = pytester.runpytest_subprocess("-p", "no:randomly")
    result.assert_outcomes(passed=1, failed=1)
    result.stdout.fnmatch_lines(
        [
            f"*rule 'dont_linger_near_obstacle'*satisfied in {k}/{n} traces*"
            "lower confidence bound*",
            "*rover-harness satisfaction claims*",
            f"PASS dont_linger_near_obstacle: {k}/{n}*point*",
            f"FAIL dont_linger_near_obstacle: {k}/{n}*lower95%*",
        ]
    )
    # plugin frames are hidden from the failure's traceback
    assert "_pytest_session.py" not in result.stdout.str()


def test_rover_unsandboxed_runs_the_code_policy_without_its_sandbox_and_says_so(
    pytester: pytest.Pytester,
) -> None:
    pytester.makepyfile(straight=STRAIGHT)
    (pytester.path / "c.yaml").write_text(_campaign())
    pytester.makepyfile(
        test_it="""
        from harness.verdict import read_unverified

        def test_it(rover):
            result = rover.certify("c.yaml")
            policy = read_unverified(result.verdict_path).predicate.policy
            print(f"trust {policy.trust.value} sandboxed {policy.sandboxed}")
        """
    )
    for flags, sandboxed in (((), True), (("--rover-unsandboxed",), False)):
        result = pytester.runpytest_subprocess("-s", "--rover-executor=inprocess", *flags)
        result.assert_outcomes(passed=1)
        result.stdout.fnmatch_lines([f"*trust code sandboxed {sandboxed}"])


def test_unknown_rule_suggests_the_closest_and_lists_the_rules(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(
        test_unknown=f"""
        import pytest

        def test_it(rover):
            report = rover.evaluate({str(RULES)!r}, {[str(p) for p in TRACES]!r})
            with pytest.raises(KeyError, match="did you mean 'timed_completion'.*no_sharp_turns"):
                rover.assert_satisfaction(report, "timed_completions", at_least=0.5)
        """
    )
    pytester.runpytest_subprocess().assert_outcomes(passed=1)


def test_rover_marker_deselects_every_test_using_the_fixture(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(
        test_sel="""
        def test_uses_rover(rover):
            pass

        def test_plain():
            pass
        """
    )
    result = pytester.runpytest_subprocess("-m", "not rover")
    result.assert_outcomes(passed=1, deselected=1)
    pytester.runpytest_subprocess("-m", "rover").assert_outcomes(passed=1, deselected=1)


@pytest.mark.pybullet
@pytest.mark.ray
@pytest.mark.parametrize("executor", ["inprocess", "ray"])
def test_certify_runs_a_campaign_once_and_reports_it_with_the_item(
    pytester: pytest.Pytester, executor: str
) -> None:
    pytester.makepyfile(straight=STRAIGHT)
    (pytester.path / "c.yaml").write_text(_campaign())
    pytester.makeconftest(
        """
        def pytest_rover_certified(config, campaign, result, item):
            print(f"certified {campaign.name} completed={result.completed} by {item.name}")
        """
    )
    pytester.makepyfile(
        test_cert="""
        def test_no_sharp_turns(rover):
            result = rover.certify("c.yaml")
            assert result.completed == 3
            rover.assert_satisfaction(result, "no_sharp_turns", at_least=1.0, bound="point")

        def test_cached(rover):
            assert rover.certify("c.yaml").completed == 3
        """
    )
    result = pytester.runpytest_subprocess("-s", "-p", "no:randomly", "--rover-executor", executor)
    result.assert_outcomes(passed=2)
    out = result.stdout.str()
    assert out.count("certified plugin-smoke completed=3 by test_no_sharp_turns") == 1
    result.stdout.fnmatch_lines(["PASS no_sharp_turns: 3/3*"])


@pytest.mark.pybullet
def test_a_ci_job_can_rerun_into_one_out_dir_with_junit_claims(pytester: pytest.Pytester) -> None:
    """The CI story: same --rover-out twice, claims in JUnit XML, campaign beside the test."""
    from harness.verdict import verify_envelope

    sub = pytester.mkdir("cert")
    (sub / "straight.py").write_text(STRAIGHT)
    (sub / "c.yaml").write_text(_campaign())
    (sub / "test_cert.py").write_text(
        """
import sys, pathlib
sys.path.insert(0, str(pathlib.Path(__file__).parent))

def test_outcome(rover):
    result = rover.certify("c.yaml")           # beside this file, not in the working directory
    rover.assert_satisfaction(result, "no_sharp_turns", at_least=0.1)
    rover.assert_outcome(result, "certified")  # timed_completion cannot pass on 3 rollouts
"""
    )
    pytester.makeini("[pytest]\nrover_executor = inprocess\n")
    out_dir = pytester.path / "rover-runs"
    elsewhere = pytester.mkdir("elsewhere")
    runs = []
    for attempt in range(2):
        junit = pytester.path / f"junit-{attempt}.xml"
        with pytest.MonkeyPatch.context() as mp:
            mp.chdir(elsewhere)
            result = pytester.runpytest_subprocess(
                str(sub), f"--rover-out={out_dir}", f"--junitxml={junit}", "-p", "no:randomly"
            )
        result.assert_outcomes(failed=1)
        result.stdout.fnmatch_lines(
            [
                "*campaign outcome not_certified, expected certified*; the claim is about a "
                "rollout drawn from: 1,612 scenarios: goal one of 1,612 free cells*"
            ]
        )
        runs.append(junit)
    sessions = sorted(p for p in out_dir.iterdir() if p.is_dir())
    assert len(sessions) == 2  # each pytest run its own folder
    verdicts = sorted(out_dir.glob("*/run-000-plugin-smoke/verdict.json"))
    assert len(verdicts) == 2
    # signed with the per-user key (the test session's private XDG_CONFIG_HOME), not a throwaway
    import os

    pub = Path(os.environ["XDG_CONFIG_HOME"]) / "rover-harness" / "rover.pub"
    for verdict in verdicts:
        assert verify_envelope(verdict, pub).outcome.value == "not_certified"
    props = {p.get("name"): p.get("value") for p in ET.parse(runs[1]).getroot().iter("property")}
    assert props["rover.rule"] in ("no_sharp_turns", "timed_completion")
    assert props["rover.outcome"] == "not_certified"
    assert props["rover.expected_outcome"] == "certified"
    assert {"rover.k", "rover.n", "rover.confidence", "rover.lower_bound"} <= set(props)
    assert props["rover.n"] == "3"
    assert Path(props["rover.run_dir"]).parent in sessions


@pytest.mark.pybullet
def test_rover_key_signs_with_the_given_key(pytester: pytest.Pytester) -> None:
    from harness.verdict import generate_keypair, verify_envelope

    keys = generate_keypair(pytester.path / "keys")
    pytester.makepyfile(straight=STRAIGHT)
    (pytester.path / "c.yaml").write_text(_campaign())
    pytester.makepyfile(
        test_key="""
        def test_it(rover):
            assert rover.certify("c.yaml").completed == 3
        """
    )
    out = pytester.path / "out"
    result = pytester.runpytest_subprocess(
        "--rover-executor=inprocess", f"--rover-key={keys.private_path}", f"--rover-out={out}"
    )
    result.assert_outcomes(passed=1)
    (verdict,) = out.glob("*/run-000-plugin-smoke/verdict.json")
    assert verify_envelope(verdict, keys.public_path).outcome.value == "not_certified"


@pytest.mark.pybullet
def test_command_line_override_wins_and_is_reported(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(straight=STRAIGHT)
    (pytester.path / "c.yaml").write_text(_campaign())
    pytester.makepyfile(
        test_over="""
        def test_it(rover):
            result = rover.certify("c.yaml", overrides=["sampling.rollouts=4"])
            assert result.planned == 2
        """
    )
    result = pytester.runpytest_subprocess(
        "--rover-executor=inprocess", "--rover-set", "sampling.rollouts=2"
    )
    result.assert_outcomes(passed=1)
    result.stdout.fnmatch_lines(
        ["override: sampling.rollouts: --rover-set sampling.rollouts=2 overrides the test's*=4*"]
    )


BROKEN_BACKEND = """
import gymnasium
from harness.errors import BackendError

class LosesItsRobot(gymnasium.Wrapper):
    def step(self, action):
        raise BackendError("the simulator lost its robot")

def make_env(params=None):
    from backends.pybullet import make_env as make_turtlebot
    return LosesItsRobot(make_turtlebot(params))
"""


@pytest.mark.pybullet
def test_a_run_with_no_completed_rollout_says_why(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(straight=STRAIGHT, broken=BROKEN_BACKEND)
    pytester.makeconftest(
        "from harness.registry import register_backend\n"
        "register_backend('test/broken', 'broken:make_env')\n"
    )
    campaign = _campaign().replace("pybullet/turtlebot3-nav", "test/broken")
    (pytester.path / "c.yaml").write_text(campaign)
    pytester.makepyfile(
        test_none="""
        def test_it(rover):
            rover.assert_satisfaction(rover.certify("c.yaml"), "no_sharp_turns", at_least=0.5)
        """
    )
    result = pytester.runpytest_subprocess("--rover-executor=inprocess")
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines(["*completed none of its 3 rollouts*the simulator lost its robot*"])


@pytest.mark.pybullet
def test_a_policy_that_fails_every_rollout_fails_the_claim_it_cannot_dodge(
    pytester: pytest.Pytester,
) -> None:
    """A policy that raises on every rollout is counted as failing each (not as incomplete)."""
    pytester.makepyfile(straight=STRAIGHT)
    (pytester.path / "c.yaml").write_text(_campaign(target="straight:explode"))
    pytester.makepyfile(
        test_none="""
        def test_it(rover):
            rover.assert_satisfaction(rover.certify("c.yaml"), "no_sharp_turns", at_least=0.5)
        """
    )
    result = pytester.runpytest_subprocess("--rover-executor=inprocess")
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines(["*no_sharp_turns*satisfied in 0/3 traces*"])


@pytest.mark.pybullet
def test_a_campaign_item_failed_by_the_policy_says_so(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(straight=STRAIGHT)
    folder = pytester.mkdir("campaigns")
    (folder / "c.yaml").write_text(_campaign(target="straight:explode"))
    result = pytester.runpytest_subprocess(str(folder), "--rover-executor=inprocess")
    result.assert_outcomes(failed=2)
    result.stdout.fnmatch_lines(
        ["*satisfied in 0/3 rollouts*(3 failed by the policy (first: *), 0 incomplete)*"]
    )


@pytest.mark.pybullet
def test_campaign_files_collect_as_one_item_per_requirement(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(straight=STRAIGHT)
    folder = pytester.mkdir("campaigns")
    (folder / "smoke.yaml").write_text(_campaign())
    (folder / "notes.yaml").write_text("title: not a campaign\n")
    result = pytester.runpytest_subprocess(
        str(folder), "--rover-executor=inprocess", "-v", "-p", "no:randomly"
    )
    result.assert_outcomes(passed=1, failed=1)
    result.stdout.fnmatch_lines(
        [
            "*smoke.yaml::no_sharp_turns PASSED*",
            "*smoke.yaml::timed_completion FAILED*",
            "*requirement timed_completion: failed: satisfied in */3 rollouts*; the claim is "
            "about a rollout drawn from: 1,612 scenarios: goal one of 1,612 free cells*",
        ]
    )
    assert "notes.yaml" not in result.stdout.str()
    deselected = pytester.runpytest_subprocess(str(folder), "-m", "not rover")
    deselected.assert_outcomes(deselected=2)


def test_a_broken_campaign_file_is_a_collection_error_naming_the_key(
    pytester: pytest.Pytester,
) -> None:
    folder = pytester.mkdir("campaigns")
    (folder / "bad.yaml").write_text(_campaign().replace("rollouts: 3", "rollouts: three"))
    result = pytester.runpytest_subprocess(str(folder))
    result.assert_outcomes(errors=1)
    result.stdout.fnmatch_lines(["*bad.yaml*sampling.rollouts*"])


def test_assert_satisfaction_takes_a_joint_requirement_by_name_or_rules(
    pytester: pytest.Pytester,
) -> None:
    import json

    from harness.metrics import compute_metrics, evaluate
    from harness.rules import load_rules
    from harness.traces import read_traces

    ruleset = load_rules(RULES)
    pair = ["no_sharp_turns", "timed_completion"]
    joint = {"all": ruleset.ids, " & ".join(pair): pair}
    report = compute_metrics(ruleset, evaluate(ruleset, read_traces(TRACES)), joint=joint)
    (pytester.path / "metrics.json").write_text(json.dumps(report.model_dump(mode="json")))
    k, n = report.joint[" & ".join(pair)].satisfied, report.joint[" & ".join(pair)].n
    assert 0 < k < n
    pytester.makepyfile(
        test_joint=f"""
        import json, pathlib, pytest

        DOC = json.loads(pathlib.Path(__file__).with_name("metrics.json").read_text())

        def test_by_name(rover):
            rover.assert_satisfaction(DOC, "all", at_least=0.0, bound="point")

        def test_by_rules(rover):
            rover.assert_satisfaction(DOC, {pair[::-1]!r}, at_least={k / n!r}, bound="point")

        def test_not_there(rover):
            with pytest.raises(KeyError, match="it has .*'all'"):
                rover.assert_satisfaction(DOC, ["timed_completion", "dont_linger"], at_least=0)

        def test_too_strict(rover):
            rover.assert_satisfaction(DOC, {" & ".join(pair)!r}, at_least={k / n!r})
        """
    )
    result = pytester.runpytest_inprocess("-p", "no:randomly")
    result.assert_outcomes(passed=3, failed=1)
    result.stdout.fnmatch_lines(
        [f"*rule '{' & '.join(pair)}' (rules together): satisfied in {k}/{n} traces*lower*"]
    )
