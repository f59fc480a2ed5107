"""The stack's nodes: ground-truth world, planner and controller, talking over a :class:`Bus`."""

from __future__ import annotations

import math
import time
import warnings
from typing import Callable

import jax
import numpy as np

from legibot_jax.optimize import baseline_weights
from legibot_jax.planner import LegibilityPlanner, plan_to_numpy
from legibot_jax.control.controller import TrajectoryController
from legibot_jax.geodesic import delivery_detour, geodesic_field
from legibot_jax.route import legible_route
from legibot_jax.scenario import Scenario, make_scene
from legibot_jax.errors import CapacityError
from legibot_jax.stack.bus import Bus
from legibot_jax.stack.messages import CmdVel, ExpectedPaths, Humans, ObserverMsg, PlanMsg, TargetMsg
from legibot_jax.types import Plan, Status, Weights


#: A person within this distance of a static circle's centre is taken for the diner seated there, m.
SEATED_DISTANCE = 0.3


def seated(xy, static) -> bool:
    """Whether a person at ``xy`` ``(2,)`` sits at one of the ``static`` circles ``(N, 3)`` (within
    :data:`SEATED_DISTANCE` of its centre): a seated diner is part of the table, not a moving obstacle."""
    static = np.asarray(static, float).reshape(-1, 3)
    return bool(len(static)) and float(np.min(np.hypot(*(static[:, :2] - np.asarray(xy, float)).T))) < SEATED_DISTANCE


def watching_observers(target_row, people_xy, people_heading, static, config) -> np.ndarray:
    """The planner scene's observer rows: O* first, and with ``planner.observers = "all"`` every other seated
    person (:func:`seated`, farther than :data:`SEATED_DISTANCE` from O*) with their own head heading and O*'s FOV.

    Args:
        target_row: ``(4,)`` O* as (x, y, heading, fov).
        people_xy: ``(N, 2)`` the people; people_heading: ``(N,)`` their head headings, rad.
        static: ``(M, 3)`` the static circles (tables).
        config: The planner's config (``observers``, ``max_observers``).

    Returns:
        ``(K, 4)`` rows.

    Raises:
        CapacityError: ``observers``, more watching diners than ``planner.max_observers``.
    """
    rows = [list(np.asarray(target_row, float))]
    if config.observers == "all":  # every other seated person watches too: head heading, O*'s FOV
        for xy, h in zip(np.asarray(people_xy, float).reshape(-1, 2), np.asarray(people_heading, float).reshape(-1)):
            if seated(xy, static) and np.hypot(*(xy - rows[0][:2])) > SEATED_DISTANCE:
                rows.append([xy[0], xy[1], h, rows[0][3]])
        if len(rows) > config.max_observers:
            raise CapacityError("observers", f"at most {config.max_observers} diners watching with "
                                "planner.observers = \"all\" (raise planner.max_observers)", len(rows))
    return np.array(rows)


class WorldNode:
    """Publishes ground truth from the scenario: every person on ``/humans``, O* on ``/observer``.

    People are the observers (seated diners, with their head heading at time t)
    followed by the scripted moving people. Target changes are published on ``/target``.

    Args:
        scenario: The scenario.
        bus: The bus.
        target_changes: ``[(t, goal_index), ...]`` new orders during the run.
    """

    def __init__(self, scenario: Scenario, bus: Bus, target_changes=()):
        self.scenario = scenario
        self.bus = bus
        self.target_changes = sorted(target_changes)
        self.target = scenario.target_index

    def tick(self, t: float, people: bool = True) -> None:
        """Publish due target changes, and (if ``people``) the ground-truth people and observer."""
        for tc, idx in self.target_changes:
            if tc <= t and idx != self.target:
                self.target = idx
                self.bus.publish("/target", TargetMsg(t, name=self.scenario.goals[idx].name))
        self.target_changes = [(tc, i) for tc, i in self.target_changes if tc > t]
        if not people:
            return
        scn = self.scenario.with_target(self.target) if self.target != self.scenario.target_index else self.scenario
        obs = scn.observers_at(t)
        pxy, pvel, _ = scn.people_at(t)
        n_o = len(obs)
        xy = np.concatenate([np.array([o.xy for o in obs]).reshape(-1, 2), pxy])
        vel = np.concatenate([np.zeros((n_o, 2)), pvel])
        heading = np.concatenate([[o.heading for o in obs], np.arctan2(pvel[:, 1], pvel[:, 0])])
        self.bus.publish("/humans", Humans(t, np.arange(len(xy)), xy, vel, heading, np.ones(len(xy))))
        k = scn.target_observer_index
        if k >= 0:
            o = obs[k]
            self.bus.publish("/observer", ObserverMsg(t, o.xy.copy(), float(o.heading), float(o.fov), k))


