"""Fixtures shared by the execution and certification tests."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from tests.harness.execution import policies


@pytest.fixture(scope="module")
def ray_local() -> Iterator[object]:
    """A local Ray instance with 2 CPUs, started once per module unless one is running, and
    shut down with the module (so Ray's reports of deliberately killed workers are printed
    during the tests, not after pytest's summary line)."""
    import ray

    started = not ray.is_initialized()
    if started:
        ray.init(
            address="local",  # never join a cluster `ray start` left on this machine
            num_cpus=2,
            include_dashboard=False,
            log_to_driver=False,
            logging_level="ERROR",
        )
    yield ray
    if started:
        ray.shutdown()


@pytest.fixture(autouse=True)
def _no_armed_faults() -> Iterator[None]:
    policies.disarm_all()
    yield
    policies.disarm_all()


@pytest.fixture(autouse=True)
def _private_config_home(
    tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Runs without --key use the per-user key: keep it in the test session, not in ~/.config."""
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path_factory.getbasetemp() / "config-home"))
