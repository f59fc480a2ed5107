r"""Cost terms of the legibility-aware planner (the paper's §III-B to §III-D).

Every term is a pure, jittable function

    ``term(path, scene, weights, ctx, config, exact=False) -> ()``

of a path ξ of shape ``(w+1, 2)`` whose first row is the robot's position.
``exact=True`` gives the reported form (hard visibility step, exact hinges);
``exact=False`` the smooth surrogate used by the optimiser. Each term's weight
lives in :class:`~legibot_jax.types.Weights` under the key given in
:data:`TERMS`. A term is one function plus one
:func:`~legibot_jax.registry.register_term` call (at the end of this module), which
carries its weight's default, range, unit and role; the total, the breakdown, the
gradient-check suite, the defaults, the baseline, the scenario keys, the CLI, the
sweeps and the notebook's sliders all derive from that one registry.

Notation, for ``T = w`` steps of length ``Δt``:

.. math::

    \dot\xi_t = (\xi_{t+1} - \xi_t)/\Delta t,\quad t = 0..T-1, \qquad
    \ddot\xi_t = (\dot\xi_t - \dot\xi_{t-1})/\Delta t \ (\dot\xi_{-1} = \text{robot velocity}),\qquad
    q_t = \xi_{t+1}.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from legibot_jax.geometry import dot2, polyline_lane, safe_norm, signed_angle
from legibot_jax import legibility_objectives as lo
from legibot_jax import registry
from legibot_jax.cost_primitives import (  # noqa: F401  (re-exported: the terms' shared pieces)
    VEL_EPS, WALKER_RANGE, _abs, _hinge, all_visibility, any_circle, circle_clearance, clearances, deviation_angle,
    diner_goals, early_weights, grid_clearance, if_circles,
    observer_log_odds, other_observers, target_observer, target_observer_index, target_view, travel_gate, visibility,
    walker_gate)
from legibot_jax.registry import register_term, register_weight
from legibot_jax.types import PlannerConfig, Scene, Weights

#: Cap on the distance ratio h(q) in C_Sim (h grows without bound as q nears an unintended goal).
H_MAX = 3.0
#: Temperature of C_Sim's confidence gate (:func:`sim_cost`), m of observer log-odds.
CONFIDENCE_SCALE = 0.1
#: Distance before the arrival radius over which the desired obstacle clearance tapers to 0, m.
GOAL_TAPER = 0.5
#: Length scale of the proximity weight in :func:`approach_cost`, m.
APPROACH_LENGTH = 0.5


class CostContext(NamedTuple):
    """Per-call data shared by the terms.

    Attributes:
        goal: ``(2,)`` the goal this path drives to (G* for ξ, G for ξ̃^G).
        expected: ``(G, w+1, 2)`` expected paths ξ̃^G (zeros when only C_Task is evaluated).
        clearance: ``(C_obs, C_app)`` of the path being evaluated (:func:`clearance_costs`), or None. Set only by
            the sums of the terms (:func:`task_cost`, :func:`legible_cost`, :func:`breakdown`) for the path they
            were given, so that the two terms read the path's clearances once; a caller of a single term leaves
            it None and the term computes its own.
        view: ``(|θ_dev|, gate)`` of the path's ξ_1..ξ_T (:func:`~legibot_jax.cost_primitives.target_view`), which
            C_FOV and the belief form of C_Sim both read; set, like ``clearance``, only by the sums.
    """

    goal: jax.Array
    expected: jax.Array
    clearance: tuple | None = None
    view: tuple | None = None


# ---- kinematics helpers ----------------------------------------------------------------------

def velocities(path: jax.Array, dt: float) -> jax.Array:
    """``(w+1, 2) -> (w, 2)`` finite-difference velocities ξ̇_t."""
    return (path[1:] - path[:-1]) / dt


def accelerations(path: jax.Array, v0: jax.Array, dt: float) -> jax.Array:
    """``(w+1, 2) -> (w, 2)`` accelerations, using the robot's current velocity ``v0`` before step 0."""
    v = velocities(path, dt)
    return (v - jnp.concatenate([v0[None], v[:-1]], axis=0)) / dt


# ---- C_Task (§III-B) -------------------------------------------------------------------------

