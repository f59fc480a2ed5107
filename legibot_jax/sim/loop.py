"""The simulator: the production closed loop (:mod:`legibot_jax.stack.loop`) on a simulated base.

:func:`simulate` is the only thing defined here. The loop itself, its clocks, :class:`RunResult` and
the ground-truth clearance live in :mod:`legibot_jax.stack.loop` (``legibot run`` uses them on a real
robot without importing this package); they are re-exported here for callers of the simulator.
"""

from __future__ import annotations

from legibot_jax.perception.nodes import SyntheticPerception
from legibot_jax.control.limits import RobotLimits
from legibot_jax.robot.sim_base import SimulatedBase
from legibot_jax.scenario import Scenario
from legibot_jax.stack.loop import (DeadlineWarning, RunResult, SimClock, WallClock, check_replan_deadline,
                                    clearance_at, ground_truth_obstacles, run_closed_loop, shared_planner)
from legibot_jax.types import Weights

__all__ = ["DeadlineWarning", "RunResult", "SimClock", "WallClock", "check_replan_deadline", "clearance_at",
           "ground_truth_obstacles", "run_closed_loop", "shared_planner", "simulate"]


def simulate(scenario: Scenario, planner: str = "legible", weights: Weights | None = None, **kw) -> RunResult:
    """Run the closed loop on a simulated base with the scenario's robot limits.

    Keyword arguments go to :func:`~legibot_jax.stack.loop.run_closed_loop` (``perception="synthetic"``
    uses the synthetic camera + LIDAR pipeline instead of ground truth).
    """
    limits = RobotLimits(max_speed=scenario.robot.max_speed, max_accel=scenario.robot.max_accel,
                         kinematics=scenario.robot.kinematics)
    control_dt = 1.0 / kw.get("control_rate", 20.0)
    base = SimulatedBase(scenario.robot.xy, scenario.robot.yaw, limits, control_dt)
    if kw.get("perception") == "synthetic":
        kw["perception"] = SyntheticPerception(scenario, seed=kw.pop("seed", 0))
    return run_closed_loop(scenario, base, planner=planner, weights=weights, clock=SimClock(base), **kw)
