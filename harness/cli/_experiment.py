"""``rover-harness experiment``: reproduce the paper's experiments end to end.

``turtlebot3-prepost`` certifies the pre- and post-verification TurtleBot3 checkpoints on the
same N rollouts (same seeds, hence the same goals) against ``specs/turtlebot3.yaml`` and prints
the paper's per-rule tables side by side, with the paper's own numbers for reference. Each arm
is a campaign run kept in ``OUT/pre`` and ``OUT/post`` (traces, signed verdict, report.html);
the experiment ends with their comparison (``OUT/compare.html`` and a terminal table).
``kart-prepost`` does the same for the racing study on ``pybullet/kart-circuit`` against
``specs/racing.yaml``, and adds the paper's six-rule mean change when a TurtleBot3 experiment's
output is at hand.
"""

from __future__ import annotations

import argparse
import json
import re
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

from harness import _runfolder as runfolder
from harness._files import atomic_write, atomic_write_json, read_regular, render_json
from harness.errors import ExecutionError

if TYPE_CHECKING:
    from harness.metrics import MetricsReport
    from harness.rules import RuleSet
    from harness.traces import Trace

#: Name of the backend the TurtleBot3 experiment runs on.
BACKEND = "pybullet/turtlebot3-nav"


class PaperRow(NamedTuple):
    """One rule's numbers in the paper (Tables turtle1-3): satisfaction %, TRV, LRV, AVRV."""

    satisfaction: float
    trv: float
    lrv: float
    avrv: float


#: The paper's TurtleBot3 tables (pre, post), keyed by a word of the rule's name. The paper's
#: "TRV" is an average per trace (e.g. -0.40), i.e. our ``mean``; see docs/reproduction.md.
PAPER: dict[str, tuple[PaperRow, PaperRow]] = {
    "sharp": (PaperRow(9, -0.01, -0.03, -0.01), PaperRow(36, -0.005, -0.03, -0.01)),
    "timed": (PaperRow(18, -0.40, -1.66, -0.48), PaperRow(54, -0.14, -0.88, -0.31)),
    "linger": (PaperRow(45, 0.02, -0.23, -0.14), PaperRow(67, 0.1, -0.22, -0.13)),
}

#: Goals reached out of 100 in the paper's Figures (pre, post).
PAPER_GOALS = (53, 87)

#: The paper's racing tables (mario_1-3), keyed by a word of the rule's name.
KART_PAPER: dict[str, tuple[PaperRow, PaperRow]] = {
    "speed": (PaperRow(30, -0.13, -12, -11.45), PaperRow(83, 10.08, -10, -5.25)),
    "track": (PaperRow(8, -17.4, -19, -19), PaperRow(99, 0.8, -19, -19)),
    "accelerate": (PaperRow(87, -0.06, -2.14, -1.56), PaperRow(95, 0.55, -2.14, -2.13)),
}


class Experiment(NamedTuple):
    """One of the paper's pre/post studies: where it runs and what the paper reported."""

    backend: str
    paper: dict[str, tuple[PaperRow, PaperRow]]
    rules: Path
    pre: Path
    post: Path
    out: Path
    layout: str
    stochastic: bool  # the default evaluation mode
    success: str  # the outcome counted as the task done
    paper_successes: tuple[int, int] | None
    requirements: tuple[str, ...]  # rules each arm's campaign lists as requirements


EXPERIMENTS: dict[str, Experiment] = {
    "turtlebot3-prepost": Experiment(
        BACKEND,
        PAPER,
        Path("specs/turtlebot3.yaml"),
        Path("models/turtlebot3_pre.zip"),
        Path("models/turtlebot3_post.zip"),
        Path("runs/turtlebot3-prepost"),
        "stage2",
        False,
        "goal",
        PAPER_GOALS,
        ("timed_completion", "dont_linger_near_obstacle"),
    ),
    "kart-prepost": Experiment(
        "pybullet/kart-circuit",
        KART_PAPER,
        Path("specs/racing.yaml"),
        Path("models/kart_pre.zip"),
        Path("models/kart_post.zip"),
        Path("runs/kart-prepost"),
        "mario-circuit-1",
        True,  # the paper's racing policy is "inherently probabilistic"
        "finished",
        None,
        ("global_speed_limit", "stay_on_track", "wait_to_accelerate"),
    ),
}


@dataclass(frozen=True)
class Arm:
    """One checkpoint under test and what its rollouts gave."""

    label: str
    checkpoint: Path
    digest: str
    report: MetricsReport
    outcomes: Counter[str]
    incomplete: int
    steps: int
    seconds: float


