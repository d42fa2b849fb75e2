"""Backend names -> factories, resolved by ``importlib`` string only when an env is made.

The harness never imports ``backends`` (or pybullet, gymnasium ...) itself: a campaign names a
backend (``"pybullet/turtlebot3-nav"``) and this module turns the name into a
``"module:attr"`` target, imports it on demand, and calls it with the campaign's parameters.

Backends come from four places, looked up in this order: :func:`register_backend` calls,
the entry point group ``rover_harness.backends`` of installed distributions (name = backend
name, value = ``"module:attr"``), the built-in table below, and a name that is itself a
factory's ``"module:attr"`` (``"my_pkg.envs:make_cart"``), imported from the installed
environment: from a package of the user's own folder on ``PYTHONPATH``, or of a distribution
that declares ``rover_harness.backends`` entry points (never the standard library or another
distribution's callable: a campaign chooses the name). A file path
(``"./envs/cart.py:make_cart"``) is refused: the harness never imports code from a folder
beside a campaign (install the package, ``pip install -e``).

A backend outside the harness's own ``backends`` package is bound to its code: :func:`env_code`
digests its factory's whole top-level package (found and hashed without importing anything)
and names the distribution that installed it, for the verdict.

>>> "pybullet/turtlebot3-nav" in known_backends()
True
>>> resolve("pybullet/turtlebot3-nav").factory
'backends.pybullet:make_env'

A *family* name covers many backends at once: ``"retro/<game>"`` is any stable-retro game, and
its factory receives ``<game>`` as the ``game`` parameter.

>>> resolve("retro/Airstriker-Genesis-v0").envs_per_process
1
"""

from __future__ import annotations

import importlib
import importlib.metadata
import importlib.util
import re
import sys
from collections.abc import Callable, Mapping
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

from harness._lazy import require
from harness.errors import BackendConfigError, BackendError, HarnessError, MissingExtraError

if TYPE_CHECKING:
    import gymnasium

__all__ = [
    "DEFAULT_ENV_MEMORY_MB",
    "ENTRY_POINT_GROUP",
    "BackendTarget",
    "EnvCode",
    "env_code",
    "env_memory",
    "envs_per_process",
    "is_deterministic",
    "known_backends",
    "make_env",
    "make_vec_env",
    "register_backend",
    "resolve",
    "unregister_backend",
]

#: Entry point group through which installed distributions contribute backends.
ENTRY_POINT_GROUP = "rover_harness.backends"


class BackendTarget(NamedTuple):
    """Where a backend lives.

    Attributes:
        factory: ``"module:attr"`` of ``make_env(params) -> gymnasium.Env``.
        vec_factory: ``"module:attr"`` of ``make_vec_env(num_envs, params)``, or ``None`` when
            the backend has no batched env.
        extra: the ``rover-harness[extra]`` that installs its dependencies, if any.
        envs_per_process: most envs of this backend one process may hold at once (``None``:
            no limit). stable-retro allows one emulator per process, so its backends say 1 and
            the execution layer runs one env per worker process (see ``envs_per_process``).
        env_memory_mb: the memory one more env of this backend takes in a worker (MB), from
            which a batch's memory is estimated before any worker starts (``None``:
            :data:`DEFAULT_ENV_MEMORY_MB`).
        deterministic: a simulator whose rollouts are a function of their seed and the policy:
            a re-run of the same experiment reproduces the same traces, so it is no new chance
            of a false certificate (``harness.verdict`` registry). ``False`` (every run a new
            draw) for real robots and for any backend that does not say so.
    """

    factory: str
    vec_factory: str | None = None
    extra: str | None = None
    envs_per_process: int | None = None
    env_memory_mb: float | None = None
    deterministic: bool = False


#: The memory estimate of one env of a backend that declares none (MB).
DEFAULT_ENV_MEMORY_MB = 64.0


# Memory per env measured with one client of K robots (TurtleBot3: under 1 MB a robot) and
# with single envs (a kart: about 30 MB, a client each), rounded up.
_TURTLEBOT3 = BackendTarget(
    "backends.pybullet:make_env",
    "backends.pybullet:make_vec_env",
    "pybullet",
    env_memory_mb=2.0,
    deterministic=True,
)

_KART = BackendTarget(
    "backends.pybullet:make_kart_env", None, "pybullet", env_memory_mb=40.0, deterministic=True
)

_BUILTIN: dict[str, BackendTarget] = {
    "pybullet/turtlebot3-nav": _TURTLEBOT3,
    "rover/TurtleBot3Nav-v0": _TURTLEBOT3,  # the gymnasium id, accepted as an alias
    "pybullet/kart-circuit": _KART,
    "rover/KartCircuit-v1": _KART,
    "ros2/turtlebot3-nav": BackendTarget("backends.ros2:make_env", None, "ros2"),
    "zenoh/turtlebot3-nav": BackendTarget("backends.zenoh:make_env", None, "zenoh"),
}

