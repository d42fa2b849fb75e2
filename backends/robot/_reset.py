"""Between rollouts: bring the robot to a start pose, and start only once it stands still."""

from __future__ import annotations

import math
import secrets
import select
import sys
import time
from typing import TYPE_CHECKING, Protocol

from backends.robot._config import ResetMode
from backends.robot._msgs import Odom, Topic
from backends.turtlebot3 import wrap_angle
from harness.errors import BackendError, RobotLinkError

if TYPE_CHECKING:
    from backends.robot._config import RobotConfig
    from backends.robot._msgs import Codec
    from backends.robot._sensors import Sensors
    from backends.robot._transport import Transport

__all__ = ["ResetProcedure", "ResettableRobot"]


class ResettableRobot(Protocol):
    """What a reset needs of the robot env (``RobotNavEnv`` is one): no import back up."""

    config: RobotConfig
    transport: Transport
    sensors: Sensors
    codec: Codec

    def command(self, v: float, w: float) -> tuple[float, float]: ...

    def emergency_stop(self) -> None: ...


class ResetProcedure:
    """The reset of ``env.config.reset``, then the stillness check; returns the start pose."""

    def __init__(self, env: ResettableRobot) -> None:
        self.env = env
        self.cfg = env.config

    def run(self, home: Odom | None) -> Odom:
        self.wait_fresh("before the reset")
        others = self.env.transport.other_drivers()
        if others:
            raise BackendError(
                f"{self.env.transport.name} robot {self.cfg.namespace!r}: {others} other "
                "node(s) command it (cmd_vel publishers or harness drivers: teleop, a second "
                "worker?); one rollout at a time per robot: stop them, or give each worker its "
                "own robot (execution.robots)"
            )
        mode = self.cfg.reset
        if mode is ResetMode.RETURN and home is not None:
            self.drive_to(home)
        elif mode is ResetMode.OPERATOR:
            self.await_operator()
        return self.wait_still()

    # ------------------------------------------------------------ sensors
    def wait_fresh(self, when: str) -> None:
        """Fresh odometry and scan, and the robot listening to ``cmd_vel`` (else the first
        commands of a rollout could go nowhere while discovery completes)."""
        s = self.env.sensors
        end = time.monotonic() + self.cfg.connect_timeout_s
        fresh = s.wait_fresh(self.cfg.stale_s, self.cfg.connect_timeout_s)
        while fresh and not self.env.transport.matched(Topic.CMD_VEL):
            if time.monotonic() > end:
                raise RobotLinkError(
                    f"{self.env.transport.name} robot {self.cfg.namespace!r}: it publishes "
                    f"odometry and scans but nothing subscribes to its cmd_vel within "
                    f"connect_timeout_s = {self.cfg.connect_timeout_s} s"
                )
            time.sleep(0.02)
        if not fresh:
            odom_age, scan_age = s.ages()
            raise RobotLinkError(
                f"{self.env.transport.name} robot {self.cfg.namespace!r}: no fresh odometry "
                f"and scan {when} within connect_timeout_s = {self.cfg.connect_timeout_s} s "
                f"(ages: odom {odom_age:.3f} s, scan {scan_age:.3f} s; is the robot up, on the "
                "same domain / Zenoh network, under this namespace?)"
            )

    def _odom(self) -> Odom:
        """The newest odometry; if it went stale, stop and wait (up to ``connect_timeout_s``)
        for the link to come back: between rollouts a gap is not yet a failure."""
        age, _ = self.env.sensors.ages()
        if age > self.cfg.stale_s:
            self.env.emergency_stop()
            self.wait_fresh("during the reset (odometry went stale)")
        odom, _ = self.env.sensors.latest()
        assert odom is not None
        return odom

    def wait_still(self) -> Odom:
        """The first fresh odometry below the still thresholds (after zero was sent)."""
        self.env.emergency_stop()
        end = time.monotonic() + self.cfg.still_timeout_s
        while True:
            odom = self._odom()
            if abs(odom.lin_vel) < self.cfg.still_lin and abs(odom.ang_vel) < self.cfg.still_ang:
                return odom
            if time.monotonic() > end:
                raise BackendError(
                    f"robot {self.cfg.namespace!r} still moving {self.cfg.still_timeout_s} s "
                    f"after zero velocity (v = {odom.lin_vel:.3f} m/s, w = {odom.ang_vel:.3f} "
                    "rad/s): a rollout never starts on a moving robot"
                )
            time.sleep(0.02)

    # ------------------------------------------------------------ return
    def drive_to(self, target: Odom) -> None:
        """Drive back to ``target`` (odom frame): turn, go, turn. No obstacle avoidance."""
        env, cfg = self.env, self.cfg
        dt = cfg.dt
        end = time.monotonic() + cfg.return_timeout_s
        v_max = min(0.15, cfg.spec.max_lin_vel)
        w_max = min(1.0, cfg.spec.max_ang_vel)
        try:
            while time.monotonic() < end:
                odom = self._odom()
                dx, dy = target.x - odom.x, target.y - odom.y
                dist = math.hypot(dx, dy)
                if dist > cfg.return_tolerance:
                    err = wrap_angle(math.atan2(dy, dx) - odom.yaw)
                    v = 0.0 if abs(err) > 0.3 else min(v_max, 0.8 * dist)
                    w = max(-w_max, min(w_max, 2.0 * err))
                else:
                    err = wrap_angle(target.yaw - odom.yaw)
                    if abs(err) < 0.05:
                        return
                    v, w = 0.0, max(-w_max, min(w_max, 2.0 * err))
                env.command(v, w)
                time.sleep(dt)
            raise BackendError(
                f"reset 'return': robot {cfg.namespace!r} did not reach its start pose within "
                f"return_timeout_s = {cfg.return_timeout_s} s"
            )
        finally:
            env.emergency_stop()

    # ----------------------------------------------------------- operator
    def await_operator(self) -> None:
        """Wait for the operator: Enter on the driver's terminal, or ``robot confirm``."""
        env, cfg = self.env, self.cfg
        nonce = secrets.token_hex(4)
        tty = sys.stdin is not None and sys.stdin.isatty()
        where = "press Enter here, or run" if tty else "run"
        ns = f" --ns {cfg.namespace}" if cfg.namespace else ""
        print(
            f"[rover-harness] robot {cfg.namespace or '(no namespace)'}: place the robot at the "
            f"start pose, clear the arena, then {where}: rover-harness robot confirm "
            f"--transport {env.transport.name}{ns}",
            file=sys.stderr,
            flush=True,
        )
        seen = len(env.sensors.confirmations)
        end = time.monotonic() + cfg.confirm_timeout_s
        while time.monotonic() < end:
            env.transport.send(Topic.AWAITING, env.codec.encode_text(Topic.AWAITING, nonce))
            if nonce in env.sensors.confirmations[seen:]:
                return
            if tty:
                ready, _, _ = select.select([sys.stdin], [], [], 0.25)
                if ready:
                    sys.stdin.readline()
                    return
            else:
                time.sleep(0.25)
        raise BackendError(
            f"reset 'operator': no confirmation for robot {cfg.namespace!r} within "
            f"confirm_timeout_s = {cfg.confirm_timeout_s} s"
        )