def rollout_seeds(root: int, n: int) -> list[int]:
    """Per-rollout seeds spawned from one root, identical for every arm.

    >>> rollout_seeds(2026, 3) == rollout_seeds(2026, 3)
    True
    >>> len(set(rollout_seeds(2026, 100)))
    100
    """
    import numpy as np

    children = np.random.SeedSequence(root).spawn(n)
    return [int(c.generate_state(1, dtype=np.uint32)[0]) for c in children]


#: Rolls ``checkpoint`` out once per seed; returns the traces and how many rollouts failed.
RolloutFn = Callable[..., tuple[list["Trace"], int]]


def run_rollouts(
    checkpoint: Path,
    seeds: Sequence[int],
    *,
    params: dict[str, Any],
    deterministic: bool,
    batch: int = 8,
    backend: str = BACKEND,
) -> tuple[list[Trace], int]:
    """Roll an SB3 checkpoint out through the harness's in-process executor."""
    from harness.execution import (
        InProcessExecutor,
        PolicySource,
        RolloutResult,
        RolloutTask,
        WorkerConfig,
        cut_units,
    )

    config = WorkerConfig(
        backend=backend,
        params=params,
        policy=PolicySource(
            "sb3", str(checkpoint), {"algo": "PPO", "deterministic": deterministic}
        ),
        batch=batch,
    )
    tasks = tuple(RolloutTask(i, s) for i, s in enumerate(seeds))
    results: list[RolloutResult] = []
    InProcessExecutor().run(
        config,
        cut_units(tasks, batch),
        retries=0,
        timeout_s=None,
        on_result=results.append,
        log=lambda line: print(f"  {line}"),
    )
    results.sort(key=lambda r: r.index)
    traces = [r.trace for r in results if r.complete and r.trace is not None]
    return traces, len(results) - len(traces)


def certify_arm(
    label: str,
    checkpoint: Path,
    ruleset: RuleSet,
    seeds: Sequence[int],
    *,
    params: dict[str, Any],
    deterministic: bool,
    rollout: RolloutFn = run_rollouts,
    backend: str = BACKEND,
) -> Arm:
    """Roll one checkpoint out on ``seeds`` and compute the ROVER metrics of its traces."""
    from harness.metrics import compute_metrics, evaluate
    from harness.policy import policy_digest

    t0 = time.perf_counter()
    traces, incomplete = rollout(
        checkpoint, seeds, params=params, deterministic=deterministic, backend=backend
    )
    if not traces:
        raise ExecutionError(f"{label} ({checkpoint}): none of {len(seeds)} rollouts completed")
    report = compute_metrics(ruleset, evaluate(ruleset, traces))
    outcomes = Counter(str(t.meta.get("outcome")) for t in traces)
    return Arm(
        label=label,
        checkpoint=checkpoint,
        digest=policy_digest(checkpoint),
        report=report,
        outcomes=outcomes,
        incomplete=incomplete,
        steps=sum(len(t) - 1 for t in traces),
        seconds=time.perf_counter() - t0,
    )


def _campaign_text(
    label: str,
    checkpoint: Path,
    rules: Path,
    seed: int,
    rollouts: int,
    params: dict[str, Any],
    deterministic: bool,
    experiment: str = "turtlebot3-prepost",
) -> str:
    """The campaign one arm runs: the experiment's options as a campaign file, so its run
    directory is a run like any other (signed, verifiable, with its report)."""
    exp = EXPERIMENTS[experiment]
    doc = {
        "schema": 1,
        "name": f"{experiment}-{label}",
        "policy": {
            "kind": "sb3",
            "algo": "PPO",
            "path": str(Path(checkpoint).resolve()),
            "deterministic": deterministic,
        },
        "scenario": {"backend": exp.backend, "params": params},
        "sampling": {"rollouts": rollouts, "seed": seed, "strategy": "random"},
        "specs": {"file": str(Path(rules).resolve())},
        "requirements": [
            {"rule": r, "min_satisfaction": 0.5, "confidence": 0.95} for r in exp.requirements
        ],
        "execution": {"workers": 1, "batch": 8, "retries": 0},
    }
    return render_json(doc).decode("utf-8")  # JSON is YAML: a campaign file like any other


