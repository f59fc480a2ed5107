"""A kinematic simulated base (holonomic or unicycle) with enforced limits."""

from __future__ import annotations

import math

import numpy as np

from legibot_jax.robot.controller import clamp_twist
from legibot_jax.robot.limits import RobotLimits
from legibot_jax.stack.messages import CmdVel, Odom


def integrate_twist(xy, yaw, cmd, dt: float, xp=np):
    r"""Pose after a constant robot-frame twist (vx, vy, ω) held for ``dt`` (exact; array-generic).

    .. math:: p_1 = p_0 + \begin{bmatrix} v_x s_x - v_y c_x \\ v_x c_x + v_y s_x \end{bmatrix},\quad
        s_x = \frac{\sin\psi_1 - \sin\psi_0}{\omega},\ c_x = \frac{\cos\psi_0 - \cos\psi_1}{\omega},\quad
        \psi_1 = \psi_0 + \omega\,dt

    (the straight-line limit for ``|ω| < 1e-9``); the yaw is wrapped to (-π, π].

    Args:
        xy: ``(2,)`` m; ``yaw`` ``()`` rad; ``cmd`` ``(3,)``; ``dt`` s; ``xp`` numpy or jax.numpy.

    Returns:
        ``(2,)`` position and ``()`` yaw.
    """
    vx, vy, wz = cmd[0], cmd[1], cmd[2]
    straight = xp.abs(wz) < 1e-9
    w = xp.where(straight, 1.0, wz)  # no 0/0, also in the unused branch's gradient
    y1 = yaw + wz * dt
    sx = xp.where(straight, xp.cos(yaw) * dt, (xp.sin(y1) - xp.sin(yaw)) / w)
    cx = xp.where(straight, xp.sin(yaw) * dt, (xp.cos(yaw) - xp.cos(y1)) / w)
    xy1 = xy + xp.stack([vx * sx - vy * cx, vx * cx + vy * sx])
    return xy1, xp.arctan2(xp.sin(y1), xp.cos(y1))


class SimulatedBase:
    """Integrates robot-frame velocity commands; implements :class:`~legibot_jax.robot.drive.Drive`.

    Commands are clamped with :func:`~legibot_jax.robot.controller.clamp_twist` against the previous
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