def goal_cost(path, scene, weights, ctx, config, exact=False):
    r"""Distance to the goal beyond the arrival radius, summed over the horizon.

    .. math:: C_{goal} = \sum_{t=1}^{T} \Delta t\ [\,d(\xi_t, G) - d_{arrive}\,]_+

    The goal may lie inside an obstacle (a table); arrival is anywhere within
    ``arrive_distance``, so the robot stops outside it.
    """
    d = safe_norm(path[1:] - ctx.goal)
    return config.dt * jnp.sum(_hinge(d - scene.arrive_distance, exact))


def clearance_costs(path, scene, weights, ctx, config, exact=False) -> tuple[jax.Array, jax.Array]:
    r"""C_obs and C_app (:func:`obstacle_cost`, :func:`approach_cost`) from one reading of the path's clearances.

    Both terms are functions of the clearances :math:`c_o(\xi_t)` of the same waypoints: one bilinear read of the
    distance grid and, when a circle slot is live, one evaluation of the moving circles (a single ``lax.cond``
    for both terms). Computed together, the forward pass reads them once and the backward pass transposes them
    once, where two separate terms did each twice.

    Args:
        path: ``(w+1, 2)``.
        scene, weights, ctx, config: As for every term.
        exact: Hard hinges (report) or smooth ones (optimise).

    Returns:
        ``(C_obs, C_app)``, each ``()``.
    """
    x = jnp.clip((safe_norm(path[1:] - ctx.goal) - scene.arrive_distance) / GOAL_TAPER, 0.0, 1.0)
    # cp.smoothstep's value, multiplied in this order: the closed loop amplifies a change of rounding
    c0 = weights.clearance * x * x * (3.0 - 2.0 * x)  # (T,)
    r = scene.robot_radius

    def obstacle(c, c0):  # c: (N,) or (N, C) clearances of the robot's disc
        c0 = c0 if c.ndim == 1 else c0[:, None]
        return jnp.sum(_hinge(c0 - c[1:], exact) ** 2)

    def approach(c):
        rate = -(c[1:] - c[:-1]) / config.dt
        prox = jnp.exp(-jnp.maximum(c[:-1], 0.0) / APPROACH_LENGTH)
        return jnp.sum(_hinge(rate, exact) * prox)

    def circles(p, c0):
        c = circle_clearance(p, scene, config.dt) - r
        return obstacle(c, c0), approach(c)

    def no_circles(p, c0):
        return jnp.zeros((), p.dtype), jnp.zeros((), p.dtype)

    # the circle slots only when one is live (cost_primitives.any_circle); masked slots read +100 m and add ~0
    obs_c, app_c = if_circles(scene, circles, no_circles, path, c0)
    g = grid_clearance(path, scene) - r
    return 0.0 + obs_c + obstacle(g, c0), config.dt * (0.0 + app_c + approach(g))


def _clearance(path, scene, weights, ctx, config, exact):
    """``ctx.clearance`` when the sum of the terms set it for this path, else :func:`clearance_costs`."""
    return ctx.clearance if ctx.clearance is not None else clearance_costs(path, scene, weights, ctx, config, exact)


def obstacle_cost(path, scene, weights, ctx, config, exact=False):
    r"""Closest distance to obstacles on a squared hinge at the desired clearance c₀.

    .. math:: C_{obs} = \sum_{t=1}^{T}\sum_{o} [\,c_0 s(\xi_t) - c_o(\xi_t)\,]_+^2,\qquad
              s(q) = \mathrm{smoothstep}\big((d(q, G) - d_{arrive}) / \ell_G\big),\ \ell_G = 0.5\,\mathrm{m}

    where :math:`c_o` is the clearance between the robot's disc and obstacle o
    (people: circles moving at constant velocity; walls, tables and the map: the baked distance grid). The desired clearance tapers to 0 over
    the last ``GOAL_TAPER`` before the arrival radius: serving a table means coming close to it, and
    with the full margin the robot stalls just outside ``arrive_distance`` whenever the perceived
    table looks a few centimetres larger than it is. Contact (c < 0) is penalised everywhere.
    Computed with C_app from one reading of the clearances (:func:`clearance_costs`).
    """
    return _clearance(path, scene, weights, ctx, config, exact)[0]


