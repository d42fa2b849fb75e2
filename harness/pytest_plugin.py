"""pytest plugin: certify policies and assert rule satisfaction rates from a test suite.

Registered through the ``pytest11`` entry point as ``rover_harness``. It adds the ``rover``
fixture, the ``--rover-*`` options (each also an ini option ``rover_*``), a hook
(``pytest_rover_certified``), JUnit XML properties for every claim, a terminal summary, and a
collector that turns a campaign file's requirements into test items (``pytest campaigns/``).
A claim is statistical: by default it passes only when the one-sided Clopper–Pearson lower
bound of the satisfaction rate reaches the threshold.

Example (``tests/test_policy_cert.py``)::

    def test_reaches_goal_in_time(rover):
        result = rover.certify("campaigns/turtlebot_cert_post.yaml",
                               overrides=["sampling.rollouts=50"])
        rover.assert_satisfaction(result, "timed_completion", at_least=0.5)
        rover.assert_outcome(result, "certified")

Campaign runs are cached for the session by (file, overrides), so several tests asserting
different rules of one campaign share one run. The state lives in
``harness._pytest_session``; this module holds only hooks and the fixture.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from harness._pytest_session import (
    OPTIONS,
    SESSION,
    CampaignFile,
    Claim,
    RoverFixture,
    RoverSession,
    is_campaign_file,
)

__all__ = ["Claim", "RoverFixture", "RoverSession"]


def pytest_addhooks(pluginmanager: pytest.PytestPluginManager) -> None:
    from harness import _pytest_hookspec

    pluginmanager.add_hookspecs(_pytest_hookspec)


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("rover-harness", "rover-harness certification")
    group.addoption(
        "--rover-set",
        action="append",
        default=None,
        metavar="KEY=VALUE",
        help="override a value of every campaign the plugin runs (repeatable); it applies "
        "after a test's own overrides, so the command line wins (the summary lists such keys)",
    )
    parser.addini("rover_set", "campaign overrides applied before --rover-set", type="linelist")
    unsandboxed = (
        "run a trust: code policy's code without its sandbox (the verdict records sandboxed: false)"
    )
    group.addoption(
        "--rover-unsandboxed",
        action="store_true",
        default=False,
        help=f"{unsandboxed}; ini: rover_unsandboxed",
    )
    parser.addini("rover_unsandboxed", unsandboxed, type="bool", default=False)
    for name, text, default in OPTIONS:
        shown = f" (default: {default})" if default is not None else ""
        group.addoption(
            f"--rover-{name}",
            default=None,
            metavar=name.upper() if name in ("out", "key", "address", "registry") else None,
            choices=("ray", "inprocess") if name == "executor" else None,
            type=int if name == "workers" else None,
            help=f"{text}{shown}; ini: rover_{name}",
        )
        parser.addini(f"rover_{name}", f"{text}{shown}", default=None)
    parser.addini(
        "rover_campaign_dirs",
        "names of folders whose campaign files are collected when a path above them is named "
        "on the command line (default: campaigns)",
        type="linelist",
        default=["campaigns"],
    )


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "rover: a test that certifies a policy with the rover-harness fixture"
    )
    session = RoverSession(config=config)
    session.check_options()
    config.stash[SESSION] = session


def pytest_collect_file(file_path: Path, parent: pytest.Collector) -> pytest.Collector | None:
    """Collect a campaign file named on the command line, or in a ``campaigns`` folder under one.

    ``pytest campaigns/`` or ``pytest campaigns/turtlebot_cert.yaml`` collects; a plain
    ``pytest`` (testpaths, no arguments) collects no campaign, so running a project's tests
    never starts a 100-rollout campaign by surprise.
    """
    config = parent.config
    if file_path.suffix not in (".yaml", ".yml"):
        return None
    if config.args_source is not pytest.Config.ArgsSource.ARGS:
        return None
    named = {Path(str(a).split("::")[0]).resolve() for a in config.args}
    here = file_path.resolve()
    dirs = set(config.getini("rover_campaign_dirs"))
    wanted = here in named or any(
        p in here.parents and dirs.intersection((*here.relative_to(p).parent.parts, p.name))
        for p in named
    )
    if not wanted or not is_campaign_file(file_path):
        return None
    return CampaignFile.from_parent(parent, path=file_path)


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark every test that uses the ``rover`` fixture, before ``-m`` deselects."""
    for item in items:
        if "rover" in getattr(item, "fixturenames", ()):
            item.add_marker("rover")


@pytest.fixture
def rover(request: pytest.FixtureRequest) -> RoverFixture:
    """Evaluate traces, certify campaigns and assert satisfaction rates and outcomes."""
    return RoverFixture(request.config.stash[SESSION], request.node)


def pytest_terminal_summary(terminalreporter: Any, config: pytest.Config) -> None:
    state = config.stash.get(SESSION, None)
    if state is None or not (state.claims or state.conflicts):
        return
    tr = terminalreporter
    tr.section("rover-harness satisfaction claims")
    for c in state.claims:
        verdict = "PASS" if c.passed else "FAIL"
        shown = f"lower{c.confidence:.0%}={c.lower:.3f}" if c.bound == "lower" else "point"
        tr.write_line(
            f"{verdict} {c.rule_id}: {c.satisfied}/{c.n} ({c.satisfied / max(c.n, 1):.1%}), "
            f"{shown} vs >= {c.threshold:.3f}  [{c.nodeid}]"
        )
    for conflict in state.conflicts:
        tr.write_line(f"override: {conflict}")
    if state.runs:
        tr.write_line(f"run directories: {state.root}")
