"""Joint requirements (``rules: [a, b]``, ``rules: all``): counted per rollout, decided, recorded,
re-derived; and the level of CERTIFIED with several requirements (the weakest confidence).

The simulations are small versions of ``benchmarks/joint_requirements.py`` (figures in
``docs/sequential.md``).
"""

from __future__ import annotations

import dataclasses
import functools
import io
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import beta

from harness.campaign import Requirement
from harness.certification import reevaluate_run
from harness.certification._sequential import columns_of, designs_of
from harness.certification._signing import counts_of, metrics_report
from harness.cli import main
from harness.cli._verify import _describe as describe
from harness.metrics import RobustnessMatrix, render_table
from harness.rules import load_rules
from harness.stats import Decision
from harness.verdict import (
    Outcome,
    RequirementResult,
    RequirementStatus,
    decide,
    verify_envelope,
)
from harness.verdict._keys import generate_keypair
from tests.harness.cli.forgery import resign, statement_of
from tests.harness.execution.conftest import SPECS, write_campaign

RULES = ("a", "b")
A, B = Requirement(rule="a", min_satisfaction=0.9), Requirement(rule="b", min_satisfaction=0.9)
BOTH = Requirement(rules=("a", "b"), min_satisfaction=0.9)
EVERY = Requirement(rules="all", min_satisfaction=0.9)


@functools.cache
def trace_ids(n: int) -> tuple[str, ...]:
    return tuple(f"rollout-{i:05d}" for i in range(n))


def matrix(satisfied: np.ndarray, policy_failed: int = 0) -> RobustnessMatrix:
    ids = trace_ids(len(satisfied))
    failed = tuple(f"failed-{i}" for i in range(policy_failed))
    return RobustnessMatrix(np.zeros(satisfied.shape), satisfied, ids, RULES, failed)


def disjoint_failures(n: int = 300, each: int = 15) -> np.ndarray:
    """Rule a fails on the first ``each`` rollouts, rule b on the next ``each``."""
    sat = np.ones((n, 2), dtype=bool)
    sat[:each, 0] = False
    sat[each : 2 * each, 1] = False
    return sat


def test_two_rules_at_285_of_300_each_certify_apart_but_not_together() -> None:
    m = matrix(disjoint_failures())
    counts = counts_of(m, [A, B, BOTH, EVERY])
    assert counts == {"a": (285, 300), "b": (285, 300), "a & b": (270, 300), "all": (270, 300)}
    results, outcome = decide([A, B], counts, incomplete=0)
    assert outcome is Outcome.CERTIFIED
    assert [round(r.lower_bound, 4) for r in results] == [0.9241, 0.9241]
    for joint in (BOTH, EVERY):
        (result,), outcome = decide([joint], counts, incomplete=0)
        assert outcome is Outcome.NOT_CERTIFIED
        assert (result.rule, result.k, result.n, result.status) == (
            joint.name,
            270,
            300,
            RequirementStatus.FAILED,
        )
        assert round(result.lower_bound, 4) == 0.8668


def test_a_policy_failed_rollout_fails_a_joint_requirement_and_an_incomplete_one_is_not_counted():
    loose = Requirement(rules=("a", "b"), min_satisfaction=0.8, confidence=0.95)
    counts = counts_of(matrix(disjoint_failures(), policy_failed=2), [loose])
    assert counts["a & b"] == (270, 302)
    (result,), outcome = decide([loose], counts, incomplete=0)
    assert (result.status, outcome) == (RequirementStatus.PASSED, Outcome.CERTIFIED)
    (result,), outcome = decide([loose], counts, incomplete=1)
    assert (result.k, result.n) == (270, 302)
    assert (result.status, outcome) == (RequirementStatus.UNDECIDED, Outcome.INCONCLUSIVE)


def test_the_statement_record_of_a_joint_requirement_names_its_rules_and_others_are_unchanged():
    counts = counts_of(matrix(disjoint_failures()), [A, BOTH, EVERY])
    results, _ = decide([A, BOTH, EVERY], counts, incomplete=0)
    docs = [r.model_dump(mode="json") for r in results]
    assert list(docs[0]) == [
        "rule",
        "threshold",
        "confidence",
        "k",
        "n",
        "lower_bound",
        "passed",
        "status",
    ]
    assert (docs[1]["rule"], docs[1]["rules"]) == ("a & b", ["a", "b"])
    assert (docs[2]["rule"], docs[2]["rules"]) == ("all", "all")
    for doc, req in zip(docs, (A, BOTH, EVERY), strict=True):
        assert RequirementResult.model_validate(doc).requirement == req