def approach_cost(path, scene, weights, ctx, config, exact=False):
    r"""Rate of approaching obstacles, weighted by proximity.

    .. math:: C_{app} = \sum_{t=0}^{T-1}\sum_o \Delta t\ \Big[-\frac{c_o(\xi_{t+1}) - c_o(\xi_t)}{\Delta t}\Big]_+
              e^{-[c_o(\xi_t)]_+/\ell}, \quad \ell = 0.5\,\mathrm{m}

    Computed with C_obs from one reading of the clearances (:func:`clearance_costs`).
    """
    return _clearance(path, scene, weights, ctx, config, exact)[1]


def accel_cost(path, scene, weights, ctx, config, exact=False):
    r"""Smoothness: squared acceleration. :math:`C_{acc} = \sum_t \Delta t\,\lVert\ddot\xi_t\rVert^2`."""
    a = accelerations(path, scene.robot_vel, config.dt)
    return config.dt * jnp.sum(a * a)


def jerk_cost(path, scene, weights, ctx, config, exact=False):
    r"""Smoothness: squared jerk. :math:`C_{jerk} = \sum_t \Delta t\,\lVert(\ddot\xi_t - \ddot\xi_{t-1})/\Delta t\rVert^2`."""
    a = accelerations(path, scene.robot_vel, config.dt)
    j = (a[1:] - a[:-1]) / config.dt
    return config.dt * jnp.sum(j * j)


def speed_cost(path, scene, weights, ctx, config, exact=False):
    r"""Preferred speed while travelling, rest on arrival.

    .. math:: C_{vel} = \sum_t \Delta t\,\big(\lVert\dot\xi_t\rVert - v_{pref}\, g_t\big)^2,\quad
              g_t = \sigma\big((d(\xi_t, G) - d_{arrive})/0.1\,\mathrm{m}\big)
    """
    v = velocities(path, config.dt)
    d = safe_norm(path[:-1] - ctx.goal) - scene.arrive_distance
    gate = (d > 0).astype(path.dtype) if exact else jax.nn.sigmoid(d / 0.1)
    return config.dt * jnp.sum((safe_norm(v) - weights.preferred_speed * gate) ** 2)


def limit_cost(path, scene, weights, ctx, config, exact=False):
    r"""Hinges at the speed and acceleration limits (and the turn rate for a unicycle).

    .. math:: C_{lim} = \sum_t [\lVert\dot\xi_t\rVert - v_{max}]_+^2 + [\lVert\ddot\xi_t\rVert - a_{max}]_+^2
              \;(+\,[|\omega_t| - \omega_{max}]_+^2 + (h_0 \times \dot\xi_0)^2 \text{ for a unicycle})
    """
    v = velocities(path, config.dt)
    a = accelerations(path, scene.robot_vel, config.dt)
    c = jnp.sum(_hinge(safe_norm(v) - config.max_speed, exact) ** 2)
    c = c + jnp.sum(_hinge(safe_norm(a) - config.max_accel, exact) ** 2)
    if config.kinematics == "unicycle":
        h0 = jnp.stack([jnp.cos(scene.robot_yaw), jnp.sin(scene.robot_yaw)])
        vprev = jnp.concatenate([h0[None] * VEL_EPS * 10, v[:-1]], axis=0)
        omega = signed_angle(vprev, v) / config.dt
        c = c + jnp.sum(_hinge(_abs(omega, exact) - 1.0, exact) ** 2)
        c = c + (h0[0] * v[0, 1] - h0[1] * v[0, 0]) ** 2
    return c


# ---- legibility terms (§III-C, III-D) --------------------------------------------------------

def cosine(a: jax.Array, b: jax.Array) -> jax.Array:
    """Cosine similarity with smoothed norms; 0 when either vector is zero. ``(*, 2) -> (*)``."""
    return dot2(a, b) / (safe_norm(a, eps=VEL_EPS) * safe_norm(b, eps=VEL_EPS))


def sim_cost(path, scene, weights, ctx, config, exact=False):
    r"""C_Sim of Eq. 2, in the form ``config.sim_form`` names (static: the choice is made while tracing).

    * ``"default"``: :func:`default_sim`;
    * ``"paper"``: :func:`legibot_jax.legibility_objectives.paper_sim_term` (Eq. 2/3/7 literally);
    * ``"belief"``: :func:`legibot_jax.legibility_objectives.belief_sim` (the FOV-gated observer's belief).

    ``config.observers == "all"`` makes the default and belief forms also ask the other diners who see
    the robot to read that it is not coming to them.

    Args:
        path: ``(w+1, 2)``.
        scene, weights, ctx, config: As for every term.
        exact: Report (True) or surrogate (False) form.

    Returns:
        ``()``.
    """
    if config.sim_form == "default":
        return default_sim(path, scene, weights, ctx, config, exact)
    fn = {"paper": lo.paper_sim_term, "belief": lo.belief_sim}[config.sim_form]
    return fn(path, scene, weights, ctx, config, exact)


