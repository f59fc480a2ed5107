"""Trajectory following: turn the current Plan into velocity commands at the control rate."""

from __future__ import annotations

import dataclasses

import numpy as np

from legibot_jax.control.limits import RobotLimits
from legibot_jax.control.xp import clip, stack
from legibot_jax.stack.messages import CmdVel, Odom


def sample_path(path, dt: float, tau, xp=np):
    """Position and velocity of a waypoint path at time ``tau`` after its start (held past the end).

    Array-generic: ``xp`` is ``numpy`` (the Python loop) or ``jax.numpy`` (the JAX rollout), so both
    follow a plan with this one function.

    .. math:: s = \\tau/\\Delta t,\\quad i = \\lfloor s \\rfloor,\\quad
        \\xi(\\tau) = (1 - f)\\,\\xi_i + f\\,\\xi_{i+1},\\quad \\dot\\xi(\\tau) = (\\xi_{i+1} - \\xi_i)/\\Delta t

    Args:
        path: ``(w+1, 2)`` waypoints spaced ``dt`` apart.
        dt: s.
        tau: ``()`` s since the path's first waypoint (clamped at 0).
        xp: The array module.

    Returns:
        ``(2,)`` position and ``(2,)`` velocity (the last waypoint and zero at or past the end).
    """
    n = path.shape[0]
    s = tau / dt
    past = s >= n - 1
    s = clip(s, 0.0, n - 1, xp)
    i = xp.minimum(xp.floor(s), n - 2).astype(np.int32)
    f = s - i
    pos = path[i] * (1 - f) + path[i + 1] * f
    vel = (path[i + 1] - path[i]) / dt
    return xp.where(past, path[-1], pos), xp.where(past, xp.zeros_like(vel), vel)


def clamp_twist(cmd, prev, dt: float, limits: RobotLimits, xp=np):
    """Clamp a robot-frame twist (vx, vy, ω) to the speed and acceleration limits (array-generic).

    The linear part is scaled to ‖v‖ ≤ max_speed, then its change from ``prev`` is limited to
    max_accel·dt as a vector; ω likewise with max_omega and max_alpha·dt. Non-finite inputs become 0;
    a unicycle's vy is 0. Written once for ``numpy`` and ``jax.numpy`` (divisions are guarded, so
    gradients stay finite).

    .. math:: v \\leftarrow v\\,\\min(1, v_{max}/\\lVert v\\rVert),\\qquad
        v \\leftarrow v_{prev} + \\Delta v\\,\\min(1, a_{max}\\,dt / \\lVert \\Delta v\\rVert)

    Args:
        cmd: ``(3,)`` requested (vx, vy, ω), m/s, m/s, rad/s.
        prev: ``(3,)`` the previous command actually sent.
        dt: Time since ``prev``, s.
        limits: The limits.
        xp: The array module.

    Returns:
        ``(3,)`` the clamped (vx, vy, ω).
    """
    cmd = xp.asarray(cmd)
    prev = xp.asarray(prev)
    cmd = xp.where(xp.isfinite(cmd), cmd, xp.zeros_like(cmd))
    vx, vy, wz = cmd[0], cmd[1], cmd[2]
    if limits.kinematics == "unicycle":
        vy = vy * 0.0
    s = xp.sqrt(vx * vx + vy * vy)
    k = xp.where(s > limits.max_speed, limits.max_speed / xp.maximum(s, 1e-12), 1.0)
    vx, vy = vx * k, vy * k
    dvx, dvy = vx - prev[0], vy - prev[1]
    dv = xp.sqrt(dvx * dvx + dvy * dvy)
    dv_max = limits.max_accel * dt
    k = xp.where(dv > dv_max, dv_max / xp.maximum(dv, 1e-12), 1.0)
    vx, vy = prev[0] + dvx * k, prev[1] + dvy * k
    wz = clip(wz, -limits.max_omega, limits.max_omega, xp)
    dw_max = limits.max_alpha * dt
    wz = clip(wz, prev[2] - dw_max, prev[2] + dw_max, xp)
    return stack([vx, vy, wz], xp)


