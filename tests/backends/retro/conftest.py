"""Fixtures of the retro backend tests."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest


@pytest.fixture(autouse=True)
def _private_dirs(
    tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The user's ROM folder and signing key stay inside the test session."""
    base = tmp_path_factory.getbasetemp()
    monkeypatch.setenv("ROVER_RETRO_DATA", str(base / "retro-data"))
    monkeypatch.setenv("XDG_CONFIG_HOME", str(base / "config-home"))


@pytest.fixture(scope="module")
def ray_local() -> Iterator[object]:
    """A local Ray instance with 2 CPUs for the module (unless one is running)."""
    import ray

    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    yield ray
    if started:
        ray.shutdown()


REPO = Path(__file__).resolve().parents[3]
