"""Plan a scenario once, legible and baseline, timed: the ``legibot plan`` JSON schema.

Formerly ``legibot_jax.report``: the module runs and times the planner, it does not only format.
"""

from __future__ import annotations

import time

import jax
import numpy as np

from legibot_jax.planner import LegibilityPlanner, plan_to_numpy
from legibot_jax.scenario import Scenario
from legibot_jax.types import Plan, Status, Weights


def weights_dict(weights: Weights) -> dict[str, float]:
    return {k: float(v) for k, v in weights._asdict().items()}


def plan_dict(plan: Plan) -> dict:
    """A Plan as JSON-ready data: path, costs, status name, iterations."""
    p = plan_to_numpy(plan)
    return {
        "path": np.round(p.path, 4).tolist(),
        "costs": {k: float(v) for k, v in p.costs.items()},
        "status": Status(int(p.status)).label,
        "iterations": int(p.iterations),
        "start": int(p.start),
    }


def plan_scenario(scn: Scenario, *, weights: Weights | None = None, planner: LegibilityPlanner | None = None
                  ) -> tuple[dict, dict[str, Plan]]:
    """Plan once with the legible and the baseline planner from the scenario's start.

    Returns:
        The report (the ``legibot plan`` JSON schema) and the two Plans.
    """
    weights = scn.weights if weights is None else weights
    planner = planner or LegibilityPlanner(scn.config)
    scene = scn.scene
    t0 = time.perf_counter()
    legible = jax.block_until_ready(planner.plan(scene, weights))
    t1 = time.perf_counter()
    baseline = jax.block_until_ready(planner.plan(scene, weights, baseline=True))
    t2 = time.perf_counter()
    # A second, warm-cache call gives the steady-state latency.
    jax.block_until_ready(planner.plan(scene, weights))
    t3 = time.perf_counter()
    exp = np.asarray(legible.expected_paths)
    report = {
        "scenario": scn.name,
        "dt": scn.config.dt,
        "horizon": scn.config.horizon,
        "weights": weights_dict(weights),
        "robot": {"xy": scn.robot.xy.tolist(), "yaw_deg": float(np.degrees(scn.robot.yaw))},
        "goals": [{"name": g.name, "xy": g.xy.tolist(), "target": g.target} for g in scn.goals],
        "observers": [{"name": o.name, "xy": o.xy.tolist(), "heading_deg": float(np.degrees(o.heading)),
                       "fov_deg": float(np.degrees(o.fov)), "target": i == scn.target_observer_index}
                      for i, o in enumerate(scn.observers)],
        "plans": {"legible": plan_dict(legible), "baseline": plan_dict(baseline)},
        "expected_paths": {g.name: np.round(exp[i], 4).tolist() for i, g in enumerate(scn.goals)},
        "timing": {"first_call_s": t1 - t0, "baseline_s": t2 - t1, "warm_s": t3 - t2},
    }
    return report, {"legible": legible, "baseline": baseline}
