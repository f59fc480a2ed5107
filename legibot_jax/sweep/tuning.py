r"""Choosing two weights from a sweep: the least detour overhead whose legibility meets a target everywhere.

:func:`tune` sweeps a coarse grid over two registered weights (by default λ_sim × λ_fov), picks the
feasible grid point with the smallest mean detour overhead (:func:`choose`), and may refine it with a
finer grid around it or by gradient ascent through the closed-loop rollout. :class:`TuneResult` holds the
choice and its evidence and writes it as a scenario ``[planner]`` table (:meth:`TuneResult.to_toml`).

Example:
    >>> from legibot_jax.sweep import tune
    >>> choice = tune(["restaurant-s1-target0", "restaurant-s2-target1"], target_legibility=0.9)
    >>> print(choice.to_toml())
    >>> tune(["head-turn"], 0.8, axes={"lambda_sim": "0:80:9", "clearance": "0.1:0.4:4"}).clearance
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from scipy.ndimage import binary_erosion

from legibot_jax import registry
from legibot_jax.errors import InputError
from legibot_jax.rollout import RolloutConfig, default_steps, objective_grad_fn, rollout_scene, stack
from legibot_jax.sweep.grid import base_weights, sweep
from legibot_jax.sweep.ranges import DEFAULT_AXES, DEFAULT_LAMBDA_FOV, DEFAULT_LAMBDA_SIM, short_name
from legibot_jax.sweep.result import OBJECTIVE_FIELDS, STATUS_NAMES, SweepResult, num
from legibot_jax.sweep.scoring import nanmean0
from legibot_jax.types import PlannerConfig

#: Defaults of :func:`tune` (and of ``legibot tune``'s help): points per axis of the grid refinement, the
#: overhead's weight μ in the gradient objective, and the gradient ascent's steps.
DEFAULT_REFINE_POINTS = 5
DEFAULT_MU = 0.5
DEFAULT_GRADIENT_STEPS = 6


@dataclasses.dataclass
class TuneResult:
    """The outcome of :func:`tune`.

    The chosen value of each axis is also an attribute named after its weight (``result.lambda_sim``,
    ``result.clearance``, ...).

    Attributes:
        feasible: Whether some grid point meets the target on every scenario.
        choice: Axis name → chosen value, in axis order (the best-scoring point when infeasible).
        target: The legibility target.
        mode: "hard" or "soft" correctness.
        per_scenario: At the choice: name → {"legibility", "overhead", "reversals", "status"} (closed loop:
            also "arrived", "collisions", "legibility_soft").
        mean_overhead: Mean detour overhead over the scenarios at the choice (:attr:`SweepResult.overhead`).
        min_legibility: Lowest legibility over the scenarios at the choice.
        n_feasible: How many grid points (of the coarse grid) meet the target.
        sweeps: The coarse sweep, then the refinement sweep if one ran (for ``refine="gradient"``: the
            closed-loop sweep of the single point the ascent ended at).
        refinement: ``refine="gradient"``: ``{"mu", "steps": [{axis: value, ..., "J", "grad"}], "kept"}``;
            else None.
    """

    feasible: bool
    choice: dict
    target: float
    mode: str
    per_scenario: dict
    mean_overhead: float | None
    min_legibility: float
    n_feasible: int
    sweeps: list
    refinement: dict | None = None

    def __getattr__(self, name: str):
        choice = self.__dict__.get("choice") or {}
        if name in choice:
            return choice[name]
        raise AttributeError(f"{type(self).__name__} has no attribute {name!r} (its axes: {list(choice)})")

    @property
    def axes(self) -> tuple[str, ...]:
        """The two tuned weights' names, in axis order."""
        return tuple(self.choice)

    def message(self) -> str:
        """One human sentence: the choice, or why there is none."""
        names = ", ".join(self.per_scenario)
        g = self.sweeps[0]
        short = [short_name(a) for a in self.axes]
        rng = " × ".join(f"{s} ∈ [{v.min():g}, {v.max():g}]" for s, v in zip(short, g.values))
        at = ", ".join(f"{s} = {v:g}" for s, v in zip(short, self.choice.values()))
        if self.feasible:
            oh = "n/a" if self.mean_overhead is None else f"{100 * self.mean_overhead:+.1f} %"
            edge = [s for s, v, vals in zip(short, self.choice.values(), g.values)
                    if len(vals) > 1 and (v >= vals.max() or (v <= vals.min() and vals.min() > 0))]
            note = f"; at the edge of the {' and '.join(edge)} range, a wider one may do better" if edge else ""
            return (f"{at}: legibility ≥ {self.target:g} ({self.mode}) on {names} with mean detour overhead {oh} "
                    f"({self.n_feasible} of {g.legibility[0].size} grid points meet the target{note})")
        return (f"no ({', '.join(short)}) in {rng} reaches legibility ≥ {self.target:g} ({self.mode}) on every "
                f"scenario ({names}); the most legible is min L = {self.min_legibility:.3f} at {at}")

    def to_toml(self) -> str:
        """The choice as a scenario ``[planner]`` table, one key per tuned weight (the evidence as comments), plus the
        objective options (``sim_form``, ``observers``, ``route``) the sweep ran with where they are not the defaults:
        weights tuned with ``--route legible`` mean something else without it."""
        lines = [f"# legibot tune: smallest mean detour overhead with legibility L >= {self.target:g} "
                 f"({self.mode}, beta = {self.sweeps[0].beta:g}) on every scenario"]
        for name, p in self.per_scenario.items():
            oh = "n/a" if p["overhead"] is None else f"{100 * p['overhead']:+.1f} %"
            lines.append(f"#   {name}: L = {p['legibility']:.3f}, detour overhead {oh}, {p['reversals']} reversals")
        g = self.sweeps[0]
        grid = ", ".join(f"{a} {v.min():g}..{v.max():g} ({len(v)})" for a, v in zip(g.axes, g.values))
        if self.refinement:
            how = (f"; refined by gradient ascent on L_soft - {self.refinement['mu']:g} * overhead "
                   f"({len(self.refinement['steps']) - 1} steps, {'kept' if self.refinement['kept'] else 'not kept'})")
        elif len(self.sweeps) > 1:
            how = f"; refined over {' x '.join(str(len(v)) for v in self.sweeps[1].values)} points around the best"
        else:
            how = ""
        lines.append(f"# grid: {grid}{how}")
        if not self.feasible:
            lines.append("# NO grid point met the target; these are the most legible weights found")
        lines += ["[planner]", *(f"{a} = {_toml_float(v)}" for a, v in self.choice.items())]
        default = PlannerConfig()  # the objective the weights were tuned under, where it is not the default's
        lines += [f'{k} = "{getattr(g.config, k)}"' for k in OBJECTIVE_FIELDS
                  if getattr(g.config, k) != getattr(default, k)]
        return "\n".join([*lines, ""])

    def to_dict(self) -> dict:
        """The choice as plain data (``legibot tune --evidence``'s ``"choice"``): the axes and one key per weight."""
        return {"feasible": self.feasible, "axes": list(self.axes), **self.choice,
                "target": self.target, "mode": self.mode, "per_scenario": self.per_scenario,
                "mean_overhead": self.mean_overhead, "min_legibility": self.min_legibility,
                "n_feasible": self.n_feasible, "message": self.message(), "refinement": self.refinement}


