r"""The sweep itself: plan (or run closed-loop) every (scenario, grid point) at once and score each.

The grid is two registered weights (:mod:`legibot_jax.sweep.ranges`; by default λ_sim × λ_fov). Every
(scene, weights) item goes through :func:`legibot_jax.batching.run_batches`: the jitted planner
(open loop) or the closed-loop rollout (:func:`legibot_jax.rollout.rollout_fn`), vmapped in fixed-size
batches and split over devices with ``shard_map``. Each result is scored
(:mod:`legibot_jax.sweep.scoring`) against one baseline per scenario (every legibility λ at 0,
:func:`legibot_jax.optimize.baseline_weights`) into a :class:`~legibot_jax.sweep.result.SweepResult`.

Example:
    >>> from legibot_jax.sweep import sweep
    >>> res = sweep(["restaurant-s1-target0"], lambda_sim="0:80:33", lambda_fov="0:4:17")
    >>> res.legibility.shape            # (scenarios, λ_sim, λ_fov)
    (1, 33, 17)
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import jax.numpy as jnp
import numpy as np

from legibot_jax.batching import DEFAULT_BATCH, run_batches
from legibot_jax.errors import InputError
from legibot_jax.evaluation._inputs import positive
from legibot_jax.optimize import baseline_weights
from legibot_jax.rollout import RolloutConfig, default_steps, ended_item, pad_scenes, rollout_fn, rollout_scene
from legibot_jax.scenario import Scenario, load_scenario
from legibot_jax.sweep.ranges import DEFAULT_AXES, DEFAULT_LAMBDA_FOV, DEFAULT_LAMBDA_SIM, parse_axes
from legibot_jax.sweep.result import SweepResult
from legibot_jax.sweep.scoring import overheads, score_path, score_trajectory
from legibot_jax.types import PlannerConfig, Status, Weights

#: Config fields that may differ between scenarios swept together (they are maxed).
_CAPACITIES = ("max_goals", "max_observers", "max_circles", "max_segments")


def as_scenarios(scenarios) -> list[Scenario]:
    """Scenario objects from one or a list of scenarios, names or paths.

    Raises:
        InputError: an empty list, or a name :func:`~legibot_jax.scenario.load_scenario` refuses.
    """
    if isinstance(scenarios, (str, Scenario)):
        scenarios = [scenarios]
    out = [s if isinstance(s, Scenario) else load_scenario(s) for s in scenarios]
    if not out:
        raise InputError("scenarios", "at least one scenario", 0)
    return out


def common_config(scenarios: Sequence[Scenario]) -> PlannerConfig:
    """One :class:`PlannerConfig` for all scenarios: their capacities maxed, every other field equal.

    Raises:
        InputError: two scenarios differ in a non-capacity setting (horizon, dt, iterations, ...).
    """
    cfgs = [s.config for s in scenarios]
    caps = {k: max(getattr(c, k) for c in cfgs) for k in _CAPACITIES}
    base = cfgs[0].replace(**caps)
    for s, c in zip(scenarios[1:], cfgs[1:]):
        if c.replace(**caps) != base:
            diff = [f.name for f in dataclasses.fields(c)
                    if f.name not in _CAPACITIES and getattr(c, f.name) != getattr(base, f.name)]
            raise InputError("scenarios", f"the same [planner] settings as {scenarios[0].name} "
                             f"(sweep them separately, or pass config=)", f"{s.name} differs in {diff}")
    return base


def base_weights(scns: Sequence[Scenario], weights) -> list[Weights]:
    """One :class:`Weights` per scenario: each scenario's own (``weights=None``), ``weights`` for all, or a list.

    Raises:
        InputError: a list whose length is not the number of scenarios.
    """
    if weights is None:
        return [s.weights for s in scns]
    if isinstance(weights, Weights):
        return [weights] * len(scns)
    out = list(weights)
    if len(out) != len(scns):
        raise InputError("weights", f"one Weights or {len(scns)} (one per scenario)", len(out))
    return out


def sweep(scenarios, lambda_sim=DEFAULT_LAMBDA_SIM, lambda_fov=DEFAULT_LAMBDA_FOV, *,
          config: PlannerConfig | None = None, weights: Weights | Sequence[Weights] | None = None,
          beta: float = 1.0, batch_size: int = DEFAULT_BATCH, devices=None, progress: bool = False,
          open_loop: bool = False, rollout_config=None, steps: int | None = None,
          axes: dict | None = None) -> SweepResult:
    """Run and score every ``(scenario, a, b)`` of a grid over two weights, vmapped (and sharded) in batches.

    The axes are λ_sim × λ_fov (``lambda_sim``, ``lambda_fov``) unless ``axes`` names any two registered
    weights, e.g. ``axes={"lambda_sim": "0:80:33", "clearance": "0.2:0.6:5"}``; every other weight is the
    scenario's (or ``weights``').

    By default each grid point is a **closed-loop run** (:func:`legibot_jax.rollout.rollout`: the
    receding-horizon loop of ``legibot simulate`` with deadlines off, replanning at 5 Hz until arrival or
    timeout), scored on the executed trajectory, and one closed-loop baseline run (every legibility λ at 0)
    per scenario gives the overheads. With ``open_loop`` each grid point is instead one cold
    :func:`~legibot_jax.optimize.plan_step` from the scenario's start (identical to
    ``LegibilityPlanner(config).plan(scene, w)``), scored as if its ``w`` waypoints were executed: fast,
    but the score of an 8 s fragment rather than of the run.

    Args:
        scenarios: Scenario objects or names/paths (one or a list).
        lambda_sim, lambda_fov: Grids (``"start:stop:count"``, a comma list, a number, or an array).
        config: Planner config for every scene; default: the scenarios' common config (:func:`common_config`).
        weights: Base weights (one for all, or one per scenario); default each scenario's own. The axes'
            weights are replaced.
        beta: Observer rationality β for the legibility score, 1/m.
        batch_size: Plans per compiled batch (one compile per config and batch size).
        devices: ``None`` (all devices; sharded when there are several), a count, or a device list.
        progress: Draw a progress bar over batches on stderr (tqdm; a widget in Jupyter).
        open_loop: Score one open-loop plan per grid point instead of a closed-loop run.
        rollout_config: Closed loop: the :class:`~legibot_jax.rollout.RolloutConfig` (default: the Python
            loop's settings with ``config``); its ``planner`` replaces ``config``.
        steps: Closed loop: control-tick bound (default: every scenario's timeout,
            :func:`legibot_jax.rollout.default_steps`).
        axes: ``{name: grid}`` of exactly two registered weights (grids as for ``lambda_sim``); replaces
            ``lambda_sim`` and ``lambda_fov``. ``result.axes`` names them, ``result.values`` holds their grids.

    Returns:
        The scored grid, arrays ``(S, N0, N1)``.

    Raises:
        InputError: bad ranges or axes, scenarios that cannot share a config, a scene over capacity,
            or a scenario without observers (the legibility score needs O*).
    """
    scns = as_scenarios(scenarios)
    names, (g0, g1) = parse_axes(axes if axes is not None else dict(zip(DEFAULT_AXES, (lambda_sim, lambda_fov))))
    beta = positive(beta, "beta", allow_zero=True)
    cfg = config or common_config(scns)
    base_w = base_weights(scns, weights)
    if not open_loop:
        rcfg = rollout_config or RolloutConfig(cfg)
        cfg = rcfg.planner
        steps = default_steps(scns, rcfg) if steps is None else steps
        scenes = pad_scenes([rollout_scene(s, rcfg) for s in scns])  # route grids of one shape: they stack
    else:
        scenes = [s.build_scene(cfg) for s in scns]
    for s in scns:
        if not s.observers:
            raise InputError("scenarios", "scenarios with at least one observer (the legibility score needs O*)",
                             s.name)

    f32 = lambda v: jnp.asarray(v, jnp.float32)  # noqa: E731
    items_s, items_w = [], []
    for k in range(len(scns)):
        for a in g0:
            for b in g1:
                items_s.append(scenes[k])
                items_w.append(base_w[k]._replace(**{names[0]: f32(a), names[1]: f32(b)}))
    for k in range(len(scns)):  # baselines
        items_s.append(scenes[k])
        items_w.append(baseline_weights(base_w[k]))
    S, N0, N1 = len(scns), len(g0), len(g1)
    ng = S * N0 * N1
    grid = lambda a: a[:ng].reshape((S, N0, N1) + a.shape[1:])  # noqa: E731
    if not open_loop:
        out, timing = run_batches(cfg, items_s, items_w, batch_size=batch_size, devices=devices, progress=progress,
                                  label="closed-loop sweep", make_fn=lambda shard: rollout_fn(rcfg, steps, True, shard),
                                  pad=ended_item)
        timing = {**timing, "rollouts_per_s": timing.pop("plans_per_s"), "steps": steps}
        return _closed_loop_result(scns, names, (g0, g1), cfg, beta, out, timing, grid, ng)
    out, timing = run_batches(cfg, items_s, items_w, batch_size=batch_size, devices=devices, progress=progress)
    paths = grid(out["path"])
    base_paths = out["path"][ng:]
    baseline = []
    for k, scn in enumerate(scns):
        sc = score_path(scn, base_paths[k], cfg.dt, beta=beta)
        baseline.append({"path": base_paths[k], "legibility": sc["legibility"],
                         "legibility_soft": sc["legibility_soft"], "length": sc["length"], "progress": sc["progress"],
                         "reversals": sc["reversals"], "status": int(out["status"][ng + k])})
    L = np.zeros((S, N0, N1))
    Ls = np.zeros((S, N0, N1))
    length = np.zeros((S, N0, N1))
    prog = np.zeros((S, N0, N1))
    rev = np.zeros((S, N0, N1), np.int64)
    for k, scn in enumerate(scns):
        for i in range(N0):
            for j in range(N1):
                sc = score_path(scn, paths[k, i, j], cfg.dt, beta=beta)
                L[k, i, j], Ls[k, i, j] = sc["legibility"], sc["legibility_soft"]
                length[k, i, j], rev[k, i, j] = sc["length"], sc["reversals"]
                prog[k, i, j] = sc["progress"]
    length_oh, overhead = overheads(length, prog, np.array([b["length"] for b in baseline]),
                                    np.array([b["progress"] for b in baseline]))
    return SweepResult(
        scenarios=scns, axes=names, values=(g0, g1), config=cfg, beta=beta, paths=paths,
        status=grid(out["status"]).astype(np.int64), iterations=grid(out["iterations"]).astype(np.int64),
        costs={k: grid(v).astype(np.float64) for k, v in out["costs"].items()},
        legibility=L, legibility_soft=Ls, path_length=length, progress=prog, length_overhead=length_oh,
        overhead=overhead, reversals=rev, baseline=baseline, timing=timing)


def _closed_loop_result(scns, names, values, cfg, beta, out, timing, grid, ng) -> SweepResult:
    """Score a batch of rollouts (grid points, then one baseline per scenario) into a SweepResult."""
    N0, N1 = (len(v) for v in values)
    n_rows = np.asarray(out.n_rows)
    trajs = np.asarray(out.trajectory, np.float64)
    scores = []
    for idx in range(len(n_rows)):
        k = idx // (N0 * N1) if idx < ng else idx - ng
        scores.append(score_trajectory(scns[k], trajs[idx, : int(n_rows[idx])], beta=beta))
    status = np.where(np.asarray(out.failed_plans) > 0, int(Status.NONFINITE_FALLBACK), int(Status.CONVERGED))
    baseline = []
    for k in range(len(scns)):
        sc, i = scores[ng + k], ng + k
        baseline.append({"path": trajs[i, : int(n_rows[i]), 1:3], "legibility": sc["legibility"],
                         "legibility_soft": sc["legibility_soft"], "length": sc["length"], "progress": sc["progress"],
                         "reversals": sc["reversals"], "status": int(status[i]), "arrived": bool(out.arrived[i]),
                         "collisions": int(out.collisions[i]), "time": float(out.time[i])})
    field = lambda key, dtype=np.float64: grid(np.array([sc[key] for sc in scores], dtype))  # noqa: E731
    length, prog = field("length"), field("progress")
    length_oh, overhead = overheads(length, prog, np.array([b["length"] for b in baseline]),
                                    np.array([b["progress"] for b in baseline]))
    return SweepResult(
        scenarios=scns, axes=names, values=values, config=cfg, beta=beta, paths=grid(trajs[..., 1:3]),
        status=grid(status).astype(np.int64), iterations=grid(np.asarray(out.replans)).astype(np.int64), costs={},
        legibility=field("legibility"), legibility_soft=field("legibility_soft"), path_length=length, progress=prog,
        length_overhead=length_oh, overhead=overhead, reversals=field("reversals", np.int64), baseline=baseline,
        timing=timing, closed_loop=True, arrived=grid(np.asarray(out.arrived)).astype(bool),
        collisions=grid(np.asarray(out.collisions)).astype(np.int64), time=grid(np.asarray(out.time, np.float64)),
        min_clearance=grid(np.asarray(out.min_clearance, np.float64)), n_rows=grid(n_rows).astype(np.int64))