def default_sim(path, scene, weights, ctx, config, exact=False):
    r"""C_Sim of Eq. 2 with the legibility-aware similarity of Eq. 7 (``sim_form = "default"``).

    The paper's form is

    .. math::

        C_{Sim} = \sum_{G \ne G^*} Sim(\xi, \tilde\xi^G) - Sim(\xi, \tilde\xi^{G^*}),\qquad
        Sim(\xi, \tilde\xi^G) = \sum_{t} v(q_t)\, h_G(q_t)\, \cos(\dot\xi_t, \dot{\tilde\xi}^G_t)

    with :math:`h_G(q) = d(q, G^*) / \max(d(q, G), h_{floor})` (smoothly floored) and v the target
    observer's visibility (Eq. 4–5; 1 when the scene has no observer). We implement

    .. math::

        C_{Sim} = s \sum_t g_t w_t \frac{1}{N}\sum_{G \ne G^*} k_G
                  \Big[v(q_t)\, h_G(q_t)\big([\cos_{G,t}]_+ + 1 - \cos_{G^*,t}\big)
                  + 3\, h_G(q_{u})\,(1 - v(q_t))\Big]

    with :math:`q_u = q_0` (the robot's position; ``config.unseen_h = "start"``, the default) or :math:`q_u = q_t`
    (``"path"``), and where :math:`\cos_{G,t} = \cos(\dot\xi_t, e_{G,t})` against the direction :math:`e_{G,t}` the
    observer expects toward G. With ``config.sim_reference == "goal"`` (default) that is the straight
    line from the waypoint itself, :math:`e_{G,t} = (G - q_t)/\lVert G - q_t\rVert` (the gradient of
    the textbook observer's cost-to-go); with ``"path"`` it is the paper's time-aligned expected
    path velocity :math:`\dot{\tilde\xi}^G_t` predicted from the robot's position.

    Departures from the paper, each fixing a failure seen in closed loop:

    * h weights the *pair* (unintended G against G*) of each step, not only the unintended part.
      With h on one side only, the per-step optimum turns toward G* when the target is the nearer
      goal (h < 1: the robot barely deviates) and away from both when it is the farther one
      (h > 1: long detours). Weighted as a pair, the step's optimum is always the direction that
      separates the two goals fastest, and h says how much the step matters;
    * :math:`k_G = \sigma\big((c - \Lambda_G(q_0))/0.1\,\mathrm{m}\big)` (:func:`observer_log_odds`
      at the robot's position, ``c = weights.sim_confident``) fades the pair out once the observer
      watching since the delivery's origin already tells G* from G: the robot stops exaggerating
      when its intent is clear, instead of paying path length for legibility it no longer needs;
    * s = :func:`walker_gate` fades the term out while a walking person comes close to the expected
      path to G*: avoiding them comes first;
    * :math:`g_t` = :func:`travel_gate` switches the terms off on arrival, and since the target
      part is a penalty :math:`1 - \cos` (not a reward :math:`-\cos`), arriving lowers the cost;
    * the N unintended goals are averaged, not summed, and h is capped at ``H_MAX``;
    * :math:`[\cos]_+` for unintended goals: moving *away* from them earns nothing (otherwise the
      robot orbits outside the arrival radius to collect reward);
    * motion the target observer cannot see (v = 0) gets the worst penalty, 3h: hiding from the
      observer is never cheaper than moving legibly in view. Taken along the path, :math:`3h_G(q_t)` is
      a potential that pushes the robot away from the unintended tables relative to G* wherever O* cannot
      see it. Where the target diner faces away from the whole approach and the other tables lie between
      the start and G*, it can park the robot in a corner. So by default (``config.unseen_h = "start"``)
      the unseen penalty takes :math:`h_G(q_0)` at the robot's position, a constant of the plan: on random
      restaurants (with the sliding safety filter) that raised arrival from 92 % to 100 % (seed range 2000)
      and from 94 % to 100 % (seed 1000); ``"path"`` keeps :math:`h_G(q_t)` (README, "Generalisation").

    Steps are also weighted by :func:`early_weights` (``weights.sim_early``).

    With ``config.observers == "all"`` every other real observer o, at its table :math:`G_o`
    (:func:`legibot_jax.cost_primitives.diner_goals`), reads the pair (G_o, G*) wherever it sees the
    robot: the step adds :math:`\frac{1}{|O'|}\sum_{o \in O'} v_o(q_t)\, k_{G_o} h_{G_o}(q_t)
    \big([\cos_{G_o,t}]_+ + 1 - \cos_{G^*,t}\big)` (a diner at G* itself reads every pair, averaged like
    O*). Motion they do not see costs them nothing.

    Args:
        path: ``(w+1, 2)``.
        scene, weights, config: As for every term.
        ctx: ``ctx.expected`` ``(G, w+1, 2)`` expected paths (their speed, and with
            ``sim_reference == "path"`` their direction).
        exact: Hard visibility and hinges (report) or their surrogates (optimise).

    Returns:
        ``()``.
    """
    v = velocities(path, config.dt)  # (T, 2)
    ve = (ctx.expected[:, 1:] - ctx.expected[:, :-1]) / config.dt  # (G, T, 2)
    q = path[1:]
    if config.sim_reference == "goal":  # the expected heading from q_t itself, at the expected path's speed
        to_goal = scene.goals[:, None] - q[None]  # (G, T, 2)
        ve = to_goal / safe_norm(to_goal)[..., None] * safe_norm(ve)[..., None]
    obs, has_obs = target_observer(scene)
    vis = jnp.where(has_obs, visibility(q, obs, config.vis_sharpness, exact), 1.0)  # (T,)
    d_star = safe_norm(q - scene.goals[scene.target])  # (T,)
    d_g = safe_norm(q[None] - scene.goals[:, None])  # (G, T)
    h = jnp.minimum(d_star[None] / jnp.sqrt(d_g * d_g + config.h_floor ** 2), H_MAX)  # (G, T)
    is_target = jnp.arange(scene.goals.shape[0]) == scene.target
    other = ~is_target & scene.goal_mask  # (G,)
    n_other = jnp.maximum(jnp.sum(other), 1)
    confident = observer_log_odds(scene.robot_xy, scene)  # (G,)
    k = jnp.where(other, jax.nn.sigmoid((weights.sim_confident - confident) / CONFIDENCE_SCALE), 0.0)
    cos = cosine(v[None], ve)  # (G, T)
    seen = _hinge(cos, exact, eps=0.05) + 1.0 - cos[scene.target][None]  # (G, T), in [0, 3]
    if config.unseen_h == "start":  # 3 h(q_0) for unseen motion: a constant of the plan (see the docstring)
        d0_star = safe_norm(scene.robot_xy - scene.goals[scene.target])
        d0_g = safe_norm(scene.robot_xy[None] - scene.goals)  # (G,)
        h0 = jnp.minimum(d0_star / jnp.sqrt(d0_g * d0_g + config.h_floor ** 2), H_MAX)[:, None]  # (G, 1)
        pair = vis[None] * h * seen + (1.0 - vis[None]) * 3.0 * h0  # (G, T)
        step = jnp.sum(k[:, None] * pair, axis=0) / n_other  # (T,)
    else:  # the same value as h·(v·seen + 3(1 − v)), written in this order: the closed loop amplifies rounding
        pair = vis[None] * seen + (1.0 - vis[None]) * 3.0
        step = jnp.sum(k[:, None] * h * pair, axis=0) / n_other  # (T,)
    if config.observers == "all":
        mine = diner_goals(scene)  # (O,)
        own = (mine[:, None] == jnp.arange(scene.goals.shape[0])[None]) & other[None]  # (O, G)
        reads = jnp.where((mine == scene.target)[:, None], other[None] / n_other, own.astype(q.dtype))  # (O, G)
        others = other_observers(scene)  # (O,)
        v_all = all_visibility(q, scene, config.vis_sharpness, exact)  # (O, T)
        per_obs = v_all * jnp.einsum("og,gt->ot", reads, k[:, None] * h * seen)  # (O, T)
        step = step + jnp.sum(jnp.where(others[:, None], per_obs, 0.0), axis=0) / jnp.maximum(jnp.sum(others), 1)
    gate = travel_gate(q, scene, exact) * early_weights(q.shape[0], weights.sim_early)
    return walker_gate(scene, ctx.expected[scene.target], config) * jnp.sum(gate * step)