class PlannerNode:
    """Replans from the latest messages and publishes ``/plan`` and ``/expected_paths``.

    The scene is the scenario's static map (walls, tables) and goals, plus:
    moving people from ``/humans`` as circles predicted at their velocity, O*
    from ``/observer`` (with ``planner.observers = "all"`` also every other seated person on
    ``/humans``, with their head heading and O*'s FOV), and the robot state from ``/odom``. A ``/target``
    message switches G*. Weights and target changes never recompile. With ``planner.belief_budget`` the
    scene also carries the delivery's detour so far (:meth:`detour`).

    Args:
        scenario: Static map and goals.
        bus: The bus.
        planner: A compiled planner (shared across runs).
        weights: Weights.
        baseline: Use λ_sim = λ_fov = 0.
        perception_timeout: Inputs older than this are stale, s; stale inputs publish no plan.
        plan_fn: Replace the planner call (tests inject slow or failing planners).
        person_radius: Radius of a walking person as an obstacle: body (0.3 m) plus personal space, m.
        use_map: Take walls and tables from ``/map`` (the perceived distance grid) instead of the scenario;
            the planner's ``grid_shape`` must match the map's.
    """

    def __init__(self, scenario: Scenario, bus: Bus, planner: LegibilityPlanner, weights: Weights, *,
                 baseline: bool = False, perception_timeout: float = 0.5,
                 plan_fn: Callable | None = None, person_radius: float = 0.55,
                 use_map: bool = False):
        self.scenario = scenario
        self.bus = bus
        self.planner = planner
        self.weights = baseline_weights(weights) if baseline else weights
        self.perception_timeout = perception_timeout
        self.plan_fn = plan_fn
        self.person_radius = person_radius
        self.use_map = use_map
        self.dropped = 0  # always 0: a person is never left out (over capacity is a CapacityError)
        walkers = [o.xy for o in scenario.observers if not seated(o.xy, scenario.circles)]
        n_people = len(walkers) + len(scenario.people)
        if n_people > planner.config.max_circles:  # checked at build time, before any replan
            raise CapacityError("people", f"at most {planner.config.max_circles} moving people and observers "
                                "(the planner's circle capacity; raise planner.max_circles)", n_people)
        self.target = scenario.target_index
        self.origin: np.ndarray | None = None  # where the current delivery began (set on the first scene)
        self.driven = 0.0  # distance driven since then, m (sampled at every scene)
        self._last_xy: np.ndarray | None = None  # where the robot was at the last scene
        self.route: np.ndarray | None = None  # the delivery's legible route (planner.route = "legible")
        self.prev: Plan | None = None
        self.prev_t = 0.0
        self.log: list[dict] = []
        bus.subscribe("/target", self._on_target)

    def _on_target(self, msg: TargetMsg) -> None:
        names = [g.name for g in self.scenario.goals]
        before = self.target
        if msg.name in names:
            self.target = names.index(msg.name)
        elif msg.xy is not None:
            self.target = int(np.argmin([np.linalg.norm(g.xy - msg.xy) for g in self.scenario.goals]))
        if self.target != before:  # a new delivery: observers judge its intent from here on
            self.origin = None

    def scene_at(self, t: float):
        """Build the Scene from the latest messages (None if an input is missing or stale)."""
        self.dropped = 0
        odom = self.bus.latest("/odom")
        humans = self.bus.latest("/humans")
        obs = self.bus.latest("/observer")
        if odom is None or humans is None:
            return None
        if t - humans.stamp > self.perception_timeout or (obs is not None and t - obs.stamp > self.perception_timeout):
            return None
        scn = self.scenario
        cfg = self.planner.config
        static = scn.circles.reshape(-1, 3)
        segments, grid = scn.segments, scn.grid
        if self.use_map:  # perceived map: walls and tables come from /map's distance grid
            m = self.bus.latest("/map")
            if m is None or m.distance is None or t - m.stamp > self.perception_timeout:
                return None
            res = float(m.resolution)
            grid = (m.distance, np.asarray(m.origin, float) + 0.5 * res, res)
            static, segments = np.zeros((0, 3)), np.zeros((0, 4))
        moving = [(xy, v) for xy, v in zip(humans.xy, humans.vel) if not seated(xy, scn.circles)]
        # Static circles are baked into the distance grid; the circle capacity is for people only,
        # and a person is never dropped: more people than capacity is an error.
        if len(moving) > cfg.max_circles:
            raise CapacityError("people", f"at most {cfg.max_circles} moving people and observers "
                                "(the planner's circle capacity; raise planner.max_circles)", len(moving))
        r = self.person_radius
        circles = np.array([[*m[0], r] for m in moving]).reshape(-1, 3)
        cvel = np.array([m[1] for m in moving]).reshape(-1, 2)
        if obs is not None:
            observers = watching_observers([obs.xy[0], obs.xy[1], obs.heading, obs.fov], humans.xy, humans.heading,
                                           scn.circles, cfg)
            t_obs = 0
        else:
            observers, t_obs = None, -1
        xy = np.array(odom.xy, float)  # this scene's own copy
        if self.origin is None:
            self.origin, self.driven, self._last_xy = xy, 0.0, xy
            self.route = self._legible_route(xy, t)
        self.driven += float(np.linalg.norm(xy - self._last_xy))
        self._last_xy = xy
        detour = self.detour(xy) if cfg.budget is not None else 0.0
        return make_scene(cfg, goals=np.array([g.xy for g in scn.goals]), target=self.target,
                          observers=observers, target_observer=t_obs, circles=circles,
                          circle_vel=cvel, static_circles=static, segments=segments, grid=grid,
                          robot_xy=odom.xy, robot_yaw=odom.yaw, robot_vel=odom.vel_world,
                          robot_radius=scn.robot.radius, arrive_distance=scn.robot.arrive_distance,
                          origin_xy=self.origin, detour=detour, route=self.route)

    def _legible_route(self, xy, t: float) -> np.ndarray | None:
        """The new delivery's legible route from ``xy`` at time ``t`` (:func:`legibot_jax.route.legible_route`,
        around the scenario's static obstacles, read by its O*), or None: ``planner.route`` is "none", λ_route is 0
        (the baseline) or no candidate kept clear of the static obstacles."""
        if self.planner.config.route != "legible" or not float(self.weights.lambda_route) > 0:
            return None
        return legible_route(self.scenario, start=xy, target=self.target, t0=float(t))

    def detour(self, xy) -> float:
        r"""The current delivery's detour so far (:attr:`legibot_jax.types.Scene.detour`).

        .. math:: \frac{D + V(q) - d_{arrive}}{V(S) - d_{arrive}} - 1

        with D the distance driven since the delivery's origin S (sampled at every scene), q the robot's
        position and V the geodesic distance to G* around the scenario's static obstacles
        (:func:`legibot_jax.geodesic.geodesic_field`, which ends at the table's centre; the arrival radius
        is taken off): :func:`legibot_jax.geodesic.delivery_detour`, which the JAX rollout computes too.

        Args:
            xy: ``(2,)`` the robot's position, m.

        Returns:
            A fraction (0 on the shortest route).
        """
        v = geodesic_field(self.scenario)(np.stack([self.origin, np.asarray(xy, float)]))[:, self.target]
        v = v - self.scenario.robot.arrive_distance
        return float(delivery_detour(self.driven, v[1], v[0]))

    def tick(self, t: float) -> None:
        scene = self.scene_at(t)
        if scene is None:
            self.log.append({"t": t, "latency": 0.0, "status": "stale_input"})
            return
        t0 = time.perf_counter()
        try:
            if self.plan_fn is not None:
                plan = self.plan_fn(scene, self.weights, self.prev, t - self.prev_t)
            else:
                plan = self.planner.plan(scene, self.weights, warm_start=self.prev,
                                         elapsed=(t - self.prev_t) if self.prev is not None else None)
            plan = plan_to_numpy(jax.block_until_ready(plan))
            status = int(plan.status)
        except Exception as e:  # a failing planner must not kill the loop: the controller holds, then stops
            self.log.append({"t": t, "latency": time.perf_counter() - t0, "status": f"error: {e}"})
            return
        latency = time.perf_counter() - t0
        ok = status != Status.NONFINITE_FALLBACK and np.all(np.isfinite(plan.path))
        self.log.append({"t": t, "latency": latency, "status": Status(status).label, "dropped": self.dropped,
                         "path": plan.path, "expected": plan.expected_paths[: len(self.scenario.goals)],
                         "target": self.target, "costs": {k: float(v) for k, v in plan.costs.items()}})
        if ok:
            self.prev, self.prev_t = plan, t
        self.bus.publish("/plan", PlanMsg(t, plan.path, self.planner.config.dt, status, latency, plan))
        self.bus.publish("/expected_paths", ExpectedPaths(t, plan.expected_paths[: len(self.scenario.goals)],
                                                          tuple(g.name for g in self.scenario.goals), self.target))


