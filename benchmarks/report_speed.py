"""Report speed and size on a large run: 1,000 rollouts of up to 800 steps.

Prints, in one run:

1. the time ``rover-harness report`` takes to build ``report.html`` from the archive (goal:
   < 10 s on 2 cores), split into reading + evaluating the traces, the figures, and the
   template (one process: ``ROVER_REPORT_FORK=0``); then the whole build as the command
   does it (two processes where it can fork), and as ``rover-harness run`` does it: its
   report child summarises each trace while the rollouts run and draws the figures while the
   driver signs, so what is left after the verdict is the signature check, the template and
   the write (figures printed against the build from the archive);
2. the page's size (goal: < 10 MB) and its largest parts;
3. that decimation dropped no violating segment: for every rollout and rule, the violating
   runs of the full trace against the red segments drawn from the decimated path.

Usage::

    .venv/bin/python benchmarks/report_speed.py [--run RUN_DIR] [--rollouts 1000]

Without ``--run`` it first runs ``campaigns/turtlebot_cert.yaml`` with ``--set
sampling.rollouts=N`` (the pre-verification policy: most rollouts run their full 800 steps) on
the local Ray executor into a temporary folder, which takes a few minutes.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
CAMPAIGN = REPO / "campaigns" / "turtlebot_cert.yaml"


def _make_run(rollouts: int, tmp: Path) -> Path:
    out = tmp / "run"
    cmd = [sys.executable, "-m", "harness", "run", str(CAMPAIGN), "--quiet"]
    cmd += ["--set", f"sampling.rollouts={rollouts}", "--out", str(out)]
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=REPO, check=False, stdout=subprocess.DEVNULL)
    print(f"made the run: {rollouts} rollouts in {time.perf_counter() - t0:.0f} s ({out})")
    return out


def _runs(mask: np.ndarray) -> int:
    """Violating runs (maximal stretches of True) in a mask."""
    m = np.asarray(mask, dtype=np.int8)
    return int(np.sum(np.diff(np.concatenate([[0], m])) == 1))


def _check_decimation(run_view: object) -> tuple[int, int, int]:
    """(full-resolution violating runs, runs kept after decimation, points kept / full)."""
    from harness.report._load import body_formula, read_full_trace, violation_mask

    full = kept = points = total = 0
    for r in run_view.complete:  # type: ignore[attr-defined]
        trace = read_full_trace(run_view, r)  # type: ignore[arg-type]
        total += len(trace)
        points += 0 if r.path is None else len(r.path)
        for rule in run_view.ruleset.rules:  # type: ignore[attr-defined]
            full += _runs(violation_mask(body_formula(rule), trace)[:-1])
            kept += _runs(r.violating[rule.id])
    return full, kept, points * 1000 // max(1, total)


def _as_run_does(run_dir: Path, traces: int) -> None:
    """The build from the archive on two processes, then the build as ``run`` does it."""
    from harness.report import write_report
    from harness.report._follow import Summaries
    from harness.report._load import points_per_path
    from harness.report._parallel import can_fork

    out = run_dir.parent / f"{run_dir.name}-bench-report.html"
    t0 = time.perf_counter()
    write_report(run_dir, out)
    whole = time.perf_counter() - t0
    where = "two processes" if can_fork() else "one process"
    print(f"whole build from the archive: {whole:.2f} s ({where})")
    from harness.report import warm_up

    warm_up()  # what the report child does while the rollouts run
    summaries = Summaries(run_dir, points_per_path(traces))
    t0 = time.perf_counter()
    summaries.poll()
    t1 = time.perf_counter()
    ahead = 0
    while summaries.draw_next(traces + 1):  # as if one rollout were still running
        ahead += 1
    t2 = time.perf_counter()
    summaries.draw_early(traces)
    t3 = time.perf_counter()
    write_report(run_dir, out, summaries=summaries)
    t4 = time.perf_counter()
    print(
        f"as run does it: {t1 - t0:.2f} s summarising and {t2 - t1:.2f} s drawing {ahead} "
        f"figures of one rollout ahead while the rollouts run; {t3 - t2:.2f} s the other "
        f"figures after the last trace, while the driver signs; {t4 - t3:.2f} s after the "
        f"verdict ({(t4 - t2) / whole:.0%} of the whole build after the last trace)"
    )
    out.unlink()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, default=None, help="an existing run directory")
    parser.add_argument("--rollouts", type=int, default=1000)
    args = parser.parse_args()
    import os

    from harness.report._load import load_run
    from harness.report._page import Signature, figures, render_report
    from harness.report._parallel import ENV

    with tempfile.TemporaryDirectory() as tmp:
        run_dir = args.run or _make_run(args.rollouts, Path(tmp))
        print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
        os.environ[ENV] = "0"
        t0 = time.perf_counter()
        view = load_run(run_dir)
        t1 = time.perf_counter()
        figures(view, salt="bench")
        t2 = time.perf_counter()
        html = render_report(view, Signature("not checked", "benchmark"))
        t3 = time.perf_counter()
        del os.environ[ENV]
        steps = sum(r.steps or 0 for r in view.complete)
        print(f"run: {len(view.rollouts)} rollouts, {steps} steps, {len(view.ruleset.rules)} rules")
        print(f"build: {t1 - t0:.2f} s reading + evaluating traces, {t2 - t1:.2f} s figures")
        print(f"       {t3 - t2:.2f} s whole page (figures again + template)")
        print(f"       total (load + page) {t1 - t0 + t3 - t2:.2f} s   goal < 10 s")
        _as_run_does(Path(run_dir), len(view.complete))
        size = len(html.encode("utf-8"))
        print(f"page: {size / 1e6:.2f} MB   goal < 10 MB")
        full, kept, permille = _check_decimation(view)
        verdict = "none dropped" if kept == full else "DROPPED"
        print(
            f"decimation: {permille / 10:.1f} % of the points kept; violating runs "
            f"{kept} drawn of {full} in the full traces ({verdict})"
        )
        print("machine: 2 cores shared with other jobs; timings vary with load")
    return 0 if kept == full else 1


if __name__ == "__main__":
    sys.exit(main())