def fov_cost(path, scene, weights, ctx, config, exact=False):
    r"""C_FOV of Eq. 6: keep the robot inside the target observer's view.

    .. math:: C_{FOV} = \sum_{t} \tanh\!\big(|\theta_{dev}(q_t)| / (\theta_{fov}/2)\big)

    Zero when the scene has no observer; each step multiplied by :func:`travel_gate`.
    """
    obs, has_obs = target_observer(scene)
    dev, gate = ctx.view if ctx.view is not None else target_view(path[1:], scene, exact)
    return jnp.where(has_obs, jnp.sum(gate * jnp.tanh(dev / (0.5 * obs[3]))), 0.0)


def route_cost(path, scene, weights, ctx, config, exact=False):
    r"""C_route: track the delivery's legible route (``planner.route = "legible"``; beyond the paper).

    .. math:: C_{route} = \sum_{t=1}^{T} \Delta t\ g_t\,\lVert \xi_t - r_t\rVert^2, \qquad
              r_t = \rho(s_0 + t\,v_{pref}\,\Delta t)

    with ρ the route ``scene.route`` by arc length, s₀ the arc length of its point nearest the robot
    (:func:`legibot_jax.geometry.polyline_lane`) and :math:`g_t` the travel gate (0 once arrived). The route is
    the path that the FOV-gated observer reads best within +15 % of the geodesic route, searched once per
    delivery over the whole way to G* (:func:`legibot_jax.route.legible_route`): what pays off beyond the
    horizon, which C_Sim over the horizon does not see. 0 when ``scene.route_on`` is False, and no part of the
    program when ``config.route`` is "none".

    Args:
        path: ``(w+1, 2)`` waypoints ξ, m (ξ_0 is the robot).
        scene: The Scene (``route``, ``route_on``, ``robot_xy``).

    Returns:
        ``()`` m²·s.
    """
    if config.route == "none":
        return jnp.zeros((), path.dtype)
    lane = polyline_lane(scene.route, scene.robot_xy, weights.preferred_speed, config.dt, path.shape[0])
    d = path[1:] - lane[1:]
    gate = travel_gate(path[1:], scene, exact)
    return jnp.where(scene.route_on, config.dt * jnp.sum(gate * jnp.sum(d * d, axis=-1)), 0.0)


