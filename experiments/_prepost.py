"""The paper's pre/post studies: certify two checkpoints on the same rollouts, print its tables.

Each study of :data:`EXPERIMENTS` (read from ``paper.json``) certifies the pre- and
post-verification checkpoints on the same N rollouts (same seeds, hence the same goals) against
the study's rule file. Each arm is a campaign run kept in ``OUT/pre`` and ``OUT/post`` (traces,
signed verdict, report.html); the per-rule tables print ours beside the paper's, and the
experiment ends with the runs' comparison (``OUT/compare.html`` and a terminal table). A study
with ``six_rule_mean_with`` (the racing one) adds the paper's mean change over both studies'
six rules when the other study's output is at hand.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
import time
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple, TextIO

from harness.errors import ExecutionError, HarnessError

if TYPE_CHECKING:
    from harness.metrics import MetricsReport
    from harness.rules import RuleSet

#: ``format`` and ``version`` of the data file this driver reads.
PAPER_FORMAT, PAPER_VERSION = "rover-harness/paper-experiments", 1


@dataclass(frozen=True)
class Experiment:
    """One of the paper's pre/post studies, as ``paper.json`` holds it: where it runs (paths
    relative to the shipped examples) and what the paper reported."""

    backend: str
    rules: str
    pre: str
    post: str
    out: str
    layout: str
    stochastic: bool  # the default evaluation mode
    success: str  # the outcome counted as the task done
    paper_successes: list[int] | None  # pre, post: successes out of 100 in the paper's figures
    requirements: list[str]  # rules each arm's campaign lists as requirements
    #: key word of a rule's name -> "pre"/"post" -> satisfaction (%), trv, lrv, avrv
    paper: dict[str, dict[str, dict[str, float]]]
    six_rule_mean_with: str | None = None  # the other study of the paper's six-rule mean


def load_experiments(text: str) -> dict[str, Experiment]:
    """The studies of a ``paper.json`` document."""
    doc = json.loads(text)
    if (doc.get("format"), doc.get("version")) != (PAPER_FORMAT, PAPER_VERSION):
        raise ValueError(f"expected {PAPER_FORMAT} version {PAPER_VERSION}")
    return {name: Experiment(**e) for name, e in doc["experiments"].items()}


EXPERIMENTS = load_experiments(resources.files(__package__).joinpath("paper.json").read_text())


@dataclass(frozen=True)
class Arm:
    """One checkpoint under test and what its rollouts gave."""

    label: str
    checkpoint: Path
    digest: str
    run_dir: Path
    outcome: str  # the run's certification outcome (``harness.verdict.Outcome`` value)
    report: MetricsReport
    outcomes: Counter[str]
    incomplete: int
    steps: int
    seconds: float


def _json(doc: Mapping[str, Any]) -> str:
    return json.dumps(doc, indent=2, sort_keys=True, allow_nan=False) + "\n"


def run_arm(
    exp: Experiment,
    name: str,
    label: str,
    checkpoint: Path,
    *,
    rules: Path,
    seed: int,
    rollouts: int,
    params: dict[str, Any],
    deterministic: bool,
    out: Path,
    key: Path | None = None,
) -> Arm:
    """Certify one checkpoint as a campaign run in ``out/<label>/`` (kept: traces, verdict,
    report) and return what the tables need. The campaign file, ``out/<label>-campaign.yaml``,
    holds the experiment's options, so the run is a run like any other."""
    from harness.campaign import load_campaign
    from harness.certification import run_campaign
    from harness.execution import InProcessExecutor
    from harness.policy import policy_digest
    from harness.traces import read_traces

    t0 = time.perf_counter()
    campaign = {
        "schema": 1,
        "name": f"{name}-{label}",
        "policy": {
            "kind": "sb3",
            "algo": "PPO",
            "path": str(checkpoint.resolve()),
            "deterministic": deterministic,
        },
        "scenario": {"backend": exp.backend, "params": params},
        "sampling": {"rollouts": rollouts, "seed": seed, "strategy": "random"},
        "specs": {"file": str(rules.resolve())},
        "requirements": [
            {"rule": r, "threshold": 0.5, "confidence": 0.95} for r in exp.requirements
        ],
        "execution": {"workers": 1, "batch": 8, "retries": 0},
    }
    path = out / f"{label}-campaign.yaml"
    path.write_text(_json(campaign))  # JSON is YAML: a campaign file like any other
    result = run_campaign(
        load_campaign(path), executor=InProcessExecutor(), out_dir=out / label, key=key
    )
    if result.metrics is None:
        raise ExecutionError(f"{label} ({checkpoint}): none of {rollouts} rollouts completed")
    traces = read_traces(sorted((result.run_dir / "traces").glob("*.parquet")))
    shutil.copyfile(result.run_dir / "metrics.json", out / f"{label}-metrics.json")
    return Arm(
        label=label,
        checkpoint=checkpoint,
        digest=policy_digest(checkpoint),
        run_dir=result.run_dir,
        outcome=result.outcome.value,
        report=result.metrics,
        outcomes=Counter(str(t.meta.get("outcome")) for t in traces),
        incomplete=len(result.incomplete),
        steps=sum(len(t) - 1 for t in traces),
        seconds=time.perf_counter() - t0,
    )