def test_the_metrics_report_counts_each_joint_requirement_over_the_rule_file() -> None:
    ruleset = load_rules(SPECS)
    ids = ruleset.ids
    sat = np.ones((40, len(ids)), dtype=bool)
    sat[:3, 0] = False
    sat[3:5, 1] = False
    m = RobustnessMatrix(np.zeros(sat.shape), sat, tuple(f"t{i}" for i in range(40)), ids)
    pair = Requirement(rules=(ids[1], ids[0]), min_satisfaction=0.5)
    report = metrics_report(
        ruleset, m, 0.9, [pair, EVERY, Requirement(rule=ids[2], min_satisfaction=0.5)]
    )
    assert report is not None
    assert {name: (j.rules, j.satisfied, j.n) for name, j in report.joint.items()} == {
        pair.name: ((ids[1], ids[0]), 35, 40),
        "all": (ids, 35, 40),
    }
    tags = {rid: report.rules[rid].requirement for rid in ids}
    assert (
        {rid: t.joint for rid, t in tags.items() if t is not None}
        == {
            ids[0]: pair.name,  # in the pair and in all: the first joint requirement holding it
            ids[1]: pair.name,
            ids[2]: None,  # its own requirement comes before any joint one
            **dict.fromkeys(ids[3:], "all"),
        }
    )
    assert {report.rules[rid].role for rid in ids} == {"required"}  # nothing left informative
    assert (tags[ids[0]].threshold, tags[ids[0]].confidence) == (0.5, 0.95)  # its own confidence
    table = io.StringIO()
    render_table(report, table, color=False)
    assert "together [all]" in table.getvalue()
    assert "required jointly as all (θ" in table.getvalue()  # the cell may wrap after it
    first, _ = pair.name.split(" & ")  # the long name may wrap within its cell
    assert f"together [{first} &" in table.getvalue()
    plain = metrics_report(ruleset, m, 0.9, [Requirement(rule=ids[2], min_satisfaction=0.5)])
    assert plain is not None
    assert "joint" not in plain.model_dump(mode="json")


# --- the level of CERTIFIED with several requirements (small version of the benchmark) --------

CAMPAIGNS = 2_000
N = 120


def upper_99(hits: int, n: int) -> float:
    return 1.0 if hits == n else float(beta.ppf(0.995, hits + 1, n - hits))


def lower_99(hits: int, n: int) -> float:
    return 0.0 if hits == 0 else float(beta.ppf(0.005, hits, n - hits + 1))


def fixed_certified(requirements: list[Requirement], satisfied: np.ndarray) -> int:
    """Campaigns CERTIFIED by the run's own decision (``counts_of``, then ``decide``)."""
    hits = 0
    for sat in satisfied:
        _, outcome = decide(requirements, counts_of(matrix(sat), requirements), incomplete=0)
        hits += outcome is Outcome.CERTIFIED
    return hits


def sequential_certified(requirements: list[Requirement], satisfied: np.ndarray) -> int:
    """Campaigns CERTIFIED by the sequential design: every requirement's walk passes."""
    certified = np.ones(len(satisfied), dtype=bool)
    for design, cols in zip(
        designs_of(requirements, N), columns_of(requirements, RULES), strict=True
    ):
        _, codes = design.simulate(satisfied[:, :, cols].all(axis=2))
        certified &= codes == list(Decision).index(Decision.PASS)
    return int(certified.sum())


def test_a_false_requirement_at_the_weaker_confidence_bounds_false_certified_by_its_alpha() -> None:
    """a is false at its threshold (confidence 0.90), b true (0.95): CERTIFIED at most 0.10 of
    the time, the weaker α, and more often than 0.05, the stronger one."""
    rng = np.random.default_rng(11)
    reqs = [
        Requirement(rule="a", min_satisfaction=0.9, confidence=0.90),
        Requirement(rule="b", min_satisfaction=0.8, confidence=0.95),
    ]
    satisfied = rng.random((CAMPAIGNS, N, 2)) < np.array([0.9, 0.97])
    fixed, sequential = fixed_certified(reqs, satisfied), sequential_certified(reqs, satisfied)
    assert upper_99(fixed, CAMPAIGNS) <= 0.10
    assert upper_99(sequential, CAMPAIGNS) <= 0.10
    assert lower_99(fixed, CAMPAIGNS) > 0.05


def test_a_false_joint_requirement_certifies_at_most_its_alpha_where_marginals_pass() -> None:
    """a and b fail on 5 % of the rollouts each, never together: one at a time at 0.9 they
    certify nearly always; together (90 %) at 0.9 at most α = 0.10 of the time."""
    rng = np.random.default_rng(12)
    u = rng.random((CAMPAIGNS, N))
    satisfied = np.stack([u >= 0.05, (u < 0.05) | (u >= 0.10)], axis=2)
    marginal = [
        Requirement(rule="a", min_satisfaction=0.8, confidence=0.90),
        Requirement(rule="b", min_satisfaction=0.8, confidence=0.95),
    ]
    together = [
        Requirement(rules=("a", "b"), min_satisfaction=0.9, confidence=0.90),
        Requirement(rule="a", min_satisfaction=0.8, confidence=0.95),
    ]
    assert fixed_certified(marginal, satisfied[:500]) / 500 > 0.9
    for certify in (fixed_certified, sequential_certified):
        assert upper_99(certify(together, satisfied), CAMPAIGNS) <= 0.10, certify.__name__