# ---- the table ---------------------------------------------------------------------------------

Term = registry.Term

#: name → Term (:data:`legibot_jax.registry.TERMS`, the same dict). C_Task is the sum of the ``task``
#: terms; C_LA adds the others (Eq. 8). Each entry comes from one :func:`~legibot_jax.registry.register_term`
#: call below, which also registers its weight (default, range, unit, meaning).
TERMS = registry.TERMS

register_term("goal", goal_cost, task=True, default=1.0, high=100.0, unit="1/(m·s)",
              doc="distance to the goal beyond `arrive_distance`, summed over the horizon × Δt")
register_term("obstacle", obstacle_cost, task=True, default=600.0, high=10000.0, unit="1/m²",
              doc="squared hinge on clearance below `clearance` (tapering to 0 over the last 0.5 m before "
                  "the arrival radius)")
register_term("approach", approach_cost, task=True, default=0.5, high=100.0, unit="s/m",
              doc="rate of approaching obstacles × proximity e^{−c/0.5 m}")
register_term("accel", accel_cost, task=True, default=0.3, high=100.0, unit="s³/m²", doc="squared acceleration")
register_term("jerk", jerk_cost, task=True, default=0.01, high=100.0, unit="s⁵/m²", doc="squared jerk")
register_term("speed", speed_cost, task=True, default=1.0, high=100.0, unit="s/m²",
              doc="(‖v‖ − v_pref)² while travelling, ‖v‖² after arrival")
register_term("limits", limit_cost, task=True, default=50.0, high=10000.0,
              doc="squared hinges at `max_speed` / `max_accel`")
register_term("sim", sim_cost, task=False, default=40.0, high=1000.0, slider=(0.0, 120.0, 1.0),
              doc="λ_sim, weight of C_Sim (Eq. 8)")
