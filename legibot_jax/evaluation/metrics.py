r"""Navigation and social metrics of a run, in the style of Francis et al. 2023, SocNavBench and HuNavSim.

Every function takes a :class:`~legibot_jax.scenario.Scenario` and a trajectory ``(T, 4)`` with rows
``[t s, x m, y m, yaw rad]``. Lengths are m, times s, angles rad. Undefined values (no people, goal
never reached) are ``None`` so that the dict is JSON-safe.
"""

from __future__ import annotations

import numpy as np

from legibot_jax.evaluation._inputs import as_trajectory, positive
from legibot_jax.evaluation.observer import in_field_of_view
from legibot_jax.geometry import min_last, segment_distance
from legibot_jax.obstacles import clearance

#: Hall's proxemic radii used for the intrusion percentages, m (gap between the bodies).
INTIMATE_DISTANCE = 0.45
PERSONAL_DISTANCE = 1.2
#: Default turning threshold of :func:`heading_reversals`, rad (10°).
REVERSAL_THRESHOLD = np.deg2rad(10.0)
#: Arc-length spacing at which the path is resampled for the direction of travel, m.
PATH_SPACING = 0.05
#: Paths shorter than this (m) carry no direction of travel (the robot is at rest).
_MIN_STEP = 1e-4


def obstacle_clearance(scenario, trajectory) -> np.ndarray:
    r"""Clearance of the robot's disc to the scenario's obstacles at each sample, m (negative: overlap).

    .. math::

        c(t) = \min\Big(\min_i \lVert q - c_i\rVert - r_i,\; \min_j d(q, s_j),\; \mathrm{sdf}(q),\;
               \min_p \lVert q - x_p(t)\rVert - r_p\Big) - r_{robot}

    over the circles :math:`(c_i, r_i)`, wall segments :math:`s_j`, the map's distance grid (bilinear)
    and the walking people at the sample's time: :func:`legibot_jax.obstacles.clearance`, the one the
    closed loop's ``min_clearance`` uses. Seated observers are not obstacles here (their gap is
    :func:`people_gaps`). ``inf`` where there are no obstacles.

    Returns:
        ``(T,)`` clearances.
    """
    traj = as_trajectory(trajectory)
    return clearance(scenario, traj[:, 1:3], traj[:, 0])


def point_clearance(scenario, points: np.ndarray) -> np.ndarray:
    """Clearance to the static map alone at bare positions (no time, so no walkers): ``(N, 2)`` → ``(N,)``, m.

    :func:`legibot_jax.obstacles.clearance` with ``times=None``.
    """
    return clearance(scenario, np.asarray(points, dtype=np.float64).reshape(-1, 2))


def people_gaps(scenario, trajectory, observer_radius: float = 0.3) -> np.ndarray:
    r"""Gap between the robot's body and each person's body at each sample, m (HuNavSim's convention).

    .. math::

        g_p(t) = \lVert q(t) - p(t)\rVert - r_{robot} - r_p

    People are the scenario's observers (seated, at ``observer.xy``, radius ``observer_radius``) and its
    moving people (at ``scenario.people_at(t)``, their own radii).

    Returns:
        ``(T, P)`` gaps; ``P`` may be 0.
    """
    traj = as_trajectory(trajectory)
    p = traj[:, 1:3]
    r_robot = float(scenario.robot.radius)
    cols = []
    if scenario.observers:
        oxy = np.array([o.xy for o in scenario.observers], dtype=np.float64)
        cols.append(np.linalg.norm(p[:, None] - oxy[None], axis=-1) - observer_radius - r_robot)
    if scenario.people:
        rows = []
        for (t, x, y) in traj[:, :3]:
            pxy, _, prad = scenario.people_at(float(t))
            rows.append(np.hypot(pxy[:, 0] - x, pxy[:, 1] - y) - prad - r_robot)
        cols.append(np.array(rows))
    return np.concatenate(cols, axis=1) if cols else np.zeros((len(p), 0))


def travel_directions(trajectory, spacing: float = PATH_SPACING) -> tuple[np.ndarray, np.ndarray]:
    """Direction of travel along the path, resampled every ``spacing`` metres of arc length.

    Directions are taken between points of the path spaced ``spacing`` apart along it (the last chord
    may be shorter), not between time samples, so that the sub-centimetre jitter of a slow or stopped
    robot does not count as turning.

    Returns:
        ``(M,)`` directions (rad) and ``(M,)`` chord lengths (m); empty for a path shorter than 0.1 mm.
    """
    traj = as_trajectory(trajectory)
    spacing = positive(spacing, "spacing")
    p = traj[:, 1:3]
    s = np.r_[0.0, np.cumsum(np.hypot(*np.diff(p, axis=0).T))] if len(p) > 1 else np.zeros(1)
    if s[-1] <= _MIN_STEP:
        return np.zeros(0), np.zeros(0)
    keep = np.r_[True, np.diff(s) > 0]                       # drop samples at rest
    s, p = s[keep], p[keep]
    grid = np.arange(0.0, s[-1], spacing)
    if s[-1] - grid[-1] > _MIN_STEP:
        grid = np.r_[grid, s[-1]]
    else:
        grid[-1] = s[-1]
    q = np.c_[np.interp(grid, s, p[:, 0]), np.interp(grid, s, p[:, 1])]
    d = np.diff(q, axis=0)
    return np.arctan2(d[:, 1], d[:, 0]), np.hypot(d[:, 0], d[:, 1])