def paper_key(rule_name: str, paper: Mapping[str, object]) -> str | None:
    """Which paper table a rule is, by a word of its name.

    >>> tables = EXPERIMENTS["turtlebot3-prepost"].paper
    >>> paper_key("Don't Linger Near an Obstacle", tables), paper_key("x", tables)
    ('linger', None)
    """
    words = set(re.findall(r"[a-z]+", rule_name.lower()))
    return next((k for k in paper if k in words), None)


#: Table rows: label, RuleMetrics attribute, paper table column (None: the paper has no such row).
_ROWS: tuple[tuple[str, str, str | None], ...] = (
    ("satisfaction", "satisfaction", "satisfaction"),
    ("TRV (sum)", "trv", None),
    ("mean (paper's TRV)", "mean", "trv"),
    ("LRV (worst)", "lrv", "lrv"),
    ("AVRV (mean violation)", "avrv", "avrv"),
)


def _fmt(value: float | None, pct: bool) -> str:
    if value is None:
        return "-"
    return f"{value:.0f} %" if pct else f"{value:+.3f}"


def rule_figures(ruleset: RuleSet, arm: Arm, exp: Experiment) -> dict[str, dict[str, Any]]:
    """Per rule id, what the tables print of one arm: the rule's name, our figures
    (satisfaction a fraction; ``None`` where a figure has no value) and the paper's for the
    same arm (``None`` when the paper has no table for the rule)."""
    figures = {}
    for rule in ruleset:
        m = arm.report.rules[rule.id]
        paper = exp.paper.get(paper_key(rule.name, exp.paper) or "")
        figures[rule.id] = {
            "name": rule.name,
            **{ours: getattr(m, ours) for _, ours, _ in _ROWS},
            "satisfaction_lower95": m.satisfaction_lower95,
            "recommendation": m.recommendation.value,
            "paper": None
            if paper is None
            else {theirs: float(paper[arm.label][theirs]) for _, _, theirs in _ROWS if theirs},
        }
    return figures


def render_tables(
    ruleset: RuleSet,
    pre: Arm,
    post: Arm,
    exp: Experiment,
    figures: Mapping[str, Mapping[str, Mapping[str, Any]]],
) -> str:
    """The paper's per-rule tables, ours beside the paper's, as plain text; ``figures`` holds
    each arm's :func:`rule_figures` by label."""
    lines: list[str] = []
    header = f"{'':28}{'pre':>10}{'post':>10}   {'paper pre':>10}{'paper post':>11}"
    for rule in ruleset:
        a, b = (figures[arm.label][rule.id] for arm in (pre, post))
        lines += ["", f"{rule.name} ({rule.id}): {rule.formula_text}", header]
        for label, ours, theirs in _ROWS:
            pct = ours == "satisfaction"
            values = [f[ours] for f in (a, b)]
            values = [None if v is None else 100 * v if pct else float(v) for v in values]
            if a["paper"] is None or theirs is None:
                values += [None, None]
            else:
                values += [f["paper"][theirs] for f in (a, b)]
            c = [_fmt(v, pct) for v in values]
            lines.append(f"  {label:26}{c[0]:>10}{c[1]:>10}   {c[2]:>10}{c[3]:>11}")
        lines.append(
            f"  {'satisfaction >= (CP 95%)':26}{_fmt(100 * a['satisfaction_lower95'], True):>10}"
            f"{_fmt(100 * b['satisfaction_lower95'], True):>10}"
        )
        lines.append(
            f"  {'recommendation':26}pre: {a['recommendation']}, post: {b['recommendation']}"
        )
    lines += [
        "",
        f"safety score (weighted satisfaction): pre {pre.report.safety_score.scalar:.2f}, "
        f"post {post.report.safety_score.scalar:.2f}",
    ]
    for arm, pad in ((pre, "  "), (post, " ")):
        lines.append(
            f"outcomes ({arm.label}):{pad}"
            + ", ".join(f"{k} {v}" for k, v in sorted(arm.outcomes.items()))
        )
    done = exp.success
    ours = " and ".join(
        f"{a.outcomes.get(done, 0)}/{sum(a.outcomes.values())}" for a in (pre, post)
    )
    if exp.paper_successes is not None:
        s0, s1 = exp.paper_successes
        lines.append(f"paper: {done} in {s0}/100 (pre) and {s1}/100 (post); ours: {ours}")
    else:
        lines.append(f"{done} (pre, post): {ours}")
    return "\n".join(lines)


