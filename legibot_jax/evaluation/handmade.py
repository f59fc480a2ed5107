"""Hand-made runs for tests, examples and demos: a constant-speed trajectory through waypoints (no planner)."""

from __future__ import annotations

import numpy as np

from legibot_jax.errors import InputError
from legibot_jax.evaluation._inputs import as_trajectory, positive


def polyline_trajectory(waypoints, speed: float = 0.45, dt: float = 0.05, t0: float = 0.0) -> np.ndarray:
    """A trajectory that follows the polyline through ``waypoints`` at constant ``speed``.

    Samples every ``dt`` (s) along the path (arc length ``speed·dt`` apart) plus the last waypoint;
    yaw is the direction of travel.

    Args:
        waypoints: ``(K ≥ 2, 2)`` positions, m.
        speed: m/s.
        dt: Sample period, s.
        t0: Time of the first sample, s.

    Returns:
        ``(N, 4)`` rows ``[t, x, y, yaw]``.
    """
    w = np.asarray(waypoints, dtype=np.float64)
    if w.ndim != 2 or w.shape[1] != 2 or len(w) < 2 or not np.all(np.isfinite(w)):
        raise InputError("waypoints", "(K ≥ 2, 2) finite positions", w.shape)
    speed, dt = positive(speed, "speed"), positive(dt, "dt")
    seg = np.hypot(*np.diff(w, axis=0).T)
    s_knots = np.r_[0.0, np.cumsum(seg)]
    total = s_knots[-1]
    s = np.arange(0.0, total, speed * dt)
    s = np.r_[s, total] if total - s[-1] > 1e-12 else s
    xy = np.c_[np.interp(s, s_knots, w[:, 0]), np.interp(s, s_knots, w[:, 1])]
    k = np.clip(np.searchsorted(s_knots, s, side="right") - 1, 0, len(seg) - 1)
    d = np.diff(w, axis=0)[k]
    yaw = np.arctan2(d[:, 1], d[:, 0])
    return np.c_[t0 + s / speed, xy, yaw]


def fake_run(scenario, trajectory, planner: str = "legible", control_dt: float = 0.05) -> dict:
    """A run dict in ``legibot simulate``'s run.json format, for a hand-made trajectory."""
    traj = as_trajectory(trajectory)
    g = np.asarray(scenario.target_goal.xy)
    return {"scenario": scenario.name, "planner": planner, "weights": {}, "control_dt": control_dt,
            "trajectory": traj.tolist(),
            "reached": bool(np.hypot(*(traj[-1, 1:3] - g)) <= scenario.robot.arrive_distance + 1e-3),
            "collisions": 0, "target": scenario.target_goal.name}
