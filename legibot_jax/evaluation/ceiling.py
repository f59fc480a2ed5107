r"""How legible can a run be at all? Ceilings of the simulated observer's scores for a scenario.

The textbook observer (:func:`~legibot_jax.evaluation.observer.goal_posterior`) judges a position,
not a path: with the path-length cost, :math:`C(\xi_{S\to Q})` is common to all goals and cancels, so

.. math::

    \log\frac{P(G^*\mid\xi_{S\to Q})}{P(G\mid\xi_{S\to Q})} = \beta\Big(\big[d(Q, G) - d(S, G)\big]
    - \big[d(Q, G^*) - d(S, G^*)\big]\Big) + \log\frac{P(G^*)}{P(G)}.

By the triangle inequality :math:`d(Q, G) - d(Q, G^*) \le d(G, G^*)`, with equality for every G at
once when Q = G*. So **no trajectory can make the observer more sure of G* than it would be with the
robot standing on G*** (:func:`belief_ceiling`), and L with soft correctness, a weighted mean of
beliefs, is bounded by the same number. A start nearer G* than the other goals lowers that bound:
in ``restaurant-s2-target0`` it is 0.635.

:func:`legibility_ceiling` estimates the best L a robot can reach under the quality goal's other
constraints (a path at most ``path_budget`` × a reference length, constant speed, clear of obstacles,
not arriving before its end) by a seeded random search over three-segment paths, scored with the
real evaluator (gating included). It is a search, so its figures are lower bounds of the true
ceiling; :func:`belief_ceiling` is exact.
"""

from __future__ import annotations

import numpy as np

from legibot_jax.errors import InputError
from legibot_jax.evaluation._inputs import positive, prior_vector
from legibot_jax.evaluation.legibility import EQ11_WEIGHTS, PARTIAL_ENDS, legibility_score
from legibot_jax.evaluation.metrics import point_clearance


def belief_ceiling(scenario, beta: float = 1.0, prior=None) -> float:
    r"""The largest belief in G* that any robot position can give the observer: P(G* | Q = G*).

    .. math:: \max_Q P(G^*\mid\xi_{S\to Q}) = \frac{P(G^*)}{\sum_G P(G)\, e^{-\beta\,(d(G, G^*) - d(S, G) + d(S, G^*))}}

    Args:
        scenario: The scenario (S is the robot's start).
        beta: Observer rationality β, 1/m.
        prior: ``(G,)`` prior; ``None`` is uniform.

    Returns:
        The ceiling in (0, 1]; also an upper bound of L with soft correctness.
    """
    beta = positive(beta, "beta", allow_zero=True)
    goals = np.array([g.xy for g in scenario.goals], dtype=np.float64).reshape(-1, 2)
    p0 = prior_vector(prior, len(goals))
    k = scenario.target_index
    start = np.asarray(scenario.robot.xy, dtype=np.float64)
    d_start = np.linalg.norm(goals - start, axis=1)
    gap = np.linalg.norm(goals - goals[k], axis=1) - d_start + d_start[k]  # Λ_G at Q = G*, m
    w = p0 * np.exp(-beta * gap)
    return float(p0[k] / w.sum())


