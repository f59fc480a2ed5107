r"""The C_Sim forms the planner can optimise (``PlannerConfig.sim_form``), and who reads them (``observers``).

:func:`legibot_jax.costs.sim_cost` dispatches on the static ``config.sim_form`` (:data:`SIM_FORMS`):

* ``"default"``: :func:`legibot_jax.costs.default_sim`, the paper's Eq. 2/7 with this project's departures
  (README, "Paper equations → code").
* ``"paper"``: the paper's Eq. 2 with Eq. 7 literally (:func:`paper_sim`), against the time-aligned
  expected paths ξ̃^G, with v(q) and h(q) as written. Eq. 6 as written is :func:`paper_fov`; the planner's
  C_FOV term (:func:`legibot_jax.costs.fov_cost`) is Eq. 6 times the travel gate, which is 1 until arrival.
* ``"belief"``: the FOV-gated observer's own belief (:func:`belief_sim`): each step costs the belief it
  leaves in the unintended goals if O* sees it, and the prior's if O* does not. Being seen never pays
  for moving toward an unintended goal, and no special-case gate is needed.

With ``config.observers == "all"`` the ``"default"`` and ``"belief"`` forms also ask every other diner
who sees the robot to read correctly whether it is coming to them (:func:`diner_goals` gives each
observer its table); the paper models one observer, so ``"paper"`` takes ``"target"`` only.

All functions are pure and jittable; shapes are written ``(T, 2)`` etc. with T = w steps, G goal slots,
O observer slots.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from legibot_jax import cost_primitives as cp
from legibot_jax.cost_primitives import all_visibility, diner_goals, other_observers  # noqa: F401  (re-exported)
from legibot_jax.geometry import safe_norm
from legibot_jax.types import OBSERVER_SETS, SIM_FORMS  # noqa: F401  (the accepted values, re-exported)

#: Smoothing of norms in the paper form, m or m/s: tiny, so values are the written ones to ~1e-12.
_EPS = 1e-6


def _norm(x: jax.Array, eps: float = _EPS) -> jax.Array:
    r"""Smoothed norm ``(*, 2) -> (*)``: :math:`\sqrt{|x|^2 + \epsilon^2}` (finite gradient at 0)."""
    return jnp.sqrt(jnp.sum(x * x, axis=-1) + eps ** 2)


def deviation(q: jax.Array, observer: jax.Array) -> jax.Array:
    r"""θ_dev of Eq. 4: angle between the observer's gaze and the direction to q, rad in [0, π].

    .. math:: \theta_{dev}(q) = \big|\operatorname{atan2}(u \times d,\ u \cdot d)\big|,\quad
              u = (\cos\psi, \sin\psi),\ d = q - o

    Args:
        q: ``(*, 2)`` positions.
        observer: ``(4,)`` row (x, y, heading ψ rad, fov rad).

    Returns:
        ``(*)`` angles, rad.
    """
    d = q - observer[:2]
    u = jnp.stack([jnp.cos(observer[2]), jnp.sin(observer[2])])
    cross = u[0] * d[..., 1] - u[1] * d[..., 0]
    dot = u[0] * d[..., 0] + u[1] * d[..., 1]
    ok = cross * cross + dot * dot > 1e-18  # q on the observer: θ_dev = 0 (and a finite gradient)
    return jnp.abs(jnp.arctan2(jnp.where(ok, cross, 0.0), jnp.where(ok, dot, 1.0)))


def visibility_step(q: jax.Array, observer: jax.Array, exact: bool = True, sharpness: float = 80.0) -> jax.Array:
    r"""v(q) of Eq. 5: 1 inside the observer's field of view, else 0 (``exact``), or σ(k(θ_fov/2 − θ_dev)).

    ``(*, 2) -> (*)``.
    """
    margin = 0.5 * observer[3] - deviation(q, observer)
    return (margin >= 0).astype(q.dtype) if exact else jax.nn.sigmoid(sharpness * margin)


def paper_sim(path: jax.Array, expected: jax.Array, goals: jax.Array, goal_mask: jax.Array, target,
              observer: jax.Array, has_observer, dt: float, *, exact: bool = True,
              sharpness: float = 80.0, eps: float = _EPS) -> jax.Array:
    r"""The paper's C_Sim (Eq. 2) with its legibility-aware similarity (Eq. 7), literally.

    .. math::

        C_{Sim} = \sum_{G \ne G^*} Sim(\xi, \tilde\xi^G) - Sim(\xi, \tilde\xi^{G^*}),\qquad
        Sim(\xi, \tilde\xi^G) = \sum_{t=0}^{T-1} v(q_t)\, h(q_t)\, \cos(\dot\xi_t, \dot{\tilde\xi}^G_t),

    .. math::

        h(q) = \frac{d(q, G^*)}{d(q, G)},\qquad \dot\xi_t = \frac{\xi_{t+1} - \xi_t}{\Delta t},\qquad
        q_t = \xi_{t+1},

    with :math:`\tilde\xi^G` the expected (C_Task-optimal) path to G predicted from the robot's position,
    compared step by step (time-aligned), and v the target observer's visibility step (Eq. 5; 1 for every
    step without an observer). For G = G*, h = 1. Every norm is smoothed, :math:`\sqrt{|x|^2 + \epsilon^2}`:
    by 1e-6 by default (the written values to ~1e-12), by ``cp.VEL_EPS`` = 0.05 inside the planner, where
    a zero velocity (the robot at rest, an expected path that has arrived) or a waypoint on a goal would
    otherwise give gradients of order 1/ε.

    Args:
        path: ``(T+1, 2)`` ξ, first row the robot, m.
        expected: ``(G, T+1, 2)`` ξ̃^G, m.
        goals: ``(G, 2)``.
        goal_mask: ``(G,)`` bool, the real goals.
        target: index of G*.
        observer: ``(4,)`` O* as (x, y, heading, fov).
        has_observer: bool, whether O* exists.
        dt: Δt, s.
        exact: the visibility step (report) or its sigmoid of sharpness ``sharpness`` 1/rad (optimise).
        sharpness: k of the sigmoid, 1/rad.
        eps: ε of the smoothed norms, m/s and m.

    Returns:
        ``()`` C_Sim.
    """
    v = (path[1:] - path[:-1]) / dt  # (T, 2)
    ve = (expected[:, 1:] - expected[:, :-1]) / dt  # (G, T, 2)
    q = path[1:]  # (T, 2)
    cos = jnp.sum(v[None] * ve, -1) / (_norm(v, eps)[None] * _norm(ve, eps))  # (G, T)
    vis = jnp.where(has_observer, visibility_step(q, observer, exact, sharpness), 1.0)  # (T,)
    d_star = _norm(q - goals[target], eps)  # (T,)
    d_g = _norm(q[None] - goals[:, None], eps)  # (G, T)
    is_target = jnp.arange(goals.shape[0]) == target
    h = jnp.where(is_target[:, None], 1.0, d_star[None] / d_g)  # (G, T)
    sim = jnp.sum(vis[None] * h * cos, axis=1)  # (G,)
    sign = jnp.where(is_target, -1.0, jnp.where(goal_mask, 1.0, 0.0))
    return jnp.sum(sign * sim)


def paper_fov(path: jax.Array, observer: jax.Array, has_observer) -> jax.Array:
    r"""The paper's C_FOV (Eq. 6): :math:`\sum_t \tanh\big(\theta_{dev}(q_t) / (\theta_{fov}/2)\big)`; 0 without O*."""
    return jnp.where(has_observer, jnp.sum(jnp.tanh(deviation(path[1:], observer) / (0.5 * observer[3]))), 0.0)


