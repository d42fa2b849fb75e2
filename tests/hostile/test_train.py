"""Hostile arguments to ``rover-harness train``."""

from __future__ import annotations

import pytest


@pytest.mark.hostile("traceback")
def test_a_negative_seed_is_refused_before_training(tmp_path, cli) -> None:
    out = tmp_path / "model.zip"
    result = cli("train", "--reward", "pre", "--seed", "-1", "--steps", "64", "--out", out)
    result.clear_error(2)
    assert "expected a seed in 0..2**32-1, found -1" in result.err
    assert not out.exists()