def follow(path, dt: float, tau, xy, yaw, prev, control_dt: float, limits: RobotLimits, k_pos: float = 1.2,
           k_yaw: float = 1.5, lead: float = 0.1, face_motion_speed: float = 0.08, xp=np):
    """The control law of :class:`TrajectoryController`, array-generic (``numpy`` or ``jax.numpy``).

    .. math:: v_{world} = \\dot\\xi(\\tau + \\tau_{lead}) + k_p (\\xi(\\tau) - q),\\qquad
        \\omega = k_{yaw}\\,\\operatorname{wrap}(\\operatorname{atan2}(v_{world}) - \\psi)

    (ω = 0 below ``face_motion_speed``), then :func:`clamp_twist`.

    Args:
        path: ``(w+1, 2)`` plan; ``dt`` its waypoint spacing, s; ``tau`` ``()`` time since its start, s.
        xy: ``(2,)`` robot position; ``yaw`` ``()`` its yaw.
        prev: ``(3,)`` previous command (vx, vy, ω), for the acceleration clamp.
        control_dt: Control period, s.
        limits: Robot limits; the gains as in :class:`TrajectoryController`.

    Returns:
        ``(3,)`` robot-frame command (vx, vy, ω).
    """
    ref, _ = sample_path(path, dt, tau, xp)
    _, v_ff = sample_path(path, dt, tau + lead, xp)
    v = v_ff + k_pos * (ref - xy)
    c, s = xp.cos(yaw), xp.sin(yaw)
    speed = xp.sqrt(v[0] * v[0] + v[1] * v[1])
    moving = speed > face_motion_speed
    vs = xp.where(moving, v, xp.ones_like(v))  # atan2(0, 0) stays out of the gradient
    d = xp.arctan2(vs[1], vs[0]) - yaw
    yaw_err = xp.where(moving, xp.arctan2(xp.sin(d), xp.cos(d)), 0.0)
    wz = k_yaw * yaw_err
    if limits.kinematics == "unicycle":
        vx = xp.maximum(0.0, c * v[0] + s * v[1]) * xp.maximum(0.0, xp.cos(yaw_err))
        vy = vx * 0.0
    else:
        vx, vy = c * v[0] + s * v[1], -s * v[0] + c * v[1]
    return clamp_twist(stack([vx, vy, wz], xp), prev, control_dt, limits, xp)


@dataclasses.dataclass
class TrajectoryController:
    """Feed-forward from the plan's velocity plus proportional feedback on the pose error.

    .. math:: v_{world} = \\dot\\xi(\\tau + \\tau_{lead}) + k_p (\\xi(\\tau) - q)

    For a holonomic base, (vx, vy) is v_world in the robot frame and the yaw
    turns toward the direction of travel; for a unicycle, v is the projection
    of v_world on the heading and ω turns the heading toward v_world. The
    result is clamped to the limits (the drive clamps again).

    Attributes:
        limits: Robot limits (speed, acceleration, yaw rate).
        k_pos: Position gain, 1/s.
        k_yaw: Yaw gain, 1/s.
        lead: Feed-forward look-ahead, s.
        face_motion_speed: Below this speed the yaw is held, m/s.
    """

    limits: RobotLimits
    k_pos: float = 1.2
    k_yaw: float = 1.5
    lead: float = 0.1
    face_motion_speed: float = 0.08

    def command(self, path: np.ndarray, dt: float, tau: float, odom: Odom, prev: tuple, control_dt: float
                ) -> CmdVel:
        """The command for time ``tau`` along ``path`` given the current odometry.

        Args:
            path: ``(w+1, 2)`` plan.
            dt: Plan waypoint spacing, s.
            tau: Time since the plan's start, s.
            odom: Current pose.
            prev: Previous command (vx, vy, ω) for the acceleration clamp.
            control_dt: Control period, s.
        """
        vx, vy, wz = (float(c) for c in follow(
            np.asarray(path, float), dt, float(tau), np.asarray(odom.xy, float), float(odom.yaw),
            np.asarray(prev, float), control_dt, self.limits, self.k_pos, self.k_yaw, self.lead,
            self.face_motion_speed))
        return CmdVel(odom.stamp, vx, vy, wz)
