"""Hostile options given to the pytest plugin: each is a usage error (pytest's exit 4) before
any test runs, never a failing test with a traceback."""

from __future__ import annotations

from pathlib import Path

import pytest

# what the plugin's option checks import, imported here first: pytester's in-process runs take
# modules first imported inside them out of sys.modules again, and numpy cannot be imported twice
import harness.campaign
import harness.execution
import harness.verdict  # noqa: F401

pytest_plugins = ["pytester"]


def _run(pytester: pytest.Pytester, *options: str) -> pytest.RunResult:
    pytester.makepyfile(test_any="def test_ran():\n    pass\n")
    return pytester.runpytest("-p", "no:randomly", "-p", "no:cacheprovider", *options)


def _usage_error(result: pytest.RunResult, says: str) -> None:
    assert result.ret == pytest.ExitCode.USAGE_ERROR, result.outlines + result.errlines
    err = "\n".join(result.errlines)
    assert f"ERROR: rover-harness: {says}" in err, err
    assert "Traceback" not in err
    assert "test_ran" not in "\n".join(result.outlines)  # no test ran


@pytest.mark.hostile("traceback")
@pytest.mark.parametrize("override", ["noequals", "a..b=1", "=3"])
def test_a_bad_rover_set_is_a_usage_error(pytester: pytest.Pytester, override: str) -> None:
    result = _run(pytester, "--rover-set", override)
    _usage_error(result, f"--rover-set {override!r}: expected key.path=value")


@pytest.mark.hostile("exit_code")
@pytest.mark.parametrize("kind", ["/dev/zero", "fifo", "garbage", "missing", "folder"])
def test_a_key_that_is_no_key_is_a_usage_error_before_anything_runs(
    pytester: pytest.Pytester, kind: str
) -> None:
    import os

    key = Path(pytester.path / kind) if kind != "/dev/zero" else Path(kind)
    if kind == "fifo":
        os.mkfifo(key)
    elif kind == "garbage":
        key.write_bytes(b"\x00\xff" * 50)
    elif kind == "folder":
        key.mkdir()
    result = _run(pytester, "--rover-key", str(key))
    _usage_error(result, f"--rover-key: {key}: ")


@pytest.mark.hostile("traceback")
def test_a_rover_out_that_is_a_file_is_a_usage_error(pytester: pytest.Pytester) -> None:
    (pytester.path / "afile").write_text("mine")
    result = _run(pytester, "--rover-out", "afile/runs")
    _usage_error(result, "--rover-out afile/runs: expected a folder, but afile is not one")
    assert (pytester.path / "afile").read_text() == "mine"


@pytest.mark.hostile("traceback")
@pytest.mark.parametrize(
    ("address", "says"),
    [
        ("localhost:99999", "the port must be 1 to 65535"),
        ("", "expected a value, found an empty string"),
        ("nohost", "expected HOST:PORT"),
    ],
)
def test_a_bad_rover_address_is_a_usage_error(
    pytester: pytest.Pytester, address: str, says: str
) -> None:
    result = _run(pytester, f"--rover-address={address}")
    _usage_error(result, "--rover-address")
    assert says in "\n".join(result.errlines)


@pytest.mark.hostile("silent")
def test_an_address_with_the_in_process_executor_is_a_usage_error(
    pytester: pytest.Pytester,
) -> None:
    result = _run(pytester, "--rover-executor", "inprocess", "--rover-address", "10.0.0.5:6379")
    _usage_error(result, "--rover-address 10.0.0.5:6379: the in-process executor joins no Ray")


@pytest.mark.hostile("traceback")
@pytest.mark.parametrize(("name", "value"), [("rover_workers", "many"), ("rover_executor", "k8s")])
def test_a_bad_ini_value_is_a_usage_error(pytester: pytest.Pytester, name: str, value: str) -> None:
    pytester.makeini(f"[pytest]\n{name} = {value}\n")
    result = _run(pytester)
    _usage_error(result, f"--{name.replace('_', '-')}: expected")
