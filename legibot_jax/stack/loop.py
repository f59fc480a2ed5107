"""The receding-horizon control loop: replan at 5 Hz with a warm start, control at 20 Hz.

This is the production loop: ``legibot run`` drives a real Pepper with :func:`run_closed_loop` and a
:class:`WallClock`. The simulator (:mod:`legibot_jax.sim`) calls the same loop with a simulated base
and a :class:`SimClock`.
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from typing import Callable

import numpy as np

from legibot_jax.errors import InputError
from legibot_jax.planner import LegibilityPlanner
from legibot_jax.control.controller import TrajectoryController
from legibot_jax.control.limits import RobotLimits
from legibot_jax.obstacles import PERSON_RADIUS, CollisionCheck, Obstacles, clearance, scenario_obstacles
from legibot_jax.control.safety import SafetyFilter
from legibot_jax.scenario import Scenario
from legibot_jax.stack.nodes import ControllerNode, PlannerNode, WorldNode
from legibot_jax.stack.bus import Bus
from legibot_jax.types import PlannerConfig, Weights


class SimClock:
    """Simulated time: ``sleep`` advances the simulated base instead of waiting.

    Args:
        base: Anything with ``advance(dt)`` (a :class:`~legibot_jax.robot.sim_base.SimulatedBase`), or None.
    """

    def __init__(self, base=None):
        self.t = 0.0
        self.base = base

    def now(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        if self.base is not None:
            self.base.advance(dt)
        self.t += dt


class WallClock:
    """Real time, for real robots: ``sleep`` waits until the next tick (drift-free)."""

    def __init__(self):
        self.t0 = time.monotonic()
        self._next = 0.0

    def now(self) -> float:
        return time.monotonic() - self.t0

    def sleep(self, dt: float) -> None:
        self._next = max(self._next + dt, self.now())
        delay = self._next - self.now()
        if delay > 0:
            time.sleep(delay)


@dataclasses.dataclass
class RunResult:
    """One closed-loop run.

    Attributes:
        scenario: The scenario run.
        planner: "legible" or "baseline".
        weights: Weights used.
        control_dt: Control period, s.
        trajectory: ``(N, 4)`` rows [t, x, y, yaw] at the control rate, start to stop.
        commands: ``(N, 4)`` rows [t, vx, vy, ω] sent (robot frame).
        replans: Per-replan records: t, latency, status, path, expected, target, costs.
        reached: Whether the robot arrived within ``arrive_distance`` of the final target.
        collisions: Control steps with the robot's disc overlapping (clearance < 0) an obstacle or a person
            (seated observers included), counted from the ground truth as :func:`clearance_at` defines it
            (computed once per tick by :class:`~legibot_jax.obstacles.CollisionCheck`),
            independently of the planner's cost and of the safety filter.
        min_clearance: Smallest clearance to obstacles and moving people over the run (observers aside), m.
        target_index: Final target goal index.
        stop_reason: "arrived", "timeout" or "stopped" (hold time exceeded with no valid plan).
        wall_time: Wall-clock seconds the loop took.
        safety_interventions: Control steps at which the safety filter slowed or stopped the command.
        deadline_warning: The start-up warning when the warm replan was slower than the deadline, else None.
        engine: "python" (this loop) or "jax" (the compiled rollout, :mod:`legibot_jax.sim.jax_engine`, whose
            replans have no latency).
    """

    scenario: Scenario
    planner: str
    weights: Weights
    control_dt: float
    trajectory: np.ndarray
    commands: np.ndarray
    replans: list
    reached: bool
    collisions: int
    min_clearance: float
    target_index: int
    stop_reason: str
    wall_time: float
    safety_interventions: int = 0
    deadline_warning: str | None = None
    engine: str = "python"

    @property
    def success(self) -> bool:
        """Arrived without any collision: a run that touched anything is never a success."""
        return bool(self.reached) and int(self.collisions) == 0

    @property
    def sim_time(self) -> float:
        return float(self.trajectory[-1, 0]) if len(self.trajectory) else 0.0

    @property
    def path_length(self) -> float:
        return float(np.sum(np.hypot(*np.diff(self.trajectory[:, 1:3], axis=0).T)))

    @property
    def latencies(self) -> np.ndarray:
        return np.array([r["latency"] for r in self.replans if "path" in r and r["latency"] is not None], float)

    def to_json(self, max_plans: int = 200) -> dict:
        """The ``run.json`` schema (every replan's plan, decimated to at most ``max_plans``)."""
        plans = [r for r in self.replans if "path" in r]
        stride = max(1, math.ceil(len(plans) / max_plans))
        lat = self.latencies
        goals = self.scenario.goals
        return {
            "scenario": self.scenario.name,
            "planner": self.planner,
            "engine": self.engine,
            "weights": {k: float(v) for k, v in self.weights._asdict().items()},
            "control_dt": self.control_dt,
            "target": goals[self.target_index].name,
            "reached": bool(self.reached),
            "collision": int(self.collisions) > 0,
            "success": self.success,
            "stop_reason": self.stop_reason,
            "collisions": int(self.collisions),
            "safety_interventions": int(self.safety_interventions),
            "min_clearance": float(self.min_clearance) if np.isfinite(self.min_clearance) else None,  # None: no obstacles
            "time": self.sim_time,
            "path_length": self.path_length,
            "wall_time": self.wall_time,
            "trajectory": np.round(self.trajectory, 4).tolist(),
            "commands": np.round(self.commands, 4).tolist(),
            "replan_latency_s": {
                "median": float(np.median(lat)) if len(lat) else None,
                "p95": float(np.percentile(lat, 95)) if len(lat) else None,
                "max": float(np.max(lat)) if len(lat) else None,
                "all": np.round(lat, 6).tolist(),
            },
            "plan_stride": stride,
            "plans": [{"t": r["t"], "status": r["status"], "latency": r["latency"], "target": goals[r["target"]].name,
                       "path": np.round(r["path"], 3).tolist(),
                       "expected_paths": {g.name: np.round(r["expected"][i], 3).tolist() for i, g in enumerate(goals)}}
                      for r in plans[::stride]],
        }


def ground_truth_obstacles(scenario: Scenario, t: float, observer_radius: float | None = PERSON_RADIUS
                           ) -> Obstacles:
    """Everything the robot must not touch at time ``t``: :func:`legibot_jax.obstacles.scenario_obstacles`.

    The scenario's obstacles (static map and walking people at ``t``) plus, by default, the observers
    as bodies of ``observer_radius`` (None leaves them out).
    """
    return scenario_obstacles(scenario, t, observer_radius=observer_radius)


def clearance_at(scenario: Scenario, xy: np.ndarray, t: float, *, observers: bool = False) -> float:
    """Clearance (m) of the robot's disc at ``xy`` at time ``t``: :func:`legibot_jax.obstacles.clearance`.

    That is the clearance to the scenario's obstacles (walls, circles, the map and walking people), the
    one ``min_clearance`` of a run reports (``None`` in a scene without obstacles). With
    ``observers=True`` the observers count too, as bodies of radius 0.3 m: that is the loop's collision
    check (``clearance < 0`` is a collision). Both use the scenario's ground truth only, so they are
    independent of the planner, its weights and its capacities.
    """
    return float(clearance(scenario, np.asarray(xy, float), t, observer_radius=PERSON_RADIUS if observers else None))


class DeadlineWarning(RuntimeWarning):
    """The planner's warm replan is slower than the replan deadline on this machine."""


def check_replan_deadline(planner: LegibilityPlanner, scene, weights: Weights, deadline: float, *,
                          repeats: int = 3) -> tuple[float, str | None]:
    """Time warm-started replans after the compile and say whether they meet ``deadline``.

    Args:
        planner: The (shared) planner.
        scene: A scene built for its config.
        weights: The weights of the run.
        deadline: The loop's replan deadline, s.
        repeats: Warm replans timed (the median is used).

    Returns:
        ``(median warm latency s, warning text or None)``; the warning is also issued as a
        :class:`DeadlineWarning`.
    """
    import jax

    prev = planner.warmup(scene, weights)
    lat = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        prev = jax.block_until_ready(planner.plan(scene, weights, warm_start=prev, elapsed=planner.config.dt))
        lat.append(time.perf_counter() - t0)
    med = float(np.median(lat))
    if med <= deadline:
        return med, None
    c = planner.config
    msg = (f"the planner's warm replan takes {med * 1e3:.0f} ms on this machine, over the replan deadline of "
           f"{deadline * 1e3:.0f} ms: late plans are discarded, so the robot will mostly hold still. "
           f"Lower planner.horizon ({c.horizon}), the iteration counts (task_iters {c.task_iters}, "
           f"legible_iters {c.legible_iters}, warm_iters {c.warm_iters}) or the capacities "
           f"(max_circles {c.max_circles}), or run on a faster machine.")
    warnings.warn(msg, DeadlineWarning, stacklevel=2)
    return med, msg


_PLANNERS: dict = {}


def shared_planner(config) -> LegibilityPlanner:
    """One LegibilityPlanner per config, so runs in one process compile once."""
    if config not in _PLANNERS:
        _PLANNERS[config] = LegibilityPlanner(config)
    return _PLANNERS[config]


def run_closed_loop(scenario: Scenario, drive, *, planner: str = "legible", weights: Weights | None = None,
                    clock=None, bus: Bus | None = None, control_rate: float = 20.0, replan_rate: float = 5.0,
                    hold_time: float = 0.5, deadline: float | None = None, max_time: float | None = None,
                    perception=None, target_changes=(), plan_fn: Callable | None = None,
                    planner_obj: LegibilityPlanner | None = None, on_tick: Callable | None = None,
                    controller: TrajectoryController | None = None, safety: bool = True,
                    check_deadline: bool | None = None) -> RunResult:
    """Drive ``drive`` through ``scenario`` with the replanning loop until arrival, stop or timeout.

    Every control tick: the world (or ``perception``) publishes people and the
    observer, the drive's odometry goes on ``/odom``, the planner replans every
    ``1/replan_rate`` s (warm-started), and the controller sends a command.

    Args:
        scenario: The scenario (map, goals, observers, scripted people).
        drive: A :class:`~legibot_jax.robot.drive.Drive`.
        planner: "legible" or "baseline" (λ_sim = λ_fov = 0).
        weights: Weights (default: the scenario's).
        clock: :class:`SimClock` (default when ``drive`` can be advanced in time, i.e. has ``advance(dt)``
            like :class:`~legibot_jax.robot.sim_base.SimulatedBase`) or :class:`WallClock`.
        bus: The bus (default: a new one); attach recorders to it.
        control_rate: Hz.
        replan_rate: Hz.
        hold_time: Follow the last valid plan at most this long without a new one, s.
        deadline: A plan slower than this is discarded, s (default: the replan period).
        max_time: Give up after this long, s (default: 3× the straight-line time + 20 s).
        perception: Object with ``step(t, robot_xy, robot_yaw, bus)`` publishing /humans, /observer (and /map);
            None for ground truth from the scenario. If it has ``grid_shape`` (a perceived map), the
            planner takes walls and tables from ``/map`` instead of the scenario.
        target_changes: ``[(t, goal_index)]`` new orders during the run.
        plan_fn: Replaces the planner call (for fault injection in tests).
        planner_obj: A compiled planner to reuse.
        on_tick: Called as ``on_tick(t, bus)`` after each control tick.
        controller: The trajectory follower (default gains).
        safety: Pass every command through the :class:`~legibot_jax.control.safety.SafetyFilter` (the
            collision check that is independent of the cost). False only to test the loop's collision count.
        check_deadline: Time warm replans at start-up and warn (:class:`DeadlineWarning`) when they are
            slower than ``deadline`` (default: on with a wall clock, i.e. on a real robot; ``legibot
            simulate`` turns it on too).

    Returns:
        RunResult.
    """
    if planner not in ("legible", "baseline"):
        raise InputError("planner", '"legible" or "baseline"', planner)
    weights = scenario.weights if weights is None else weights
    bus = bus or Bus()
    if clock is None:
        clock = SimClock(drive) if callable(getattr(drive, "advance", None)) else WallClock()
    control_dt = 1.0 / control_rate
    replan_every = max(1, round(control_rate / replan_rate))
    deadline = replan_every * control_dt if deadline is None else deadline
    limits = getattr(drive, "limits", None) or RobotLimits(
        max_speed=scenario.robot.max_speed, max_accel=scenario.robot.max_accel, kinematics=scenario.robot.kinematics)
    use_map = perception is not None and hasattr(perception, "grid_shape")
    config = scenario.config.replace(grid_shape=tuple(perception.grid_shape)) if use_map else scenario.config
    if perception is not None and "max_circles" not in scenario.planner:
        # perceived tracks (a diner's noisy position off its seat, a ghost) are not the scenario's people
        config = config.replace(max_circles=max(config.max_circles, PlannerConfig().max_circles))
    pl = planner_obj or shared_planner(config)
    world = WorldNode(scenario, bus, target_changes)
    pnode = PlannerNode(scenario, bus, pl, weights, baseline=(planner == "baseline"), plan_fn=plan_fn,
                        use_map=use_map)
    sfilter = SafetyFilter(scenario, bus, limits, control_dt) if safety else None
    cnode = ControllerNode(bus, controller or TrajectoryController(limits), control_dt, hold_time, deadline,
                           safety=sfilter)
    if check_deadline is None:
        check_deadline = isinstance(clock, WallClock)
    deadline_warning = None
    if check_deadline and plan_fn is None and not use_map:
        _, deadline_warning = check_replan_deadline(pl, scenario.build_scene(config), pnode.weights, deadline)
    bus.subscribe("/cmd_vel", drive.send)
    if max_time is None:
        d = float(np.linalg.norm(scenario.target_goal.xy - scenario.robot.xy))
        max_time = 3.0 * d / max(scenario.robot.max_speed, 0.05) + 20.0

    traj, cmds = [], []
    ground_truth = CollisionCheck(scenario)  # clearance_at and its observers=True twin, static part built once
    reached, collisions, min_clear, reason = False, 0, math.inf, "timeout"
    wall0 = time.perf_counter()
    k = 0
    try:
        while True:
            t = clock.now()
            odom = drive.odom()
            odom = dataclasses.replace(odom, stamp=t)
            bus.publish("/odom", odom)
            traj.append([t, odom.xy[0], odom.xy[1], odom.yaw])
            c, hit = ground_truth.check(odom.xy, t)
            min_clear = min(min_clear, c)
            collisions += int(hit)
            target = scenario.goals[pnode.target]
            if np.linalg.norm(odom.xy - target.xy) <= scenario.robot.arrive_distance:
                reached, reason = True, "arrived"
                break
            if t >= max_time:
                break
            world.tick(t, people=perception is None)  # orders always come from the world
            if perception is not None:
                perception.step(t, odom.xy, odom.yaw, bus)
            if k % replan_every == 0:
                pnode.tick(t)
            cmd = cnode.tick(t)
            cmds.append([t, cmd.vx, cmd.vy, cmd.wz])
            if cnode.stopped_at is not None and t - cnode.stopped_at > 2.0 and np.hypot(*odom.vel_world) < 1e-3:
                reason = "stopped"
                break
            if on_tick is not None:
                on_tick(t, bus)
            clock.sleep(control_dt)
            k += 1
    finally:
        drive.stop()
    return RunResult(scenario=scenario, planner=planner, weights=weights, control_dt=control_dt,
                     trajectory=np.array(traj).reshape(-1, 4), commands=np.array(cmds).reshape(-1, 4),
                     replans=pnode.log, reached=reached, collisions=collisions, min_clearance=min_clear,
                     target_index=pnode.target, stop_reason=reason, wall_time=time.perf_counter() - wall0,
                     safety_interventions=sfilter.interventions if sfilter is not None else 0,
                     deadline_warning=deadline_warning)

