"""``rover-harness experiment``: reproduce the paper's experiments end to end.

``turtlebot3-prepost`` certifies the pre- and post-verification TurtleBot3 checkpoints on the
same N rollouts (same seeds, hence the same goals) against ``specs/turtlebot3.yaml`` and prints
the paper's per-rule tables side by side, with the paper's own numbers for reference. Each arm
is a campaign run kept in ``OUT/pre`` and ``OUT/post`` (traces, signed verdict, report.html);
the experiment ends with their comparison (``OUT/compare.html`` and a terminal table).
"""

from __future__ import annotations

import argparse
import json
import re
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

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
        backend=BACKEND,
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
) -> Arm:
    """Roll one checkpoint out on ``seeds`` and compute the ROVER metrics of its traces."""
    from harness.metrics import compute_metrics, evaluate
    from harness.policy import policy_digest

    t0 = time.perf_counter()
    traces, incomplete = rollout(checkpoint, seeds, params=params, deterministic=deterministic)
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
) -> str:
    """The campaign one arm runs: the experiment's options as a campaign file, so its run
    directory is a run like any other (signed, verifiable, with its report)."""
    return json.dumps(
        {
            "schema": 1,
            "name": f"turtlebot3-prepost-{label}",
            "policy": {
                "kind": "sb3",
                "algo": "PPO",
                "path": str(Path(checkpoint).resolve()),
                "deterministic": deterministic,
            },
            "scenario": {"backend": BACKEND, "params": params},
            "sampling": {"rollouts": rollouts, "seed": seed, "strategy": "random"},
            "specs": {"file": str(Path(rules).resolve())},
            "requirements": [
                {"rule": r, "min_satisfaction": 0.5, "confidence": 0.95}
                for r in ("timed_completion", "dont_linger_near_obstacle")
            ],
            "execution": {"workers": 1, "batch": 8, "retries": 0},
        },
        indent=2,
    )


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
    path.write_text(
        _campaign_text(label, checkpoint, rules, seed, rollouts, params, deterministic) + "\n"
    )
    result = run_campaign(
        load_campaign(path), executor=InProcessExecutor(), out_dir=out / label, key=key
    )
    if result.metrics is None:
        raise ExecutionError(f"{label} ({checkpoint}): none of {rollouts} rollouts completed")
    traces = [read_parquet(p) for p in sorted((result.run_dir / "traces").glob("*.parquet"))]
    counts = json.loads((result.run_dir / "metrics.json").read_text()).get("outcomes")
    if counts is None:
        counts = outcome_counts(RolloutOutcome(str(t.meta.get("outcome"))) for t in traces)
    counts = {k: v for k, v in counts.items() if v and k != "error"}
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


def paper_key(rule_name: str) -> str | None:
    """Which paper table a rule is, by a word of its name.

    >>> paper_key("Don't Linger Near an Obstacle"), paper_key("No Sharp Turns"), paper_key("x")
    ('linger', 'sharp', None)
    """
    words = set(re.findall(r"[a-z]+", rule_name.lower()))
    return next((k for k in PAPER if k in words), None)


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


def render_tables(ruleset: RuleSet, pre: Arm, post: Arm) -> str:
    """The paper's per-rule tables, ours beside the paper's, as plain text."""
    lines: list[str] = []
    header = f"{'':28}{'pre':>10}{'post':>10}   {'paper pre':>10}{'paper post':>11}"
    for rule in ruleset:
        a, b = pre.report.rules[rule.id], post.report.rules[rule.id]
        key = paper_key(rule.name)
        paper = PAPER.get(key) if key else None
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
    n_pre = sum(pre.outcomes.values())
    lines += [
        "",
        f"safety score (weighted satisfaction): pre {pre.report.safety_score.scalar:.2f}, "
        f"post {post.report.safety_score.scalar:.2f}",
        "outcomes (pre):  " + ", ".join(f"{k} {v}" for k, v in sorted(pre.outcomes.items())),
        "outcomes (post): " + ", ".join(f"{k} {v}" for k, v in sorted(post.outcomes.items())),
        f"paper: goal reached in {PAPER_GOALS[0]}/100 (pre) and {PAPER_GOALS[1]}/100 (post); "
        f"ours: {pre.outcomes.get('goal', 0)}/{n_pre} and "
        f"{post.outcomes.get('goal', 0)}/{sum(post.outcomes.values())}",
    ]
    return "\n".join(lines)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "experiment",
        help="reproduce one of the paper's experiments",
        description="turtlebot3-prepost: certify the pre and post TurtleBot3 checkpoints on the "
        "same rollouts and print the paper's tables side by side.",
    )
    p.add_argument("name", choices=("turtlebot3-prepost",))
    p.add_argument("--rollouts", type=int, default=100)
    p.add_argument("--seed", type=int, default=2026, help="root seed of the rollout seeds")
    p.add_argument("--out", type=Path, default=Path("runs/turtlebot3-prepost"))
    p.add_argument("--pre", type=Path, default=Path("models/turtlebot3_pre.zip"))
    p.add_argument("--post", type=Path, default=Path("models/turtlebot3_post.zip"))
    p.add_argument("--rules", type=Path, default=Path("specs/turtlebot3.yaml"))
    p.add_argument("--layout", default="stage2")
    p.add_argument(
        "--key", type=Path, default=None, help="Ed25519 private key (PEM) to sign both runs"
    )
    p.add_argument(
        "--stochastic",
        action="store_true",
        help="sample actions from the policy (seeded per rollout); default: its most probable "
        "action, as a deployed controller and SB3's evaluate_policy do",
    )
    p.set_defaults(handler=_handle)


def _handle(args: argparse.Namespace) -> int:
    from harness.rules import load_rules

    if args.rollouts < 1:
        raise ExecutionError(f"experiment: expected --rollouts >= 1, found {args.rollouts}")
    ruleset = load_rules(args.rules)
    params: dict[str, Any] = {"layout": args.layout}
    for label in ("pre", "post"):
        if (args.out / label / "campaign.json").exists():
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
            deterministic=not args.stochastic,
            out=args.out,
            key=args.key,
        )
        print(f"{label}: {arm.steps} steps in {arm.seconds:.1f} s", flush=True)
        arms.append(arm)
    pre, post = arms
    print(render_tables(ruleset, pre, post))
    for arm in arms:
        (args.out / f"{arm.label}-metrics.json").write_text(
            json.dumps(arm.report.to_json(), indent=2, sort_keys=True) + "\n"
        )
    summary = {
        "experiment": "turtlebot3-prepost",
        "rollouts": args.rollouts,
        "root_seed": args.seed,
        "deterministic": not args.stochastic,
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
    (args.out / "experiment.json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    print(f"\nwrote {args.out}/pre-metrics.json, post-metrics.json, experiment.json")
    print(f"kept the runs (traces, signed verdicts, report.html): {args.out}/pre, {args.out}/post")
    _compare(args.out, args.key)
    return 0


def _compare(out: Path, key: Path | None) -> None:
    """End with the comparison of the two runs (page and terminal table)."""
    import sys

    from harness.errors import HarnessError
    from harness.report._compare import render_compare_table
    from harness.report._write import write_compare

    try:
        page, comparison = write_compare(out / "pre", out / "post", out / "compare.html", key=key)
    except (HarnessError, ImportError) as err:
        print(f"compare report not written: {err}", file=sys.stderr)
        return
    render_compare_table(comparison, sys.stdout)  # type: ignore[arg-type]
    print(f"wrote {page}")
