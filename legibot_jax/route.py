r"""The delivery's legible route (``planner.route = "legible"``): a search over whole deliveries, and its lane.

A plan sees 8 s ahead (w = 20 steps of 0.4 s); what the observer reads over the rest of the delivery is
outside its cost. :func:`legible_route` searches, once per delivery, the three-segment path from the start
to G*'s arrival disc that the FOV-gated straight-line observer (the planner's own observer model) reads best
within +15 % of the geodesic route. The planner's C_route (:func:`legibot_jax.costs.route_cost`) then pulls
each plan toward the route's lane, the route's points ahead of the robot at the preferred speed
(:func:`legibot_jax.geometry.polyline_lane`), while C_Task keeps it clear of people and C_Sim and C_FOV shape it within the horizon
(README, "A legible route for the whole delivery").

The candidates and their gated ranking are shared with the evaluation's ceiling search
(:func:`legibot_jax.evaluation.ceiling.gated_ceilings`), which adds more observer models and an exact
rescoring on top:

* :func:`candidate_paths` draws the seeded three-segment paths S → w₁ → w₂ → E that keep the robot's disc
  clear of the static obstacles, fit the length budget and do not arrive early;
* :func:`last_seen` finds, for each of Eq. 11's partials, the last arc-length sample O* sees;
* :func:`gated_partial_beliefs` turns a cost-to-go at the samples into the gated observer's belief at the end of
  each partial.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from legibot_jax.errors import InputError, positive
from legibot_jax.obstacles import clearance
from legibot_jax.types import EQ11_WEIGHTS, PARTIAL_ENDS, ROUTE_VERTICES

#: Path budget of the route search: the route is at most this times the geodesic route to G*'s arrival disc.
ROUTE_BUDGET = 1.15
#: Candidates of the route search (0.03–0.3 s per delivery on the 2-core CPU).
ROUTE_SAMPLES = 20_000
#: Arc-length samples per candidate in the gated ranking (partials end at samples 12, 24 and 36).
RANK_POINTS = 49


def along(pts: np.ndarray, cum: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc lengths ``s (M, F)`` along polylines ``pts (M, V, 2)`` with cumulative lengths ``cum (M, V)``.

    Returns:
        ``(M, F, 2)``, m.
    """
    seg = np.diff(cum, axis=1)
    i = np.clip((cum[:, None, 1:] < s[..., None]).sum(-1), 0, pts.shape[1] - 2)  # (M, F)
    c0 = np.take_along_axis(cum, i, 1)
    f = (s - c0) / np.maximum(np.take_along_axis(seg, i, 1), 1e-9)
    p0 = np.take_along_axis(pts, i[..., None], 1)
    p1 = np.take_along_axis(pts, i[..., None] + 1, 1)
    return p0 + f[..., None] * (p1 - p0)


def candidate_paths(scenario, reference_length, path_budget, samples, seed, proposal: str = "box"):
    """Seeded three-segment candidates S → w₁ → w₂ → E (E within the arrival distance of G*).

    A candidate is kept when it is no longer than ``path_budget × reference_length``, keeps the robot's disc
    clear of the static obstacles (:func:`~legibot_jax.obstacles.clearance` at 80 points) and does not come
    within 0.85 × the arrival distance of G* before its last three points.

    ``proposal="box"``: w₁, w₂ uniform in boxes of half the start–target distance d around S and G*.
    ``"corridor"``: half the candidates so, the other half along the line S → G*, w₁ at a fraction
    U(0, 0.6) and w₂ at U(0.4, 1.0) of it, each offset sideways by U(−0.4, 0.4)·d (more of them fit
    a tight budget).

    Args:
        scenario: The scenario (robot start and arrival distance, goals, static obstacles).
        reference_length: The length the budget is relative to, m.
        path_budget: Allowed ratio to ``reference_length``.
        samples: Number of candidates drawn.
        seed: RNG seed (the same seed gives the same candidates).
        proposal: ``"box"`` or ``"corridor"``.

    Returns:
        ``pts (M, 4, 2)``, ``cum (M, 4)`` cumulative lengths, ``length (M,)``, m.

    Raises:
        InputError: a non-positive reference length, budget or sample count.
    """
    reference_length = positive(reference_length, "reference_length")
    path_budget = positive(path_budget, "path_budget")
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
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
    if proposal == "corridor":
        h = m // 2
        axis = (goals[k] - start) / max(span, 1e-9)
        side = np.array([-axis[1], axis[0]])
        a1, a2 = rng.uniform(0.0, 0.6, h), rng.uniform(0.4, 1.0, h)
        o1, o2 = rng.uniform(-0.4, 0.4, h) * span, rng.uniform(-0.4, 0.4, h) * span
        w1[:h] = start + (a1 * span)[:, None] * axis + o1[:, None] * side
        w2[:h] = start + (a2 * span)[:, None] * axis + o2[:, None] * side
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
        dense = along(pts[sl], cum[sl], np.linspace(0.0, 1.0, 80)[None] * length[sl, None])  # (chunk, 80, 2)
        clear = clearance(scenario, dense.reshape(-1, 2)).reshape(dense.shape[:2])
        ok[sl] = (clear.min(-1) >= 0.0) & \
            ~(np.linalg.norm(dense[:, :-3] - goals[k], axis=-1) < 0.85 * arrive).any(-1)
    return pts[ok], cum[ok], length[ok]


