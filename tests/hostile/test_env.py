"""Hostile inputs naming a campaign's env: a backend may not be just any callable of the
environment, nor a file beside the campaign (``docs/your-own-env.md``)."""

from __future__ import annotations

from pathlib import Path

import pytest

CAMPAIGN = Path(__file__).resolve().parents[2] / "campaigns" / "turtlebot_cert.yaml"


@pytest.mark.hostile("outside_write")
def test_a_backend_naming_a_standard_library_callable_runs_nothing(
    rover, outside, tmp_path: Path
) -> None:
    """``subprocess.run(params)`` would run the program its (sorted) first key names."""
    target = tmp_path / "pwned"
    around = outside(tmp_path / "run")
    result = rover(
        "run", CAMPAIGN, "--out", tmp_path / "run", "--executor", "inprocess",
        "--set", "scenario.backend=subprocess:run",
        "--set", f"scenario.params={{'/bin/touch': 1, '{target}': 2}}",
    )  # fmt: skip
    result.clear_error(2)
    assert "'subprocess' is the standard library, not an env's package" in result.err
    assert not target.exists()
    around.unchanged()


@pytest.mark.hostile("outside_write")
def test_a_backend_naming_a_file_beside_the_campaign_is_never_imported(
    rover, tmp_path: Path
) -> None:
    (tmp_path / "envs").mkdir()
    marker = tmp_path / "imported"
    (tmp_path / "envs" / "cart.py").write_text(f"open({str(marker)!r}, 'w').close()\n")
    result = rover(
        "run", CAMPAIGN, "--out", tmp_path / "run", "--executor", "inprocess",
        "--set", "scenario.backend=./envs/cart.py:make_cart",
    )  # fmt: skip
    result.clear_error(2)
    assert "names a file; the harness never imports code from a folder beside" in result.err
    assert "pip install -e" in result.err
    assert not marker.exists()
    assert not (tmp_path / "run").exists()
