"""The base's kinematics: the exact pose after a constant robot-frame twist (holonomic or unicycle)."""

from __future__ import annotations

import numpy as np

from legibot_jax.control.xp import stack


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
    xy1 = xy + stack([vx * sx - vy * cx, vx * cx + vy * sx], xp)
    return xy1, xp.arctan2(xp.sin(y1), xp.cos(y1))
