r"""Scoring one plan or one executed run: legibility, length, progress, reversals, overheads, the Pareto front.

A plan path (``w + 1`` waypoints, ``Δt`` apart) is scored as if it were executed
(:func:`path_to_trajectory`); a closed-loop run is scored on its trajectory rows ``[t, x, y, yaw]``.
The legibility L is the simulated, FOV-gated observer's score (the paper's Eq. 11,
:func:`legibot_jax.evaluation.legibility_score`), with hard (arg-max) and soft (P(G*)) correctness.

The detour overhead compares length per metre of progress toward G* with the baseline's:

.. math:: o = \frac{\ell / p}{\ell^{base} / p^{base}} - 1,

and the length overhead is :math:`\ell / \ell^{base} - 1` (:func:`overheads`).
"""

from __future__ import annotations

import math

import numpy as np

from legibot_jax.evaluation import heading_reversals, legibility_score
from legibot_jax.scenario import Scenario


def path_to_trajectory(path, dt: float, yaw0: float = 0.0) -> np.ndarray:
    """A plan path ``(w+1, 2)`` as a trajectory ``(w+1, 4)`` of rows ``[t, x, y, yaw]``.

    ``t = k·dt``; the yaw is the direction of travel of the step leaving each waypoint (the last
    waypoint keeps the last step's; steps shorter than 1 mm keep the previous yaw, starting at ``yaw0``).
    """
    p = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    t = np.arange(len(p)) * float(dt)
    d = np.diff(p, axis=0)
    yaw = np.empty(len(p))
    prev = float(yaw0)
    for k in range(len(p)):
        step = d[min(k, len(d) - 1)] if len(d) else np.zeros(2)
        if np.hypot(*step) > 1e-3:
            prev = math.atan2(step[1], step[0])
        yaw[k] = prev
    return np.c_[t, p, yaw]


def path_length(path) -> float:
    """Length of a polyline ``(N, 2)``, m."""
    p = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    return float(np.sum(np.hypot(*np.diff(p, axis=0).T)))


def score_path(scenario: Scenario, path, dt: float, *, beta: float = 1.0, margin: float = 0.1) -> dict:
    """Legibility (hard and soft Eq. 11), length, progress toward G* and heading reversals of one plan path ``(w+1, 2)``."""
    traj = path_to_trajectory(path, dt, scenario.robot.yaw)
    p = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    g = np.asarray(scenario.target_goal.xy, dtype=np.float64)
    return {
        "legibility": legibility_score(scenario, traj, beta=beta, mode="hard", margin=margin),
        "legibility_soft": legibility_score(scenario, traj, beta=beta, mode="soft"),
        "length": path_length(p),
        "progress": float(np.linalg.norm(p[0] - g) - np.linalg.norm(p[-1] - g)),
        "reversals": int(heading_reversals(traj)),
    }


def score_trajectory(scenario: Scenario, traj, *, beta: float = 1.0, margin: float = 0.1) -> dict:
    """Legibility (hard and soft Eq. 11), length, progress toward G* and heading reversals of an executed run ``(T, 4)``."""
    traj = np.asarray(traj, dtype=np.float64)
    g = np.asarray(scenario.target_goal.xy, dtype=np.float64)
    return {
        "legibility": legibility_score(scenario, traj, beta=beta, mode="hard", margin=margin),
        "legibility_soft": legibility_score(scenario, traj, beta=beta, mode="soft"),
        "length": path_length(traj[:, 1:3]),
        "progress": float(np.linalg.norm(traj[0, 1:3] - g) - np.linalg.norm(traj[-1, 1:3] - g)),
        "reversals": int(heading_reversals(traj)),
    }


def pareto_front(legibility, overhead) -> np.ndarray:
    """Indices (into the flattened inputs) of the points not dominated in (max legibility, min overhead).

    A point is dominated when another has legibility ≥ and overhead ≤, one of them strictly. NaNs are
    ignored. The indices come sorted by increasing overhead.
    """
    L = np.asarray(legibility, dtype=np.float64).reshape(-1)
    o = np.asarray(overhead, dtype=np.float64).reshape(-1)
    ok = np.flatnonzero(np.isfinite(L) & np.isfinite(o))
    order = ok[np.lexsort((-L[ok], o[ok]))]  # by overhead, then legibility descending
    front, best = [], -np.inf
    for i in order:
        if L[i] > best:
            front.append(int(i))
            best = L[i]
    return np.asarray(front, dtype=np.int64)


def overheads(length, progress, base_length, base_progress, min_progress: float = 1e-3):
    """``(length_overhead, detour_overhead)`` of plans ``(S, ...)`` over per-scenario baselines ``(S,)``.

    See :class:`~legibot_jax.sweep.SweepResult` for the definitions (``inf`` for a plan without
    progress, NaN where the baseline has no length or no progress).
    """
    length, progress = np.asarray(length, np.float64), np.asarray(progress, np.float64)
    shape = (-1,) + (1,) * (length.ndim - 1)
    bl = np.asarray(base_length, np.float64).reshape(shape)
    bp = np.asarray(base_progress, np.float64).reshape(shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        length_oh = np.where(bl > 1e-6, length / bl - 1.0, np.nan)
        detour = np.where(progress > min_progress, length / np.maximum(progress, min_progress), np.inf)
        base_detour = np.where(bp > min_progress, bl / np.maximum(bp, min_progress), np.nan)
        oh = np.where(np.isfinite(base_detour), detour / base_detour - 1.0, np.nan)
    return length_oh, oh


def nanmean0(a) -> np.ndarray:
    """Mean over axis 0 ignoring NaN (an undefined baseline) but keeping inf (a plan with no progress)."""
    a = np.asarray(a, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        ok = ~np.isnan(a)
        cnt = ok.sum(axis=0)
        tot = np.where(ok, a, 0.0).sum(axis=0)
        return np.where(cnt > 0, tot / np.maximum(cnt, 1), np.nan)
