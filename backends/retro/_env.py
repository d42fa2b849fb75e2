"""``RetroGameEnv``: any stable-retro game and state, headless, recording RAM-variable signals."""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any

import gymnasium
import numpy as np
import numpy.typing as npt

from backends._params import FromParams, integer
from backends.retro._roms import check_rom, setup_paths
from backends.retro._signals import SignalSpec, parse_signals
from backends.retro._smk import REQUIRED_VARIABLES, SmkRacingReward, racing_preset
from harness._lazy import require
from harness.campaign import ScenarioDraw, ScenarioPopulation
from harness.errors import BackendConfigError, BackendError, PolicyError
from harness.traces import MAX_STEPS

__all__ = ["RetroConfig", "RetroGameEnv", "retro_population"]

#: stable-retro's own action sets; a mapping of names to button lists makes a Discrete of its own.
ACTION_SETS = ("discrete", "multi_discrete", "filtered")
OBSERVATIONS = ("variables", "ram", "image")


def _retro() -> ModuleType:
    return require("stable_retro", "retro", "the stable-retro backend")


def _combos_from_text(lines: Sequence[object]) -> dict[str, list[str]]:
    """``["idle=", "fire=B", "fire_left=B+LEFT"]`` -> ``{"idle": [], "fire": ["B"], ...}``."""
    out: dict[str, list[str]] = {}
    for line in lines:
        name, eq, buttons = str(line).partition("=")
        name = name.strip()
        if not isinstance(line, str) or not eq or not name:
            raise BackendConfigError(
                f"parameter 'actions': expected 'name=BUTTON+BUTTON' (or 'name=' for none), "
                f"found {line!r}"
            )
        if name in out:
            raise BackendConfigError(f"parameter 'actions': {name!r} is listed twice")
        out[name] = [b.strip() for b in buttons.split("+") if b.strip()]
    return out


@dataclass(frozen=True)
class RetroConfig(FromParams):
    """What ``make_env(params)`` accepts for ``retro/<game>``.

    Attributes:
        game: stable-retro game id (``Airstriker-Genesis-v0``); the backend name's suffix.
        state: save state name (``None``: the game's default state).
        scenario: scenario name or ``.json`` path (``None``: ``scenario.json``).
        actions: ``"discrete"``, ``"multi_discrete"``, ``"filtered"`` (stable-retro's), or a
            list of named button combinations ``"name=B+LEFT"`` (``"idle="`` presses none):
            a ``Discrete`` over them, in order. A mapping ``name -> [buttons]`` works too.
        observation: ``"variables"`` (the RAM variables of ``data.json``, float32, in name
            order), ``"ram"`` or ``"image"``.
        frame_skip: emulator frames per step (the action is held, rewards summed).
        fps: emulator frames per second (60 for NTSC consoles): ``dt = frame_skip / fps``.
        max_steps: steps before the episode is truncated.
        noop_max: at reset, up to this many no-op frames drawn from the seed (varied starts).
        signals: derived signals (see ``backends.retro._signals``).
        reward: ``None`` (the scenario's reward), or for a racing game
            (``SuperMarioKart-Snes-v0``) the paper's racing reward: ``"pre"``, ``"post"`` or a
            mapping of terms (``backends.retro._smk``); what ``rover-harness train`` sets.

    >>> RetroConfig.from_params({"game": "Airstriker-Genesis-v0"}).frame_skip
    4
    """

    CONFIGURES = "the retro backend"

    game: str
    state: str | None = None
    scenario: str | None = None
    actions: str | Sequence[str] | Mapping[str, Sequence[str]] = "discrete"
    observation: str = "variables"
    frame_skip: int = 4
    fps: float = 60.0
    max_steps: int = 4500
    noop_max: int = 0
    signals: Sequence[str] | Mapping[str, Mapping[str, object]] = field(default_factory=tuple)
    reward: object = None

    def __post_init__(self) -> None:
        if not isinstance(self.game, str) or not self.game:
            raise BackendConfigError(f"parameter 'game' must be a game id, found {self.game!r}")
        if self.reward is not None:
            object.__setattr__(self, "reward", racing_preset(self.game, self.reward))
        for name in ("state", "scenario"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, str) or not value):
                raise BackendConfigError(f"parameter {name!r} must be a name, found {value!r}")
        if isinstance(self.actions, list | tuple):
            object.__setattr__(self, "actions", _combos_from_text(self.actions))
        if isinstance(self.actions, str):
            known = self.actions in ACTION_SETS
        else:
            known = isinstance(self.actions, Mapping) and bool(self.actions)
        if not known:
            raise BackendConfigError(
                f"parameter 'actions' must be one of {list(ACTION_SETS)} or a non-empty mapping "
                f"of names to button lists, found {self.actions!r}"
            )
        if self.observation not in OBSERVATIONS:
            raise BackendConfigError(
                f"parameter 'observation' must be one of {list(OBSERVATIONS)}, "
                f"found {self.observation!r}"
            )
        for name, low in (("frame_skip", 1), ("noop_max", 0)):
            integer(name, getattr(self, name), low=low)
        integer("max_steps", self.max_steps, high=MAX_STEPS)
        fps = self.fps
        if isinstance(fps, bool) or not isinstance(fps, int | float) or not 0 < fps < 1000:
            raise BackendConfigError(f"parameter 'fps' must be in (0, 1000), found {fps!r}")

    @classmethod
    def from_params(cls, params: Mapping[str, object] | None = None) -> RetroConfig:
        """Build from a campaign's ``params``; unknown keys and a missing ``game`` are errors."""
        given = set(params or {})
        if "game" not in given and given <= set(cls.accepted()):  # unknown keys are told first
            raise BackendConfigError("the retro backend needs a 'game' (the name retro/<game>)")
        return super().from_params(params)