def last_seen(scenario, xy: np.ndarray, times: np.ndarray) -> np.ndarray:
    r"""For each of Eq. 11's partials, the last sample O* sees: −1 where O* has seen none yet.

    A sample is seen when the robot's centre is within O*'s field of view at that time
    (:meth:`~legibot_jax.scenario.Observer.sees`); a scenario without observers sees everything. Partial k ends
    at sample ``round(PARTIAL_ENDS[k] × (F − 1))``.

    Args:
        scenario: The scenario (O*, its field of view and head schedule).
        xy: ``(M, F, 2)`` positions along M paths, m.
        times: ``(M, F)`` when the robot is there, s.

    Returns:
        ``(M, 3)`` int sample indices.
    """
    mm, ff = xy.shape[:2]
    ends = (np.asarray(PARTIAL_ENDS) * (ff - 1)).round().astype(int)  # (3,)
    if scenario.observers:
        vis = scenario.observers[scenario.target_observer_index].sees(xy, np.broadcast_to(times, (mm, ff)))
    else:
        vis = np.ones((mm, ff), bool)
    return np.maximum.accumulate(np.where(vis, np.arange(ff)[None], -1), axis=1)[:, ends]


def gated_partial_beliefs(v: np.ndarray, last: np.ndarray, beta: float = 1.0) -> np.ndarray:
    r"""The gated observer's belief over the goals at the end of each partial.

    With :math:`V_G(q)` the observer's cost-to-go and :math:`q_0` the start, the belief at a sample is
    :math:`P(G \mid q) \propto e^{-\beta (V_G(q) - V_G(q_0))}`; the belief at the end of partial k is that of the
    last sample O* has seen (:func:`last_seen`), and the uniform prior before O* has seen any.

    Args:
        v: ``(M, F, G)`` cost-to-go at each sample, m (sample 0 is the start).
        last: ``(M, 3)`` from :func:`last_seen`.
        beta: Observer rationality β, 1/m.

    Returns:
        ``(M, 3, G)`` beliefs.
    """
    n_goals = v.shape[-1]
    logits = -beta * (v - v[:, :1])
    post = np.exp(logits - logits.max(-1, keepdims=True))
    post /= post.sum(-1, keepdims=True)
    b = np.take_along_axis(post, np.maximum(last, 0)[..., None], axis=1)  # (M, 3, G)
    return np.where(last[..., None] >= 0, b, 1.0 / n_goals)