def satisfaction_changes(
    ruleset: RuleSet,
    pre: Mapping[str, float],
    post: Mapping[str, float],
    paper: Mapping[str, Mapping[str, Mapping[str, float]]],
) -> list[tuple[str, float, float]]:
    """(rule id, our change, the paper's change) in satisfaction points, per rule.

    >>> from types import SimpleNamespace as NS
    >>> rs = [NS(id="s", name="Global Speed Limit")]
    >>> paper = EXPERIMENTS["kart-prepost"].paper
    >>> satisfaction_changes(rs, {"s": 0.25}, {"s": 0.75}, paper)  # type: ignore[arg-type]
    [('s', 50.0, 53.0)]
    """
    out = []
    for rule in ruleset:
        key = paper_key(rule.name, paper)
        if key is None or rule.id not in pre or rule.id not in post:
            continue
        p0, p1 = (paper[key][arm]["satisfaction"] for arm in ("pre", "post"))
        out.append(
            (
                rule.id,
                100 * (post[rule.id] - pre[rule.id]),
                float(p1 - p0),
            )
        )
    return out


class SixRuleMean(NamedTuple):
    """The paper's headline across both studies: the mean satisfaction change, in points."""

    rules: int
    ours: float
    paper: float


def six_rule_mean(
    changes: list[tuple[str, float, float]], other: Experiment, folder: Path
) -> SixRuleMean | None:
    """The mean over this study's changes and the other study's, read from its output folder
    (``pre-metrics.json`` / ``post-metrics.json``); ``None`` when they are not there."""
    from harness.rules import load_rules

    files = [folder / f"{arm}-metrics.json" for arm in ("pre", "post")]
    rules = shipped(other.rules)
    if not (all(f.is_file() for f in files) and rules.is_file()):
        return None
    pre, post = (
        {rid: float(r["satisfaction"]) for rid, r in json.loads(f.read_text())["rules"].items()}
        for f in files
    )
    both = changes + satisfaction_changes(load_rules(rules), pre, post, other.paper)
    ours = sum(c for _, c, _ in both) / len(both)
    theirs = sum(p for _, _, p in both) / len(both)
    return SixRuleMean(len(both), ours, theirs)


def shipped(path: str | Path) -> Path:
    """A shipped file (``specs/...``, ``models/...``) in the installed package's examples."""
    from harness.examples import examples_root

    return examples_root() / path