def heading_reversals(trajectory, threshold: float = REVERSAL_THRESHOLD) -> int:
    r"""Number of zig-zags: changes of the turning direction of the path, with hysteresis.

    Let :math:`\psi(s)` be the unwrapped direction of travel along the path (rad; resampled every
    5 cm of arc length, :func:`travel_directions`). Turning left
    (:math:`\psi` increasing) is one sense, turning right the other. A turning sense is established
    once :math:`\psi` has moved ``threshold`` from its running extreme; a *reversal* is counted each
    time :math:`\psi` then moves back by at least ``threshold`` from the extreme reached in the current
    sense (a peak-to-valley swing ≥ threshold). So it counts the sign changes of the turning direction:
    a straight line or a single arc scores 0, an S-bend (left then right) 1, a zig-zag with n
    alternating turns n - 1. The hysteresis makes it insensitive to jitter smaller than ``threshold``.

    Args:
        trajectory: ``(T, 4)`` rows ``[t, x, y, yaw]``.
        threshold: Minimum swing of the direction of travel, rad (default 10°).

    Returns:
        The count.
    """
    threshold = positive(threshold, "threshold")
    phi, _ = travel_directions(trajectory)
    if len(phi) < 2:
        return 0
    psi = np.unwrap(phi)
    sense, count = 0, 0
    hi = lo = psi[0]
    for v in psi[1:]:
        if sense == 0:
            hi, lo = max(hi, v), min(lo, v)
            if v - lo >= threshold:
                sense, hi = 1, v
            elif hi - v >= threshold:
                sense, lo = -1, v
        elif sense == 1:
            if v > hi:
                hi = v
            elif hi - v >= threshold:
                sense, lo, count = -1, v, count + 1
        else:
            if v < lo:
                lo = v
            elif v - lo >= threshold:
                sense, hi, count = 1, v, count + 1
    return count


def jerk_series(trajectory) -> np.ndarray:
    r"""Magnitude of the jerk :math:`\lVert \dddot q(t) \rVert` (m/s³) at each distinct sample time.

    Three applications of :func:`numpy.gradient` over the sample times (second-order central
    differences inside, first-order at the ends); repeated times (held samples) are dropped first.

    Returns:
        ``(T',)`` jerk magnitudes for the ``T'`` distinct times; zeros with fewer than 4 of them.
    """
    traj = as_trajectory(trajectory)
    keep = np.r_[True, np.diff(traj[:, 0]) > 0]
    t, p = traj[keep, 0], traj[keep, 1:3]
    if len(t) < 4:
        return np.zeros(max(len(t), 1))
    j = p
    for _ in range(3):
        j = np.gradient(j, t, axis=0)
    return np.hypot(j[:, 0], j[:, 1])


def path_distance(points, polyline) -> np.ndarray:
    r"""Distance of every point to a polyline: :math:`d_i = \min_k \lVert p_i - \Pi_{[a_k, b_k]}(p_i) \rVert`.

    How far two runs' paths lie apart, whatever their timing: the largest :math:`d_i` of one run's samples
    against the other run's path (and the other way round) is the path deviation of ``tests/test_rollout.py``
    and ``benchmarks/bench_spread.py``.

    Args:
        points: ``(N, 2)`` positions, m.
        polyline: ``(M, 2)`` vertices, M ≥ 2, m.

    Returns:
        ``(N,)`` distances, m.
    """
    poly = np.asarray(polyline, float)
    segments = np.concatenate([poly[:-1], poly[1:]], axis=1)
    return min_last(segment_distance(np.asarray(points, float), segments, eps=0.0, xp=np), np)