def run_arm(
    label: str,
    checkpoint: Path,
    rules: Path,
    seed: int,
    rollouts: int,
    *,
    params: dict[str, Any],
    deterministic: bool,
    out: Path,
    key: Path | None = None,
    experiment: str = "turtlebot3-prepost",
) -> Arm:
    """Certify one checkpoint as a campaign run in ``out/<label>/`` (kept: traces, verdict,
    report) and return what the tables need."""
    from harness.campaign import load_campaign
    from harness.certification import run_campaign
    from harness.execution import InProcessExecutor
    from harness.metrics import RolloutOutcome, outcome_counts
    from harness.policy import policy_digest
    from harness.traces import read_parquet

    t0 = time.perf_counter()
    path = out / f"{label}-campaign.yaml"
    text = _campaign_text(
        label, checkpoint, rules, seed, rollouts, params, deterministic, experiment
    )
    atomic_write(path, text.encode("utf-8"))
    result = run_campaign(
        load_campaign(path), executor=InProcessExecutor(), out_dir=out / label, key=key
    )
    if result.metrics is None:
        raise ExecutionError(f"{label} ({checkpoint}): none of {rollouts} rollouts completed")
    traces = [
        read_parquet(p) for p in sorted((result.run_dir / runfolder.TRACES).glob("*.parquet"))
    ]
    counts = json.loads(read_regular(result.run_dir / runfolder.METRICS)).get("outcomes")
    if counts is None:
        counts = outcome_counts(RolloutOutcome(str(t.meta.get("outcome"))) for t in traces)
    counts = {k: v for k, v in counts.items() if v and k != "error"}
    if set(counts) <= {"unknown"}:  # outcomes the metrics do not know (the kart's finished, ...)
        counts = dict(Counter(str(t.meta.get("outcome")) for t in traces))
    return Arm(
        label=label,
        checkpoint=checkpoint,
        digest=policy_digest(checkpoint),
        report=result.metrics,
        outcomes=Counter(counts),
        incomplete=len(result.incomplete),
        steps=sum(len(t) - 1 for t in traces),
        seconds=time.perf_counter() - t0,
    )


def paper_key(rule_name: str, paper: dict[str, tuple[PaperRow, PaperRow]] = PAPER) -> str | None:
    """Which paper table a rule is, by a word of its name.

    >>> paper_key("Don't Linger Near an Obstacle"), paper_key("No Sharp Turns"), paper_key("x")
    ('linger', 'sharp', None)
    >>> paper_key("Wait to Accelerate", KART_PAPER)
    'accelerate'
    """
    words = set(re.findall(r"[a-z]+", rule_name.lower()))
    return next((k for k in paper if k in words), None)


#: Table rows: label, RuleMetrics attribute, PaperRow field (None: the paper has no such row).
_ROWS: tuple[tuple[str, str, str | None], ...] = (
    ("satisfaction", "satisfaction", "satisfaction"),
    ("TRV (sum)", "trv", None),
    ("mean (paper's TRV)", "mean", "trv"),
    ("LRV (worst)", "lrv", "lrv"),
    ("AVRV (mean violation)", "avrv", "avrv"),
)


def _metric(m: Any, name: str) -> float | None:
    value = getattr(m, name)
    return None if value is None else (100 * value if name == "satisfaction" else float(value))


def _paper(row: PaperRow, name: str | None) -> float | None:
    return None if name is None else float(getattr(row, name))


def _fmt(value: float | None, pct: bool = False) -> str:
    if value is None:
        return "-"
    if pct:
        return f"{value:.0f} %"
    return f"{value:+.3f}"