def retro_population(cfg: RetroConfig) -> ScenarioPopulation:
    """What a retro rollout's seed draws: the number of no-op steps before play, 0 to
    ``noop_max``, each equally likely; fixed: the game and its start state."""
    state = f"state {cfg.state}" if cfg.state is not None else "the game's default state"
    fixed = (f"game {cfg.game} from {state}",)
    if cfg.noop_max == 0:
        return ScenarioPopulation(fixed=(*fixed, "no no-op steps before play"))
    n = cfg.noop_max + 1
    text = f"one of {n} counts 0 .. {cfg.noop_max} of no-op steps before play, equally likely"
    draw = ScenarioDraw(name="noops", kind="finite", values=n, description=text)
    return ScenarioPopulation(draws=(draw,), fixed=fixed)


class RetroGameEnv(gymnasium.Env[Any, Any]):
    """One stable-retro emulator behind the harness's backend contract.

    ``info["signals"]`` holds every RAM variable of the game's ``data.json`` (raw values,
    unit ``"1"``) and the derived signals of ``signals`` (with their units), plus ``t`` (s)
    and ``reward`` (the scenario's reward of the step). ``info["outcome"]`` is ``running``,
    ``done`` (the scenario's end condition, e.g. game over) or ``timeout``.

    stable-retro allows one emulator per process: the backend declares it
    (``envs_per_process = 1`` in ``harness.registry``) and the harness runs one env per worker
    process. A second env in the same process raises :class:`BackendError`.
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 - gymnasium's convention

    def __init__(self, render_mode: str | None = None, **params: object) -> None:
        if render_mode is not None:
            raise BackendConfigError(
                f"render_mode {render_mode!r} is not supported; the env runs headless (None)"
            )
        self.config = RetroConfig.from_params(params)
        self.render_mode = None
        retro = _retro()
        self._retro = retro
        setup_paths(retro)
        check_rom(retro, self.config.game)
        self._env = self._make(retro)
        self._buttons: list[str] = list(self._env.buttons)
        self._variables = tuple(sorted(self._env.data.lookup_all()))
        self._signals: tuple[SignalSpec, ...] = parse_signals(
            self.config.signals, self._variables, self._buttons
        )
        self._combos, self.action_space = self._action_space()
        self.observation_space = self._observation_space()
        self._racing: SmkRacingReward | None = None
        if self.config.reward is not None:
            missing = sorted(set(REQUIRED_VARIABLES) - set(self._variables))
            if missing:
                raise BackendConfigError(
                    f"retro game {self.config.game!r}: the racing reward reads {missing}, "
                    f"which its data.json does not define (it has {list(self._variables)})"
                )
            self._racing = SmkRacingReward(self.config.reward)  # type: ignore[arg-type]
        self._started = False
        self._done = False
        self._before: dict[str, float] | None = None

    def _make(self, retro: ModuleType) -> Any:
        cfg = self.config
        kinds = {
            "discrete": retro.Actions.DISCRETE,
            "multi_discrete": retro.Actions.MULTI_DISCRETE,
            "filtered": retro.Actions.FILTERED,
        }
        use = kinds[cfg.actions] if isinstance(cfg.actions, str) else retro.Actions.ALL
        obs = retro.Observations.IMAGE if cfg.observation == "image" else retro.Observations.RAM
        kwargs: dict[str, Any] = {
            "inttype": retro.data.Integrations.ALL,
            "use_restricted_actions": use,
            "obs_type": obs,
            "render_mode": None,
        }
        if cfg.state is not None:
            kwargs["state"] = cfg.state
        if cfg.scenario is not None:
            kwargs["scenario"] = cfg.scenario
        try:
            return retro.make(cfg.game, **kwargs)
        except RuntimeError as err:
            if "multiple emulator" in str(err):
                raise BackendError(
                    f"retro game {cfg.game!r}: stable-retro allows one emulator per process and "
                    "this process already holds one; close it first (the harness runs one "
                    "retro env per worker process)"
                ) from err
            raise BackendError(f"retro game {cfg.game!r}: {err}") from err
        except (FileNotFoundError, ValueError) as err:
            raise BackendConfigError(f"retro game {cfg.game!r}: {err}") from err

    def _action_space(self) -> tuple[list[npt.NDArray[np.uint8]] | None, gymnasium.Space[Any]]:
        actions = self.config.actions
        if isinstance(actions, str):
            return None, self._env.action_space
        combos = []
        for name, buttons in actions.items():
            if isinstance(buttons, str) or not isinstance(buttons, Sequence):
                raise BackendConfigError(
                    f"action {name!r}: expected a list of buttons, found {buttons!r}"
                )
            mask = np.zeros(len(self._buttons), dtype=np.uint8)
            for b in buttons:
                if b not in self._buttons:
                    raise BackendConfigError(
                        f"action {name!r}: unknown button {b!r}; the game's buttons are "
                        f"{self._buttons}"
                    )
                mask[self._buttons.index(b)] = 1
            combos.append(mask)
        return combos, gymnasium.spaces.Discrete(len(combos))

    def _observation_space(self) -> gymnasium.Space[Any]:
        if self.config.observation != "variables":
            return self._env.observation_space  # type: ignore[no-any-return]
        n = len(self._variables)
        return gymnasium.spaces.Box(-(2.0**32), 2.0**32, shape=(n,), dtype=np.float32)

    @property
    def dt(self) -> float:
        """Time between two samples (s): ``frame_skip / fps``."""
        return self.config.frame_skip / self.config.fps

    @property
    def reset_options(self) -> tuple[str, ...]:
        """None: ``reset(options=...)`` takes no options (the game starts from its state)."""
        return ()

    @property
    def signal_units(self) -> dict[str, str]:
        """Unit of every signal: raw RAM variables are ``"1"``."""
        units = {"t": "s", "reward": "1"}
        units.update(dict.fromkeys(self._variables, "1"))
        units.update({s.name: s.unit for s in self._signals})
        return units

    @property
    def variables(self) -> tuple[str, ...]:
        """The game's RAM variables (``data.json``), in observation order."""
        return self._variables

    @property
    def buttons(self) -> tuple[str, ...]:
        """The console pad's buttons, in stable-retro's order."""
        return tuple(self._buttons)

    def _emulator_action(self, action: Any) -> tuple[Any, frozenset[str]]:
        """What the emulator is given for ``action``, and the buttons it presses."""
        if self._combos is not None:
            move = mask = self._combos[int(action)]
        else:
            move, mask = action, self._env.action_to_array(action)[0]
        return move, frozenset(b for b, on in zip(self._buttons, mask, strict=True) if on)

    def _sense(
        self, raw_obs: Any, pressed: frozenset[str], reward: float
    ) -> tuple[Any, dict[str, float]]:
        values = {k: float(v) for k, v in self._env.data.lookup_all().items()}
        signals: dict[str, float] = {"t": self._steps * self.dt, "reward": reward}
        signals.update({v: values[v] for v in self._variables})
        for spec in self._signals:
            signals[spec.name] = spec.value(values, self._before, pressed, self.dt)
        self._before = values
        if self.config.observation == "variables":
            obs = np.array([values[v] for v in self._variables], dtype=np.float32)
        else:
            obs = raw_obs
        return obs, signals

    def scenario_population(self, varied: Collection[str]) -> ScenarioPopulation:
        """What each rollout's seed draws and what is fixed (:func:`retro_population`; the
        backend takes no reset options, so ``varied`` is empty)."""
        del varied
        return retro_population(self.config)

    def reset(
        self, *, seed: int | None = None, options: Mapping[str, object] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Restart the game's state; ``noop_max`` no-op frames drawn from the seed follow."""
        super().reset(seed=seed)
        if options:
            raise BackendConfigError(
                f"the retro backend takes no reset options, found {sorted(options)}"
            )
        obs, _ = self._env.reset(seed=seed)
        noops = int(self.np_random.integers(0, self.config.noop_max + 1))
        space = self._env.action_space
        idle: Any = (
            0
            if isinstance(space, gymnasium.spaces.Discrete)
            else np.zeros(space.shape, dtype=space.dtype)
        )
        for _ in range(noops):
            obs, *_ = self._env.step(idle)
        self._steps, self._before = 0, None
        self._started, self._done = True, False
        obs, signals = self._sense(obs, frozenset(), 0.0)
        if self._racing is not None:
            assert self._before is not None
            self._racing.reset(self._before)
        return obs, {"signals": signals, "outcome": "running"}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Hold the action for ``frame_skip`` frames."""
        if not self._started:
            raise BackendError("step() called before reset(); call reset() first")
        if self._done:
            raise BackendError("step() called after the episode ended; call reset()")
        if not self.action_space.contains(action):
            raise PolicyError(f"action {action!r} is outside the action space {self.action_space}")
        move, pressed = self._emulator_action(action)
        total, done = 0.0, False
        obs: Any = None
        for _ in range(self.config.frame_skip):
            obs, reward, done, _, _ = self._env.step(move)
            total += float(reward)
            if done:
                break
        self._steps += 1
        timeout = not done and self._steps >= self.config.max_steps
        self._done = done or timeout
        obs, signals = self._sense(obs, pressed, total)
        info: dict[str, Any] = {}
        if self._racing is not None:
            assert self._before is not None
            terms = self._racing.step(self._before, finished=done)
            total = signals["reward"] = terms.total
            info["reward_terms"] = terms
        outcome = "done" if done else ("timeout" if timeout else "running")
        if not all(math.isfinite(v) for v in signals.values()):
            raise BackendError(
                f"retro game {self.config.game!r}: a signal is not finite: {signals}"
            )
        info.update(signals=signals, outcome=outcome)
        return obs, total, bool(done), bool(timeout), info

    def close(self) -> None:
        """Release the emulator (so that another one may start in this process)."""
        env = self.__dict__.pop("_env", None)
        if env is not None:
            env.close()
            del env
            import gc

            gc.collect()
        super().close()
