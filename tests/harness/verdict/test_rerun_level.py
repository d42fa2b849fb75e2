"""The small, fast version of ``benchmarks/rerun_level.py``: re-running after each run that did
not certify, and aborting runs that do not certify early, break the level without the run
registry and keep it with it (the benchmark runs 20,000 campaigns per strategy)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

BENCHMARK = Path(__file__).parents[3] / "benchmarks" / "rerun_level.py"


@pytest.fixture(scope="module")
def rerun_level():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("rerun_level", BENCHMARK)
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["rerun_level"] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    yield module
    del sys.modules["rerun_level"]


def test_rerunning_and_aborting_keep_the_level_only_with_the_registry(rerun_level) -> None:
    rng = np.random.default_rng(3)
    today = rerun_level.rerun_until_certified(6, 1000, rng, registry=False)
    kept = rerun_level.rerun_until_certified(6, 1000, rng, registry=True)
    aborted_today = rerun_level.abort_and_restart(6, 1000, rng, registry=False)
    aborted_kept = rerun_level.abort_and_restart(6, 1000, rng, registry=True)
    alpha = rerun_level.ALPHA
    for broken in (today, aborted_today):
        assert rerun_level.interval(broken.hits, broken.campaigns)[0] > 2 * alpha
    # with the registry only the first run can certify: the rate is (at most) one run's, which
    # is exactly 0.034 ≤ α (1,000 campaigns are too few to put the interval itself under α)
    one_run = rerun_level.sequential_design().operating_point(rerun_level.THETA).p_certify
    assert one_run <= alpha
    for held in (kept, aborted_kept):
        assert rerun_level.interval(held.hits, held.campaigns)[0] <= one_run, held.line()
    assert rerun_level.may_certify(rerun_level.campaign(), 0)
    assert not rerun_level.may_certify(rerun_level.campaign(), 1)
    assert rerun_level.may_certify(rerun_level.campaign(runs=3), 2)