#: Name prefix -> target; the rest of the name is passed as the ``game`` parameter.
_FAMILIES: dict[str, BackendTarget] = {
    "retro/": BackendTarget("backends.retro:make_env", None, "retro", envs_per_process=1),
}

_registered: dict[str, BackendTarget] = {}


def _check_target(text: object, what: str) -> str:
    if not isinstance(text, str) or text.count(":") != 1 or not all(text.split(":")):
        raise BackendConfigError(f"{what} must be a 'module:attr' string, found {text!r}")
    return text


def register_backend(
    name: str,
    target: str,
    *,
    vec_target: str | None = None,
    extra: str | None = None,
    envs_per_process: int | None = None,
    replace: bool = False,
    deterministic: bool = False,
) -> None:
    """Make ``name`` resolve to the factory ``target`` (``"module:attr"``).

    Nothing is imported here; the target is imported by :func:`make_env`. Registering a name
    that already exists is an error unless ``replace`` is set. ``deterministic``: see
    :class:`BackendTarget` (say it only of a simulator whose traces a seed reproduces).

    >>> register_backend("demo/doctest", "my_pkg.envs:make_env", extra="pybullet", replace=True)
    >>> resolve("demo/doctest").extra
    'pybullet'
    >>> unregister_backend("demo/doctest")
    """
    if not isinstance(name, str) or not name:
        raise BackendConfigError(f"a backend name must be a non-empty string, found {name!r}")
    _check_target(target, f"backend {name!r}: target")
    if vec_target is not None:
        _check_target(vec_target, f"backend {name!r}: vec_target")
    if not replace and name in _known():
        raise BackendConfigError(
            f"backend {name!r} is already registered (as {_known()[name].factory!r}); "
            "pass replace=True to override it"
        )
    if envs_per_process is not None and (
        isinstance(envs_per_process, bool)
        or not isinstance(envs_per_process, int)
        or envs_per_process < 1
    ):
        raise BackendConfigError(
            f"backend {name!r}: envs_per_process must be a positive integer or None, "
            f"found {envs_per_process!r}"
        )
    _registered[name] = BackendTarget(
        target, vec_target, extra, envs_per_process, deterministic=bool(deterministic)
    )


def unregister_backend(name: str) -> None:
    """Forget a name added with :func:`register_backend` (built-ins and entry points stay)."""
    if _registered.pop(name, None) is None:
        raise BackendConfigError(f"backend {name!r} was not added with register_backend")


def _entry_points() -> dict[str, BackendTarget]:
    found: dict[str, BackendTarget] = {}
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        found[ep.name] = BackendTarget(ep.value)
    return found


def _known() -> dict[str, BackendTarget]:
    return {**_BUILTIN, **_entry_points(), **_registered}


def known_backends() -> tuple[str, ...]:
    """Every backend name that resolves, sorted (families as ``"retro/<game>"``)."""
    return tuple(sorted([*_known(), *(f"{prefix}<game>" for prefix in _FAMILIES)]))


def _family(name: str) -> tuple[str, BackendTarget] | None:
    for prefix, target in _FAMILIES.items():
        if name.startswith(prefix) and len(name) > len(prefix):
            return name[len(prefix) :], target
    return None


#: Top-level packages whose sources the verdict's ``code`` digest already covers.
_HARNESS_PACKAGES = ("harness", "backends")

#: A factory named directly: dotted module, one attribute.
FACTORY_NAME = r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*:[A-Za-z_][A-Za-z0-9_]*$"

#: What a file path given as a backend is told.
FILE_REFUSAL = (
    "backend {name!r} names a file; the harness never imports code from a folder beside a "
    "campaign. Install the env's package (pip install -e <its project folder>) and name its "
    "factory as 'module:attr' (e.g. 'my_pkg.envs:make_env') or by its "
    f"{ENTRY_POINT_GROUP!r} entry point"
)


def is_file_path(name: str) -> bool:
    """Whether a backend name reads as a file path with an attribute (``./envs/cart.py:f``).

    >>> is_file_path("./envs/cart.py:make_cart"), is_file_path("my_pkg.envs:make_cart")
    (True, False)
    """
    head = name.rpartition(":")[0]
    return ":" in name and ("/" in head or "\\" in head or head.endswith(".py"))


@lru_cache(maxsize=4)
def _distributions(path: tuple[str, ...]) -> Mapping[str, list[str]]:
    """Top-level module -> the distributions that install it, for one ``sys.path``."""
    del path  # the cache key: what packages_distributions() reads
    return importlib.metadata.packages_distributions()


