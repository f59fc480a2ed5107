"""Typed messages carried on the stack bus.

All quantities are SI and in the world frame (REP-103: x forward, z up,
counter-clockwise yaw) unless a field says otherwise. ``stamp`` is seconds on
the run's clock (simulated or wall).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from legibot_jax.maps import OccupancyMap  # noqa: F401 (the /map message; defined beside its file format)


@dataclass(frozen=True)
class Humans:
    """Tracked people; each can be a goal (the table in front of them) or an obstacle.

    Attributes:
        stamp: Time of the observation, s.
        ids: Track IDs, shape ``(N,)`` int.
        xy: Positions, shape ``(N, 2)``, m.
        vel: Velocities, shape ``(N, 2)``, m/s.
        heading: Head heading, shape ``(N,)``, rad (NaN where unknown).
        confidence: Track confidence in [0, 1], shape ``(N,)``.
    """

    stamp: float
    ids: np.ndarray
    xy: np.ndarray
    vel: np.ndarray
    heading: np.ndarray
    confidence: np.ndarray


@dataclass(frozen=True)
class ObserverMsg:
    """The target observer O* = (x, y, θ) with its field of view.

    Attributes:
        stamp: s.
        xy: Head position, shape ``(2,)``, m.
        heading: Gaze heading, rad.
        fov: Full field-of-view angle, rad (default 120° = 2.094 rad).
        track_id: The tracked person this observer is, or -1.
    """

    stamp: float
    xy: np.ndarray
    heading: float
    fov: float = float(np.deg2rad(120.0))
    track_id: int = -1


@dataclass(frozen=True)
class LaserScan:
    """A planar LIDAR scan in the sensor frame (sensor_msgs/LaserScan fields).

    Attributes:
        stamp: s.
        angle_min: rad.
        angle_increment: rad.
        range_min: m.
        range_max: m.
        ranges: ``(N,)`` m; inf or NaN for no return.
        pose: World pose (x, y, yaw) of the sensor at ``stamp``.
    """

    stamp: float
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    ranges: np.ndarray
    pose: np.ndarray


@dataclass(frozen=True)
class Odom:
    """Robot odometry.

    Attributes:
        stamp: s.
        xy: ``(2,)`` m.
        yaw: rad.
        vel_world: ``(2,)`` linear velocity in the world frame, m/s.
        omega: Yaw rate, rad/s.
    """

    stamp: float
    xy: np.ndarray
    yaw: float
    vel_world: np.ndarray
    omega: float = 0.0


@dataclass(frozen=True)
class CmdVel:
    """A velocity command in the robot frame (geometry_msgs/Twist subset).

    Attributes:
        stamp: s.
        vx: Forward speed, m/s.
        vy: Leftward speed, m/s (0 for a unicycle).
        wz: Yaw rate, rad/s.
    """

    stamp: float
    vx: float
    vy: float
    wz: float


@dataclass(frozen=True)
class PlanMsg:
    """A plan from the planner node.

    Attributes:
        stamp: Time the plan starts (the robot state it was planned from), s.
        path: ``(w+1, 2)`` waypoints from the robot's position, m.
        dt: Waypoint spacing, s.
        status: :class:`legibot_jax.types.Status` value.
        latency: Wall time the replan took, s.
        plan: The full :class:`legibot_jax.types.Plan` (or None).
    """

    stamp: float
    path: np.ndarray
    dt: float
    status: int
    latency: float = 0.0
    plan: object = None


@dataclass(frozen=True)
class ExpectedPaths:
    """The observer's expected path to every goal.

    Attributes:
        stamp: s.
        paths: ``(G, w+1, 2)``, m.
        names: Goal names, length G.
        target: Index of the true goal G*.
    """

    stamp: float
    paths: np.ndarray
    names: tuple = field(default_factory=tuple)
    target: int = 0


@dataclass(frozen=True)
class TargetMsg:
    """The goal the robot delivers to: a goal name, a track ID or a position.

    Attributes:
        stamp: s.
        name: Goal name, or "".
        track_id: Track ID of the person, or -1.
        xy: ``(2,)`` position, or None.
    """

    stamp: float
    name: str = ""
    track_id: int = -1
    xy: np.ndarray | None = None