# --- a run through the CLI: a sequential design with joint requirements ------------------------


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory):
    return generate_keypair(tmp_path_factory.mktemp("keys"))


@pytest.mark.pybullet
def test_a_run_with_joint_requirements_is_decided_recorded_and_verified(
    tmp_path: Path, keys, capsys
) -> None:
    """A sequential run: the walk follows the joint requirement per rollout; the statement,
    metrics.json, verify, the report and a forged record."""
    campaign = write_campaign(tmp_path, rollouts=8, max_steps=40, batch=4)
    text = campaign.read_text().replace("  seed: 7\n", "  seed: 7\n  design: sequential\n")
    campaign.write_text(
        text.replace(
            "  - rule: dont_linger_near_obstacle\n",
            "  - rules: [no_sharp_turns, dont_linger_near_obstacle]\n"
            "    min_satisfaction: 0.5\n    confidence: 0.9\n"
            "  - rule: dont_linger_near_obstacle\n",
        )
    )
    out = tmp_path / "run"
    argv = ["run", str(campaign), "--executor", "inprocess", "--unsandboxed", "--quiet"]
    assert main([*argv, "--key", str(keys.private_path), "--out", str(out)]) == 0
    name = "no_sharp_turns & dont_linger_near_obstacle"
    assert f"  {name}: 5/5 satisfied" in capsys.readouterr().out
    p = statement_of(out / "verdict.json")["predicate"]
    assert p["design"]["stopping_time"] == 5  # the first N at which all passes certify
    joint, single = p["requirements"]
    assert (joint["rule"], joint["rules"], joint["k"], joint["n"], joint["status"]) == (
        name,
        ["no_sharp_turns", "dont_linger_near_obstacle"],
        5,
        5,
        "passed",
    )
    assert "rules" not in single
    assert [e["rule"] for e in p["design"]["requirements"]] == [name, single["rule"]]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["joint"][name]["satisfied"] == 5
    assert metrics["joint"][name]["rules"] == joint["rules"]
    page = (out / "report.html").read_text()
    assert "(rules together)" in page
    tag = metrics["rules"]["no_sharp_turns"]["requirement"]
    assert tag == {"threshold": 0.5, "confidence": 0.9, "joint": name}  # decides, jointly
    assert "joint" not in metrics["rules"]["dont_linger_near_obstacle"]["requirement"]
    assert "required jointly as no_sharp_turns &amp; dont_linger_near_obstacle (θ 0.5" in page

    assert main(["verify", str(out), "--key", str(keys.public_path)]) == 0
    assert f"passed    {name} (together): 5/5 satisfied" in capsys.readouterr().out
    vs = verify_envelope(out / "verdict.json", keys.public_path)
    elsewhere = vs.requirements[0].model_copy(
        update={"rule": "no_sharp_turns & zzz", "rules": ("no_sharp_turns", "zzz")}
    )
    predicate = vs.predicate.model_copy(update={"requirements": (elsewhere, vs.requirements[1])})
    forged = dataclasses.replace(
        vs, statement=vs.statement.model_copy(update={"predicate": predicate})
    )
    assert reevaluate_run(out, forged)[-1] == (
        "requirement 'no_sharp_turns & zzz' names a rule the archived rule file lacks"
    )
    assert reevaluate_run(out, vs) == []
    earlier = json.loads(json.dumps(vs.predicate.metrics.report))  # before joint rules were tagged
    earlier["rules"]["no_sharp_turns"]["role"] = "informative"
    del earlier["rules"]["no_sharp_turns"]["requirement"]
    other = json.loads(json.dumps(vs.predicate.metrics.report))  # a joint tag not the run's
    other["rules"]["no_sharp_turns"]["requirement"]["threshold"] = 0.1
    for report, differs in ((earlier, False), (other, True)):
        block = vs.predicate.metrics.model_copy(update={"report": report})
        predicate = vs.predicate.model_copy(update={"metrics": block})
        recorded = dataclasses.replace(
            vs, statement=vs.statement.model_copy(update={"predicate": predicate})
        )
        assert any("metrics differ" in r for r in reevaluate_run(out, recorded)) is differs
    every = vs.requirements[0].model_copy(update={"rule": "all", "rules": "all"})
    predicate = vs.predicate.model_copy(update={"requirements": (every, vs.requirements[1])})
    shown = describe(
        dataclasses.replace(vs, statement=vs.statement.model_copy(update={"predicate": predicate}))
    )
    assert any(line.startswith("  passed    all (every rule together): 5/5") for line in shown)

    def claim_other_rules(st: dict) -> None:
        st["predicate"]["requirements"][0]["rules"] = ["no_sharp_turns", "timed_completion"]

    resign(out / "verdict.json", keys.private_path, claim_other_rules)
    assert main(["verify", str(out), "--key", str(keys.public_path)]) == 1
    assert "requirements: the verdict says" in capsys.readouterr().out