def _declares_backends(distribution: str) -> bool:
    try:
        found = importlib.metadata.distribution(distribution).entry_points
    except importlib.metadata.PackageNotFoundError:
        return False
    return bool(found.select(group=ENTRY_POINT_GROUP))


def _direct(name: str) -> BackendTarget:
    """A factory named as ``module:attr``, if its package may provide envs (nothing imported).

    A campaign (and so a verdict ``verify --replay`` re-runs) chooses this name, so it may not
    name just any callable of the environment (``subprocess:run``): the top-level package must
    be on the import path without a distribution (the user's own folder on ``PYTHONPATH``) or
    come from a distribution that declares ``rover_harness.backends`` entry points; never the
    standard library, nor the harness's own packages (named by their registered names).
    """
    top = name.partition(":")[0].partition(".")[0]
    if top in sys.stdlib_module_names or top in _HARNESS_PACKAGES:
        what = "the standard library" if top in sys.stdlib_module_names else "the harness's own"
        raise BackendConfigError(
            f"backend {name!r}: {top!r} is {what}, not an env's package; name a factory of "
            "your env's package, or a registered backend"
        )
    distributions = sorted(_distributions(tuple(sys.path)).get(top, ()))
    if distributions and not any(_declares_backends(d) for d in distributions):
        raise BackendConfigError(
            f"backend {name!r}: package {top!r} is installed by {', '.join(distributions)}, "
            f"which declares no {ENTRY_POINT_GROUP!r} entry point; a factory named directly "
            "must come from a package that declares one (an env provider) or from your own "
            "folder on PYTHONPATH"
        )
    return BackendTarget(name)


def resolve(name: str) -> BackendTarget:
    """The target of ``name``, or a :class:`BackendConfigError` listing the known names."""
    known = _known()
    if isinstance(name, str) and name in known:
        return known[name]
    family = _family(name) if isinstance(name, str) else None
    if family is not None:
        return family[1]
    if isinstance(name, str) and is_file_path(name):
        raise BackendConfigError(FILE_REFUSAL.format(name=name))
    if isinstance(name, str) and re.fullmatch(FACTORY_NAME, name):
        return _direct(name)
    raise BackendConfigError(
        f"unknown backend {name!r}; known backends: {', '.join(known_backends())} "
        f"(add one with harness.registry.register_backend or the {ENTRY_POINT_GROUP!r} "
        "entry point group, or name a factory of an installed package as 'module:attr')"
    )


def env_memory(name: str) -> int:
    """The memory (bytes) one env of backend ``name`` is estimated to take in a worker.

    >>> env_memory("pybullet/turtlebot3-nav") == 2 << 20
    True
    """
    declared = resolve(name).env_memory_mb
    return int((DEFAULT_ENV_MEMORY_MB if declared is None else declared) * (1 << 20))


def is_deterministic(name: str) -> bool:
    """Whether backend ``name`` declares itself a deterministic simulator (:class:`BackendTarget`).

    >>> is_deterministic("pybullet/turtlebot3-nav"), is_deterministic("zenoh/turtlebot3-nav")
    (True, False)
    """
    try:
        return resolve(name).deterministic
    except BackendConfigError:
        return False


def envs_per_process(name: str) -> int | None:
    """How many envs of backend ``name`` one process may hold at once (``None``: no limit).

    >>> envs_per_process("pybullet/turtlebot3-nav"), envs_per_process("retro/Pong-Atari2600-v0")
    (None, 1)
    """
    return resolve(name).envs_per_process


def _load(name: str, target: str, extra: str | None) -> Callable[..., Any]:
    module_name, attr = target.split(":")
    try:
        module = importlib.import_module(module_name)
    except HarnessError:
        raise  # e.g. MissingExtraError raised by the backend's own lazy import
    except ImportError as err:
        missing = err.name or ""
        ours = missing and (module_name == missing or module_name.startswith(missing + "."))
        if ours:
            raise BackendConfigError(
                f"backend {name!r} points at module {module_name!r}, which cannot be found"
            ) from err
        if extra is None:
            raise BackendError(
                f"backend {name!r}: importing {module_name!r} failed: {err}"
            ) from err
        raise MissingExtraError(f"backend {name!r}", extra, module=missing or None) from err
    factory = getattr(module, attr, None)
    if not callable(factory):
        raise BackendConfigError(
            f"backend {name!r}: module {module_name!r} has no callable {attr!r}"
        )
    return factory  # type: ignore[no-any-return]


def _call(name: str, factory: Callable[..., Any], *args: object) -> Any:
    try:
        return factory(*args)
    except HarnessError:
        raise
    except Exception as err:
        raise BackendError(f"backend {name!r}: creating the env failed: {err!r}") from err