def legible_route(scenario, *, start=None, target: int | None = None, t0: float = 0.0,
                  path_budget: float = ROUTE_BUDGET, samples: int = ROUTE_SAMPLES, seed: int = 0,
                  beta: float = 1.0) -> np.ndarray | None:
    r"""The polyline that the FOV-gated straight-line observer reads best within ``path_budget`` × the route.

    The candidates (:func:`candidate_paths`, the ``"corridor"`` proposal) run from ``start`` to G*'s arrival
    disc, no longer than ``path_budget`` × the geodesic distance there (:func:`legibot_jax.geodesic.geodesic_field`,
    less the arrival distance). Each is driven at the robot's top speed, sampled at 49 arc-length points and
    ranked by Eq. 11's soft score of the gated straight-line observer,

    .. math:: L_{soft} = \frac{\sum_k P_{\tau_k}(G^*)/k}{\sum_k 1/k}, \qquad
              P(G \mid q) \propto e^{-\beta\,(\lVert q - G\rVert - \lVert q_0 - G\rVert)},

    :math:`\tau_k` the last sample O* sees by the end of partial k (:func:`last_seen`, :func:`gated_partial_beliefs`).

    Args:
        scenario: The :class:`~legibot_jax.scenario.Scenario` (its goals, observers, static obstacles).
        start: ``(2,)`` where the delivery begins, m (default: the scenario's robot start).
        target: Index of G* (default: the scenario's target).
        t0: Scenario time at which the delivery begins, s: O*'s head schedule is read from there.
        path_budget: Allowed ratio to the geodesic route (> 0).
        samples: Number of candidates.
        seed: RNG seed of the candidates (the same seed gives the same route).
        beta: Observer rationality β, 1/m.

    Returns:
        ``(4, 2)`` vertices S → w₁ → w₂ → E, m, or None when no candidate kept clear of the static obstacles.

    Raises:
        InputError: a bad ``start``, ``target``, ``t0``, budget or sample count, naming it.
    """
    if isinstance(t0, bool) or not isinstance(t0, (int, float, np.floating, np.integer)) or not np.isfinite(t0):
        raise InputError("t0", "a finite time, s", t0)
    from legibot_jax.geodesic import geodesic_field

    field = geodesic_field(scenario)  # the static obstacles' field: the same for any start and target
    if target is not None:
        if isinstance(target, bool) or not isinstance(target, (int, np.integer)):
            raise InputError("target", f"a goal index in [0, {len(scenario.goals)})", target)
        if int(target) != scenario.target_index:  # another delivery: its O* is re-derived
            scenario = scenario.with_target(int(target))
    if start is not None:
        xy = np.asarray(start, np.float64).reshape(-1)
        if xy.shape != (2,) or not np.all(np.isfinite(xy)):
            raise InputError("start", "a finite (x, y) position, m", np.asarray(start).tolist())
        scenario = dataclasses.replace(scenario, robot=dataclasses.replace(scenario.robot, xy=xy))
    k = scenario.target_index
    s0 = np.asarray(scenario.robot.xy, np.float64).reshape(1, 2)
    route = float(field(s0)[0, k]) - float(scenario.robot.arrive_distance)
    pts, cum, length = candidate_paths(scenario, max(route, 1e-3), path_budget, samples, seed, "corridor")
    if len(pts) == 0:
        return None
    frac = np.linspace(0.0, 1.0, RANK_POINTS)
    s = frac[None] * length[:, None]
    xy = along(pts, cum, s)  # (M, F, 2)
    goals = np.array([g.xy for g in scenario.goals], np.float64).reshape(-1, 2)
    v = np.linalg.norm(xy[..., None, :] - goals, axis=-1)  # (M, F, G): the straight-line cost-to-go
    b = gated_partial_beliefs(v, last_seen(scenario, xy, t0 + s / float(scenario.robot.max_speed)), beta)
    soft = b[..., k] @ (EQ11_WEIGHTS / EQ11_WEIGHTS.sum())
    return pts[int(np.argmax(soft))].copy()


def pad_route(route, field: str = "route") -> np.ndarray:
    """A polyline of 2 to :data:`~legibot_jax.types.ROUTE_VERTICES` vertices, padded to that many by repeating its end.

    Raises:
        InputError: naming ``field``, for anything else than 2 to ``ROUTE_VERTICES`` finite (x, y) vertices.
    """
    r = np.asarray(route, np.float64)
    if r.ndim != 2 or r.shape[1] != 2 or not 2 <= r.shape[0] <= ROUTE_VERTICES or not np.all(np.isfinite(r)):
        raise InputError(field, f"2 to {ROUTE_VERTICES} finite (x, y) vertices, m", np.shape(r))
    return np.concatenate([r, np.repeat(r[-1:], ROUTE_VERTICES - len(r), axis=0)]).astype(np.float32)