def render_tables(
    ruleset: RuleSet, pre: Arm, post: Arm, experiment: Experiment | None = None
) -> str:
    """The paper's per-rule tables, ours beside the paper's, as plain text."""
    exp = experiment or EXPERIMENTS["turtlebot3-prepost"]
    lines: list[str] = []
    header = f"{'':28}{'pre':>10}{'post':>10}   {'paper pre':>10}{'paper post':>11}"
    for rule in ruleset:
        a, b = pre.report.rules[rule.id], post.report.rules[rule.id]
        key = paper_key(rule.name, exp.paper)
        paper = exp.paper.get(key) if key else None
        lines += ["", f"{rule.name} ({rule.id}): {rule.formula_text}", header]
        for label, ours, theirs in _ROWS:
            x, y = (_metric(m, ours) for m in (a, b))
            px, py = (None, None) if paper is None else (_paper(p, theirs) for p in paper)
            pct = ours == "satisfaction"
            lines.append(
                f"  {label:26}{_fmt(x, pct):>10}{_fmt(y, pct):>10}   "
                f"{_fmt(px, pct):>10}{_fmt(py, pct):>11}"
            )
        lines.append(
            f"  {'satisfaction >= (CP 95%)':26}{_fmt(100 * a.satisfaction_lower95, True):>10}"
            f"{_fmt(100 * b.satisfaction_lower95, True):>10}"
        )
        lines.append(
            f"  {'recommendation':26}pre: {a.recommendation.value}, post: {b.recommendation.value}"
        )
    n_pre, n_post = sum(pre.outcomes.values()), sum(post.outcomes.values())
    lines += [
        "",
        f"safety score (weighted satisfaction): pre {pre.report.safety_score.scalar:.2f}, "
        f"post {post.report.safety_score.scalar:.2f}",
        "outcomes (pre):  " + ", ".join(f"{k} {v}" for k, v in sorted(pre.outcomes.items())),
        "outcomes (post): " + ", ".join(f"{k} {v}" for k, v in sorted(post.outcomes.items())),
    ]
    done = exp.success
    ours = f"{pre.outcomes.get(done, 0)}/{n_pre} and {post.outcomes.get(done, 0)}/{n_post}"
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
    paper: dict[str, tuple[PaperRow, PaperRow]],
) -> list[tuple[str, float, float]]:
    """(rule id, our change, the paper's change) in satisfaction points, per rule.

    >>> from types import SimpleNamespace as NS
    >>> rs = [NS(id="s", name="Global Speed Limit")]
    >>> satisfaction_changes(rs, {"s": 0.25}, {"s": 0.75}, KART_PAPER)  # type: ignore[arg-type]
    [('s', 50.0, 53.0)]
    """
    out = []
    for rule in ruleset:
        key = paper_key(rule.name, paper)
        if key is None or rule.id not in pre or rule.id not in post:
            continue
        p0, p1 = paper[key]
        change = float(p1.satisfaction - p0.satisfaction)
        out.append((rule.id, 100 * (post[rule.id] - pre[rule.id]), change))
    return out


def _satisfactions(metrics_json: Path) -> dict[str, float]:
    data = json.loads(read_regular(metrics_json, what="a metrics file"))
    return {rid: float(r["satisfaction"]) for rid, r in data["rules"].items()}


def six_rule_summary(
    kart: list[tuple[str, float, float]], turtlebot_dir: Path, turtlebot_rules: Path
) -> str:
    """The paper's headline across both studies, from our kart changes and a TurtleBot3
    experiment's output folder (its ``pre-metrics.json`` / ``post-metrics.json``)."""
    from harness.rules import load_rules

    pre_file, post_file = turtlebot_dir / "pre-metrics.json", turtlebot_dir / "post-metrics.json"
    if not (pre_file.is_file() and post_file.is_file() and turtlebot_rules.is_file()):
        return (
            f"six-rule mean: run 'rover-harness experiment turtlebot3-prepost --out "
            f"{turtlebot_dir}' first (no {pre_file} / {post_file} here)"
        )
    tb = satisfaction_changes(
        load_rules(turtlebot_rules), _satisfactions(pre_file), _satisfactions(post_file), PAPER
    )
    both = kart + tb
    ours = sum(c for _, c, _ in both) / len(both)
    theirs = sum(p for _, _, p in both) / len(both)
    return (
        f"six-rule mean satisfaction change ({len(both)} rules, points): ours {ours:+.1f}, "
        f"paper {theirs:+.1f} (from its tables; its abstract's +43.8 % is another measure)"
    )


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "experiment",
        help="reproduce one of the paper's experiments",
        description="turtlebot3-prepost / kart-prepost: certify the pre and post checkpoints "
        "of the paper's navigation / racing study on the same rollouts and print the paper's "
        "tables side by side.",
    )
    p.add_argument("name", choices=tuple(EXPERIMENTS))
    p.add_argument("--rollouts", type=int, default=100)
    p.add_argument("--seed", type=int, default=2026, help="root seed of the rollout seeds")
    p.add_argument("--out", type=Path, default=None, help="default runs/<name>")
    p.add_argument(
        "--pre", type=Path, default=None, help="default: the shipped models/<study>_pre.zip"
    )
    p.add_argument(
        "--post", type=Path, default=None, help="default: the shipped models/<study>_post.zip"
    )
    p.add_argument(
        "--rules", type=Path, default=None, help="default: the study's shipped specs/*.yaml"
    )
    p.add_argument("--layout", default=None, help="default stage2 / mario-circuit-1")
    p.add_argument(
        "--key", type=Path, default=None, help="Ed25519 private key (PEM) to sign both runs"
    )
    mode = p.add_mutually_exclusive_group()
    mode.add_argument(
        "--stochastic",
        action="store_const",
        const=True,
        dest="stochastic",
        help="sample actions from the policy (seeded per rollout); the default of kart-prepost "
        "(the paper's racing policy is probabilistic)",
    )
    mode.add_argument(
        "--deterministic",
        action="store_const",
        const=False,
        dest="stochastic",
        help="the policy's most probable action, as a deployed controller and SB3's "
        "evaluate_policy do; the default of turtlebot3-prepost",
    )
    p.add_argument(
        "--turtlebot3-run",
        type=Path,
        default=Path("runs/turtlebot3-prepost"),
        help="kart-prepost: a turtlebot3-prepost output folder for the six-rule mean",
    )
    p.set_defaults(handler=_handle)


