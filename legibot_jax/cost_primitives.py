r"""Shared pieces of the cost terms: clearances, the target observer, visibility and the step gates.

:mod:`legibot_jax.costs` (the cost table) and :mod:`legibot_jax.legibility_objectives` (the C_Sim forms)
both build on these; this module imports neither, so the two never import each other. ``costs``
re-exports every name here (``costs.target_observer`` etc. keep working).

Shapes: T steps, G goal slots, O observer slots, C circle slots.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from legibot_jax.geometry import NORM_EPS, grid_distance, safe_norm, signed_angle, smooth_abs, smooth_relu
from legibot_jax.types import PlannerConfig, Scene

#: Clearance between a walking person and the expected path below which C_Sim fades out, m.
WALKER_RANGE = 1.0
#: Smoothing of velocity norms inside cosines, m/s: near-zero velocities (an expected path that
#: has arrived) give a cosine near 0 instead of a noisy direction.
VEL_EPS = 0.05


def _hinge(x, exact, eps=0.02):
    return jnp.maximum(x, 0.0) if exact else smooth_relu(x, eps)


def _abs(x, exact):
    return jnp.abs(x) if exact else smooth_abs(x)


def smoothstep(x: jax.Array) -> jax.Array:
    r""":math:`3u^2 - 2u^3` of :math:`u = \mathrm{clip}(x, 0, 1)`: 0 up to x = 0, 1 from x = 1, C¹ in between."""
    u = jnp.clip(x, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def clearances(points: jax.Array, scene: Scene, dt: float) -> tuple[jax.Array, jax.Array]:
    """Clearance of the robot's disc to every obstacle, at waypoint times.

    Static obstacles (walls, tables, the map) are one bilinear read of the baked distance grid, so
    the cost does not grow with their number; the moving people are exact circles, computed only when
    at least one circle slot is live (``lax.cond``, :func:`any_circle`): a scene without people pays nothing
    for the C slots. Kept as two arrays (not concatenated), which keeps XLA's CPU fusion intact under vmap.

    Args:
        points: ``(N, 2)`` waypoints q_k at times k·Δt (k = 0..N-1).
        scene: The scene; circles move with ``circle_vel``.
        dt: Waypoint spacing, s.

    Returns:
        ``(N, C)`` circle and ``(N,)`` grid clearances, m.
        Masked-out circles (and the grid when disabled) read +100 m.
    """
    dc = if_circles(scene, lambda p: circle_clearance(p, scene, dt),
                    lambda p: jnp.full((p.shape[0], scene.circles.shape[0]), 100.0, p.dtype), points)
    r = scene.robot_radius
    return dc - r, grid_clearance(points, scene) - r


def any_circle(scene: Scene) -> jax.Array:
    """``()`` bool: at least one circle slot is live. Where none is (static obstacles are in the grid, so a
    scene without people), the terms skip the C circle slots with a ``lax.cond`` instead of computing them
    masked, forward and backward (under a vmap over scenes the cond becomes a select)."""
    return jnp.any(scene.circle_mask)


def if_circles(scene: Scene, live_fn, none_fn, *operands):
    """``live_fn(*operands)`` if :func:`any_circle`, else ``none_fn(*operands)``: a ``lax.cond`` when the scene is
    traced (inside ``jit``/``vmap``), a Python branch when it is concrete (eager code, and scenes closed over by a
    jitted function), so eager callers do not trace and compile a cond on every call."""
    live = any_circle(scene)
    try:
        concrete = bool(live)
    except jax.errors.ConcretizationTypeError:
        return jax.lax.cond(live, live_fn, none_fn, *operands)
    return live_fn(*operands) if concrete else none_fn(*operands)


def circle_clearance(points: jax.Array, scene: Scene, dt: float) -> jax.Array:
    """Distance of ``(N, 2)`` waypoints at times k·Δt to the C circles moving at ``circle_vel``, minus their
    radius (not the robot's): ``(N, C)``, masked slots +100 m (:func:`clearances`' circle part)."""
    n = points.shape[0]
    times = jnp.arange(n, dtype=points.dtype) * dt
    cx = scene.circles[None, :, 0] + times[:, None] * scene.circle_vel[None, :, 0]  # (N, C)
    cy = scene.circles[None, :, 1] + times[:, None] * scene.circle_vel[None, :, 1]
    dx, dy = points[:, 0, None] - cx, points[:, 1, None] - cy
    dc = jnp.sqrt(dx * dx + dy * dy + NORM_EPS * NORM_EPS) - scene.circles[None, :, 2]
    return jnp.where(scene.circle_mask[None], dc, 100.0)


def grid_clearance(points: jax.Array, scene: Scene) -> jax.Array:
    """Distance of ``(N, 2)`` points to the baked grid (+100 m when the grid is disabled), ``(N,)``
    (:func:`clearances`' grid part)."""
    return jnp.where(scene.grid_enabled,
                     grid_distance(points, scene.grid_sdf, scene.grid_origin, scene.grid_resolution), 100.0)


def target_observer_index(scene: Scene) -> jax.Array:
    """``()`` int32 slot of O*: the given target observer, else the observer nearest G*."""
    g = scene.goals[scene.target]
    d = jnp.where(scene.observer_mask, safe_norm(scene.observers[:, :2] - g), jnp.inf)
    return jnp.where(scene.target_observer >= 0, scene.target_observer, jnp.argmin(d))


def target_observer(scene: Scene) -> tuple[jax.Array, jax.Array]:
    """O*: the given target observer, else the observer nearest G* (:func:`target_observer_index`).

    Returns:
        ``(4,)`` observer row (x, y, heading, fov) and ``()`` bool "an observer exists".
    """
    idx = target_observer_index(scene)
    has = jnp.any(scene.observer_mask)
    # Without observers, a harmless stand-in (full FOV) keeps every gradient finite; callers mask with ``has``.
    stand_in = jnp.array([0.0, 0.0, 0.0, 2 * jnp.pi], scene.observers.dtype)
    obs = scene.observers[idx]
    obs = jnp.where(has, obs.at[3].set(jnp.maximum(obs[3], 1e-3)), stand_in)
    return obs, has


def deviation_angle(q: jax.Array, observer: jax.Array) -> jax.Array:
    r"""θ_dev of Eq. 4: the angle between the observer's gaze and the direction to q.

    .. math:: \theta_{dev}(q) = \operatorname{atan2}(h \times (q - o),\ h \cdot (q - o)),
              \quad h = (\cos\theta_o, \sin\theta_o)

    Args:
        q: ``(*, 2)`` points.
        observer: ``(4,)`` (x, y, heading, fov).

    Returns:
        ``(*)`` signed deviation in (−π, π]; 0 at the observer's own position.
    """
    h = jnp.stack([jnp.cos(observer[2]), jnp.sin(observer[2])])
    return signed_angle(jnp.broadcast_to(h, q.shape), q - observer[:2])


def target_view(q: jax.Array, scene: Scene, exact: bool) -> tuple[jax.Array, jax.Array]:
    r"""What C_FOV and the belief form of C_Sim both read of the points ``q``: :math:`|\theta_{dev}(q)|` to O*
    (:func:`deviation_angle`, :func:`target_observer`; smooth unless ``exact``) and the travel gate
    (:func:`travel_gate`). The sums of the terms compute them once per path (``CostContext.view``).

    Args:
        q: ``(T, 2)`` points (a path's ξ_1..ξ_T).
        scene: Scene.
        exact: Report (True) or surrogate (False) forms.

    Returns:
        ``(T,)`` absolute deviation, rad, and ``(T,)`` gate.
    """
    obs, _ = target_observer(scene)
    return _abs(deviation_angle(q, obs), exact), travel_gate(q, scene, exact)


def visibility(q: jax.Array, observer: jax.Array, sharpness: float, exact: bool,
               dev: jax.Array | None = None) -> jax.Array:
    r"""v(q) of Eq. 4–5: 1 inside the observer's field of view, 0 outside.

    .. math:: v(q) = \mathbb{1}[\,|\theta_{dev}(q)| \le \theta_{fov}/2\,]
              \ \approx\ \sigma\big(k(\theta_{fov}/2 - |\theta_{dev}(q)|)\big)

    The surrogate (``exact=False``) is a logistic with sharpness ``k`` (1/rad).

    Args:
        q: ``(*, 2)`` points.
        observer: ``(4,)``.
        sharpness: k, 1/rad.
        exact: Step (report) or sigmoid (optimise).
        dev: ``(*)`` :math:`|\theta_{dev}(q)|` when the caller has it (:func:`target_view`), or None.
    """
    dev = _abs(deviation_angle(q, observer), exact) if dev is None else dev
    margin = 0.5 * observer[3] - dev
    return (margin >= 0).astype(q.dtype) if exact else jax.nn.sigmoid(sharpness * margin)


def travel_gate(q: jax.Array, scene: Scene, exact: bool) -> jax.Array:
    r"""1 while travelling, 0 once arrived at G*: :math:`g(q) = \sigma((d(q, G^*) - d_{arrive})/0.1\,\mathrm{m})`.

    The legibility terms act only before arrival; after it there is no intent left to express.
    ``(*, 2) -> (*)``.
    """
    d = safe_norm(q - scene.goals[scene.target]) - scene.arrive_distance
    return (d > 0).astype(q.dtype) if exact else jax.nn.sigmoid(d / 0.1)


def early_weights(n: int, early: jax.Array) -> jax.Array:
    r"""Per-step weights :math:`w_t = (1 - e) + e \cdot 2(n - t)/(n + 1)`, t = 1..n (mean ≈ 1).

    With e = 0 every step counts the same (the paper's sum); with e = 1 the
    weight falls linearly with time, like Dragan's f(t) = T − t. In receding
    horizon only the first steps of each plan are executed, so weighting them
    more makes the robot show its intent early instead of deferring the
    legible part of the path to the end of every horizon.
    """
    t = jnp.arange(1, n + 1, dtype=jnp.float32)
    return (1.0 - early) + early * 2.0 * (n - t + 1) / (n + 1)


def observer_log_odds(points: jax.Array, scene: Scene) -> jax.Array:
    r"""How far the textbook observer's belief favours G* over each goal, in metres of progress.

    For the Bayesian observer of Dragan & Srinivasa (2013) with path-length cost, watching since the
    delivery's origin S (``scene.origin_xy``),

    .. math:: \Lambda_G(q) = \frac{1}{\beta}\log\frac{P(G^*\mid\xi_{S\to q})}{P(G\mid\xi_{S\to q})}
              = \big[d(q, G) - d(S, G)\big] - \big[d(q, G^*) - d(S, G^*)\big]

    (uniform prior). Zero at S and for G = G*; bounded above by :math:`|G^* - G| - d(S, G) + d(S, G^*)`.

    Args:
        points: ``(*, 2)``.
        scene: Goals, target and origin.

    Returns:
        ``(G, *)`` metres.
    """
    goals = scene.goals.reshape(scene.goals.shape[:1] + (1,) * (points.ndim - 1) + (2,))
    g_star = scene.goals[scene.target]
    to_goal = safe_norm(points[None] - goals) - safe_norm(scene.origin_xy - scene.goals).reshape(goals.shape[:-1])
    to_star = safe_norm(points - g_star) - safe_norm(scene.origin_xy - g_star)
    return to_goal - to_star[None]


def walker_gate(scene: Scene, reference: jax.Array, config: PlannerConfig) -> jax.Array:
    r"""Safety first: 0 while a walking person comes close to the reference path, 1 otherwise.

    .. math:: s = \mathrm{smoothstep}\big(\min_{t, o\ \mathrm{moving}} c_o(\tilde\xi^{G^*}_t) / \ell_s\big),\quad
              \ell_s = ``WALKER_RANGE``

    with :math:`c_o` the clearance to person o predicted at constant velocity (circles faster than
    0.05 m/s) along the expected path to G*. It scales C_Sim: while someone walks across the robot's way,
    the plan is the task-optimal avoidance, and legibility resumes once they have passed. It depends on
    the scene only (not on the optimised path), so it neither pulls the robot toward people nor biases
    the choice between starts.

    Args:
        scene: Scene (moving circles).
        reference: ``(w+1, 2)`` the expected path to G*.
        config: Static config (Δt).

    Returns:
        ``()`` in [0, 1].
    """
    dc, _ = clearances(reference, scene, config.dt)  # (w+1, C)
    speed = safe_norm(scene.circle_vel)
    moving = scene.circle_mask & (speed > 0.05)
    near = jnp.min(jnp.where(moving[None], dc, 100.0))
    return jax.lax.stop_gradient(smoothstep(near / WALKER_RANGE))


def diner_goals(scene) -> jax.Array:
    """The table of every observer: the index of the real goal nearest to it. ``() -> (O,)`` int32."""
    d = safe_norm(scene.observers[:, None, :2] - scene.goals[None])  # (O, G)
    return jnp.argmin(jnp.where(scene.goal_mask[None], d, jnp.inf), axis=1)


def other_observers(scene) -> jax.Array:
    """``(O,)`` bool: the real observers other than O* (:func:`target_observer_index`)."""
    idx = target_observer_index(scene)
    return scene.observer_mask & (jnp.arange(scene.observers.shape[0]) != idx)


def all_visibility(q: jax.Array, scene, sharpness: float, exact: bool) -> jax.Array:
    """v_o(q_t) of Eq. 4–5 for every observer slot: ``(T, 2) -> (O, T)`` (padded slots read a harmless FOV)."""
    obs = scene.observers.at[:, 3].set(jnp.maximum(scene.observers[:, 3], 1e-3))
    return jax.vmap(lambda o: visibility(q, o, sharpness, exact))(obs)
