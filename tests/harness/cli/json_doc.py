"""Reading a command's ``--json`` document the way a script does, held to docs/json-output.md.

``read_document(out, command, status)`` is what every ``--json`` test calls on the captured
standard output: one JSON object and nothing else, its ``format`` and ``exit_status`` as the
contract says, and exactly the top-level keys the command's section of the page lists.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from harness.cli._output import output_format

PAGE = Path(__file__).resolve().parents[3] / "docs" / "json-output.md"


def documented_keys(command: str) -> list[str]:
    """The keys listed in the ``## `COMMAND --json` `` section's table, in order."""
    text = PAGE.read_text()
    match = re.search(rf"^## `{re.escape(command)} --json`\n(.*?)(?=^## |\Z)", text, re.M | re.S)
    assert match, f"docs/json-output.md has no section for {command} --json"
    return re.findall(r"^\| `([a-z_0-9]+)` \|", match.group(1), flags=re.M)


def read_document(out: str, command: str, status: int) -> dict[str, Any]:
    """Parse ``out`` (a whole standard output) as ``command``'s document and check it."""
    doc = json.loads(out)  # one document, nothing before or after it (json.loads refuses)
    assert isinstance(doc, dict)
    assert out.endswith("}\n")
    keys = list(doc)
    assert keys[0] == "format"
    assert doc["format"] == output_format(command)
    assert keys[-1] == "exit_status"
    assert doc["exit_status"] == status
    assert sorted(keys) == sorted(documented_keys(command)), "docs/json-output.md lists others"
    return doc