def navigation_metrics(scenario, trajectory, *, intimate: float = INTIMATE_DISTANCE,
                       personal: float = PERSONAL_DISTANCE, reversal_threshold: float = REVERSAL_THRESHOLD,
                       observer_radius: float = 0.3) -> dict:
    r"""Navigation and social metrics of one run.

    Keys (units):

    * ``reached`` (bool): the last sample is within ``robot.arrive_distance`` (+1 mm) of G*.
    * ``collision`` (bool): the robot's disc overlapped an obstacle (clearance < 0) or a person's body
      (a negative gap of :func:`people_gaps`: a seated observer or a moving person).
    * ``success`` (bool): ``reached and not collision``.
    * ``time_to_goal`` (s): time of the first sample within ``arrive_distance`` of G*, from the start;
      ``None`` if never.
    * ``duration`` (s): last minus first sample time.
    * ``path_length`` (m): :math:`\sum_i \lVert q_{i+1} - q_i\rVert`.
    * ``path_ratio`` (1): path length over the straight line between the first and the last
      position (≥ 1; ``None`` for a run that ends where it began).
    * ``path_irregularity`` (rad/m): total turning of the direction of travel over the path length,
      :math:`\sum_i |\operatorname{wrap}(\phi_{i+1} - \phi_i)| / \ell`, with :math:`\phi_i` the directions of
      the path resampled every 5 cm (:func:`travel_directions`) (a holonomic base needs no turning
      on a straight path, so all of it is "unnecessary" in Guzzi et al.'s sense).
    * ``min_clearance`` (m): minimum of :func:`obstacle_clearance`, the clearance to the scenario's
      obstacles (static map and walking people; :mod:`legibot_jax.obstacles`), the same quantity as
      ``run.json``'s ``min_clearance`` (``None`` without obstacles).
    * ``min_person_distance`` (m): minimum body-to-body gap to any person (:func:`people_gaps`);
      ``None`` without people.
    * ``intrusion_intimate_pct`` / ``intrusion_personal_pct`` (%): share of samples at which the gap
      to the nearest person is below ``intimate`` (0.45 m) / ``personal`` (1.2 m).
    * ``jerk`` / ``jerk_max`` (m/s³): mean and maximum of :func:`jerk_series`.
    * ``heading_reversals`` (count): :func:`heading_reversals` with ``reversal_threshold``.
    * ``target_visibility_pct`` (%): share of samples with the robot inside O*'s field of view
      (``None`` without observers).

    Args:
        scenario: The scenario.
        trajectory: ``(T, 4)`` rows ``[t, x, y, yaw]``.
        intimate, personal: Proxemic radii, m.
        reversal_threshold: rad.
        observer_radius: Body radius of a seated observer, m.

    Returns:
        The dict above (JSON-safe: floats, ints, bools, ``None``).
    """
    traj = as_trajectory(trajectory)
    intimate, personal = positive(intimate, "intimate"), positive(personal, "personal")
    observer_radius = positive(observer_radius, "observer_radius", allow_zero=True)
    t, p = traj[:, 0], traj[:, 1:3]
    g = np.asarray(scenario.target_goal.xy, dtype=np.float64)
    dist_goal = np.hypot(*(p - g).T)
    arrive = float(scenario.robot.arrive_distance) + 1e-3
    inside = np.flatnonzero(dist_goal <= arrive)
    reached = bool(dist_goal[-1] <= arrive)

    steps = np.hypot(*np.diff(p, axis=0).T) if len(p) > 1 else np.zeros(0)
    length = float(steps.sum())
    chord = float(np.hypot(*(p[-1] - p[0])))
    phi, _ = travel_directions(traj)
    turning = float(np.abs(np.diff(np.unwrap(phi))).sum()) if len(phi) > 1 else 0.0

    clear = obstacle_clearance(scenario, traj)
    gaps = people_gaps(scenario, traj, observer_radius=observer_radius)
    nearest = gaps.min(axis=1) if gaps.shape[1] else None
    person_collision = bool(gaps.shape[1] and np.any(gaps < 0))  # contact with anyone, seated or walking
    min_clear = float(clear.min()) if np.isfinite(clear.min()) else None
    collision = bool((min_clear is not None and min_clear < 0) or person_collision)
    jerk = jerk_series(traj)
    vis = in_field_of_view(scenario, traj) if scenario.observers else None
    return {
        "reached": reached,
        "collision": collision,
        "success": bool(reached and not collision),
        "time_to_goal": float(t[inside[0]] - t[0]) if len(inside) else None,
        "duration": float(t[-1] - t[0]),
        "path_length": length,
        "path_ratio": length / chord if chord > 1e-9 else None,
        "path_irregularity": turning / length if length > 1e-9 else 0.0,
        "min_clearance": min_clear,
        "min_person_distance": float(nearest.min()) if nearest is not None else None,
        "intrusion_intimate_pct": float(100.0 * np.mean(nearest < intimate)) if nearest is not None else 0.0,
        "intrusion_personal_pct": float(100.0 * np.mean(nearest < personal)) if nearest is not None else 0.0,
        "jerk": float(jerk.mean()),
        "jerk_max": float(jerk.max()),
        "heading_reversals": int(heading_reversals(traj, reversal_threshold)),
        "target_visibility_pct": float(100.0 * vis.mean()) if vis is not None else None,
    }