def _along(pts: np.ndarray, cum: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc lengths ``s (M, F)`` along polylines ``pts (M, V, 2)`` with cumulative lengths ``cum (M, V)``."""
    seg = np.diff(cum, axis=1)
    i = np.clip((cum[:, None, 1:] < s[..., None]).sum(-1), 0, pts.shape[1] - 2)  # (M, F)
    c0 = np.take_along_axis(cum, i, 1)
    f = (s - c0) / np.maximum(np.take_along_axis(seg, i, 1), 1e-9)
    p0 = np.take_along_axis(pts, i[..., None], 1)
    p1 = np.take_along_axis(pts, i[..., None] + 1, 1)
    return p0 + f[..., None] * (p1 - p0)


def legibility_ceiling(scenario, reference_length: float, *, path_budget: float = 1.15, samples: int = 100_000,
                       seed: int = 0, beta: float = 1.0, margin: float = 0.1) -> dict:
    r"""Search for the most legible constant-speed paths within a path-length budget.

    Candidates are three-segment paths S → w₁ → w₂ → E with E within the arrival distance of G*,
    w₁ near the start and w₂ near G* (uniform in boxes of half the start–target distance), no longer
    than ``path_budget × reference_length``, keeping the robot's disc clear of the static obstacles
    (:func:`~legibot_jax.evaluation.metrics.point_clearance`, checked at 80 points) and not arriving
    early. The observer's belief is read at 25/50/75 % of the arc length (constant speed). The best
    candidates are then scored by
    :func:`~legibot_jax.evaluation.legibility.legibility_score` on a sampled trajectory.

    Args:
        scenario: The scenario.
        reference_length: The length the budget is relative to (the baseline's path, m).
        path_budget: Allowed ratio to ``reference_length``.
        samples: Number of random candidates.
        seed: RNG seed.
        beta: Observer rationality β, 1/m.
        margin: Hard-correctness margin.

    Returns:
        ``{"L_soft", "L_hard", "min_p_target", "path_soft", "path_margin", "length_soft", "length_margin",
        "candidates"}``: the best L_soft and its path (``(4, 2)`` vertices), the best smallest per-partial
        belief in G* (the hard score needs ``≥ (1 + margin) / 2`` for two goals) and its path, and how many
        candidates met the constraints. Scores are ``nan`` when none did.

    Raises:
        InputError: a non-positive reference length, budget or sample count.
    """
    reference_length = positive(reference_length, "reference_length")
    path_budget = positive(path_budget, "path_budget")
    if not isinstance(samples, (int, np.integer)) or samples < 1:
        raise InputError("samples", "a positive integer", samples)
    rng = np.random.default_rng(seed)
    goals = np.array([g.xy for g in scenario.goals], dtype=np.float64).reshape(-1, 2)
    k = scenario.target_index
    start = np.asarray(scenario.robot.xy, dtype=np.float64)
    arrive = float(scenario.robot.arrive_distance)
    span = np.linalg.norm(goals[k] - start)
    m = int(samples)
    w1 = start + rng.uniform(-0.5, 0.5, (m, 2)) * span
    w2 = goals[k] + rng.uniform(-0.5, 0.5, (m, 2)) * span
    ang = rng.uniform(0.0, 2 * np.pi, m)
    end = goals[k] + np.stack([np.cos(ang), np.sin(ang)], -1) * (arrive * rng.uniform(0.85, 1.0, m))[:, None]
    pts = np.stack([np.broadcast_to(start, (m, 2)), w1, w2, end], 1)
    cum = np.concatenate([np.zeros((m, 1)), np.cumsum(np.linalg.norm(np.diff(pts, axis=1), axis=-1), 1)], 1)
    length = cum[:, -1]
    keep = length <= path_budget * reference_length
    pts, cum, length = pts[keep], cum[keep], length[keep]
    ok = np.zeros(len(pts), bool)
    for c in range(0, len(pts), 4096):  # in chunks: (chunk, 80, obstacles) distances
        sl = slice(c, c + 4096)
        dense = _along(pts[sl], cum[sl], np.linspace(0.0, 1.0, 80)[None] * length[sl, None])  # (chunk, 80, 2)
        clear = point_clearance(scenario, dense.reshape(-1, 2)).reshape(dense.shape[:2])
        ok[sl] = (clear.min(-1) >= 0.0) & \
            ~(np.linalg.norm(dense[:, :-3] - goals[k], axis=-1) < 0.85 * arrive).any(-1)
    pts, cum, length = pts[ok], cum[ok], length[ok]
    nan = float("nan")
    if len(pts) == 0:
        return {"L_soft": nan, "L_hard": nan, "min_p_target": nan, "path_soft": None, "path_margin": None,
                "length_soft": nan, "length_margin": nan, "candidates": 0}
    q = _along(pts, cum, np.asarray(PARTIAL_ENDS)[None] * length[:, None])  # (M, 3, 2)
    logits = -beta * (np.linalg.norm(q[..., None, :] - goals, axis=-1) - np.linalg.norm(start - goals, axis=-1))
    p = np.exp(logits - logits.max(-1, keepdims=True))
    p_target = (p / p.sum(-1, keepdims=True))[..., k]  # (M, 3)
    soft = p_target @ EQ11_WEIGHTS / EQ11_WEIGHTS.sum()
    i_soft, i_min = int(np.argmax(soft)), int(np.argmax(p_target.min(-1)))
    speed = float(scenario.robot.max_speed)

    def trajectory(i):
        s = np.linspace(0.0, length[i], 400)
        xy = _along(pts[i:i + 1], cum[i:i + 1], s[None])[0]
        return np.c_[s / speed, xy, np.zeros(len(s))]

    return {
        "L_soft": legibility_score(scenario, trajectory(i_soft), beta=beta, mode="soft"),
        "L_hard": legibility_score(scenario, trajectory(i_min), beta=beta, mode="hard", margin=margin),
        "min_p_target": float(p_target[i_min].min()),
        "path_soft": pts[i_soft], "path_margin": pts[i_min],
        "length_soft": float(length[i_soft]), "length_margin": float(length[i_min]),
        "candidates": int(len(pts)),
    }
