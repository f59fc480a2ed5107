r"""Legibility scores of a run: the paper's partial-video score L (Eq. 11) and Dragan's integral.

Partials. A run of duration :math:`D = t_N - t_0` is cut at :math:`t_k = t_0 + kD/4`, :math:`k = 1, 2, 3`:
partial 1 is 0–25 %, partial 2 is 25–50 %, partial 3 is 50–75 % of the run. The observer's answer
for partial :math:`k` is its belief at the end of the partial: the last sample with :math:`t \le t_k`.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy.integrate import trapezoid

from legibot_jax.errors import InputError
from legibot_jax.evaluation._inputs import as_trajectory, probability
from legibot_jax.evaluation.observer import goal_posterior
from legibot_jax.types import EQ11_WEIGHTS, PARTIAL_ENDS  # noqa: F401  (re-exported)


def eq11_score(correctness: Sequence[float]) -> float:
    r"""The legibility score of Eq. 11 from the per-partial correctness :math:`c_k \in [0, 1]`.

    .. math::

        L = \frac{\sum_{k=1}^{3} c_k / k}{\sum_{k=1}^{3} 1 / k}

    Early correct answers weigh more: ``eq11_score([1, 1, 1]) == 1`` and
    ``eq11_score([1, 1, 0]) == (1 + 1/2) / (1 + 1/2 + 1/3)``.

    Args:
        correctness: ``(3,)`` c_1, c_2, c_3 (0/1 answers, rates or probabilities).

    Raises:
        InputError: not three numbers in [0, 1].
    """
    c = np.asarray(correctness, dtype=np.float64).reshape(-1)
    if c.shape != (3,) or not np.all(np.isfinite(c)) or np.any(c < 0) or np.any(c > 1):
        raise InputError("correctness", "three numbers c_1..c_3 in [0, 1]", np.asarray(correctness).tolist())
    return float(np.dot(EQ11_WEIGHTS, c) / EQ11_WEIGHTS.sum())


def partial_end_indices(trajectory) -> np.ndarray:
    """Index of the last sample at or before the end of each partial (25, 50, 75 % of the duration).

    Returns:
        ``(3,)`` int indices into the trajectory.
    """
    traj = as_trajectory(trajectory)
    t = traj[:, 0]
    ends = t[0] + np.asarray(PARTIAL_ENDS) * (t[-1] - t[0])
    return np.searchsorted(t, ends + 1e-9, side="right") - 1


def partial_beliefs(scenario, trajectory, beta: float = 1.0, prior=None, fov_gating: bool = True,
                    model: str = "dragan", observer=None) -> np.ndarray:
    """The observer's belief at the end of each partial: ``(3, G)`` (``model``, ``observer``: :func:`goal_posterior`)."""
    post = goal_posterior(scenario, trajectory, beta=beta, prior=prior, fov_gating=fov_gating, model=model,
                          observer=observer)
    return post[partial_end_indices(trajectory)]


def correctness(beliefs: np.ndarray, target: int, mode: str = "hard", margin: float = 0.1) -> np.ndarray:
    r"""Per-partial correctness :math:`c_k` from beliefs.

    * ``hard``: :math:`c_k = 1` if :math:`\arg\max_G P_k(G) = G^*` and
      :math:`P_k(G^*) - \max_{G \ne G^*} P_k(G) \ge` ``margin``; else 0 (a wrong guess and "not sure" both count 0).
    * ``soft``: :math:`c_k = P_k(G^*)`.

    Args:
        beliefs: ``(K, G)`` beliefs.
        target: Index of G*.
        mode: ``"hard"`` or ``"soft"``.
        margin: The hard mode's margin over the runner-up (probability, in [0, 1)).

    Returns:
        ``(K,)`` floats in [0, 1].
    """
    b = np.asarray(beliefs, dtype=np.float64)
    if mode not in ("hard", "soft"):
        raise InputError("mode", '"hard" or "soft"', mode)
    p_target = b[:, target]
    if mode == "soft":
        return p_target
    margin = probability(margin, "margin", lo_open=False)
    others = np.delete(b, target, axis=1)
    runner_up = others.max(axis=1) if others.shape[1] else np.zeros(len(b))
    return ((p_target - runner_up) >= margin - 1e-12).astype(np.float64)


def legibility_score(scenario, trajectory, beta: float = 1.0, mode: str = "hard", margin: float = 0.1,
                     prior=None, fov_gating: bool = True, model: str = "dragan", observer=None) -> float:
    r"""The paper's legibility score L (Eq. 11) with the simulated, FOV-gated Bayesian observer.

    .. math::

        L = \frac{\sum_{k=1}^{3} c_k / k}{\sum_{k=1}^{3} 1/k}, \qquad
        c_k = \begin{cases}
          \mathbb{1}\big[\arg\max P_k = G^* \wedge P_k(G^*) - \max_{G\ne G^*} P_k(G) \ge m\big] & \text{hard}\\
          P_k(G^*) & \text{soft}
        \end{cases}

    with :math:`P_k` the belief (:func:`goal_posterior`) at the end of partial :math:`k` (25, 50, 75 %).

    Args:
        scenario: The scenario (G* is ``scenario.target_index``).
        trajectory: ``(T, 4)`` rows ``[t, x, y, yaw]``.
        beta: Rationality β, 1/m.
        mode: ``"hard"`` (arg-max with margin) or ``"soft"`` (probability of G*).
        margin: Hard-mode margin m over the runner-up.
        prior: ``(G,)`` prior; ``None`` is uniform.
        fov_gating: Gate the observer by O*'s field of view.
        model: Observer model, ``"dragan"`` or ``"geodesic"`` (:func:`goal_posterior`).
        observer: Whose view gates the belief (index or name); ``None`` for O*.

    Returns:
        L in [0, 1].
    """
    b = partial_beliefs(scenario, trajectory, beta=beta, prior=prior, fov_gating=fov_gating, model=model,
                        observer=observer)
    return eq11_score(correctness(b, scenario.target_index, mode=mode, margin=margin))


def dragan_legibility(scenario, trajectory, beta: float = 1.0, prior=None, fov_gating: bool = True,
                      model: str = "dragan") -> float:
    r"""Dragan & Srinivasa's legibility integral with the weighting :math:`f(t) = T - t`.

    .. math::

        \mathrm{Legibility}(\xi) = \frac{\int_0^T P(G^* \mid \xi_{S\to\xi(t)})\, f(t)\, dt}{\int_0^T f(t)\, dt},
        \qquad f(t) = T - t

    integrated with the trapezoidal rule over the samples (t relative to the start, T the duration);
    a run of zero duration scores its initial belief.

    Returns:
        The legibility in [0, 1].
    """
    traj = as_trajectory(trajectory)
    p = goal_posterior(scenario, traj, beta=beta, prior=prior, fov_gating=fov_gating,
                       model=model)[:, scenario.target_index]
    t = traj[:, 0] - traj[0, 0]
    duration = t[-1]
    if duration <= 0:
        return float(p[0])
    f = duration - t
    return float(trapezoid(p * f, t) / trapezoid(f, t))
