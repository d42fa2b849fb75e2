"""``rover-harness run CAMPAIGN``: run a certification campaign and sign its verdict.

Exit status: 0 certified, 1 not certified, 3 inconclusive, 2 bad input or usage (the error is
printed and nothing runs).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from harness._text import printable
from harness.cli._options import add_campaign_options, add_unsandboxed_option
from harness.cli._output import add_json_option, print_json
from harness.errors import CampaignError

_RESUME_LATEST = "\0latest"


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "run",
        help="run a certification campaign (rollouts, streaming verification, signed verdict)",
        description=(
            "Roll the campaign's policy out, verify every trace against the rules as it "
            "arrives, and write a run directory with the traces, metrics and a signed verdict. "
            "Exit status: 0 certified, 1 not certified, 3 inconclusive, 2 bad input."
        ),
    )
    p.add_argument(
        "campaign",
        metavar="CAMPAIGN",
        type=Path,
        help="campaign file (campaigns/*.yaml), or the name of a shipped campaign "
        "(turtlebot_cert; see `rover-harness examples --list`)",
    )
    add_campaign_options(p)
    add_unsandboxed_option(p)
    p.add_argument(
        "--out", type=Path, default=None, help="run directory (default runs/<name>/<UTC stamp>/)"
    )
    p.add_argument(
        "--resume",
        nargs="?",
        const=_RESUME_LATEST,
        default=None,
        metavar="RUN_DIR",
        help="continue a run directory (RUN_DIR, else --out, else the latest under runs/<name>)",
    )
    p.add_argument(
        "--key",
        type=Path,
        default=None,
        help=(
            "Ed25519 private key (PEM) to sign the verdict (default: the per-user key, "
            "$XDG_CONFIG_HOME/rover-harness/rover.key or ~/.config/rover-harness/rover.key, "
            "created on first use)"
        ),
    )
    p.add_argument(
        "--registry",
        type=Path,
        default=None,
        metavar="PATH",
        help="the run registry every run is registered in before its first rollout "
        "(default: beside the signing key, <key stem>.runs.jsonl)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress display")
    add_json_option(p, "the result (no table, no progress display)")
    p.set_defaults(handler=_handle)


def _latest_run(root: Path) -> Path:
    from harness._runfolder import is_run_folder

    runs = sorted(p for p in root.glob("*") if is_run_folder(p))
    if not runs:
        raise CampaignError(f"--resume: no run directory to continue under {root}")
    return runs[-1]


def _run_dir(args: argparse.Namespace, campaign: Any) -> tuple[Path, bool]:
    from harness.certification import default_run_dir

    if args.resume is None:
        from harness.execution import RunDir

        out = args.out or default_run_dir(campaign)
        RunDir.check_free(out)  # before Ray starts: a taken folder is refused at once
        return out, False
    if args.resume != _RESUME_LATEST:
        if args.out is not None and Path(args.resume) != args.out:
            raise CampaignError(f"--resume {args.resume} and --out {args.out} name two folders")
        return Path(args.resume), True
    if args.out is not None:
        return args.out, True
    return _latest_run(Path("runs") / str(campaign.name)), True


def _handle(args: argparse.Namespace) -> int:
    from harness.campaign import load_campaign
    from harness.certification import check_can_pass, make_executor, run_campaign
    from harness.examples import campaign_path

    campaign = load_campaign(campaign_path(args.campaign), overrides=tuple(args.overrides))
    for note in (*campaign.deprecations, *campaign.load_rules().deprecations):
        print(f"deprecated: {printable(note)}", file=sys.stderr)
    check_can_pass(campaign)  # one that can never pass: exit 2, naming the N it needs
    executor = make_executor(campaign, args.executor, workers=args.workers, address=args.address)
    out_dir, resume = _run_dir(args, campaign)
    display = None if args.quiet or args.json else RichProgress()
    with executor:  # Ray and its workers start while the campaign is checked, stop at the end
        result = run_campaign(
            campaign,
            executor=executor,
            out_dir=out_dir,
            key=args.key,
            resume=resume,
            progress=display,
            sandbox=not args.unsandboxed,
            registry=args.registry,
        )
    if args.json:
        return print_json("run", result.to_json(), int(result.exit_status))
    _summary(result, campaign)
    return int(result.exit_status)


def _summary(result: Any, campaign: Any) -> None:
    out = sys.stdout
    if result.metrics is not None:
        from harness.metrics import render_table

        render_table(result.metrics, out)
    print(f"campaign   {campaign.name} ({result.planned} rollouts planned)", file=out)
    failed = f", policy failed {len(result.policy_failed)}" if result.policy_failed else ""
    print(
        f"completed  {result.completed}{failed}, ran now {result.ran}, in "
        f"{result.elapsed_s:.1f} s (verifier busy {result.verifier_busy_s:.2f} s)",
        file=out,
    )
    sequential = campaign.sampling.design.value == "sequential"
    if sequential:
        print(
            f"sequential stopped after {result.planned} of {campaign.sampling.rollouts} "
            "rollouts (anytime-valid bounds, docs/sequential.md)",
            file=out,
        )
    bound = "anytime lower bound" if sequential else "lower bound"
    for req in result.requirements:
        print(
            f"  {req.rule}: {req.k}/{req.n} satisfied, {bound} {req.lower_bound:.3f} at "
            f"{req.confidence:.0%} vs required {req.threshold:g}: {req.status.value}",
            file=out,
        )
    if result.metrics is not None:
        informative = [r for r, m in result.metrics.rules.items() if m.role == "informative"]
        if informative:
            print(f"  informative (decide nothing): {', '.join(informative)}", file=out)
    for record in result.policy_failed:
        print(f"  policy failed: {record.failure}", file=out)
    for r in result.incomplete:
        print(f"  incomplete: {r.error}", file=out)
    if result.new_key is not None:
        print(
            f"signing key created: {result.new_key} (public key beside it, "
            f"{result.new_key.with_suffix('.pub').name})",
            file=out,
        )
    record = result.registry
    if record is not None:
        spending = sum(r.spends for r in record.registered)
        level = min(record.claim_confidence.values())
        print(
            f"registry   run {record.run}, {len(record.registered)} registered run(s) of this "
            f"policy and claim ({spending} spending error); claim level {level:.4g}",
            file=out,
        )
        if result.registry_note:
            print(f"  {result.registry_note}", file=out)
    print(f"outcome    {result.outcome.name}", file=out)
    print(f"run dir    {result.run_dir}", file=out)
    print(f"verdict    {result.verdict_path}", file=out)


class RichProgress:
    """A progress bar with the running satisfaction of every rule (rich, on stderr)."""

    def __init__(self) -> None:
        self._live: Any = None
        self._bar: Any = None
        self._task: Any = None
        self._rules: Sequence[Any] = ()
        self._failed = 0  # incomplete rollouts
        self._policy_failed = 0

    def start(self, *, total: int, done: int, rules: Sequence[Any]) -> None:
        from rich.console import Console
        from rich.live import Live
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

        console = Console(stderr=True)
        self._bar = Progress(
            "[bold]rollouts",
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            console=console,
        )
        self._task = self._bar.add_task("rollouts", total=total, completed=done)
        self._rules = rules
        self._live = Live(self._render(), console=console, refresh_per_second=8, transient=False)
        self._live.start()

    def _render(self) -> Any:
        from rich.console import Group
        from rich.table import Table

        table = Table(box=None, pad_edge=False, show_header=True)
        table.add_column("rule")
        table.add_column("satisfied", justify="right")
        table.add_column("rate", justify="right")
        for rule in self._rules:
            rate = "-" if not rule.verified else f"{rule.rate:6.1%}"
            table.add_row(rule.rule_id, f"{rule.satisfied}/{rule.verified}", rate)
        if self._policy_failed:
            table.add_row("[red]policy failed[/red]", str(self._policy_failed), "")
        if self._failed:
            table.add_row("[red]incomplete[/red]", str(self._failed), "")
        return Group(self._bar, table)

    def update(self, result: Any, rules: Sequence[Any]) -> None:
        self._rules = rules
        if result.incomplete:
            self._failed += 1
        elif not result.complete:
            self._policy_failed += 1
        self._bar.advance(self._task)
        self._live.update(self._render())

    def stop(self) -> None:
        if self._live is not None:
            self._live.update(self._render())
            self._live.stop()
            if not self._live.console.is_terminal:
                self._live.console.line()  # end the last frame before the summary
