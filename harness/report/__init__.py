"""The run report: one self-contained HTML page per run, and the comparison of two runs.

``rover-harness run`` writes ``report.html`` into the run directory at the end;
``rover-harness report RUN_DIR`` rebuilds it from the archive alone and ``rover-harness
compare RUN_A RUN_B`` lays two runs side by side (``docs/report.md``). The page has no
network dependency: styles, the table-sorting script and every figure (inline SVG, drawn by
matplotlib) are in it. jinja2 and matplotlib come with the ``report`` extra and are imported
only when a page is built.
"""

from harness.report._compare import comparison_doc, exact_mcnemar, render_compare_table
from harness.report._write import (
    REPORT_FILE,
    build_report,
    write_checked_report,
    write_compare,
    write_report,
    write_run_report,
)

__all__ = [
    "REPORT_FILE",
    "build_report",
    "comparison_doc",
    "exact_mcnemar",
    "render_compare_table",
    "write_checked_report",
    "write_compare",
    "write_report",
    "write_run_report",
]
