"""A two-node Ray cluster that loses a node mid-campaign gives the undisturbed traces."""

from __future__ import annotations

import threading
from collections.abc import Iterator

import pytest

from harness.execution import InProcessExecutor, RayExecutor, RolloutTask, cut_units
from tests.harness.execution.conftest import Collector, worker_config

pytestmark = [pytest.mark.ray, pytest.mark.pybullet, pytest.mark.slow]

TASKS = [RolloutTask(i, 9000 + 13 * i) for i in range(8)]
UNITS = cut_units(TASKS, 2)


@pytest.fixture(scope="module")
def cluster() -> Iterator[object]:
    import ray
    from ray.cluster_utils import Cluster

    if ray.is_initialized():
        ray.shutdown()
    c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    c.add_node(num_cpus=1)
    c.wait_for_nodes()
    yield c
    if ray.is_initialized():
        ray.shutdown()
    c.shutdown()


def test_losing_a_node_retries_its_unit_on_the_other_and_changes_nothing(cluster) -> None:
    config = worker_config("slow_seek_goal", max_steps=100)  # units long enough to interrupt
    reference = Collector()
    InProcessExecutor().run(
        config,
        UNITS,
        retries=2,
        timeout_s=60.0,
        on_result=reference.on_result,
        log=reference.log,
    )
    node = next(n for n in cluster.list_all_nodes() if n is not cluster.head_node)
    out = Collector()
    timers = []

    def log(line: str) -> None:
        out.log(line)
        if "ready" in line and node.node_id in line:  # its worker is up and gets a unit now
            timers.append(threading.Timer(0.3, cluster.remove_node, args=(node,)))
            timers[-1].start()

    # joins the cluster by address (as `rover-harness run --address` does), leaves it after
    RayExecutor(workers=2, address=cluster.address).run(
        config, UNITS, retries=2, timeout_s=60.0, on_result=out.on_result, log=log
    )
    for t in timers:
        t.join()
    assert timers, out.lines
    assert any("worker died" in line for line in out.lines), out.lines
    assert f"joined the Ray cluster at {cluster.address}" in out.lines
    assert out.digests() == reference.digests()
    assert sorted(r.index for r in out.results) == list(range(8))


def test_more_workers_than_the_cluster_has_cpus_are_refused_once_joined(cluster) -> None:
    from harness.errors import ExecutionError

    executor = RayExecutor(workers=3, address=cluster.address)
    out = Collector()
    # 2 CPUs, or 1 once the test before has killed a node: fewer than 3 either way
    with pytest.raises(ExecutionError, match=rf"cluster at {cluster.address} offers [12] CPUs"):
        executor.run(
            worker_config(), UNITS, retries=0, timeout_s=None, on_result=out.on_result,
            log=out.log,
        )  # fmt: skip
    assert out.results == []
    assert not executor.connection.owned  # it left the cluster
