r"""The obstacles of a scenario and the robot's clearance to them: the package's one definition.

**The obstacles** at time :math:`t` are the scenario's static map (its circles: tables and posts; its
wall segments; its map's distance grid) together with the walking people
(``scenario.people``, discs of their own radius at their position at :math:`t`). The **clearance** of
the robot's disc (radius :math:`r`) at a point :math:`q` at time :math:`t` is

.. math::

    c(q, t) = \min\Big(\min_i \lVert q - c_i\rVert - r_i,\;
              \min_j d(q, s_j),\; \mathrm{sdf}(q),\;
              \min_p \lVert q - x_p(t)\rVert - r_p\Big) - r

(negative: overlap; ``inf`` with no obstacle at all). Every reported ``min_clearance`` is the minimum
of :math:`c` over the samples of a run: ``run.json`` (the closed loop), the evaluator's JSON
(:func:`~legibot_jax.evaluation.metrics.navigation_metrics`) and the batched rollouts.

Seated observers are people but not part of "the obstacles": their body (a disc of
:data:`PERSON_RADIUS`) is added only where asked (``observer_radius=``), which is how the collision
check sees them (a run collides when :math:`c < 0` with the observers' bodies included) and why the
evaluator reports the gap to them separately (``min_person_distance``). The planner's own
``Plan.costs["min_clearance"]`` is a different quantity: the clearance of the *planned* waypoints to the
planner's scene (people predicted at constant velocity, the static map baked into its distance grid),
see :func:`legibot_jax.costs.min_clearance`.

:func:`disc_clearance` is the array kernel (numpy or ``jax.numpy``, fixed capacity with masks under
jit); :func:`scenario_obstacles` builds its input from a scenario; :func:`clearance` is the two
together over points and times.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from legibot_jax.geometry import circle_distance, grid_distance, min_last, segment_distance

#: Body radius of a person (seated observer or walker) when no radius is known, m.
PERSON_RADIUS = 0.3


class Obstacles(NamedTuple):
    """What the robot must not touch, in the world frame at time 0 of a query.

    The numpy callers pass exactly the obstacles there are; a traced (``jax.numpy``) caller passes
    fixed-capacity arrays and the masks of the slots in use.

    Attributes:
        circles: ``(N, 3)`` rows (x, y, r): tables, posts, people's bodies.
        circle_vel: ``(N, 2)`` velocity of each circle (0 for static ones), m/s.
        segments: ``(S, 4)`` wall segments (x1, y1, x2, y2).
        grid: ``None`` or ``(sdf (H, W), origin_centre (2,), resolution)`` distance grid of a map.
        circle_mask: ``None`` (every row counts) or ``(N,)`` bool.
        segment_mask: ``None`` (every row counts) or ``(S,)`` bool.
    """

    circles: np.ndarray
    circle_vel: np.ndarray
    segments: np.ndarray
    grid: tuple | None = None
    circle_mask: np.ndarray | None = None
    segment_mask: np.ndarray | None = None


def disc_clearance(points, times, obstacles: Obstacles, radius: float, xp=np):
    r"""Clearance of a disc of ``radius`` at ``points`` (``(..., 2)``) at ``times`` (``(...)`` s after 0).

    .. math:: c(q, t) = \min\big(\min_i \lVert q - (c_i + t\,v_i)\rVert - r_i,\ \min_j d(q, s_j),\
        \mathrm{sdf}(q)\big) - r

    Circles move at their velocity; segments and the grid are static; masked rows do not count.
    Distances are exact (no smoothing). ``inf`` without obstacles. Array-generic: ``xp`` is ``numpy``
    (float64) or ``jax.numpy`` (traceable; the grid is sampled by the same
    :func:`~legibot_jax.geometry.grid_distance` in both).

    Args:
        points: ``(..., 2)`` disc centres, m.
        times: ``(...)`` (or broadcastable) times after the obstacles' time 0, s.
        obstacles: :class:`Obstacles`.
        radius: Disc radius, m.
        xp: ``numpy`` or ``jax.numpy``.

    Returns:
        ``(...)`` clearances, m (negative: overlap).
    """
    f = np.float64 if xp is np else None
    p = xp.asarray(points, dtype=f)
    shape = p.shape[:-1]
    p = p.reshape(-1, 2)
    tt = xp.broadcast_to(xp.asarray(times, dtype=f), shape).reshape(-1)
    d = xp.full((p.shape[0],), xp.inf, dtype=p.dtype)
    c = xp.asarray(obstacles.circles, dtype=f).reshape(-1, 3)
    if c.shape[0]:
        cv = xp.asarray(obstacles.circle_vel, dtype=f).reshape(-1, 2)
        dc = circle_distance(p, c, cv, tt, xp=xp)
        if obstacles.circle_mask is not None:
            dc = xp.where(obstacles.circle_mask[None], dc, xp.inf)
        d = xp.minimum(d, min_last(dc, xp))
    s = xp.asarray(obstacles.segments, dtype=f).reshape(-1, 4)
    if s.shape[0]:
        ds = segment_distance(p, s, eps=0.0, xp=xp)
        if obstacles.segment_mask is not None:
            ds = xp.where(obstacles.segment_mask[None], ds, xp.inf)
        d = xp.minimum(d, min_last(ds, xp))
    if obstacles.grid is not None:
        sdf, origin, res = obstacles.grid
        d = xp.minimum(d, grid_distance(p, xp.asarray(sdf, dtype=f), xp.asarray(origin, dtype=f), res, xp=xp))
    return (d - radius).reshape(shape)


def scenario_obstacles(scenario, t: float | None = None, *, observer_radius: float | None = None) -> Obstacles:
    """The obstacles of ``scenario`` at time ``t`` (the module's definition), as numpy :class:`Obstacles`.

    Args:
        scenario: A :class:`~legibot_jax.scenario.Scenario` (its ground truth, not a planner's scene).
        t: Scenario time, s: the walking people at their position and velocity then; ``None`` is the
            static map alone (circles, walls, the map grid).
        observer_radius: Add every seated observer as a static body of this radius, m (the collision
            check uses :data:`PERSON_RADIUS`); ``None`` leaves them out.

    Returns:
        Circles (the scenario's, then the observers', then the walkers'), their velocities, the wall
        segments and the map grid.
    """
    circles = [np.asarray(scenario.circles, np.float64).reshape(-1, 3)]
    if observer_radius is not None and scenario.observers:
        circles.append(observer_bodies(scenario, observer_radius))
    n_static = sum(len(c) for c in circles)
    vel = [np.zeros((n_static, 2))]
    if t is not None and scenario.people:
        pxy, pvel, prad = scenario.people_at(float(t))
        circles.append(np.c_[pxy, prad])
        vel.append(np.asarray(pvel, np.float64).reshape(-1, 2))
    return Obstacles(np.concatenate(circles), np.concatenate(vel),
                     np.asarray(scenario.segments, np.float64).reshape(-1, 4), scenario.grid)


def observer_bodies(scenario, radius: float = PERSON_RADIUS) -> np.ndarray:
    """The seated observers as ``(K, 3)`` circle rows (x, y, ``radius``), in the scenario's order."""
    oxy = np.array([o.xy for o in scenario.observers], np.float64).reshape(-1, 2)
    return np.c_[oxy, np.full(len(oxy), float(radius))]


def clearance(scenario, points, times=None, *, observer_radius: float | None = None,
              static: Obstacles | None = None) -> np.ndarray:
    r"""Clearance :math:`c(q, t)` of the scenario's robot disc to the scenario's obstacles (module docstring).

    Args:
        scenario: The scenario (``robot.radius`` is the disc).
        points: ``(..., 2)`` robot positions, m.
        times: ``(...)`` scenario times of the points, s (broadcast; a number for all of them); ``None``
            measures against the static map alone (no walker has a position without a time).
        observer_radius: Count the seated observers as bodies of this radius too, m (the collision check).
        static: ``scenario_obstacles(scenario, None, observer_radius=observer_radius)`` when the caller has
            built it already (a control loop asks every tick; the answer is the same).

    Returns:
        ``(...)`` clearances, m (negative: overlap; ``inf`` without obstacles).
    """
    p = np.asarray(points, np.float64)
    shape = p.shape[:-1]
    p = p.reshape(-1, 2)
    radius = float(scenario.robot.radius)
    if static is None:
        static = scenario_obstacles(scenario, None, observer_radius=observer_radius)
    out = disc_clearance(p, 0.0, static, radius)
    if times is None or not scenario.people:
        return out.reshape(shape)
    # the walkers, at each distinct time (min over the union = min of the two parts)
    tt = np.broadcast_to(np.asarray(times, np.float64), shape).reshape(-1)
    none = np.zeros((0, 4))
    for t in np.unique(tt):
        at = tt == t
        pxy, _, prad = scenario.people_at(float(t))
        walkers = Obstacles(np.c_[pxy, prad], np.zeros((len(prad), 2)), none)
        out[at] = np.minimum(out[at], disc_clearance(p[at], 0.0, walkers, radius))
    return out.reshape(shape)


class CollisionCheck:
    r"""The closed loop's ground-truth check of one scenario, its static obstacles built once.

    ``check(xy, t)`` gives the clearance :math:`c(q, t)` of :func:`clearance` (observers aside: the run's
    ``min_clearance``) and whether the robot's disc overlaps anything, the observers' bodies
    (:data:`PERSON_RADIUS`) included. The overlap test is the clearance with the observers,
    :math:`\min(c, c_{obs}) < 0`, computed as :math:`c < 0 \lor c_{obs} < 0` with :math:`c_{obs}` the
    clearance to the observers alone: every distance is the same number, and a minimum is exact.

    Args:
        scenario: The scenario (its ground truth).
    """

    def __init__(self, scenario):
        self.scenario = scenario
        self.radius = float(scenario.robot.radius)
        self.static = scenario_obstacles(scenario)
        bodies = observer_bodies(scenario)
        self.bodies = Obstacles(bodies, np.zeros((len(bodies), 2)), np.zeros((0, 4))) if len(bodies) else None

    def check(self, xy, t: float) -> tuple[float, bool]:
        """``(clearance m, collided)`` of the robot at ``xy`` ``(2,)`` at scenario time ``t``."""
        c = float(clearance(self.scenario, xy, t, static=self.static))
        hit = c < 0 or (self.bodies is not None and float(disc_clearance(xy, 0.0, self.bodies, self.radius)) < 0)
        return c, bool(hit)