register_term("fov", fov_cost, task=False, default=1.0, high=100.0, slider=(0.0, 5.0, 0.05),
              doc="λ_fov, weight of C_FOV (Eq. 8)")
register_term("route", route_cost, task=False, default=2.0, high=100.0, unit="1/(m²·s)", slider=(0.0, 10.0, 0.1),
              doc="λ_route, weight of C_route, tracking the delivery's legible route (`planner.route = "
                  "\"legible\"`; beyond the paper; no effect with the default `route = \"none\"`)")
# tunables the terms read (not a term's weight)
register_weight("preferred_speed", 0.45, low=0.0, high=0.55, unit="m/s",  # 0.55 m/s: Pepper's hard speed bound
                doc="cruise speed")
register_weight("clearance", 0.15, low=0.0, high=2.0, unit="m",
                doc="desired gap between the robot's disc and any obstacle")
register_weight("sim_early", 1.0, low=0.0, high=1.0,
                doc="0: every step of C_Sim counts the same; 1: weight falls linearly over the horizon "
                    "(the default form; the belief form counts every step the same)")
register_weight("sim_confident", 0.25, low=0.0, high=10.0, unit="m",
                doc="C_Sim's contrast with goal G fades out once the observer's log-odds of G* over G exceed "
                    "this (in metres of progress since the delivery began); a large value disables the gate")


def breakdown(path: jax.Array, scene: Scene, weights: Weights, ctx: CostContext, config: PlannerConfig,
              *, exact: bool = True, task_only: bool = False) -> dict[str, jax.Array]:
    """Every term's unweighted value, plus ``task`` (weighted C_Task) and ``total`` (weighted C_LA).

    Args:
        path: ``(w+1, 2)``.
        scene, weights, ctx, config: As for the terms.
        exact: Report (True) or surrogate (False) forms.
        task_only: Evaluate C_Task only (``total`` = ``task``).

    Returns:
        dict name → ``()``.
    """
    out = {}
    task = 0.0
    extra = 0.0
    ctx = _shared(path, scene, weights, ctx, config, exact, [t for t in TERMS.values() if t.task or not task_only])
    for name, term in TERMS.items():
        if task_only and not term.task:
            continue
        val = term.fn(path, scene, weights, ctx, config, exact)
        out[name] = val
        w = getattr(weights, term.weight)
        if term.task:
            task = task + w * val
        else:
            extra = extra + w * val
    out["task"] = task
    out["total"] = task + extra
    return out


def _shared(path, scene, weights, ctx, config, exact, terms) -> CostContext:
    """``ctx`` with what several of ``terms`` read of ``path`` computed once: ``clearance`` (C_obs and C_app,
    :func:`clearance_costs`) and ``view`` (C_FOV and C_Sim, :func:`~legibot_jax.cost_primitives.target_view`)."""
    if ctx.clearance is None and any(t.fn in (obstacle_cost, approach_cost) for t in terms):
        ctx = ctx._replace(clearance=clearance_costs(path, scene, weights, ctx, config, exact))
    if ctx.view is None and any(t.fn in (fov_cost, sim_cost) for t in terms):
        ctx = ctx._replace(view=target_view(path[1:], scene, exact))
    return ctx


def task_cost(path, scene, weights, ctx, config, exact=False) -> jax.Array:
    """C_Task: the weighted sum of the §III-B terms (the observer's model of efficient motion)."""
    terms = [t for t in TERMS.values() if t.task]
    ctx = _shared(path, scene, weights, ctx, config, exact, terms)
    return sum(getattr(weights, t.weight) * t.fn(path, scene, weights, ctx, config, exact) for t in terms)


def legible_cost(path, scene, weights, ctx, config, exact=False) -> jax.Array:
    r"""C_LA of Eq. 8: :math:`C_{Task} + \lambda_{sim} C_{Sim} + \lambda_{fov} C_{FOV}`."""
    terms = list(TERMS.values())
    ctx = _shared(path, scene, weights, ctx, config, exact, terms)
    return sum(getattr(weights, t.weight) * t.fn(path, scene, weights, ctx, config, exact) for t in terms)


def min_clearance(path: jax.Array, scene: Scene, config: PlannerConfig) -> jax.Array:
    """Smallest clearance (m) between the robot's disc and any obstacle along ``path`` (waypoints)."""
    dc, dg = clearances(path, scene, config.dt)
    return jnp.minimum(jnp.min(dc), jnp.min(dg))