def paper_sim_term(path, scene, weights, ctx, config, exact=False):
    """:func:`paper_sim` with the cost table's signature (``sim_form = "paper"``); ``ctx.expected`` is ξ̃^G.

    Norms are smoothed by ``cp.VEL_EPS`` (see :func:`paper_sim`).
    """
    obs, has_obs = cp.target_observer(scene)
    return paper_sim(path, ctx.expected, scene.goals, scene.goal_mask, scene.target, obs, has_obs, config.dt,
                     exact=exact, sharpness=config.vis_sharpness, eps=cp.VEL_EPS)


def goal_belief(q: jax.Array, scene, beta: float = 1.0) -> jax.Array:
    r"""The textbook observer's belief in every goal, watching since the delivery's origin.

    .. math:: P(G\mid q) = \frac{e^{-\beta\Lambda_G(q)}}{\sum_{G'} e^{-\beta\Lambda_{G'}(q)}}

    with :math:`\Lambda_G` of :func:`legibot_jax.cp.observer_log_odds` (Λ_{G*} = 0, uniform prior).

    Args:
        q: ``(T, 2)`` positions.
        scene: Goals, target, origin.
        beta: Rationality β, 1/m.

    Returns:
        ``(G, T)``, each column summing to 1 over the real goals (0 on padded slots).
    """
    lam = cp.observer_log_odds(q, scene)  # (G, T)
    is_target = jnp.arange(scene.goals.shape[0]) == scene.target
    real = (scene.goal_mask | is_target)[:, None]
    e = jnp.where(real, jnp.exp(-beta * jnp.where(real, lam, 0.0)), 0.0)
    return e / jnp.sum(e, axis=0)