def _params(name: str, params: Mapping[str, object] | None) -> dict[str, object]:
    if params is not None and not isinstance(params, Mapping):
        raise BackendConfigError(
            f"backend {name!r}: params must be a mapping, found {type(params).__name__}"
        )
    out = dict(params or {})
    family = None if name in _known() else _family(name)
    if family is not None:
        game = out.setdefault("game", family[0])
        if game != family[0]:
            raise BackendConfigError(
                f"backend {name!r}: parameter 'game' is {game!r}, but the name says {family[0]!r}"
            )
    return out


def make_env(name: str, params: Mapping[str, object] | None = None) -> gymnasium.Env[Any, Any]:
    """Build one env of backend ``name`` with the campaign's ``params``.

    Raises:
        BackendConfigError: unknown name (the message lists the known ones), or bad target.
        MissingExtraError: the backend's optional dependencies are not installed (the message
            gives the ``pip install 'rover-harness[extra]'`` line).
        BackendError: the factory failed or did not return a ``gymnasium.Env``.
    """
    target = resolve(name)
    env = _call(name, _load(name, target.factory, target.extra), _params(name, params))
    gym = require("gymnasium", target.extra or "pybullet", f"backend {name!r}")
    if not isinstance(env, gym.Env):
        raise BackendError(
            f"backend {name!r}: {target.factory} returned {type(env).__name__}, "
            "expected a gymnasium.Env"
        )
    return env  # type: ignore[no-any-return]


def make_vec_env(name: str, num_envs: int, params: Mapping[str, object] | None = None) -> Any:
    """Build the batched env of backend ``name`` (K robots), or ``None`` if it has none.

    The batched env follows ``harness.execution.BatchEnv``: ``reset(seeds=, options=)``,
    ``step(actions[K])``, per-robot ``info["signals"]`` arrays, no auto-reset.
    """
    target = resolve(name)
    if target.vec_factory is None:
        return None
    if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
        raise BackendConfigError(
            f"backend {name!r}: num_envs must be a positive integer, found {num_envs!r}"
        )
    factory = _load(name, target.vec_factory, target.extra)
    return _call(name, factory, num_envs, _params(name, params))


class EnvCode(NamedTuple):
    """The code of a backend outside the harness: its factory, the factory's top-level package
    (or module file) and its :func:`harness.policy.package_digest`, and the distribution that
    installed the package (``None``: on the import path without one, e.g. ``PYTHONPATH``)."""

    factory: str
    package: str
    digest: str
    distribution: str | None
    version: str | None


def _package_root(top: str, name: str) -> Path | None:
    """The folder (or module file) of top-level module ``top``, found without importing it."""
    from harness.policy import SplitPackageError, module_root

    try:
        found = module_root(top)
    except ImportError:
        return None
    except SplitPackageError as err:
        raise BackendConfigError(
            f"backend {name!r}: {err}; its code cannot be bound to one digest"
        ) from err
    return found if isinstance(found, Path) else None


def _distribution(top: str) -> tuple[str | None, str | None]:
    names = sorted(_distributions(tuple(sys.path)).get(top, ()))
    if not names:
        return None, None
    try:
        return names[0], importlib.metadata.version(names[0])
    except importlib.metadata.PackageNotFoundError:
        return names[0], None


def env_code(name: str, factory: str | None = None) -> EnvCode | None:
    """The code of backend ``name`` as installed here, or ``None`` for one of the harness's own
    backends (covered by ``harness.provenance.code_identity``) or, with ``factory`` given (what
    a verdict names), when that factory's package is not installed here.

    Nothing is imported: the top-level package is found on the import path and hashed
    (every file but ``__pycache__``, as ``harness.policy.package_digest`` does).

    >>> env_code("pybullet/turtlebot3-nav") is None
    True

    Raises:
        BackendConfigError: the name is unknown, or its package is not installed (without
            ``factory``), is a namespace package spread over several folders, or holds a
            symbolic link or a special file.
    """
    from harness.errors import PolicyError
    from harness.policy import package_digest

    target = factory if factory is not None else resolve(name).factory
    top = target.partition(":")[0].partition(".")[0]
    if top in _HARNESS_PACKAGES:
        return None
    root = _package_root(top, name)
    if root is None:
        if factory is not None:
            return None
        raise BackendConfigError(
            f"backend {name!r}: no module {top!r} on the import path; install the env's package "
            "(pip install -e <its project folder>)"
        )
    try:
        digest = package_digest(root)
    except (PolicyError, OSError) as err:
        raise BackendConfigError(
            f"backend {name!r}: cannot hash the package {root}: {err}"
        ) from err
    distribution, version = _distribution(top)
    return EnvCode(target, top, digest, distribution, version)
