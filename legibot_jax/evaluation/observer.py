r"""The simulated observer: Bayesian goal inference (Dragan & Srinivasa 2013) with field-of-view gating.

The observer watches the robot travel from its start :math:`S` to its current position :math:`Q`
along :math:`\xi_{S\to Q}` and infers the goal with

.. math::

    P(G \mid \xi_{S\to Q}) \;\propto\;
    \frac{\exp\!\big(-\beta\, C(\xi_{S\to Q}) - \beta\, V_G(Q)\big)}{\exp\!\big(-\beta\, V_G(S)\big)}\; P(G),

where :math:`C` is the travelled path length (m), :math:`V_G(x) = \lVert x - G\rVert` the straight-line
distance to goal :math:`G` (m) and :math:`\beta` (1/m) the rationality. This is the Laplace
approximation of Dragan's ratio of path integrals with the cost "path length"; :math:`C` is common to all
goals and cancels in the normalisation, so the belief depends on how much closer to each goal the
robot has come since :math:`S`.

FOV gating: the observer is the target observer O* (``scenario.target_observer_index``). Its belief
starts at the prior, is updated (set to the posterior above for the whole path seen so far) only at
the samples where the robot's centre lies inside O*'s field of view at that time (the heading follows
the observer's head-turn schedule, ``scenario.observers_at(t)``), and is held otherwise.

Observer models (``model=``): ``"dragan"`` is the above with the straight-line cost-to-go. ``"geodesic"``
(:class:`GeodesicField`) keeps everything but replaces :math:`V_G` by the shortest collision-free path
for the robot's disc around tables, people, clutter and walls: an observer who knows the robot cannot
drive through a table. The two disagree where it matters: moving along a wall or around a table toward
a goal behind it is progress for the geodesic observer and a detour for the straight-line one.
"""

from __future__ import annotations

import numpy as np

from legibot_jax.errors import InputError
from legibot_jax.evaluation._inputs import as_trajectory, positive, prior_vector
from legibot_jax.geodesic import GEODESIC_RESOLUTION, GeodesicField, geodesic_field  # noqa: F401  (re-exported)


def observer_index(scenario, observer=None) -> int:
    """Resolve an observer given by index, name or ``None`` (O*) to its index.

    Raises:
        InputError: no such observer, or the scenario has none.
    """
    n = len(scenario.observers)
    if n == 0:
        raise InputError("observers", "a scenario with at least one observer", 0, source=scenario.source or None)
    if observer is None:
        return int(scenario.target_observer_index)
    if isinstance(observer, (int, np.integer)) and not isinstance(observer, bool):
        if 0 <= int(observer) < n:
            return int(observer)
    elif isinstance(observer, str):
        names = [o.name for o in scenario.observers]
        if observer in names:
            return names.index(observer)
        if observer.isdigit() and int(observer) < n:
            return int(observer)
    raise InputError("observer", f"an observer index in [0, {n}) or a name ({', '.join(o.name for o in scenario.observers)})",
                     observer)


def observer_headings(scenario, times: np.ndarray, observer=None) -> np.ndarray:
    """Heading (rad) of an observer at each time (:meth:`~legibot_jax.scenario.Observer.headings_at`).

    Args:
        scenario: The scenario.
        times: ``(T,)`` times, s.
        observer: Index or name; ``None`` for O*.

    Returns:
        ``(T,)`` headings, rad.
    """
    return scenario.observers[observer_index(scenario, observer)].headings_at(np.asarray(times).reshape(-1))


def in_field_of_view(scenario, trajectory, observer=None) -> np.ndarray:
    r"""Whether the robot's centre is inside an observer's field of view at each sample.

    .. math::

        \mathrm{vis}(t) = \big|\operatorname{wrap}\big(\operatorname{atan2}(q_y - o_y, q_x - o_x)
        - \psi_o(t)\big)\big| \le \theta_{fov}/2

    (no range limit; a robot exactly at the observer's position counts as visible;
    :meth:`~legibot_jax.scenario.Observer.sees`).

    Args:
        scenario: The scenario.
        trajectory: ``(T, 4)`` rows ``[t, x, y, yaw]``.
        observer: Index or name; ``None`` for O*.

    Returns:
        ``(T,)`` bool.
    """
    traj = as_trajectory(trajectory)
    return scenario.observers[observer_index(scenario, observer)].sees(traj[:, 1:3], traj[:, 0])