class ControllerNode:
    """Follows the latest valid plan; holds it for ``hold_time`` when plans stop coming, then stops.

    A plan is valid when its status is not NONFINITE_FALLBACK, its path is
    finite and it arrived within ``deadline`` of its start.

    Args:
        bus: The bus (reads ``/plan``, ``/odom``; publishes ``/cmd_vel``).
        controller: The trajectory follower.
        control_dt: Control period, s.
        hold_time: How long to keep following the last valid plan, s.
        deadline: Latest acceptable planner latency, s.
        safety: A :class:`~legibot_jax.control.safety.SafetyFilter` that every command (stops included)
            passes through before it is published, independent of the planner and its weights; None sends
            the controller's command unfiltered.
    """

    def __init__(self, bus: Bus, controller: TrajectoryController, control_dt: float, hold_time: float = 0.5,
                 deadline: float = 0.2, safety=None):
        self.bus = bus
        self.safety = safety
        self.controller = controller
        self.control_dt = control_dt
        self.hold_time = hold_time
        self.deadline = deadline
        self.plan: PlanMsg | None = None
        self.plan_received = -math.inf
        self.prev = (0.0, 0.0, 0.0)
        self.stopped_at: float | None = None
        bus.subscribe("/plan", self._on_plan)

    def _on_plan(self, msg: PlanMsg) -> None:
        if (msg.status != Status.NONFINITE_FALLBACK and np.all(np.isfinite(msg.path))
                and msg.latency <= self.deadline):
            self.plan = msg
            self.plan_received = msg.stamp

    def tick(self, t: float) -> CmdVel:
        odom = self.bus.latest("/odom")
        if self.plan is None or t - self.plan_received > self.hold_time or odom is None:
            cmd = CmdVel(t, 0.0, 0.0, 0.0)
            if self.plan is not None and self.stopped_at is None:
                self.stopped_at = t
        else:
            self.stopped_at = None
            cmd = self.controller.command(self.plan.path, self.plan.dt, t - self.plan.stamp, odom, self.prev,
                                          self.control_dt)
        if self.safety is not None and odom is not None:
            cmd = CmdVel(cmd.stamp, *self.safety.filter(t, odom, (cmd.vx, cmd.vy, cmd.wz), self.prev))
        self.prev = (cmd.vx, cmd.vy, cmd.wz)
        self.bus.publish("/cmd_vel", cmd)
        return cmd
