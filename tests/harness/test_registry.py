"""Backend names resolve by string; errors name what is known and how to install extras."""

from __future__ import annotations

import re
import subprocess
import sys
import textwrap
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from harness import registry
from harness.errors import BackendConfigError, BackendError, MissingExtraError


@pytest.fixture
def scratch_backends() -> Iterator[list[str]]:
    """Names registered by a test, removed afterwards."""
    names: list[str] = []
    yield names
    for name in names:
        registry.unregister_backend(name)


@pytest.fixture
def tmp_module(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Callable[[str, str], str]:
    """Write a module into a directory on sys.path; returns a writer."""
    monkeypatch.syspath_prepend(str(tmp_path))

    def write(name: str, source: str) -> str:
        (tmp_path / f"{name}.py").write_text(textwrap.dedent(source))
        sys.modules.pop(name, None)
        return name

    return write


def _run(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=Path(__file__).resolve().parents[2],
        check=False,
    )


def test_builtin_name_resolves_to_the_pybullet_factory() -> None:
    target = registry.resolve("pybullet/turtlebot3-nav")
    assert target == registry.BackendTarget(
        "backends.pybullet:make_env",
        "backends.pybullet:make_vec_env",
        "pybullet",
        None,
        2.0,
        deterministic=True,
    )
    assert "pybullet/turtlebot3-nav" in registry.known_backends()


def test_only_the_simulators_that_say_so_are_deterministic() -> None:
    """A re-run of a registered experiment spends no error only on these (the run registry)."""
    assert registry.is_deterministic("pybullet/kart-circuit")
    for robot in ("ros2/turtlebot3-nav", "zenoh/turtlebot3-nav", "retro/Pong-Atari2600-v0"):
        assert not registry.is_deterministic(robot)
    assert not registry.is_deterministic("no/such-backend")
    registry.register_backend("demo/sim", "my_pkg.envs:make_env", deterministic=True, replace=True)
    registry.register_backend("demo/robot", "my_pkg.envs:make_env", replace=True)
    try:
        assert registry.is_deterministic("demo/sim")
        assert not registry.is_deterministic("demo/robot")
    finally:
        registry.unregister_backend("demo/sim")
        registry.unregister_backend("demo/robot")


def test_unknown_name_lists_the_known_ones() -> None:
    with pytest.raises(
        BackendConfigError, match=r"unknown backend 'gazebo/x'.*pybullet/turtlebot3-nav"
    ):
        registry.make_env("gazebo/x")


def test_importing_the_registry_imports_no_backend() -> None:
    proc = _run(
        """
        import sys
        import harness.registry as r
        r.known_backends()
        heavy = [m for m in ("backends", "backends.pybullet", "pybullet", "gymnasium", "torch")
                 if m in sys.modules]
        print(heavy)
        """
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


@pytest.mark.pybullet
def test_make_env_builds_the_turtlebot_env_with_params() -> None:
    env = registry.make_env("pybullet/turtlebot3-nav", {"layout": "empty", "max_steps": 7})
    try:
        assert type(env).__name__ == "TurtleBot3NavEnv"
        assert env.unwrapped.config.max_steps == 7  # type: ignore[attr-defined]
        _, info = env.reset(seed=0)
        assert "signals" in info
    finally:
        env.close()


@pytest.mark.pybullet
def test_make_vec_env_builds_k_robots() -> None:
    vec = registry.make_vec_env("pybullet/turtlebot3-nav", 3, {"layout": "empty"})
    try:
        obs, infos = vec.reset(seeds=[1, 2, 3])
        assert obs.shape == (3, 26)
        assert infos["signals"]["x"].shape == (3,)
    finally:
        vec.close()


@pytest.mark.pybullet
def test_backend_parameter_errors_pass_through() -> None:
    with pytest.raises(BackendConfigError, match=r"unknown parameter\(s\) \['colour'\]"):
        registry.make_env("pybullet/turtlebot3-nav", {"colour": "red"})


def test_registered_backend_is_imported_by_string(
    tmp_module: Callable[[str, str], str], scratch_backends: list[str]
) -> None:
    mod = tmp_module(
        "rover_demo_backend",
        """
        import gymnasium as gym

        class Demo(gym.Env):
            observation_space = gym.spaces.Discrete(2)
            action_space = gym.spaces.Discrete(2)
            def __init__(self, params):
                self.params = params

        def make_env(params):
            return Demo(params)

        def not_an_env(params):
            return object()
        """,
    )
    registry.register_backend("demo/ok", f"{mod}:make_env")
    registry.register_backend("demo/bad", f"{mod}:not_an_env")
    registry.register_backend("demo/noattr", f"{mod}:nope")
    scratch_backends += ["demo/ok", "demo/bad", "demo/noattr"]
    env = registry.make_env("demo/ok", {"a": 1})
    assert env.params == {"a": 1}  # type: ignore[attr-defined]
    assert registry.make_vec_env("demo/ok", 2) is None  # no batched env
    with pytest.raises(BackendError, match=r"returned object, expected a gymnasium.Env"):
        registry.make_env("demo/bad")
    with pytest.raises(BackendConfigError, match=r"has no callable 'nope'"):
        registry.make_env("demo/noattr")
    with pytest.raises(BackendConfigError, match="already registered"):
        registry.register_backend("demo/ok", f"{mod}:make_env")


def test_missing_dependency_raises_missing_extra_with_the_pip_line(
    tmp_module: Callable[[str, str], str], scratch_backends: list[str]
) -> None:
    mod = tmp_module("rover_needs_missing", "import rover_not_installed_xyz\n")
    registry.register_backend("demo/missing", f"{mod}:make_env", extra="pybullet")
    scratch_backends.append("demo/missing")
    with pytest.raises(MissingExtraError) as info:
        registry.make_env("demo/missing")
    msg = str(info.value)
    assert "pip install 'rover-harness[pybullet]'" in msg
    assert "rover_not_installed_xyz" in msg


def test_missing_backend_module_is_a_config_error(scratch_backends: list[str]) -> None:
    registry.register_backend("demo/nomod", "rover_no_such_module_abc:make_env")
    scratch_backends.append("demo/nomod")
    with pytest.raises(
        BackendConfigError, match=r"module 'rover_no_such_module_abc'.*cannot be found"
    ):
        registry.make_env("demo/nomod")


@pytest.mark.parametrize("target", ["no_colon", "a:b:c", ":attr", 3])
def test_bad_targets_are_refused(target: object) -> None:
    with pytest.raises(BackendConfigError, match="'module:attr'"):
        registry.register_backend("demo/never", target)  # type: ignore[arg-type]


@pytest.mark.pybullet
def test_without_pybullet_the_turtlebot_backend_names_the_extra() -> None:
    proc = _run(
        """
        import sys
        sys.modules["pybullet"] = None  # what an environment without the extra looks like
        from harness.errors import MissingExtraError
        from harness.registry import make_env
        try:
            make_env("pybullet/turtlebot3-nav")
        except MissingExtraError as err:
            print("OK", err)
        """
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("OK")
    assert "pip install 'rover-harness[pybullet]'" in proc.stdout


def test_entry_points_are_read(monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib.metadata as md

    ep = md.EntryPoint("thirdparty/sim", "thirdparty_pkg.envs:make_env", registry.ENTRY_POINT_GROUP)

    def fake_entry_points(*, group: str) -> list[md.EntryPoint]:
        return [ep] if group == registry.ENTRY_POINT_GROUP else []

    monkeypatch.setattr(registry.importlib.metadata, "entry_points", fake_entry_points)
    assert "thirdparty/sim" in registry.known_backends()
    assert registry.resolve("thirdparty/sim").factory == "thirdparty_pkg.envs:make_env"


def test_a_factory_named_directly_resolves_and_builds_with_the_params(
    tmp_module: Callable[[str, str], str],
) -> None:
    mod = tmp_module(
        "rover_direct_factory",
        """
        import gymnasium

        class Demo(gymnasium.Env):
            def __init__(self, params):
                self.params = params

        def make(params):
            return Demo(params)
        """,
    )
    assert registry.resolve(f"{mod}:make") == registry.BackendTarget(f"{mod}:make")
    env = registry.make_env(f"{mod}:make", {"wall": 2.0})
    assert env.params == {"wall": 2.0}  # type: ignore[attr-defined]


@pytest.mark.parametrize(
    "name", ["./envs/cart.py:make_cart", "envs/cart:make", "cart.py:make", r"C:\envs\cart:make"]
)
def test_a_file_path_is_refused_with_the_install_line(name: str) -> None:
    with pytest.raises(BackendConfigError) as info:
        registry.resolve(name)
    assert "never imports code from a folder beside a campaign" in str(info.value)
    assert "pip install -e" in str(info.value)


def test_env_code_digests_the_factory_package_without_importing_it(tmp_path: Path) -> None:
    from harness.policy import package_digest

    pkg = tmp_path / "rover_unimported_env"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("raise SystemExit('imported')\n")
    (pkg / "envs.py").write_text("def make(params): ...\n")
    sys.path.insert(0, str(tmp_path))
    try:
        code = registry.env_code("rover_unimported_env.envs:make")
        assert code is not None
        assert "rover_unimported_env" not in sys.modules
        assert code.digest == package_digest(pkg)
        assert (code.package, code.distribution, code.version) == (
            "rover_unimported_env",
            None,
            None,
        )
        (pkg / "envs.py").write_text("def make(params): return 1\n")
        assert registry.env_code("rover_unimported_env.envs:make").digest != code.digest  # type: ignore[union-attr]
    finally:
        sys.path.remove(str(tmp_path))
    # what verify does: the factory a verdict names, not installed here
    assert registry.env_code("x", "rover_unimported_env.envs:make") is None
    with pytest.raises(BackendConfigError, match="no module 'rover_unimported_env'"):
        registry.env_code("rover_unimported_env.envs:make")


def test_the_harness_own_backends_have_no_env_code() -> None:
    assert registry.env_code("pybullet/kart-circuit") is None
    assert registry.env_code("retro/Airstriker-Genesis-v0") is None
    assert registry.env_code("x", "backends.pybullet:make_env") is None


@pytest.mark.parametrize(
    ("name", "said"),
    [
        ("subprocess:run", "'subprocess' is the standard library, not an env's package"),
        ("os:system", "'os' is the standard library"),
        ("backends.pybullet:make_env", "'backends' is the harness's own"),
        ("numpy:zeros", "package 'numpy' is installed by numpy, which declares no"),
    ],
)
def test_a_factory_named_directly_is_never_just_any_callable(name: str, said: str) -> None:
    """A campaign (a verdict's, under ``verify --replay``) chooses the name: it cannot make
    the harness call ``subprocess.run(params)``."""
    with pytest.raises(BackendConfigError, match=re.escape(said)):
        registry.make_env(name, {"/bin/touch": 1, "/tmp/rover-pwned": 2})
    assert not Path("/tmp/rover-pwned").exists()