def goal_posterior(scenario, trajectory, beta: float = 1.0, prior=None, fov_gating: bool = True,
                   model: str = "dragan", observer=None) -> np.ndarray:
    r"""The observer's belief over the goals at every sample of a trajectory.

    .. math::

        P_t(G) = P(G \mid \xi_{S\to Q_{\tau(t)}}), \qquad
        P(G \mid \xi_{S\to Q}) = \frac{P(G)\, e^{-\beta (C(\xi_{S\to Q}) + V_G(Q) - V_G(S))}}
        {\sum_{G'} P(G')\, e^{-\beta (C(\xi_{S\to Q}) + V_{G'}(Q) - V_{G'}(S))}}

    with :math:`\tau(t)` the last sample :math:`\le t` at which the robot was inside O*'s field of view
    (:math:`\tau(t) = t` without gating); before the first such sample the belief is the prior.

    Args:
        scenario: A :class:`~legibot_jax.scenario.Scenario` (goals, observers).
        trajectory: ``(T, 4)`` rows ``[t s, x m, y m, yaw rad]`` (or a run / ``RunResult``).
        beta: Rationality β, 1/m (≥ 0; 0 keeps the prior).
        prior: ``(G,)`` prior P(G) (normalised here); ``None`` is uniform.
        fov_gating: Gate the updates by the observer's field of view.
        model: ``"dragan"`` (straight-line :math:`V_G`) or ``"geodesic"`` (:class:`GeodesicField`).
        observer: Whose field of view gates the updates: index or name; ``None`` for O*.

    Returns:
        ``(T, G)`` beliefs; every row sums to 1.

    Raises:
        InputError: a bad trajectory, β or prior, or gating asked for in a scenario without observers.
    """
    traj = as_trajectory(trajectory)
    beta = positive(beta, "beta", allow_zero=True)
    goals = np.array([g.xy for g in scenario.goals], dtype=np.float64).reshape(-1, 2)
    p0 = prior_vector(prior, len(goals))
    xy = traj[:, 1:3]
    path = np.r_[0.0, np.cumsum(np.hypot(*np.diff(xy, axis=0).T))]              # C(ξ_S→Q), (T,)
    v_q = cost_to_go(scenario, xy, model)                                          # V_G(Q), (T, G)
    with np.errstate(divide="ignore"):
        logits = -beta * (path[:, None] + v_q - v_q[:1]) + np.log(p0)[None, :]
    logits -= logits.max(axis=1, keepdims=True)
    post = np.exp(logits)
    post /= post.sum(axis=1, keepdims=True)
    if not fov_gating:
        return post
    vis = in_field_of_view(scenario, traj, observer)                               # raises without observers
    last = np.maximum.accumulate(np.where(vis, np.arange(len(traj)), -1))
    return np.where(last[:, None] >= 0, post[np.maximum(last, 0)], p0[None, :])


#: Observer models accepted by :func:`goal_posterior` (and the evaluator's ``observer_model``).
OBSERVER_MODELS = ("dragan", "geodesic")


def check_model(model: str) -> str:
    """Validate an observer model name (:data:`OBSERVER_MODELS`)."""
    if model not in OBSERVER_MODELS:
        raise InputError("observer_model", " or ".join(f'"{m}"' for m in OBSERVER_MODELS), model)
    return model


def cost_to_go(scenario, points, model: str = "dragan") -> np.ndarray:
    r"""The observer's expected cost-to-go :math:`V_G` at ``points (N, 2)`` → ``(N, G)``, m.

    ``"dragan"``: :math:`\lVert x - G\rVert`; ``"geodesic"``: :class:`GeodesicField`.
    """
    model = check_model(model)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if model == "geodesic":
        return geodesic_field(scenario)(p)
    goals = np.array([g.xy for g in scenario.goals], dtype=np.float64).reshape(-1, 2)
    return np.linalg.norm(p[:, None, :] - goals[None, :, :], axis=-1)