#: Width of the belief form's budget fade (``PlannerConfig.belief_budget``), as a fraction of the route.
BUDGET_FADE = 0.05
#: m: the shortest straight route :func:`plan_detour` divides by (a delivery that begins at its goal).
MIN_ROUTE = 0.5


def plan_detour(path: jax.Array, scene, ctx, exact: bool = False) -> jax.Array:
    r"""The delivery's detour with what the plan commits to (``belief_budget_from = "plan"``).

    .. math::

        \hat\delta(\xi) = \delta + \frac{\big[\ell(\xi) + \lVert \xi_w - \tilde\xi^{G^*}_w\rVert
            - \ell(\tilde\xi^{G^*})\big]_+}{\max(\lVert S - G^*\rVert - d_{arrive},\ 0.5)}

    with δ the detour already driven (:attr:`~legibot_jax.types.Scene.detour`), ℓ a path's length over the
    horizon, ξ̃^{G*} the expected path to G* (C_Task's optimum, which goes round the obstacles in reach) and S the
    delivery's origin. The numerator is the length the plan adds if the robot then rejoins the expected path at
    its end: a plan that sidesteps now pays for it in ℓ, and one that ends away from the expected path pays the
    way back, so it cannot promise to catch up after the horizon. (Measured against the straight line from the
    plan's end to G* instead, a plan ending on the far side of a table looked cheap; README "A budget read from the
    plan".) The straight route in the denominator is no longer than the geodesic one that δ divides by, so the
    committed part is not undercounted.

    Args:
        path: ``(T+1, 2)``.
        scene: Scene (``detour``, ``target``, ``goals``, ``origin_xy``, ``arrive_distance``).
        ctx: CostContext (``expected``).
        exact: A hard hinge (report) or a softplus of temperature 0.01 (optimise).

    Returns:
        ``()`` the detour as a fraction of the route.
    """
    ref = ctx.expected[scene.target]
    length = lambda p: jnp.sum(safe_norm(p[1:] - p[:-1]))  # noqa: E731
    extra = length(path) + safe_norm(path[-1] - ref[-1]) - length(ref)
    extra = jnp.maximum(extra, 0.0) if exact else 0.01 * jax.nn.softplus(extra / 0.01)
    route = jnp.maximum(safe_norm(scene.origin_xy - scene.goals[scene.target]) - scene.arrive_distance, MIN_ROUTE)
    return scene.detour + extra / route