def shipped(path: Path) -> Path:
    """A shipped file (``specs/...``, ``models/...``) in the installed package's examples."""
    from harness.examples import examples_root

    return examples_root() / path


def _handle(args: argparse.Namespace) -> int:
    from harness.rules import load_rules

    if args.rollouts < 1:
        raise ExecutionError(f"experiment: expected --rollouts >= 1, found {args.rollouts}")
    exp = EXPERIMENTS[args.name]
    args.out = args.out or exp.out
    # the shipped rule file and checkpoints, wherever the command runs (package data)
    args.pre, args.post = args.pre or shipped(exp.pre), args.post or shipped(exp.post)
    args.rules = args.rules or shipped(exp.rules)
    stochastic = exp.stochastic if args.stochastic is None else args.stochastic
    ruleset = load_rules(args.rules)
    params: dict[str, Any] = {"layout": args.layout or exp.layout}
    for label in ("pre", "post"):
        if runfolder.is_run_folder(args.out / label):
            raise ExecutionError(
                f"experiment: {args.out / label} already holds a run; choose another --out"
            )
    args.out.mkdir(parents=True, exist_ok=True)
    arms = []
    for label, path in (("pre", args.pre), ("post", args.post)):
        print(f"{label}: {args.rollouts} rollouts of {path} ...", flush=True)
        arm = run_arm(
            label,
            path,
            args.rules,
            args.seed,
            args.rollouts,
            params=params,
            deterministic=not stochastic,
            out=args.out,
            key=args.key,
            experiment=args.name,
        )
        print(f"{label}: {arm.steps} steps in {arm.seconds:.1f} s", flush=True)
        arms.append(arm)
    pre, post = arms
    print(render_tables(ruleset, pre, post, exp))
    if exp.paper is KART_PAPER:
        changes = satisfaction_changes(
            ruleset,
            {r: m.satisfaction for r, m in pre.report.rules.items()},
            {r: m.satisfaction for r, m in post.report.rules.items()},
            exp.paper,
        )
        tb_rules = shipped(EXPERIMENTS["turtlebot3-prepost"].rules)
        print(six_rule_summary(changes, args.turtlebot3_run, tb_rules))
    for arm in arms:
        atomic_write_json(
            args.out / f"{arm.label}-metrics.json", arm.report.model_dump(mode="json")
        )
    summary = {
        "experiment": args.name,
        "rollouts": args.rollouts,
        "root_seed": args.seed,
        "deterministic": not stochastic,
        "params": params,
        "rules": str(args.rules),
        "arms": {
            arm.label: {
                "checkpoint": str(arm.checkpoint),
                "sha256": arm.digest,
                "outcomes": dict(arm.outcomes),
                "incomplete": arm.incomplete,
                "steps": arm.steps,
                "seconds": round(arm.seconds, 2),
            }
            for arm in arms
        },
    }
    atomic_write_json(args.out / "experiment.json", summary)
    print(f"\nwrote {args.out}/pre-metrics.json, post-metrics.json, experiment.json")
    print(f"kept the runs (traces, signed verdicts, report.html): {args.out}/pre, {args.out}/post")
    _compare(args.out, args.key)
    return 0


def _compare(out: Path, key: Path | None) -> None:
    """End with the comparison of the two runs (page and terminal table)."""
    import sys

    from harness.errors import HarnessError
    from harness.report import render_compare_table, write_compare

    try:
        page, comparison = write_compare(out / "pre", out / "post", out / "compare.html", key=key)
    except (HarnessError, ImportError) as err:
        print(f"compare report not written: {err}", file=sys.stderr)
        return
    render_compare_table(comparison, sys.stdout)  # type: ignore[arg-type]
    print(f"wrote {page}")
