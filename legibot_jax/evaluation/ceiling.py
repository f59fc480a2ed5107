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
from legibot_jax.evaluation.observer import check_model, cost_to_go
from legibot_jax.route import along, candidate_paths, gated_partial_beliefs, last_seen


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


def legibility_ceiling(scenario, reference_length: float, *, path_budget: float = 1.15, samples: int = 100_000,
                       seed: int = 0, beta: float = 1.0, margin: float = 0.1) -> dict:
    r"""Search for the most legible constant-speed paths within a path-length budget.

    Candidates are three-segment paths S → w₁ → w₂ → E with E within the arrival distance of G*,
    w₁ near the start and w₂ near G* (uniform in boxes of half the start–target distance), no longer
    than ``path_budget × reference_length``, keeping the robot's disc clear of the static obstacles
    (:func:`~legibot_jax.obstacles.clearance` to the static map, checked at 80 points) and not arriving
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
    pts, cum, length = candidate_paths(scenario, reference_length, path_budget, samples, seed)
    goals = np.array([g.xy for g in scenario.goals], dtype=np.float64).reshape(-1, 2)
    k = scenario.target_index
    start = np.asarray(scenario.robot.xy, dtype=np.float64)
    nan = float("nan")
    if len(pts) == 0:
        return {"L_soft": nan, "L_hard": nan, "min_p_target": nan, "path_soft": None, "path_margin": None,
                "length_soft": nan, "length_margin": nan, "candidates": 0}
    q = along(pts, cum, np.asarray(PARTIAL_ENDS)[None] * length[:, None])  # (M, 3, 2)
    logits = -beta * (np.linalg.norm(q[..., None, :] - goals, axis=-1) - np.linalg.norm(start - goals, axis=-1))
    p = np.exp(logits - logits.max(-1, keepdims=True))
    p_target = (p / p.sum(-1, keepdims=True))[..., k]  # (M, 3)
    soft = p_target @ EQ11_WEIGHTS / EQ11_WEIGHTS.sum()
    i_soft, i_min = int(np.argmax(soft)), int(np.argmax(p_target.min(-1)))
    speed = float(scenario.robot.max_speed)

    def trajectory(i):
        s = np.linspace(0.0, length[i], 400)
        xy = along(pts[i:i + 1], cum[i:i + 1], s[None])[0]
        return np.c_[s / speed, xy, np.zeros(len(s))]

    return {
        "L_soft": legibility_score(scenario, trajectory(i_soft), beta=beta, mode="soft"),
        "L_hard": legibility_score(scenario, trajectory(i_min), beta=beta, mode="hard", margin=margin),
        "min_p_target": float(p_target[i_min].min()),
        "path_soft": pts[i_soft], "path_margin": pts[i_min],
        "length_soft": float(length[i_soft]), "length_margin": float(length[i_min]),
        "candidates": int(len(pts)),
    }


def gated_ceilings(scenario, reference_length: float, *, models=("dragan",), path_budget: float = 1.15,
                   samples: int = 20_000, seed: int = 0, beta: float = 1.0, margin: float = 0.1,
                   points: int = 49, rescore: int = 5) -> dict:
    r"""The best L_soft and L_hard within a path budget, ranked with the FOV gating, for each observer model.

    The candidates are :func:`legibility_ceiling`'s constraints with the ``"corridor"`` proposal
    (half of them along the start–target line, so more fit a tight budget). Unlike it, every
    candidate is ranked by the gated observer itself: the constant-speed path is sampled at
    ``points`` arc-length positions (partials end at samples 12, 24, 36 of 49), O*'s field of view is
    tested at each, and the belief at partial k is the posterior at the last visible sample
    :math:`\le` its end (the prior before any),

    .. math:: L_{soft} = \frac{\sum_k P_{\tau_k}(G^*)/k}{\sum_k 1/k}, \qquad
              L_{hard} = \frac{\sum_k \mathbb{1}[P_{\tau_k}(G^*) - \max_{G \ne G^*} P_{\tau_k}(G) \ge m]/k}{\sum_k 1/k},

    with :math:`V_G` the model's cost-to-go (:func:`~legibot_jax.evaluation.observer.cost_to_go`).
    The ``rescore`` best of each ranking are then scored by
    :func:`~legibot_jax.evaluation.legibility.legibility_score` on a 400-sample trajectory and the best
    is kept. Budget: ``samples`` candidates (20,000 take ~0.5 s per scene and model here); the
    figures are lower bounds of the true ceiling.

    Args:
        scenario: The scenario.
        reference_length: Length the budget is relative to (the baseline's path), m.
        models: Observer models to score (``"dragan"``, ``"geodesic"``).
        path_budget: Allowed ratio to ``reference_length``.
        samples: Random candidates drawn.
        seed: RNG seed.
        beta: Observer rationality β, 1/m.
        margin: Hard-correctness margin.
        points: Arc-length samples per candidate for the ranking (``points − 1`` divisible by 4).
        rescore: How many of the best-ranked candidates the exact evaluator rescores.

    Returns:
        ``{model: {"L_soft", "L_hard", "path_soft", "path_hard", "candidates"}}`` (``nan`` / ``None``
        when no candidate met the constraints).

    Raises:
        InputError: a bad reference length, budget, sample count, ``points`` or model.
    """
    for m in models:
        check_model(m)
    if not isinstance(points, int) or points < 5 or (points - 1) % 4:
        raise InputError("points", "an integer ≥ 5 with points − 1 divisible by 4", points)
    pts, cum, length = candidate_paths(scenario, reference_length, path_budget, samples, seed, "corridor")
    nan = float("nan")
    if len(pts) == 0:
        return {m: {"L_soft": nan, "L_hard": nan, "path_soft": None, "path_hard": None, "candidates": 0}
                for m in models}
    k = scenario.target_index
    speed = float(scenario.robot.max_speed)
    frac = np.linspace(0.0, 1.0, points)
    xy = along(pts, cum, frac[None] * length[:, None])  # (M, F, 2)
    mm, ff = xy.shape[:2]
    last = last_seen(scenario, xy, frac[None] * length[:, None] / speed)  # (M, 3)

    def trajectory(i):
        s = np.linspace(0.0, length[i], 400)
        p = along(pts[i:i + 1], cum[i:i + 1], s[None])[0]
        return np.c_[s / speed, p, np.zeros(len(s))]

    out = {}
    for model in models:
        v = cost_to_go(scenario, xy.reshape(-1, 2), model).reshape(mm, ff, -1)  # (M, F, G)
        n_goals = v.shape[-1]
        b = gated_partial_beliefs(v, last, beta)  # (M, 3, G)
        p_star = b[..., k]
        runner = np.delete(b, k, axis=-1).max(-1) if n_goals > 1 else np.zeros_like(p_star)
        w = EQ11_WEIGHTS / EQ11_WEIGHTS.sum()
        soft = p_star @ w
        hard = ((p_star - runner) >= margin - 1e-12).astype(float) @ w
        res = {"candidates": int(mm)}
        for key, rank, mode in (("soft", soft, "soft"), ("hard", hard + 1e-3 * soft, "hard")):
            best = np.argsort(-rank)[:rescore]
            scores = [legibility_score(scenario, trajectory(int(i)), beta=beta, mode=mode, margin=margin,
                                       model=model) for i in best]
            j = int(np.argmax(scores))
            res[f"L_{key}"] = float(scores[j])
            res[f"path_{key}"] = pts[int(best[j])]
        out[model] = res
    return out