def _toml_float(v: float) -> str:
    s = repr(float(round(v, 6)))
    return s if ("." in s or "e" in s) else s + ".0"


class Choice(NamedTuple):
    """The best grid point of one sweep (:func:`choose`)."""

    feasible: bool
    i: int
    j: int
    min_legibility: float
    mean_overhead: float | None
    n_feasible: int
    robust: bool = False


#: Default ``neighbourhood`` of :func:`choose` / :func:`tune`: the target must hold on the 3 × 3 grid points
#: around the choice, not only on the point itself.
DEFAULT_NEIGHBOURHOOD = 1


def _check_neighbourhood(n) -> None:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise InputError("neighbourhood", "an integer ≥ 0", n)


def choose(res: SweepResult, target: float, mode: str, neighbourhood: int = DEFAULT_NEIGHBOURHOOD) -> Choice:
    """The best grid point ``(i, j)`` of one sweep.

    Feasible points have legibility ≥ ``target`` on every scenario (closed loop: and every run arrives
    without a collision); the best of them has the smallest mean detour overhead (ties: the smaller sum of
    the two axes' values, then the smaller index). Without a feasible point: the most legible point
    (ties: the higher soft L, then the smaller overhead, then the smaller sum).

    With ``neighbourhood`` n ≥ 1, the best is taken among the *robust* feasible points when there are any:
    those whose (2n+1) × (2n+1) neighbours on the grid are all feasible too (the grid's edge counts as
    feasible). A closed-loop L_hard can flip between 1 and 0.45 on a partial P(G*) that sits within 0.001
    of the 0.55 margin, so an isolated feasible point may meet the target by rounding alone and miss it in
    ``legibot simulate``; a point inside a feasible region does not. ``Choice.robust`` says which rule chose.
    """
    _check_neighbourhood(neighbourhood)
    L = res.score(mode)
    minL = L.min(axis=0)
    oh = nanmean0(res.overhead)
    v0, v1 = res.values
    value_sum = v0[:, None] + v1[None, :]
    feas = minL >= target - 1e-9
    if res.closed_loop:  # a run that does not arrive, or touches anything, never qualifies
        feas &= res.arrived.all(axis=0) & (res.collisions.sum(axis=0) == 0)
    n_feas = int(feas.sum())
    robust = False
    if n_feas:
        pick = feas
        if neighbourhood > 0:
            inner = binary_erosion(feas, structure=np.ones((2 * neighbourhood + 1,) * 2, bool), border_value=1)
            if inner.any():
                pick, robust = inner, True
        key = np.where(pick, np.nan_to_num(oh, nan=np.inf), np.inf)
        cand = np.argwhere(key == key.min())
        i, j = min(map(tuple, cand), key=lambda ij: (value_sum[ij], ij))
    else:  # the most legible point (ties: the higher soft L, then the cheaper)
        soft = res.legibility_soft.min(axis=0)
        cand = np.argwhere(minL == minL.max())
        i, j = min(map(tuple, cand), key=lambda ij: (-soft[ij], np.nan_to_num(oh[ij], nan=np.inf), value_sum[ij]))
    return Choice(bool(n_feas), int(i), int(j), float(minL[i, j]), num(oh[i, j]), n_feas, robust)


