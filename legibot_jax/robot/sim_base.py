"""A kinematic simulated base (holonomic or unicycle) with enforced limits."""

from __future__ import annotations

import math

import numpy as np

from legibot_jax.control.controller import clamp_twist
from legibot_jax.control.kinematics import integrate_twist
from legibot_jax.control.limits import RobotLimits
from legibot_jax.stack.messages import CmdVel, Odom


class SimulatedBase:
    """Integrates robot-frame velocity commands; implements :class:`~legibot_jax.robot.drive.Drive`.

    Commands are clamped with :func:`~legibot_jax.control.controller.clamp_twist` against the previous
    command over the control period ``control_dt``, so speed and acceleration
    limits hold at every step. Time advances only through :meth:`advance`.

    Args:
        xy: Start position, ``(2,)`` m.
        yaw: Start yaw, rad.
        limits: Command limits.
        control_dt: Period at which commands arrive, s (for the acceleration clamp).
    """

    def __init__(self, xy, yaw: float, limits: RobotLimits | None = None, control_dt: float = 0.05):
        self.limits = limits or RobotLimits()
        self.control_dt = float(control_dt)
        self.xy = np.asarray(xy, dtype=float).copy()
        self.yaw = float(yaw)
        self.cmd = (0.0, 0.0, 0.0)  # robot frame, after clamping
        self.t = 0.0
        self.history: list[tuple[float, float, float]] = []  # the clamped commands, in order

    def send(self, cmd: CmdVel) -> None:
        c = clamp_twist(np.array([cmd.vx, cmd.vy, cmd.wz], float), np.array(self.cmd, float), self.control_dt,
                        self.limits)
        self.cmd = (float(c[0]), float(c[1]), float(c[2]))
        self.history.append(self.cmd)

    def stop(self) -> None:
        # A stop is a command too: it decelerates within the limits (Pepper's stopMove does the same).
        self.send(CmdVel(self.t, 0.0, 0.0, 0.0))

    def velocity_world(self) -> np.ndarray:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        vx, vy, _ = self.cmd
        return np.array([c * vx - s * vy, s * vx + c * vy])

    def odom(self) -> Odom:
        return Odom(self.t, self.xy.copy(), self.yaw, self.velocity_world(), self.cmd[2])

    def advance(self, dt: float) -> None:
        """Integrate the current command for ``dt`` seconds (exact for constant ω)."""
        xy, yaw = integrate_twist(self.xy, self.yaw, np.array(self.cmd, float), dt)
        self.xy, self.yaw = np.asarray(xy, float), float(yaw)
        self.t += dt
