"""Choose the executor for a campaign: one rule for the CLI, the nightly job and the plugin."""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal

from harness.errors import CampaignError

if TYPE_CHECKING:
    from harness.campaign import Campaign
    from harness.execution import Executor

__all__ = ["make_executor"]


def make_executor(
    campaign: Campaign,
    kind: Literal["ray", "inprocess"] = "ray",
    *,
    workers: int | None = None,
    address: str | None = None,
) -> Executor:
    """The in-process executor, or Ray with ``workers`` (default: the campaign's) actors.

    Raises:
        CampaignError: ``workers`` below 1, an ``address`` for the in-process executor, or an
            unknown ``kind``.
    """
    from harness.execution import InProcessExecutor, RayExecutor

    if workers is not None and workers < 1:
        raise CampaignError(f"--workers: expected an integer >= 1, found {workers}")
    robots = campaign.execution.robots
    if robots and workers is not None and workers != len(robots):
        raise CampaignError(
            f"--workers {workers}: the campaign drives {len(robots)} robots, one worker each"
        )
    if kind == "inprocess":
        if address is not None:
            raise CampaignError(
                f"--address {address}: the in-process executor runs every rollout here and joins "
                "no Ray cluster; drop --address, or use the Ray executor"
            )
        if len(robots) > 1:
            raise CampaignError(
                f"execution.robots: the in-process executor drives one robot, found "
                f"{len(robots)} ({', '.join(robots)}); use the Ray executor for a fleet"
            )
        return InProcessExecutor(robot=robots[0] if robots else None)
    if kind != "ray":
        raise CampaignError(f"executor: expected 'ray' or 'inprocess', found {kind!r}")
    count = workers or campaign.execution.resolved_workers()
    return RayExecutor(workers=count, address=address, robots=robots)