def tune(scenarios, target_legibility: float, lambda_sim=DEFAULT_LAMBDA_SIM, lambda_fov=DEFAULT_LAMBDA_FOV, *,
         axes: dict | None = None, mode: str = "hard", refine="grid", refine_points: int = DEFAULT_REFINE_POINTS,
         coarse: SweepResult | None = None, mu: float = DEFAULT_MU, gradient_steps: int = DEFAULT_GRADIENT_STEPS,
         neighbourhood: int = DEFAULT_NEIGHBOURHOOD, **sweep_kw) -> TuneResult:
    r"""The two weights with the smallest mean detour overhead whose legibility meets the target on every scenario.

    A coarse :func:`~legibot_jax.sweep.sweep` over the grid picks the best grid point (:func:`choose`).
    With ``refine``, a second sweep of ``refine_points``² points over the neighbouring grid cells
    (same config and batch size, so nothing recompiles) may improve it; the refined choice is kept
    only if it too meets the target and costs no more overhead.

    Args:
        scenarios: Scenario objects or names.
        target_legibility: Target L in [0, 1].
        lambda_sim, lambda_fov: The search grid over λ_sim × λ_fov (the default axes).
        axes: ``{name: grid}`` of any two registered weights instead (as :func:`~legibot_jax.sweep.sweep`);
            with ``coarse``, its names must be the coarse sweep's axes (default: λ_sim × λ_fov).
        mode: "hard" (the paper's arg-max correctness) or "soft" (P(G*)).
        refine: ``"grid"`` (or True): the local refinement sweep; ``"gradient"``: gradient ascent on
            :math:`J = \overline{L_{soft}} - \mu\,\overline{\text{overhead}}` through the closed-loop
            rollout (:func:`legibot_jax.rollout.objective_grad_fn`, forward mode, over the sweep's two axes) from the
            best grid point, kept if its closed-loop sweep meets the target (and improves J, or reaches a
            target the grid missed); ``"none"`` (or False): the grid point.
        refine_points: Points per axis of the grid refinement.
        mu: Weight of the detour overhead in the gradient objective.
        neighbourhood: The target must also hold on the grid points within this many cells of the choice,
            where any such point exists (:func:`choose`; 0: the point alone).
        gradient_steps: Ascent steps (each one closed-loop rollout per scenario with two tangents).
        coarse: A ready coarse sweep to reuse (its grid and scenarios are used).
        **sweep_kw: Passed to :func:`~legibot_jax.sweep.sweep` (config, weights, beta, batch_size, devices,
            progress, open_loop, ...).

    Returns:
        TuneResult; ``feasible`` is False (and :meth:`TuneResult.message` says so) when no grid point meets the target.

    Raises:
        InputError: a bad target, mode, refine, axes (or axes that are not the coarse sweep's), or any input
            :func:`~legibot_jax.sweep.sweep` refuses.
    """
    if (isinstance(target_legibility, bool) or not isinstance(target_legibility, (int, float, np.floating))
            or not 0.0 <= float(target_legibility) <= 1.0):
        raise InputError("target_legibility", "a number in [0, 1]", target_legibility)
    if mode not in ("hard", "soft"):
        raise InputError("mode", '"hard" or "soft"', mode)
    names = DEFAULT_AXES if axes is None else tuple(axes)
    if coarse is not None and tuple(coarse.axes) != names:
        raise InputError("axes", f"the coarse sweep's axes {list(coarse.axes)} (pass axes= with those names)",
                         list(names))
    refine = {True: "grid", False: "none"}.get(refine, refine)
    if refine not in ("grid", "gradient", "none"):
        raise InputError("refine", '"grid", "gradient" or "none"', refine)
    if isinstance(mu, bool) or not isinstance(mu, (int, float, np.floating)) or not (0 <= mu < math.inf):
        raise InputError("mu", "a number ≥ 0", mu)  # before the sweep, whatever the refinement
    _check_neighbourhood(neighbourhood)
    target = float(target_legibility)
    if coarse is not None:
        res = coarse
    elif axes is None:
        res = sweep(scenarios, lambda_sim, lambda_fov, **sweep_kw)
    else:
        res = sweep(scenarios, axes=axes, **sweep_kw)
    sweeps = [res]
    c = choose(res, target, mode, neighbourhood)
    feas, minL, oh, n_feas = c.feasible, c.min_legibility, c.mean_overhead, c.n_feasible
    best = (res, c.i, c.j)
    refinement = None
    kw = dict(sweep_kw)
    kw.setdefault("config", res.config)
    kw.setdefault("open_loop", not res.closed_loop)  # a refinement scores like the coarse sweep
    kw["beta"] = res.beta
    if refine == "grid" and feas and any(len(v) > 1 for v in res.values):
        def around(vals, k):
            if len(vals) == 1:
                return np.array([vals[0]])
            lo, hi = vals[max(k - 1, 0)], vals[min(k + 1, len(vals) - 1)]
            return np.linspace(lo, hi, max(int(refine_points), 2))

        fine = sweep(res.scenarios, axes={res.axes[0]: around(res.values[0], c.i),
                                          res.axes[1]: around(res.values[1], c.j)}, **kw)
        sweeps.append(fine)
        f = choose(fine, target, mode, neighbourhood)
        if f.feasible and (oh is None or (f.mean_overhead is not None and f.mean_overhead < oh - 1e-12)):
            best, minL, oh = (fine, f.i, f.j), f.min_legibility, f.mean_overhead
    elif refine == "gradient":
        if not res.closed_loop:
            raise InputError("refine", '"grid" or "none" for an open-loop sweep (the gradient is taken through '
                             'the closed loop)', refine)
        trail, theta = _gradient_ascent(res, c.i, c.j, mu, gradient_steps, kw)
        fine = sweep(res.scenarios, axes={res.axes[0]: [theta[0]], res.axes[1]: [theta[1]]}, **kw)
        sweeps.append(fine)
        f = choose(fine, target, mode, neighbourhood)
        J_grid = trail[0]["J"] if trail[0]["J"] is not None else -np.inf
        kept = f.feasible and (not feas or max(t["J"] if t["J"] is not None else -np.inf for t in trail)
                               > J_grid + 1e-9)
        if kept:
            best, minL, oh, feas = (fine, f.i, f.j), f.min_legibility, f.mean_overhead, True
        refinement = {"mu": float(mu), "steps": trail, "kept": bool(kept)}
    r, i, j = best
    L = r.score(mode)
    per = {s.name: {"legibility": float(L[k, i, j]), "overhead": num(r.overhead[k, i, j]),
                    "reversals": int(r.reversals[k, i, j]), "status": STATUS_NAMES[int(r.status[k, i, j])]}
           for k, s in enumerate(r.scenarios)}
    if r.closed_loop:
        for k, s in enumerate(r.scenarios):
            per[s.name].update(arrived=bool(r.arrived[k, i, j]), collisions=int(r.collisions[k, i, j]),
                               legibility_soft=float(r.legibility_soft[k, i, j]))
    return TuneResult(feasible=feas, choice=r.at(i, j), target=target, mode=mode, per_scenario=per,
                      mean_overhead=oh, min_legibility=minL, n_feasible=n_feas, sweeps=sweeps, refinement=refinement)


