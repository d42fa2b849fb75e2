"""Hooks the rover-harness pytest plugin calls (implement them in a ``conftest.py``)."""

from __future__ import annotations

from typing import Any


def pytest_rover_certified(config: Any, campaign: Any, result: Any, item: Any) -> None:
    """Called once per campaign the plugin ran (cached runs are not reported again).

    Use it to publish a run: copy ``result.run_dir`` (traces, ``metrics.json``, signed
    ``verdict.json``) to an artefact store in a nightly certification job. An implementation
    may take any subset of the arguments.

    Args:
        config: the pytest config.
        campaign: the loaded ``harness.campaign.Campaign``.
        result: the ``harness.certification.RunResult``.
        item: the test item (``pytest.Item``) whose request ran the campaign.
    """
