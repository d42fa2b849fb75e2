"""Run the hostile-input cases (tests/hostile/) and print, per class of misbehaviour, how many
cases there are and how many misbehaved. Exit status: pytest's (0 when every case held).

    PYTHONPATH=$PWD .venv/bin/python scripts/hostile_counts.py [pytest options]
"""

from __future__ import annotations

import sys
from collections import Counter
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CLASSES = ("outside_write", "hang", "traceback", "exit_code", "silent")


class Count:
    """A pytest plugin that tallies each case's outcome under its ``hostile`` mark."""

    def __init__(self) -> None:
        self.cases: Counter[str] = Counter()
        self.failed: Counter[str] = Counter()
        self.cls: dict[str, str] = {}

    def pytest_collection_modifyitems(self, items: list[pytest.Item]) -> None:
        for item in items:
            mark = item.get_closest_marker("hostile")
            if mark is not None:
                self.cls[item.nodeid] = mark.args[0]

    def pytest_runtest_logreport(self, report: pytest.TestReport) -> None:
        cls = self.cls.get(report.nodeid)
        if cls is None or (report.when != "call" and not report.failed):
            return
        if report.when == "call" or report.failed:
            if report.when == "call":
                self.cases[cls] += 1
            if report.failed:
                self.failed[cls] += 1


def main(argv: list[str]) -> int:
    count = Count()
    code = pytest.main([str(ROOT / "tests" / "hostile"), "-q", *argv], plugins=[count])
    print()
    print(f"{'class':<15}{'cases':>7}{'misbehaved':>12}")
    for cls in CLASSES:
        print(f"{cls:<15}{count.cases[cls]:>7}{count.failed[cls]:>12}")
    print(f"{'total':<15}{sum(count.cases.values()):>7}{sum(count.failed.values()):>12}")
    return int(code)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