def _gradient_ascent(res: SweepResult, i: int, j: int, mu: float, n_steps: int, sweep_kw: dict):
    r"""Ascend J(θ) (:func:`legibot_jax.rollout.objective`) over the sweep's two axes from grid point (i, j);
    returns (trail, best θ (2,)).

    Each step moves by ``step`` grid cells along the range-scaled gradient direction
    (:math:`u = g \odot r`, θ += step · r ⊙ u / ‖u‖ with r the grid's ranges, each axis clipped to its
    registered range); a step that lowers J is
    undone and ``step`` halved. Starts at one grid cell.
    """
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise InputError("gradient_steps", "a positive integer", n_steps)
    scns = res.scenarios
    rcfg = sweep_kw.get("rollout_config") or RolloutConfig(res.config)
    steps = sweep_kw.get("steps") or default_steps(scns, rcfg)
    scenes = stack([rollout_scene(s, rcfg) for s in scns])
    weights = stack(base_weights(scns, sweep_kw.get("weights")))
    base_detour = np.array([b["length"] / max(b["progress"], 1e-3) for b in res.baseline], np.float32)
    fn = objective_grad_fn(rcfg, int(steps), float(mu), float(res.beta), tuple(res.axes))
    lo = np.array([registry.spec(a).low for a in res.axes], np.float64)  # each axis stays in its valid range
    hi = np.array([registry.spec(a).high for a in res.axes], np.float64)
    span = lambda v: float(v.max() - v.min()) if len(v) > 1 else max(float(v[0]), 1.0)  # noqa: E731
    r = np.array([span(v) for v in res.values])
    cells = np.array([max(len(v) - 1, 1) for v in res.values], float)
    step = 1.0
    theta = np.array([res.values[0][i], res.values[1][j]], np.float64)
    point = lambda th: dict(zip(res.axes, map(float, th)))  # noqa: E731
    trail = []
    J, g, aux = fn(jnp.asarray(theta, jnp.float32), scenes, weights, base_detour)
    best_J, best_theta = float(J), theta.copy()
    for _ in range(int(n_steps)):
        g = np.asarray(g, np.float64)
        trail.append({**point(theta), "J": num(J), "grad": [num(x) for x in g]})
        u = g * r
        norm = float(np.linalg.norm(u))
        if not np.isfinite(norm) or norm == 0.0:
            break
        cand = np.clip(theta + step * (r / cells) * u / norm * np.sqrt(2.0), lo, hi)
        J2, g2, _ = fn(jnp.asarray(cand, jnp.float32), scenes, weights, base_detour)
        if float(J2) >= float(J):
            theta, J, g = cand, J2, g2
            if float(J) > best_J:
                best_J, best_theta = float(J), theta.copy()
        else:
            step *= 0.5
    trail.append({**point(theta), "J": num(J), "grad": [num(x) for x in np.asarray(g, np.float64)]})
    return trail, best_theta

