"""The names of a run folder's files: the one place that knows them.

A run folder (documented in ``docs/run-output.md``) is written by ``harness.execution`` and
``harness.certification``, checked by ``harness.verdict``, drawn by ``harness.report``, found by
``harness.nightly``, the command line and the pytest plugin; all of them take its file names
from here::

    RUN_DIR/
      campaign.yaml        the campaign file as given (byte copy)
      campaign.json        the effective campaign (overrides applied), with its digest
      rules.yaml           the rule file as read (byte copy), so the archive is self-contained
      traces/rollout-00000.parquet ...
      traces/rollout-00000.rosbag2/ ...  files a backend attached to that trace (a rosbag2;
                           harness.execution._attachments)
      journal.jsonl        one line per archived trace, appended (and fsynced) after its file
      run.log              what happened, line by line, across every invocation
      manifest.json        every archived trace with its file's SHA-256 and its data digest
      status.json          counts and the rollouts that did not complete, with the reason
      metrics.json         the metrics report
      verdict.json         the signed verdict (DSSE envelope)
      registration.jsonl   the run's line in the run registry (signed; the verdict names its
                           digest), written before the first rollout
      report.html          the run's report: a view rebuilt from the above, listed in the
                           manifest as unsigned, never evidence

>>> trace_file("rollout-00003"), is_run_folder(Path("/nonexistent"))
('traces/rollout-00003.parquet', False)
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = [
    "CAMPAIGN_JSON",
    "CAMPAIGN_YAML",
    "JOURNAL",
    "LOCK",
    "LOG",
    "MANIFEST",
    "METRICS",
    "RECORDS",
    "REGISTRATION",
    "REPORT",
    "RULES",
    "STATUS",
    "TRACES",
    "TRACE_SUFFIX",
    "UNSIGNED_FILES",
    "VERDICT",
    "is_run_folder",
    "trace_file",
    "unvouched_files",
]

CAMPAIGN_YAML = "campaign.yaml"
CAMPAIGN_JSON = "campaign.json"
RULES = "rules.yaml"
JOURNAL = "journal.jsonl"
LOG = "run.log"
MANIFEST = "manifest.json"
STATUS = "status.json"
METRICS = "metrics.json"
VERDICT = "verdict.json"
REPORT = "report.html"
TRACES = "traces"
TRACE_SUFFIX = ".parquet"
LOCK = ".lock"
REGISTRATION = "registration.jsonl"

#: The run's own records beside the verdict, the traces and the metrics: regenerated from the
#: signed statement by ``verify`` and compared byte for byte.
RECORDS = (CAMPAIGN_YAML, CAMPAIGN_JSON, RULES, MANIFEST, STATUS)

#: Files of a run folder that are views of the evidence, rebuilt from it, never signed.
UNSIGNED_FILES = (REPORT,)


def trace_file(trace_id: str) -> str:
    """Where a run folder archives one trace, relative to it (POSIX separators)."""
    return f"{TRACES}/{trace_id}{TRACE_SUFFIX}"


def is_run_folder(path: Path) -> bool:
    """Whether ``path`` holds a run (its ``campaign.json`` is written before any rollout)."""
    return (Path(path) / CAMPAIGN_JSON).is_file()


#: Every name the harness writes at a run folder's top level (``traces/`` is checked file by file
#: against the verdict by ``harness.verdict.verify_run_dir``).
_OWN = frozenset(
    (*RECORDS, METRICS, VERDICT, *UNSIGNED_FILES, LOG, JOURNAL, LOCK, TRACES, REGISTRATION)
)


def unvouched_files(run_dir: Path) -> list[str]:
    """The files beside a run's own, relative to ``run_dir`` and sorted: nothing vouches for
    them and nothing of rover-harness reads or runs them (a planted ``torch.py``, a folder of
    modules). Links are listed, never followed.
    """
    run = Path(run_dir)
    found: list[str] = []
    for entry in sorted(run.iterdir()) if run.is_dir() else ():
        if entry.name in _OWN:
            continue
        if entry.is_dir() and not entry.is_symlink():
            for folder, dirs, files in os.walk(entry):  # never follows links
                found += [Path(folder, f).relative_to(run).as_posix() for f in files]
                found += [
                    Path(folder, d).relative_to(run).as_posix()
                    for d in dirs
                    if Path(folder, d).is_symlink()
                ]
        else:
            found.append(entry.name)
    return sorted(found)
