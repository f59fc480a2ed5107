"""``legibot simulate --engine jax``: the closed loop as one compiled program, returned as a :class:`RunResult`.

:func:`simulate_jax` runs :func:`legibot_jax.rollout.rollout` (the receding-horizon loop of
:func:`legibot_jax.sim.simulate` written in JAX: the same planner, controller, safety filter and base model,
checked against the Python loop in ``tests/test_rollout.py``) and converts its arrays into the Python loop's
:class:`~legibot_jax.stack.loop.RunResult`, so that ``run.json``, the plot, the GIF and the evaluator take it
unchanged. What differs from the Python engine:

* ground truth only (no perception pipeline, no bag recording);
* no wall-clock plan deadline (the Python simulator's deadline is checked against the wall clock; here every
  plan is followed, as in the equivalence test), so ``replans[i]["latency"]`` is None;
* the run ends on arrival or timeout (never "stopped").

Once compiled it runs a restaurant delivery at several times the Python loop's speed (README, Benchmarks).
"""

from __future__ import annotations

import dataclasses
import math
import time

import jax
import numpy as np

from legibot_jax import aot
from legibot_jax.errors import InputError
from legibot_jax.optimize import baseline_weights
from legibot_jax.rollout import (RolloutConfig, RolloutResult, default_max_time, rollout, rollout_fn, rollout_scene,
                                 trajectory)
from legibot_jax.scenario import Scenario
from legibot_jax.stack.loop import RunResult
from legibot_jax.types import Status, Weights

#: Control ticks are rounded up to a multiple of this (200 s at 20 Hz), so that scenarios whose timeouts differ
#: share one compiled program (``steps`` is static and sizes only the recorded arrays; the loop stops when the run
#: ends, at its own scenario's timeout at the latest): every built-in scenario's default timeout fits one bound.
STEPS_BUCKET = 4000
#: The tree of a :class:`~legibot_jax.rollout.RolloutResult` (the stored program's output, :func:`legibot_jax.aot.call`).
_RESULT_TREE = jax.tree_util.tree_structure(RolloutResult(*range(len(RolloutResult._fields))))


def rollout_steps(max_time: float, config: RolloutConfig) -> int:
    """The static control-tick bound for a run of at most ``max_time`` s, rounded up to :data:`STEPS_BUCKET`."""
    need = math.ceil(max_time * config.control_rate) + 1
    return int(-(-need // STEPS_BUCKET) * STEPS_BUCKET)


def simulate_jax(scenario: Scenario, planner: str = "legible", weights: Weights | None = None,
                 max_time: float | None = None, config: RolloutConfig | None = None) -> RunResult:
    """Run the closed loop of :func:`legibot_jax.sim.simulate` as the jitted JAX rollout.

    Args:
        scenario: The scenario (ground truth: observers, obstacles, walking people, head schedule).
        planner: "legible" or "baseline" (λ_sim = λ_fov = 0, as the Python loop's baseline).
        weights: Weights (default: the scenario's).
        max_time: Give up after this many simulated seconds (default: the Python loop's,
            3 × the straight-line time + 20 s).
        config: Rollout settings (default ``RolloutConfig(scenario.config, record_plans=True)``: the
            Python loop's rates, gains and safety filter). Plans are always recorded.

    Returns:
        RunResult with ``engine == "jax"``: the trajectory and commands at the control rate, one replan
        record per replan period (``t``, ``status``, ``path``, ``expected``, ``target``; ``latency`` None),
        arrival, collisions, min clearance, safety interventions and the wall time of the compiled call
        (the first call of a process includes the compile).

    Raises:
        InputError: a bad planner name or ``max_time``; anything :func:`~legibot_jax.rollout.rollout_scene`
            rejects (CapacityError for more people or discs than the capacities hold).
    """
    if planner not in ("legible", "baseline"):
        raise InputError("planner", '"legible" or "baseline"', planner)
    weights = scenario.weights if weights is None else weights
    if planner == "baseline":
        weights = baseline_weights(weights)
    cfg = RolloutConfig(scenario.config, record_plans=True) if config is None else config
    if not cfg.record_plans:
        cfg = dataclasses.replace(cfg, record_plans=True)
    max_time = default_max_time(scenario) if max_time is None else max_time
    rs = rollout_scene(scenario, cfg, max_time=max_time)
    steps = rollout_steps(max_time, cfg)
    t0 = time.perf_counter()
    # with the compilation cache on, a stored executable: a later process neither traces nor compiles (aot)
    if aot.directory() is not None:
        out = aot.call("rollout", rollout_fn(cfg, steps), (rs, weights), (cfg, steps), _RESULT_TREE)
    else:
        out = rollout(rs, weights, cfg, steps)
    res = jax.tree_util.tree_map(np.asarray, jax.device_get(out))
    wall = time.perf_counter() - t0
    traj = trajectory(res)
    n = len(traj)
    dt_c = 1.0 / cfg.control_rate
    every = max(1, round(cfg.control_rate / cfg.replan_rate))
    n_goals = len(scenario.goals)
    replans = []
    for i in range(len(res.plan_starts)):
        if res.plan_starts[i] < 0 or i * every >= n:
            continue
        replans.append({"t": i * every * dt_c, "latency": None,
                        "status": Status(int(res.plan_status[i])).label,
                        "path": res.plans[i].astype(np.float64),
                        "expected": res.plan_expected[i, :n_goals].astype(np.float64),
                        "target": scenario.target_index, "costs": {}})
    arrived = bool(res.arrived)
    clear = float(res.min_clearance)
    return RunResult(scenario=scenario, planner=planner, weights=weights, control_dt=dt_c, trajectory=traj,
                     commands=np.asarray(res.commands[: n - 1], np.float64), replans=replans, reached=arrived,
                     collisions=int(res.collisions), min_clearance=clear if np.isfinite(clear) else math.inf,
                     target_index=scenario.target_index, stop_reason="arrived" if arrived else "timeout", wall_time=wall,
                     safety_interventions=int(res.safety_interventions), engine="jax")