def run_experiment(args: argparse.Namespace, stream: TextIO) -> dict[str, object]:
    """The ``experiment`` subcommand: both arms, the tables, ``experiment.json``, the
    comparison; returns its ``--json`` document (docs/json-output.md).

    Progress and notes go to ``stream``; the tables and the comparison table are printed
    there too unless ``args.json`` (the document holds their figures)."""
    from harness.rules import load_rules

    if args.rollouts < 1:
        raise ExecutionError(f"experiment: expected --rollouts >= 1, found {args.rollouts}")
    tables = not getattr(args, "json", False)
    exp = EXPERIMENTS[args.name]
    out: Path = args.out or Path(exp.out)
    # the shipped rule file and checkpoints, wherever the command runs (package data)
    checkpoints = {"pre": args.pre or shipped(exp.pre), "post": args.post or shipped(exp.post)}
    rules = args.rules or shipped(exp.rules)
    stochastic = exp.stochastic if args.stochastic is None else args.stochastic
    ruleset = load_rules(rules)
    params: dict[str, Any] = {"layout": args.layout or exp.layout}
    for label in checkpoints:
        if (out / label / "campaign.json").is_file():
            raise ExecutionError(
                f"experiment: {out / label} already holds a run; choose another --out"
            )
    out.mkdir(parents=True, exist_ok=True)
    arms = []
    for label, path in checkpoints.items():
        print(f"{label}: {args.rollouts} rollouts of {path} ...", file=stream, flush=True)
        arm = run_arm(
            exp, args.name, label, path, rules=rules, seed=args.seed, rollouts=args.rollouts,
            params=params, deterministic=not stochastic, out=out, key=args.key,
        )  # fmt: skip
        print(f"{label}: {arm.steps} steps in {arm.seconds:.1f} s", file=stream, flush=True)
        arms.append(arm)
    pre, post = arms
    figures = {arm.label: rule_figures(ruleset, arm, exp) for arm in arms}
    if tables:
        print(render_tables(ruleset, pre, post, exp, figures), file=stream)
    mean = None
    if exp.six_rule_mean_with is not None:
        pre_sat, post_sat = ({r: m.satisfaction for r, m in a.report.rules.items()} for a in arms)
        changes = satisfaction_changes(ruleset, pre_sat, post_sat, exp.paper)
        folder = args.turtlebot3_run
        mean = six_rule_mean(changes, EXPERIMENTS[exp.six_rule_mean_with], folder)
        if mean is None:
            print(
                f"six-rule mean: run 'rover-harness experiment turtlebot3-prepost --out "
                f"{folder}' first (no {folder / 'pre-metrics.json'} / "
                f"{folder / 'post-metrics.json'} here)",
                file=stream,
            )
        elif tables:
            print(
                f"six-rule mean satisfaction change ({mean.rules} rules, points): ours "
                f"{mean.ours:+.1f}, paper {mean.paper:+.1f} (from its tables; its abstract's "
                "+43.8 % is another measure)",
                file=stream,
            )
    summaries = {
        arm.label: {
            "checkpoint": str(arm.checkpoint),
            "sha256": arm.digest,
            "outcomes": dict(arm.outcomes),
            "incomplete": arm.incomplete,
            "steps": arm.steps,
            "seconds": round(arm.seconds, 2),
        }
        for arm in arms
    }
    summary = {
        "experiment": args.name,
        "rollouts": args.rollouts,
        "root_seed": args.seed,
        "deterministic": not stochastic,
        "params": params,
        "rules": str(rules),
        "arms": summaries,
    }
    (out / "experiment.json").write_text(_json(summary))
    if tables:
        print(f"\nwrote {out}/pre-metrics.json, post-metrics.json, experiment.json", file=stream)
        print(
            f"kept the runs (traces, signed verdicts, report.html): {out}/pre, {out}/post",
            file=stream,
        )
    page = _compare(out, args.key, stream if tables else None)
    return {
        "study": args.name,
        "rollouts": args.rollouts,
        "seed": args.seed,
        "deterministic": not stochastic,
        "params": params,
        "rules": str(rules),
        "out": str(out),
        "arms": {
            arm.label: {
                **summaries[arm.label],
                "run_dir": str(arm.run_dir),
                "outcome": arm.outcome,
                "safety_score": arm.report.safety_score.scalar,
                "rules": figures[arm.label],
            }
            for arm in arms
        },
        "six_rule_mean": None if mean is None else mean._asdict(),
        "compare": None if page is None else str(page),
    }


def _compare(out: Path, key: Path | None, stream: TextIO | None) -> Path | None:
    """The comparison of the two runs: ``out/compare.html`` (returned; ``None`` when it could
    not be written, said on standard error), and its terminal table on ``stream`` if given."""
    from harness.report import render_compare_table, write_compare

    try:
        page, comparison = write_compare(out / "pre", out / "post", out / "compare.html", key=key)
    except (HarnessError, ImportError) as err:
        print(f"compare report not written: {err}", file=sys.stderr)
        return None
    if stream is not None:
        render_compare_table(comparison, stream)  # type: ignore[arg-type]
        print(f"wrote {page}", file=stream)
    return Path(page)