def belief_sim(path: jax.Array, scene, weights, ctx, config, exact: bool = False, *, beta: float = 1.0) -> jax.Array:
    r"""C_Sim as the FOV-gated observer's belief: what each step leaves unread (``sim_form = "belief"``).

    .. math::

        C = s\,\kappa \sum_t g_t \Big[v^*(q_t)\,[c - P(G^*\mid q_t)]_+ + \big(1 - v^*(q_t)\big)[c - P_0]_+
            + \frac{1}{|O'|}\sum_{o \in O'} v_o(q_t)\, r_o(q_t)\Big]

    with :math:`P(G\mid q)` of :func:`goal_belief`, :math:`P_0 = 1/N` the uniform prior, :math:`v^*` the target
    observer's visibility, :math:`g_t` the travel gate, s the walker gate,
    κ = ``config.belief_scale`` and c the cap: ``config.belief_cap`` itself, or with
    ``config.belief_cap_from = "prior"`` :math:`c = P_0 + c_{cfg}(1 - P_0)`, the same share of the way from the
    prior to certainty whatever the number of goals (c = 1: no cap; the hinge is a softplus of
    temperature 0.02 while optimising). A step out of view costs what the observer believed before seeing
    anything; in view it costs the belief there, so entering the view toward an unintended table costs
    more than staying out of it. It depends only on positions; no h is needed (the belief saturates by
    itself). Once the observer gives G* the probability c the step costs nothing more, so the robot stops
    paying path length for legibility it no longer needs.

    With ``config.belief_budget = ε`` the whole term is multiplied by :math:`s_b = \mathrm{smoothstep}((ε - δ) /
    0.05)`, δ the delivery's detour so far (``scene.detour``): 1 up to δ = ε − 0.05, 0 from δ = ε on, so the
    robot stops paying path for legibility once the delivery has spent its budget. s_b is a constant of the plan,
    unless ``config.belief_budget_from = "plan"``: then δ also counts what the plan commits to
    (:func:`plan_detour`), s_b depends on the path, and the term is
    :math:`C(\xi) + (1 - s_b)\,[C(\tilde\xi^{G^*}) - C(\xi)]_+`: a plan past its budget pays the larger of its
    own cost and the expected path's, so the legibility it buys beyond ξ̃^{G*}'s stops counting, and the fade never
    makes a longer path cheaper (a plain fade of a cost to 0 would reward spending past the budget).

    Every step counts the same: the form ignores ``weights.sim_early``. Its steps are shortfalls, so
    weighting the early ones more (:func:`~legibot_jax.cost_primitives.early_weights`) makes a plan that
    waits one step and defers its shortfall to a lighter step cheaper than one that moves; in receding
    horizon the deferred step is never taken, and the robot stood still in front of a table for 60 s
    (random-s1000-017, README "Generalisation").

    With ``config.observers == "all"``, O' holds the other real observers, each at its table
    :math:`G_o` (:func:`diner_goals`), and :math:`r_o` is its misreading of "is it coming to me":
    :math:`[P(G_o\mid q) - (1 - c)]_+` for a diner at another table, :math:`[c - P(G^*\mid q)]_+` for one at
    the target's. Motion they do not see costs them nothing (only O* must be shown the robot).

    Args:
        path: ``(T+1, 2)``.
        scene, weights, ctx, config: As for every cost term.
        exact: Hard visibility and hinges (report) or their surrogates (optimise).
        beta: Observer rationality, 1/m.

    Returns:
        ``()``.
    """
    expected = ctx.expected[scene.target]  # ξ̃^{G*}
    walker = cp.walker_gate(scene, expected, config)
    if config.budget is not None and config.belief_budget_from == "plan":
        s_b = _budget_fade(config.budget, plan_detour(path, scene, ctx, exact))
        ref = _belief_shortfall(expected, scene, config, exact, beta)
        own = _belief_shortfall(path, scene, config, exact, beta, ctx.view)
        return config.belief_scale * walker * (own + (1.0 - s_b) * jnp.maximum(ref - own, 0.0))
    scale = config.belief_scale
    if config.budget is not None:  # s_b: fade out as the delivery's detour reaches its budget
        scale = scale * _budget_fade(config.budget, scene.detour)
    return scale * walker * _belief_shortfall(path, scene, config, exact, beta, ctx.view)


def _budget_fade(budget: float, detour: jax.Array) -> jax.Array:
    """s_b of :func:`belief_sim`: smoothstep((ε − δ) / ``BUDGET_FADE``), 1 up to δ = ε − 0.05, 0 from ε on."""
    return cp.smoothstep((budget - detour) / BUDGET_FADE)


def _belief_shortfall(path: jax.Array, scene, config, exact: bool, beta: float, view=None) -> jax.Array:
    """:func:`belief_sim`'s sum over the steps, Σ_t g_t [...], before κ, the walker gate and the budget; ``view``:
    ``path``'s :func:`~legibot_jax.cost_primitives.target_view` when the caller has it (``CostContext.view``)."""
    short = (lambda x: jnp.maximum(x, 0.0)) if exact else (lambda x: 0.02 * jax.nn.softplus(x / 0.02))
    q = path[1:]
    p = goal_belief(q, scene, beta)  # (G, T)
    p_star = p[scene.target]  # (T,)
    is_target = jnp.arange(scene.goals.shape[0]) == scene.target
    p0 = 1.0 / jnp.maximum(jnp.sum(scene.goal_mask | is_target), 1)
    c = config.belief_cap if config.belief_cap_from == "absolute" else p0 + (1.0 - p0) * config.belief_cap
    obs, has_obs = cp.target_observer(scene)
    dev, gate = cp.target_view(q, scene, exact) if view is None else view
    vis = jnp.where(has_obs, cp.visibility(q, obs, config.vis_sharpness, exact, dev), 1.0)
    step = vis * short(c - p_star) + (1.0 - vis) * short(c - p0)  # (T,)
    if config.observers == "all":
        mine = diner_goals(scene)  # (O,)
        p_mine = p[mine]  # (O, T)
        at_target = (mine == scene.target)[:, None]
        wrong = jnp.where(at_target, short(c - p_star)[None], short(p_mine - (1.0 - c)))  # (O, T)
        others = other_observers(scene)
        v_all = all_visibility(q, scene, config.vis_sharpness, exact)  # (O, T)
        step = step + jnp.sum(jnp.where(others[:, None], v_all * wrong, 0.0), axis=0) / jnp.maximum(jnp.sum(others), 1)
    return jnp.sum(gate * step)
