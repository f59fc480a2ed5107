r"""Closed-loop rollouts in JAX: the receding-horizon loop of :mod:`legibot_jax.stack.loop`, jitted, batched, differentiable.

One rollout drives the simulated base through a scenario exactly as ``legibot simulate`` does with
ground-truth perception and no wall-clock deadline:

* every control tick (``1/control_rate`` s) the pose is recorded as a ``[t, x, y, yaw]`` row, its
  clearance to tables, walls and walking people is measured, and the run ends once the robot is within
  ``arrive_distance`` of G* (arrival) or the time reaches ``max_time`` (timeout); from then on the state
  is frozen (masked);
* every ``control_rate / replan_rate`` ticks the planner replans
  (:func:`~legibot_jax.optimize.plan_step`, warm-started from the last valid plan shifted by the time
  since it was made; a run that has ended plans no iterations, ``active=False``, so that it never holds the
  vmapped lanes of its batch at its own iteration counts) on the scene the planner node would build: static
  tables and walls, the observers that do not sit at a table and the walking people as discs of
  ``person_radius`` (people predicted at their current velocity), O* with its head heading at that time; its
  circle capacity is the rollout's
  ``circle_slots`` (4: lone observers and walker slots; tables live in the distance grid), at most
  ``planner.max_circles`` (a scenario's config fits it to its people and observers: 4 for every built-in,
  as in the Python loop): empty slots add nothing to the costs but cost time in every iteration;
* the trajectory controller (:func:`~legibot_jax.control.controller.follow`, the same array-generic
  function the Python controller calls) turns the plan into a twist, the base clamps it to its limits
  (:func:`~legibot_jax.control.controller.clamp_twist`) and integrates it exactly
  (:func:`~legibot_jax.control.kinematics.integrate_twist`), holonomic or unicycle;
* every command first passes the loop's safety filter (:func:`~legibot_jax.control.safety.safe_command`, the
  same array-generic function, on the scenario's circles, walls and people at fixed capacity, masked); its
  candidates' stopping rollouts run only at ticks where some live rollout of the batch has something within
  reach (a branch for the whole batch, :func:`~legibot_jax.control.safety.any_in_batch`), with the same
  commands bit for bit;
* warm starts are those of :meth:`LegibilityPlanner.plan <legibot_jax.planner.LegibilityPlanner.plan>`: the
  last valid plan's path, expected paths and (when :func:`~legibot_jax.optimize.plan_step` takes
  ``warm_candidates``) every lane's own result, shifted by the exact elapsed ticks × dt;
* with ``planner.belief_budget`` each replan's scene carries the delivery's detour so far
  (:attr:`~legibot_jax.types.Scene.detour`) as the planner node computes it: the distance driven, sampled at
  every replan, and G*'s geodesic cost-to-go read from the scenario's
  :class:`~legibot_jax.geodesic.GeodesicField` (:func:`~legibot_jax.geodesic.delivery_detour`);
* with ``planner.route = "legible"`` the scene carries the delivery's legible route, searched once on the host
  from the robot's start (:func:`~legibot_jax.route.legible_route`, as the planner node does at the delivery's
  start), and each replan's C_route reads its lane from the robot's position then.

The loop over replan periods is a ``lax.while_loop`` bounded by ``steps`` control ticks that stops as soon as
every rollout of a batch has ended (a ``lax.scan`` would keep planning for frozen runs); each period plans
once and then runs its control ticks in a ``fori_loop`` (one copy of the tick in the program, not one per
tick: the traced program has 38 % fewer equations, and its compile is shorter). Derivatives through a rollout
are forward-mode (``jax.jvp`` / ``jax.jacfwd``), as the loop over periods is a ``while_loop``: two tangents
for (λ_sim, λ_fov) cost about as much as two more rollouts, and need no checkpointing. Each plan's tangent is
implicit (``PlannerConfig.derivative = "implicit"``, :func:`~legibot_jax.optimize.solve_lanes`): the
derivative of the minimiser, from its optimality condition, not of the optimiser's iterations; through Adam's
iterations the tangents of a closed-loop run grew to 10¹³–10³⁰ or NaN.

Example:
    >>> from legibot_jax.rollout import RolloutConfig, rollout, rollout_scene
    >>> scn = lj.load_scenario("restaurant-s1-target0")
    >>> cfg = RolloutConfig(scn.config)
    >>> res = rollout(rollout_scene(scn, cfg), scn.weights, cfg)
    >>> bool(res.arrived), float(res.time)
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from functools import lru_cache
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from legibot_jax import xla
from legibot_jax.batching import resolve_devices, shard_batch
from legibot_jax.errors import CapacityError, InputError
from legibot_jax.geodesic import delivery_detour, field_at, geodesic_field
from legibot_jax.geometry import wrap_angle
from legibot_jax.optimize import plan_step
from legibot_jax.control.kinematics import integrate_twist
from legibot_jax.control.controller import TrajectoryController, clamp_twist, follow
from legibot_jax.control.limits import RobotLimits
from legibot_jax.control.safety import (PERSON_RADIUS, SAFETY_MARGIN, SAFETY_SCALES, Obstacles, disc_clearance,
                                    safe_command)
from legibot_jax.route import legible_route
from legibot_jax.scenario import Scenario, make_scene
from legibot_jax.stack.nodes import SEATED_DISTANCE, seated, watching_observers
from legibot_jax.types import PlannerConfig, Scene, Status, Weights

_CTRL = TrajectoryController(RobotLimits())
#: Whether :func:`plan_step` takes per-lane warm starts (``warm_candidates``, ``Plan.candidates``); the rollout
#: then carries them as :meth:`LegibilityPlanner.plan <legibot_jax.planner.LegibilityPlanner.plan>` does.
_PER_LANE_WARM = "warm_candidates" in inspect.signature(plan_step).parameters
#: The simulated observer's partial ends (fractions of the run) and Eq. 11's weights 1/k.
_PARTIALS = (0.25, 0.5, 0.75)
_EQ11 = np.array([1.0, 1.0 / 2.0, 1.0 / 3.0])


@dataclasses.dataclass(frozen=True)
class RolloutConfig:
    """Static settings of a rollout (hashable; a change recompiles). Defaults are the Python loop's.

    Attributes:
        planner: The planner config (its ``max_speed``, ``max_accel`` and ``kinematics`` are the base's limits).
        control_rate: Control ticks per second, Hz.
        replan_rate: Replans per second, Hz (``control_rate / replan_rate`` rounds to the ticks per replan).
        hold_time: The controller follows the last valid plan at most this long without a new one, s.
        k_pos, k_yaw, lead, face_motion_speed: The trajectory controller's gains (see
            :class:`~legibot_jax.control.controller.TrajectoryController`).
        max_omega, max_alpha: Yaw-rate and yaw-acceleration limits of the base, rad/s, rad/s².
        person_radius: Radius of a person as the planner's obstacle (body plus personal space), m.
        body_radius: Radius of a seated observer's body for the clearance (collision) check, m.
        max_people: Capacity for walking people.
        max_waypoints: Capacity for each person's waypoints (``(t, x, y)`` rows).
        max_schedule: Capacity for O*'s head-heading schedule rows.
        safety: Pass every command through the safety filter (:func:`~legibot_jax.control.safety.safe_command`,
            the function the Python loop's :class:`~legibot_jax.control.safety.SafetyFilter` calls), as
            ``legibot simulate`` does by default.
        safety_margin: The filter's clearance margin, m.
        safety_scales: The filter's candidate scales of the linear velocity.
        record_plans: Also return every replan's path, expected paths, status, winning lane and iteration
            count, and every control tick's command (:attr:`RolloutResult.plans`, :attr:`RolloutResult.commands`;
            the Python loop logs them in ``RunResult.replans`` and ``RunResult.commands``).
        circle_slots: Circle capacity C of the rollout's planner scenes (:attr:`planner_config`): the observers
            away from any table plus ``max_people`` walker slots (tables live in the distance grid). The Python
            loop's planner pads to ``planner.max_circles`` (``Scenario.config`` fits it to the scenario: 4 for
            every built-in; :class:`PlannerConfig`'s default is 16); a masked slot adds nothing to any
            cost or gradient, but every slot is computed in every iteration of every lane, and on a CPU the
            clearance terms' cost grows with C (README, rollout speed: 16 → 4 slots is about 3× per replan).
            None keeps ``planner.max_circles``. A scene with more discs raises a CapacityError naming it.
        route_cells: ``(H, W)`` capacity of :attr:`RolloutScene.route_field` (the belief budget's geodesic grid,
            0.1 m cells: 25.6 m × 25.6 m by default). Every scene's grid is padded to it, so that scenes of any
            size within it share one compiled rollout; a larger one raises a CapacityError naming it. None:
            each scene's own size (then a new size recompiles).
    """

    planner: PlannerConfig
    control_rate: float = 20.0
    replan_rate: float = 5.0
    hold_time: float = 0.5
    k_pos: float = _CTRL.k_pos
    k_yaw: float = _CTRL.k_yaw
    lead: float = _CTRL.lead
    face_motion_speed: float = _CTRL.face_motion_speed
    max_omega: float = RobotLimits().max_omega
    max_alpha: float = RobotLimits().max_alpha
    person_radius: float = 0.55
    body_radius: float = 0.3
    max_people: int = 2
    max_waypoints: int = 8
    max_schedule: int = 8
    safety: bool = True
    safety_margin: float = SAFETY_MARGIN
    safety_scales: tuple = SAFETY_SCALES
    record_plans: bool = False
    circle_slots: int | None = 4
    route_cells: tuple | None = (256, 256)

    def __post_init__(self):
        if not isinstance(self.planner, PlannerConfig):
            raise InputError("rollout.planner", "a PlannerConfig", type(self.planner).__name__)
        for name in ("control_rate", "replan_rate", "hold_time", "person_radius", "body_radius"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0 < v < math.inf):
                raise InputError(f"rollout.{name}", "a positive finite number", v)
        if self.replan_rate > self.control_rate:
            raise InputError("rollout.replan_rate", f"at most control_rate ({self.control_rate} Hz)", self.replan_rate)
        for name in ("max_people", "max_waypoints", "max_schedule"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < (1 if name == "max_people" else 2):
                raise InputError(f"rollout.{name}", "an integer ≥ 2" if name != "max_people" else "an integer ≥ 1", v)
        cs = self.circle_slots
        if cs is not None and (isinstance(cs, bool) or not isinstance(cs, int) or cs < self.max_people):
            raise InputError("rollout.circle_slots", f"None or an integer ≥ max_people ({self.max_people})", cs)
        rc = self.route_cells
        if rc is not None and (not isinstance(rc, tuple) or len(rc) != 2 or
                               not all(isinstance(v, int) and not isinstance(v, bool) and v >= 2 for v in rc)):
            raise InputError("rollout.route_cells", "None or two integers ≥ 2 (H, W)", rc)
        if not isinstance(self.record_plans, bool):
            raise InputError("rollout.record_plans", "true or false", self.record_plans)
        if not isinstance(self.safety, bool):
            raise InputError("rollout.safety", "true or false", self.safety)
        m = self.safety_margin
        if isinstance(m, bool) or not isinstance(m, (int, float)) or not (0 <= m < math.inf):
            raise InputError("rollout.safety_margin", "a finite number ≥ 0", m)
        sc = self.safety_scales
        if (not isinstance(sc, tuple) or not sc or
                not all(isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v <= 1 for v in sc)):
            raise InputError("rollout.safety_scales", "a non-empty tuple of numbers in [0, 1]", sc)
        self.limits  # validates max_omega / max_alpha

    @property
    def control_dt(self) -> float:
        return 1.0 / self.control_rate

    @property
    def replan_every(self) -> int:
        """Control ticks per replan (the Python loop's ``round(control_rate / replan_rate)``)."""
        return max(1, round(self.control_rate / self.replan_rate))

    @property
    def planner_config(self) -> PlannerConfig:
        """The planner config the rollout plans with: :attr:`planner` with at most ``circle_slots`` circles."""
        p = self.planner
        if self.circle_slots is None or self.circle_slots >= p.max_circles:
            return p
        return dataclasses.replace(p, max_circles=self.circle_slots)

    @property
    def limits(self) -> RobotLimits:
        p = self.planner
        return RobotLimits(max_speed=p.max_speed, max_accel=p.max_accel, max_omega=self.max_omega,
                           max_alpha=self.max_alpha, kinematics=p.kinematics)

    def replace(self, **kw) -> "RolloutConfig":
        return dataclasses.replace(self, **kw)


class RolloutScene(NamedTuple):
    """A scenario as rollout input: fixed-capacity arrays (stack and vmap them), built by :func:`rollout_scene`.

    ``C``, ``P``, ``K``, ``H`` are the planner's circle capacity and the config's ``max_people``,
    ``max_waypoints``, ``max_schedule``.

    Attributes:
        scene: The planner's Scene at t = 0, built as the planner node builds it: its circles are the
            tables (unless the planner bakes them into its distance grid), then the observers away from any
            table (discs of ``person_radius``), then one slot per walking person (filled in at each replan);
            observer slot 0 is O*.
        tables: ``(C, 3)`` the scenario's own circles (x, y, r), for clearance and for telling seated people.
        static_mask: ``(C,)`` bool.
        walls: ``(S, 4)`` the scenario's wall segments, for clearance (``S`` = ``planner.max_segments``).
        wall_mask: ``(S,)`` bool.
        bodies: ``(O, 3)`` every observer's body (x, y, ``body_radius``), for clearance only.
        body_mask: ``(O,)`` bool.
        people_waypoints: ``(P, K, 3)`` rows (t, x, y), padded by repeating the last row.
        people_radius: ``(P,)`` body radius, m (for clearance).
        people_mask: ``(P,)`` bool.
        people_slot: ``(P,)`` int32 circle slot of each person.
        observer_schedule: ``(H, 2)`` O*'s (t s, heading rad) rows, padded by repeating the last row.
        has_schedule: ``()`` bool; without a schedule the heading stays ``scene.observers[0, 2]``.
        has_observer: ``()`` bool, whether there is an O*.
        max_time: ``()`` the run times out at this time, s.
        safety_radius: ``()`` radius of every person (observers and walkers) for the safety filter, m: the
            Python filter's ``max(0.3, people's radii)``.
        map_sdf: ``(H, W)`` the scenario's own map grid (``Scenario.grid``: signed distance, m), for clearance
            and the safety filter as the Python loop reads it; a 2 × 2 grid of :data:`NO_MAP` without a map.
        map_origin: ``(2,)`` world xy of the map grid's cell (0, 0) centre.
        map_resolution: ``()`` its cell size, m.
        route_field: ``(Hr, Wr)`` with ``planner.belief_budget``: the geodesic cost-to-go of G* at the cell
            centres of the scenario's :class:`~legibot_jax.geodesic.GeodesicField` (the planner node's), m,
            padded (edge values) to :attr:`RolloutConfig.route_cells`; with ``route_cells = None`` its own size,
            and :func:`stack` pads it to the batch's largest shape. Without a budget a 2 × 2 placeholder.
        route_origin: ``(2,)`` world xy of its cell (0, 0) centre.
        route_resolution: ``()`` its cell size, m.
        route_size: ``(2,)`` int32 its own ``(Wr, Hr)`` (before any padding).
        route_length: ``()`` :math:`V_{G^*}(S) - d_{arrive}` from the start S, m: the delivery's shortest route.
    """

    scene: Scene
    tables: jax.Array
    static_mask: jax.Array
    walls: jax.Array
    wall_mask: jax.Array
    bodies: jax.Array
    body_mask: jax.Array
    people_waypoints: jax.Array
    people_radius: jax.Array
    people_mask: jax.Array
    people_slot: jax.Array
    observer_schedule: jax.Array
    has_schedule: jax.Array
    has_observer: jax.Array
    max_time: jax.Array
    safety_radius: jax.Array
    map_sdf: jax.Array
    map_origin: jax.Array
    map_resolution: jax.Array
    route_field: jax.Array
    route_origin: jax.Array
    route_resolution: jax.Array
    route_size: jax.Array
    route_length: jax.Array


#: Distance every cell of the placeholder map grid reads in a scenario without a map, m (never the minimum).
NO_MAP = 1e6


class RolloutResult(NamedTuple):
    """One closed-loop rollout (leading batch axes under vmap).

    Attributes:
        trajectory: ``(steps+1, 4)`` rows ``[t, x, y, yaw]`` at the control rate, as run.json; rows past
            ``n_rows`` repeat the last one.
        n_rows: ``()`` int32 number of valid rows.
        arrived: ``()`` bool, the run ended within ``arrive_distance`` of G*.
        time: ``()`` time of the last row, s.
        min_clearance: ``()`` smallest clearance of the robot's disc to the obstacles (the scenario's circles,
            walls and map grid, and the walking people; seated observers aside), m: the quantity ``run.json``
            reports (:mod:`legibot_jax.obstacles`). ``inf`` without obstacles.
        collisions: ``()`` int32 control ticks at which the robot's disc overlaps an obstacle or a seated
            observer's body (``body_radius``): the Python loop's collision check.
        path_length: ``()`` m.
        replans: ``()`` int32 planner calls.
        failed_plans: ``()`` int32 plans not followed (NONFINITE_FALLBACK or a non-finite path).
        safety_interventions: ``()`` int32 control ticks at which the safety filter slowed or stopped the
            command (the Python loop's ``safety_interventions``).
        plans: With ``record_plans``: ``(N, w+1, 2)`` the plan of replan period n (made at tick n·R; zeros
            after the end), else ``(0, w+1, 2)``; ``N = ⌈(steps+1)/R⌉``.
        plan_starts: ``(N,)`` int32 its winning lane (``Plan.start``), -1 where no plan was made.
        plan_iterations: ``(N,)`` int32 its iterations (``Plan.iterations``).
        plan_expected: With ``record_plans``: ``(N, G, w+1, 2)`` its expected paths (``Plan.expected_paths``),
            else ``(0, G, w+1, 2)``.
        plan_status: ``(N,)`` int32 its :class:`~legibot_jax.types.Status` code.
        commands: With ``record_plans``: ``(steps+1, 4)`` rows ``[t, vx, vy, ω]``, the command the control tick
            starting at row k's time sent to the base (robot frame, after the safety filter, before the base's
            clamp), as ``RunResult.commands``; ``n_rows − 1`` valid rows. Else ``(0, 4)``.
    """

    trajectory: jax.Array
    n_rows: jax.Array
    arrived: jax.Array
    time: jax.Array
    min_clearance: jax.Array
    collisions: jax.Array
    path_length: jax.Array
    replans: jax.Array
    failed_plans: jax.Array
    safety_interventions: jax.Array
    plans: jax.Array
    plan_starts: jax.Array
    plan_iterations: jax.Array
    plan_expected: jax.Array
    plan_status: jax.Array
    commands: jax.Array


# ---- building inputs (host, validated) -----------------------------------------------------------

def default_max_time(scenario: Scenario) -> float:
    """The Python loop's timeout: 3 × the straight-line time to G* plus 20 s."""
    d = float(np.linalg.norm(scenario.target_goal.xy - scenario.robot.xy))
    return 3.0 * d / max(scenario.robot.max_speed, 0.05) + 20.0


def default_steps(scenarios, config: RolloutConfig) -> int:
    """Control ticks that cover every scenario's :func:`default_max_time` (the static ``steps``)."""
    scns = [scenarios] if isinstance(scenarios, Scenario) else list(scenarios)
    return int(max(math.ceil(default_max_time(s) * config.control_rate) + 1 for s in scns))


def _pad_rows(rows: np.ndarray, n: int, width: int, field: str) -> np.ndarray:
    rows = np.asarray(rows, np.float64).reshape(-1, width)
    if len(rows) > n:
        raise CapacityError(field, f"at most {n} rows (raise the rollout config's capacity)", len(rows))
    return np.concatenate([rows, np.repeat(rows[-1:], n - len(rows), axis=0)])


def _observer_rows(scenario: Scenario, cfg: PlannerConfig) -> np.ndarray:
    """The planner scene's observer rows at t = 0, as the planner node builds them
    (:func:`~legibot_jax.stack.nodes.watching_observers`: O*, and with ``planner.observers = "all"`` every
    other seated diner, with their own head heading and O*'s FOV).

    Raises:
        InputError: ``observers[i].heading_schedule`` for a watching diner other than O* with a head schedule (the
            rollout turns only O*'s head).
        CapacityError: ``observers``, more watching diners than ``planner.max_observers``.
    """
    obs = scenario.observers
    k = scenario.target_observer_index
    rows = watching_observers([*obs[k].xy, obs[k].heading, obs[k].fov], [o.xy for o in obs],
                              [o.heading for o in obs], scenario.circles, cfg)
    for i, o in enumerate(obs):
        if cfg.observers == "all" and i != k and len(o.heading_schedule) and seated(o.xy, scenario.circles):
            raise InputError(f"observers[{i}].heading_schedule", "none for a watching diner other than the target "
                             "observer (a rollout with planner.observers = \"all\" turns only O*'s head)",
                             np.asarray(o.heading_schedule).tolist())
    return rows


def rollout_scene(scenario: Scenario, config: RolloutConfig, *, max_time: float | None = None) -> RolloutScene:
    """The :class:`RolloutScene` of ``scenario`` for ``config`` (checked on the host, before any jit).

    Args:
        scenario: The scenario (robot start, goals, observers, obstacles, walking people, head schedule).
        config: Capacities and the person radius.
        max_time: Timeout, s (default :func:`default_max_time`).

    Raises:
        CapacityError: more people, waypoints, schedule rows or discs than the capacities hold.
        InputError: a scenario the planner cannot take (see :func:`~legibot_jax.scenario.make_scene`),
            kinematics or limits that differ from ``config.planner``'s, or a bad ``max_time``.
    """
    if not isinstance(scenario, Scenario):
        raise InputError("scenario", "a Scenario", type(scenario).__name__)
    cfg = config.planner
    for name in ("max_speed", "max_accel", "kinematics"):
        if getattr(scenario.robot, name) != getattr(cfg, name):
            raise InputError(f"robot.{name}", f"{getattr(cfg, name)!r} (the rollout config's planner.{name})",
                             getattr(scenario.robot, name))
    cfg = config.planner_config
    mt = default_max_time(scenario) if max_time is None else max_time
    if isinstance(mt, bool) or not isinstance(mt, (int, float)) or not (0 < mt < math.inf):
        raise InputError("max_time", "a positive finite number of seconds", mt)
    static = scenario.circles.reshape(-1, 3)
    k = scenario.target_observer_index
    obs = scenario.observers
    # observers the planner node does not take for seated diners (stack.nodes.seated)
    lone = [o.xy for o in obs if not seated(o.xy, static)]
    n_people = len(scenario.people)
    if n_people > config.max_people:
        raise CapacityError("people", f"at most {config.max_people} walking people (rollout max_people)", n_people)
    lone_discs = np.array([[*xy, config.person_radius] for xy in lone]).reshape(-1, 3)
    kw = {}
    if "static_circles" in inspect.signature(make_scene).parameters:  # tables baked into the grid, as the node does
        fixed, kw["static_circles"] = lone_discs, static
    else:
        fixed = np.concatenate([static, lone_discs])
    n_fixed = len(fixed)
    if n_fixed + config.max_people > cfg.max_circles:
        raise CapacityError("circles", f"observers away from tables + max_people ≤ {cfg.max_circles} (the rollout "
                            "config's circle_slots, capped by planner.max_circles)",
                            n_fixed + config.max_people)
    circles = np.concatenate([fixed, np.zeros((config.max_people, 3))])
    circles[n_fixed:, 2] = config.person_radius
    observers = None if k < 0 else _observer_rows(scenario, cfg)
    scene = make_scene(cfg, goals=np.array([g.xy for g in scenario.goals]), target=scenario.target_index,
                       observers=observers, target_observer=0 if k >= 0 else -1, circles=circles,
                       circle_vel=np.zeros((len(circles), 2)), segments=scenario.segments, grid=scenario.grid,
                       robot_xy=scenario.robot.xy, robot_yaw=scenario.robot.yaw, robot_vel=np.zeros(2),
                       robot_radius=scenario.robot.radius, arrive_distance=scenario.robot.arrive_distance,
                       origin_xy=scenario.robot.xy,
                       route=legible_route(scenario) if cfg.route == "legible" else None, **kw)
    scene = scene._replace(circle_mask=scene.circle_mask.at[n_fixed:].set(False))
    n_static_cap = max(config.planner.max_circles, len(static))
    tables = np.zeros((n_static_cap, 3))
    tables[: len(static)] = static
    static_mask = np.arange(n_static_cap) < len(static)
    P, K = config.max_people, config.max_waypoints
    wp = np.zeros((P, K, 3))
    wp[:, :, 0] = np.arange(K)  # padded people: never used (masked)
    rad = np.zeros(P)
    for i, person in enumerate(scenario.people):
        wp[i] = _pad_rows(person.waypoints, K, 3, f"people[{i}].waypoints")
        rad[i] = person.radius
    pmask = np.arange(P) < n_people
    slot = n_fixed + np.arange(P)
    if k >= 0 and len(obs[k].heading_schedule):
        sched, has_sched = _pad_rows(obs[k].heading_schedule, config.max_schedule, 2, "observers.heading_schedule"), True
    else:
        sched, has_sched = np.zeros((config.max_schedule, 2)), False
        sched[:, 0] = np.arange(config.max_schedule)
    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    bodies = np.zeros((cfg.max_observers, 3))
    bodies[:, 2] = config.body_radius
    bodies[: len(obs), :2] = np.array([o.xy for o in obs]).reshape(-1, 2)
    seg = np.asarray(scenario.segments, np.float64).reshape(-1, 4)
    if len(seg) > cfg.max_segments:
        raise CapacityError("segments", f"at most {cfg.max_segments} (planner.max_segments)", len(seg))
    walls = np.zeros((cfg.max_segments, 4))
    walls[: len(seg)] = seg
    if scenario.grid is not None:
        sdf, origin, res = scenario.grid
        map_sdf, map_origin, map_res = np.asarray(sdf), np.asarray(origin).reshape(2), float(res)
    else:
        map_sdf, map_origin, map_res = np.full((2, 2), NO_MAP), np.zeros(2), 1.0
    if cfg.budget is not None:  # the planner node's detour, on the same field (stack.nodes.PlannerNode.detour)
        field = geodesic_field(scenario)
        route = field.dist[scenario.target_index]
        own = route.shape
        if config.route_cells is not None:  # one shape for every scene: no recompiles (read within route_size)
            cap = config.route_cells
            if route.shape[0] > cap[0] or route.shape[1] > cap[1]:
                raise CapacityError("rollout.route_cells", f"a geodesic grid of at most {cap} cells (H, W) at "
                                    f"{field.resolution} m; raise rollout.route_cells", route.shape)
            route = np.pad(route, [(0, cap[0] - route.shape[0]), (0, cap[1] - route.shape[1])], mode="edge")
        route_kw = dict(route_field=f32(route), route_origin=f32(field.origin), route_resolution=f32(field.resolution),
                        route_size=jnp.asarray([own[1], own[0]], jnp.int32),
                        route_length=f32(field(np.asarray(scenario.robot.xy, float)[None])[0, scenario.target_index]
                                         - scenario.robot.arrive_distance))
    else:
        route_kw = dict(route_field=f32(np.zeros((2, 2))), route_origin=f32(np.zeros(2)), route_resolution=f32(1.0),
                        route_size=jnp.asarray([2, 2], jnp.int32), route_length=f32(1.0))
    return RolloutScene(scene=scene, tables=f32(tables), static_mask=jnp.asarray(static_mask), walls=f32(walls),
                        wall_mask=jnp.asarray(np.arange(cfg.max_segments) < len(seg)), bodies=f32(bodies),
                        body_mask=jnp.asarray(np.arange(cfg.max_observers) < len(obs)), people_waypoints=f32(wp),
                        people_radius=f32(rad), people_mask=jnp.asarray(pmask),
                        people_slot=jnp.asarray(slot, jnp.int32), observer_schedule=f32(sched),
                        has_schedule=jnp.asarray(has_sched), has_observer=jnp.asarray(k >= 0), max_time=f32(mt),
                        safety_radius=f32(max([PERSON_RADIUS] + [float(p.radius) for p in scenario.people])),
                        map_sdf=f32(map_sdf), map_origin=f32(map_origin), map_resolution=f32(map_res), **route_kw)


def ended_item(scene: RolloutScene, weights: Weights) -> tuple[RolloutScene, Weights]:
    """A filler for a batch's empty slots: ``scene`` with ``max_time = 0``, a run that ends at its first row.

    Its rollout records the start and ends before any replan, so a chunk of such runs (a vmapped
    ``while_loop`` that stops when every member has ended) runs no period at all, and one beside real runs
    only idles (masked). :func:`legibot_jax.batching.run_batches` takes it as ``pad``.
    """
    return scene._replace(max_time=jnp.zeros_like(scene.max_time)), weights


def pad_scenes(scenes: list) -> list:
    """RolloutScenes whose ``route_field`` grids are padded (edge values) to the largest among them, so that
    they stack; ``route_size`` keeps each grid's own size, and no read goes past it."""
    shapes = [np.shape(s.route_field) for s in scenes]
    hw = tuple(max(sh[k] for sh in shapes) for k in (0, 1))
    return [s if np.shape(s.route_field) == hw else
            s._replace(route_field=np.pad(np.asarray(s.route_field),
                                          [(0, hw[0] - np.shape(s.route_field)[0]),
                                           (0, hw[1] - np.shape(s.route_field)[1])], mode="edge"))
            for s in scenes]


def stack(trees):
    """Stack pytrees (RolloutScenes, Weights) along a new leading batch axis (host numpy); RolloutScenes are
    padded first (:func:`pad_scenes`)."""
    trees = list(trees)
    if trees and all(isinstance(t, RolloutScene) for t in trees):
        trees = pad_scenes(trees)
    return jax.tree_util.tree_map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *trees)


# ---- the world at time t (traced) ---------------------------------------------------------------

def _person_state(wp: jax.Array, t: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Position ``(2,)`` and velocity ``(2,)`` of a piecewise-linear walker ``wp (K, 3)`` at ``t``."""
    ts = wp[:, 0]
    xy = jnp.stack([jnp.interp(t, ts, wp[:, 1]), jnp.interp(t, ts, wp[:, 2])])
    k = jnp.clip(jnp.searchsorted(ts, t, side="right") - 1, 0, wp.shape[0] - 2)
    dt = ts[k + 1] - ts[k]
    vel = (wp[k + 1, 1:] - wp[k, 1:]) / jnp.where(dt > 0, dt, 1.0)
    moving = (t >= ts[0]) & (t < ts[-1]) & (dt > 0)
    return xy, jnp.where(moving, vel, 0.0)


def observer_heading(rs: RolloutScene, t: jax.Array) -> jax.Array:
    """O*'s head heading at ``t``: the schedule interpolated on the unit circle, held at the ends."""
    sch = rs.observer_schedule
    h = jnp.arctan2(jnp.interp(t, sch[:, 0], jnp.sin(sch[:, 1])), jnp.interp(t, sch[:, 0], jnp.cos(sch[:, 1])))
    return jnp.where(rs.has_schedule, h, rs.scene.observers[0, 2])


def _people_at(rs: RolloutScene, t):
    return jax.vmap(_person_state, in_axes=(0, None))(rs.people_waypoints, t)


def _map(rs: RolloutScene) -> tuple:
    return rs.map_sdf, rs.map_origin, rs.map_resolution


def clearance(rs: RolloutScene, xy: jax.Array, t: jax.Array, *, observers: bool = False) -> jax.Array:
    r"""Clearance of the robot's disc at ``xy`` to the scenario's obstacles at ``t``, m (:mod:`legibot_jax.obstacles`).

    .. math:: c(q, t) = \min\big(\min_i \lVert q - c_i\rVert - r_i,\ \min_j d(q, s_j),\ \mathrm{sdf}(q),\
              \min_p \lVert q - x_p(t)\rVert - r_p\big) - r_{robot}

    over the scenario's circles, walls and map grid and the walking people at ``t`` (``inf`` without
    obstacles): :func:`legibot_jax.stack.loop.clearance_at`, the run's ``min_clearance``. With
    ``observers=True`` the seated observers count too, as bodies of ``body_radius``: the loop's collision
    check (``clearance_at(..., observers=True)``).

    Args:
        rs: The rollout's scene.
        xy: ``(2,)`` robot position, m.
        t: ``()`` time, s.
        observers: Include the observers' bodies.

    Returns:
        ``()`` clearance, m.
    """
    pxy, _ = _people_at(rs, t)
    parts = [rs.tables, jnp.concatenate([pxy, rs.people_radius[:, None]], axis=1)]
    masks = [rs.static_mask, rs.people_mask]
    if observers:
        parts.insert(1, rs.bodies)
        masks.insert(1, rs.body_mask)
    circles = jnp.concatenate(parts)
    obstacles = Obstacles(circles, jnp.zeros_like(circles[:, :2]), rs.walls, _map(rs), jnp.concatenate(masks),
                          rs.wall_mask)
    return disc_clearance(xy, jnp.zeros(()), obstacles, rs.scene.robot_radius, jnp)  # the package's one clearance


def safety_obstacles(rs: RolloutScene, t) -> Obstacles:
    """What the Python loop's safety filter checks at ``t``, at fixed capacity (masked).

    The scenario's circles, every observer's body and every walking person at its place at ``t``, all
    people as discs of ``rs.safety_radius`` held where they stand (the filter's default), the walls and
    the map grid.
    """
    pxy, _ = _people_at(rs, t)
    r = rs.safety_radius
    bodies = rs.bodies.at[:, 2].set(r)
    people = jnp.concatenate([pxy, jnp.broadcast_to(r, pxy.shape[:1])[:, None]], axis=1)
    circles = jnp.concatenate([rs.tables, bodies, people])
    mask = jnp.concatenate([rs.static_mask, rs.body_mask, rs.people_mask])
    return Obstacles(circles, jnp.zeros_like(circles[:, :2]), rs.walls, _map(rs), mask, rs.wall_mask)


def planner_scene(rs: RolloutScene, t, xy, yaw, vel_world) -> Scene:
    """The Scene the planner node builds at ``t``: people at their place and velocity, O*'s heading then."""
    sc = rs.scene
    pxy, pvel = _people_at(rs, t)
    d = jnp.linalg.norm(pxy[:, None, :] - rs.tables[None, :, :2], axis=-1)
    near = jnp.any((d < SEATED_DISTANCE) & rs.static_mask[None], axis=1)  # a person at a table: its diner
    circles = sc.circles.at[rs.people_slot, :2].set(pxy)
    cvel = sc.circle_vel.at[rs.people_slot].set(pvel)
    cmask = sc.circle_mask.at[rs.people_slot].set(rs.people_mask & ~near)
    observers = sc.observers.at[0, 2].set(observer_heading(rs, t))
    return sc._replace(circles=circles, circle_vel=cvel, circle_mask=cmask, observers=observers,
                       robot_xy=xy, robot_yaw=yaw, robot_vel=vel_world)


# ---- the loop (traced) ---------------------------------------------------------------------------

class _Carry(NamedTuple):
    k: jax.Array          # index of the next row to record (= control ticks run)
    xy: jax.Array
    yaw: jax.Array
    base_cmd: jax.Array   # (3,) the base's last clamped command
    ctrl_prev: jax.Array  # (3,) the controller's last command
    path: jax.Array       # the last valid plan (followed, and the warm start)
    expected: jax.Array
    lanes: jax.Array      # (n_starts, w+1, 2) the last valid plan's lane paths (Plan.candidates), per-lane warm starts
    lane: jax.Array       # () int32 its winning lane (Plan.start)
    plan_k: jax.Array     # the tick of the last valid plan (elapsed times are tick differences × dt, exact)
    has_plan: jax.Array
    done: jax.Array
    arrived: jax.Array
    min_clear: jax.Array
    collisions: jax.Array
    replans: jax.Array
    failed: jax.Array
    interventions: jax.Array
    traj: jax.Array
    plans: jax.Array
    plan_starts: jax.Array
    plan_iterations: jax.Array
    plan_expected: jax.Array
    plan_status: jax.Array
    commands: jax.Array
    driven: jax.Array     # () distance driven since the start, sampled at every replan (planner.belief_budget)
    last_xy: jax.Array    # (2,) where the robot was at the last replan


def _vel_world(yaw, cmd):
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    return jnp.stack([c * cmd[0] - s * cmd[1], s * cmd[0] + c * cmd[1]])


def _tied(carry, weights: Weights, scene) -> "_Carry":
    r"""``carry``, every leaf made to depend on the weights and the scene, with its value unchanged.

    A float leaf is multiplied by exactly 1 (:math:`1 + 0 \cdot \tanh(\sum w)`), an integer one gets
    0 × the target index, a boolean one is and-ed with a true test of it. The values (signed zeros and
    infinities included) are the same bits, but under ``jax.jvp`` and ``vmap`` every carry of the rollout's
    ``while_loop`` then starts with a tangent and a batch axis. Without that, the loop's differentiation and
    batching rules trace the whole period again (and the planner's loops inside it) until they find which
    carries the weights and the scene reach; with it they trace it once (the trace of the forward-mode
    objective of ``benchmarks/bench_gradients.py`` through the iterations went from 41 s to 26 s).
    """
    f32 = jnp.float32
    one = 1.0 + 0.0 * jnp.tanh(sum(jnp.sum(jnp.asarray(x, f32)) for x in weights) + jnp.sum(scene.robot_xy))
    zero = 0 * jnp.asarray(scene.target, jnp.int32)

    def tie(x):
        if jnp.issubdtype(x.dtype, jnp.floating):
            return x * one.astype(x.dtype)
        if x.dtype == jnp.bool_:
            return x & (zero == 0)
        return x + zero.astype(x.dtype)

    return jax.tree_util.tree_map(tie, carry)


def _run(rs: RolloutScene, weights: Weights, config: RolloutConfig, steps: int) -> RolloutResult:
    pc = config.planner_config
    dt_c = config.control_dt
    R = config.replan_every
    limits = config.limits
    sc = rs.scene
    goal = sc.goals[sc.target]
    t1 = pc.horizon + 1
    f32 = jnp.float32

    def record(c: _Carry) -> _Carry:
        """Record row k (unless the run has ended) and end the run on arrival or timeout."""
        live = ~c.done
        t = c.k.astype(f32) * f32(dt_c)
        row = jnp.stack([t, c.xy[0], c.xy[1], c.yaw])
        traj = jax.lax.dynamic_update_slice(c.traj, jnp.where(live, row, c.traj[jnp.minimum(c.k, steps)])[None],
                                            (jnp.minimum(c.k, steps), 0))
        cl = clearance(rs, c.xy, t)
        hit = clearance(rs, c.xy, t, observers=True) < 0  # the loop's collision check
        arrived = jnp.linalg.norm(c.xy - goal) <= sc.arrive_distance
        end = arrived | (t >= rs.max_time) | (c.k >= steps)
        return c._replace(traj=traj, min_clear=jnp.where(live, jnp.minimum(c.min_clear, cl), c.min_clear),
                          collisions=c.collisions + (live & hit).astype(jnp.int32),
                          arrived=c.arrived | (live & arrived), done=c.done | end)

    def replan(c: _Carry) -> _Carry:
        live = ~c.done
        t = c.k.astype(f32) * f32(dt_c)
        scene = planner_scene(rs, t, c.xy, c.yaw, _vel_world(c.yaw, c.base_cmd))
        if pc.budget is not None:  # the delivery's detour so far, as the planner node tracks it
            d2 = jnp.sum((c.xy - c.last_xy) ** 2)
            driven = c.driven + jnp.where(live & (d2 > 0), jnp.sqrt(jnp.where(d2 > 0, d2, 1.0)), 0.0)
            left = field_at(rs.route_field[None], rs.route_origin, rs.route_resolution, c.xy[None], rs.route_size,
                            xp=jnp)[0, 0] - sc.arrive_distance
            scene = scene._replace(detour=delivery_detour(driven, left, rs.route_length, xp=jnp))
            c = c._replace(driven=driven, last_xy=jnp.where(live, c.xy, c.last_xy))
        elapsed = jnp.where(c.has_plan, (c.k - c.plan_k).astype(f32) * f32(dt_c), 0.0)
        if _PER_LANE_WARM:  # the planner warm-starts every lane from its own last result (as LegibilityPlanner.plan)
            plan = plan_step(scene, weights, c.path, c.expected, c.has_plan, elapsed, c.lanes, c.lane, active=live,
                             config=pc)
            lanes, lane = plan.candidates, plan.start
        else:
            plan = plan_step(scene, weights, c.path, c.expected, c.has_plan, elapsed, active=live, config=pc)
            lanes, lane = c.lanes, c.lane
        ok = live & (plan.status != Status.NONFINITE_FALLBACK) & jnp.all(jnp.isfinite(plan.path))
        if config.record_plans:
            n = jnp.minimum(c.k // R, c.plans.shape[0] - 1)
            keep = lambda a, new: a.at[n].set(jnp.where(live, new, a[n]))  # noqa: E731
            c = c._replace(plans=keep(c.plans, plan.path), plan_starts=keep(c.plan_starts, plan.start),
                           plan_iterations=keep(c.plan_iterations, plan.iterations),
                           plan_expected=keep(c.plan_expected, plan.expected_paths),
                           plan_status=keep(c.plan_status, plan.status.astype(jnp.int32)))
        return c._replace(path=jnp.where(ok, plan.path, c.path), expected=jnp.where(ok, plan.expected_paths, c.expected),
                          lanes=jnp.where(ok, lanes, c.lanes), lane=jnp.where(ok, lane, c.lane),
                          plan_k=jnp.where(ok, c.k, c.plan_k), has_plan=c.has_plan | ok,
                          replans=c.replans + live.astype(jnp.int32),
                          failed=c.failed + (live & ~ok).astype(jnp.int32))

    def control(c: _Carry) -> _Carry:
        """One control tick: command from the plan, the safety filter, the base's clamp, exact integration."""
        live = ~c.done
        t = c.k.astype(f32) * f32(dt_c)
        tau = (c.k - c.plan_k).astype(f32) * f32(dt_c)
        cmd = follow(c.path, pc.dt, tau, c.xy, c.yaw, c.ctrl_prev, dt_c, limits, config.k_pos, config.k_yaw,
                     config.lead, config.face_motion_speed, xp=jnp)
        cmd = jnp.where(c.has_plan & (tau <= config.hold_time), cmd, 0.0)
        intervened = jnp.asarray(False)
        if config.safety:
            cmd, scale, _ = safe_command(c.xy, c.yaw, cmd, c.ctrl_prev, safety_obstacles(rs, t), sc.robot_radius,
                                         limits, dt_c, margin=config.safety_margin, scales=config.safety_scales,
                                         active=live, xp=jnp)
            intervened = scale != 1.0
        base_cmd = clamp_twist(cmd, c.base_cmd, dt_c, limits, xp=jnp)
        xy, yaw = integrate_twist(c.xy, c.yaw, base_cmd, dt_c, xp=jnp)
        keep = lambda new, old: jnp.where(live, new, old)  # noqa: E731
        if config.record_plans:
            i = jnp.minimum(c.k, steps)
            row = jnp.concatenate([t[None], cmd])
            c = c._replace(commands=jax.lax.dynamic_update_slice(c.commands, keep(row, c.commands[i])[None], (i, 0)))
        return c._replace(k=c.k + live.astype(jnp.int32), xy=keep(xy, c.xy), yaw=keep(yaw, c.yaw),
                          base_cmd=keep(base_cmd, c.base_cmd), ctrl_prev=keep(cmd, c.ctrl_prev),
                          interventions=c.interventions + (live & intervened).astype(jnp.int32))

    def tick(_, c: _Carry) -> _Carry:
        return record(control(c))

    def period(c: _Carry) -> _Carry:
        # A replan, then R control ticks, each recording the pose it ends at (the first row is recorded
        # before the loop): the program (its trace, jvp and compile) holds one tick, not R copies of it.
        return jax.lax.fori_loop(0, R, tick, replan(c))

    xy0 = sc.robot_xy.astype(f32)
    n_plans = -(-(steps + 1) // R) if config.record_plans else 0
    c0 = _Carry(k=jnp.int32(0), xy=xy0, yaw=sc.robot_yaw.astype(f32), base_cmd=jnp.zeros(3, f32),
                ctrl_prev=jnp.zeros(3, f32), path=jnp.zeros((t1, 2), f32),
                expected=jnp.zeros((pc.max_goals, t1, 2), f32), lanes=jnp.zeros((pc.n_starts, t1, 2), f32),
                lane=jnp.int32(0), plan_k=jnp.int32(0), has_plan=jnp.asarray(False),
                done=jnp.asarray(False), arrived=jnp.asarray(False), min_clear=f32(jnp.inf),
                collisions=jnp.int32(0), replans=jnp.int32(0), failed=jnp.int32(0),
                interventions=jnp.int32(0), traj=jnp.zeros((steps + 1, 4), f32),
                plans=jnp.zeros((n_plans, t1, 2), f32), plan_starts=jnp.full((n_plans,), -1, jnp.int32),
                plan_iterations=jnp.zeros((n_plans,), jnp.int32),
                plan_expected=jnp.zeros((n_plans, pc.max_goals, t1, 2), f32),
                plan_status=jnp.zeros((n_plans,), jnp.int32),
                commands=jnp.zeros((steps + 1 if config.record_plans else 0, 4), f32),
                driven=f32(0.0), last_xy=xy0)
    c = jax.lax.while_loop(lambda c: ~c.done, period, record(_tied(c0, weights, sc)))
    n = jnp.minimum(c.k, steps) + 1
    idx = jnp.arange(steps + 1)
    traj = jnp.where((idx < n)[:, None], c.traj, c.traj[n - 1])
    step_len = jnp.sqrt(jnp.sum(jnp.diff(traj[:, 1:3], axis=0) ** 2, axis=-1) + 1e-18) - 1e-9
    length = jnp.sum(jnp.where(idx[1:] < n, step_len, 0.0))
    # a scene without a map reads the placeholder grid's NO_MAP: the run's clearance is inf then, as run.json's
    min_clear = jnp.where(c.min_clear >= 0.5 * NO_MAP, jnp.inf, c.min_clear)
    return RolloutResult(trajectory=traj, n_rows=n.astype(jnp.int32), arrived=c.arrived, time=traj[n - 1, 0],
                         min_clearance=min_clear, collisions=c.collisions, path_length=length,
                         replans=c.replans, failed_plans=c.failed, safety_interventions=c.interventions,
                         plans=c.plans, plan_starts=c.plan_starts, plan_iterations=c.plan_iterations,
                         plan_expected=c.plan_expected, plan_status=c.plan_status, commands=c.commands)


# ---- the simulated observer in JAX (differentiable) ----------------------------------------------

def legibility(rs: RolloutScene, result: RolloutResult, beta: float = 1.0, margin: float = 0.1
               ) -> tuple[jax.Array, jax.Array]:
    r"""(L_hard, L_soft) of a rollout under the FOV-gated Bayesian observer (Eq. 11), traceable.

    The same model as :func:`legibot_jax.evaluation.legibility_score` (uniform prior):

    .. math::
        P_t(G) \propto e^{-\beta (C(\xi_{S\to Q}) + V_G(Q) - V_G(S))},\quad
        L = \frac{\sum_k c_k / k}{\sum_k 1/k},\ c_k = P_{\tau(t_k)}(G^*)\ \text{(soft)}

    with :math:`\tau(t)` the last sample ≤ t at which the robot was inside O*'s field of view and
    :math:`t_k` the ends of the partials (25, 50, 75 % of the run). L_soft is differentiable in the
    trajectory (the partial ends and the gating are piecewise constant).

    Args:
        rs: The rollout's scene (O* must exist: ``has_observer``).
        result: A :class:`RolloutResult` (one rollout; vmap for a batch).
        beta: Rationality β, 1/m.
        margin: Hard correctness margin over the runner-up.

    Returns:
        ``()`` L_hard and ``()`` L_soft.
    """
    sc = rs.scene
    traj = result.trajectory
    n = result.n_rows
    idx = jnp.arange(traj.shape[0])
    xy = traj[:, 1:3]
    steps = jnp.sqrt(jnp.sum(jnp.diff(xy, axis=0) ** 2, -1) + 1e-18) - 1e-9
    path = jnp.concatenate([jnp.zeros(1), jnp.cumsum(steps)])
    v = jnp.sqrt(jnp.sum((xy[:, None, :] - sc.goals[None]) ** 2, -1) + 1e-18)
    logits = -beta * (path[:, None] + v - v[:1])
    logits = jnp.where(sc.goal_mask[None], logits, -jnp.inf)
    post = jax.nn.softmax(logits, axis=-1)
    prior = jnp.where(sc.goal_mask, 1.0, 0.0) / jnp.sum(sc.goal_mask)
    o = sc.observers[0]
    d = xy - o[:2]
    bearing = jnp.arctan2(d[:, 1], d[:, 0] + jnp.where(jnp.abs(d[:, 0]) + jnp.abs(d[:, 1]) > 0, 0.0, 1.0))
    heading = jax.vmap(lambda t: observer_heading(rs, t))(traj[:, 0])
    dev = jnp.abs(wrap_angle(bearing - heading))
    at_eye = jnp.sum(d * d, -1) < 1e-18
    vis = ((dev <= 0.5 * o[3] + 1e-6) | at_eye) & (idx < n)
    last = jax.lax.cummax(jnp.where(vis, idx, -1))
    t = traj[:, 0]
    t0, t_end = t[0], t[n - 1]
    ends = t0 + jnp.asarray(_PARTIALS) * (t_end - t0)
    k_end = jnp.sum((t[None, :] <= ends[:, None] + 1e-5) & (idx[None] < n), axis=1) - 1
    j = last[k_end]
    beliefs = jnp.where((j >= 0)[:, None], post[jnp.maximum(j, 0)], prior[None])
    target = sc.target
    p_t = beliefs[:, target]
    others = jnp.where(jnp.arange(beliefs.shape[1])[None] == target, -jnp.inf, jnp.where(sc.goal_mask[None], beliefs, -jnp.inf))
    runner = jnp.maximum(jnp.max(others, axis=1), 0.0)
    w = jnp.asarray(_EQ11 / _EQ11.sum(), jnp.float32)
    hard = jnp.dot(w, ((p_t - runner) >= margin - 1e-6).astype(jnp.float32))
    return hard, jnp.dot(w, p_t)


# ---- compiled entry points -----------------------------------------------------------------------

def _check_steps(steps) -> int:
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise InputError("steps", "a positive number of control ticks", steps)
    return int(steps)


#: Rollouts vmapped together inside a batch (:func:`rollout_fn`): larger batches run as a ``lax.map`` over chunks.
ROLLOUT_CHUNK = 8


@lru_cache(maxsize=16)
def rollout_fn(config: RolloutConfig, steps: int, batched: bool = False, devices: tuple = (),
               chunk: int | None = ROLLOUT_CHUNK):
    """The jitted ``(rollout_scene, weights) -> RolloutResult``, compiled once per (config, steps).

    With ``batched`` both arguments carry a leading batch axis (``vmap``); with more than one device
    the batch is split with the sweep's ``shard_map`` (:func:`legibot_jax.batching.shard_batch`). Each
    device's batch runs in chunks of ``chunk`` vmapped rollouts (``lax.map(..., batch_size=chunk)``; None:
    one vmap over the whole batch): a vmapped loop runs until its slowest rollout has ended, so a chunk's
    finished rollouts idle for less time, and its arrays stay in cache (on the 2-core CPU, batch 64 runs at
    batch 8's rate instead of about 20 % below it).
    """
    steps = _check_steps(steps)
    if chunk is not None and (isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1):
        raise InputError("chunk", "None or a positive number of rollouts", chunk)
    f = lambda rs, w: _run(rs, w, config, steps)  # noqa: E731
    if not batched:
        return xla.jit(f)
    vf = jax.vmap(f)

    def chunked(rs, w):
        b = jax.tree_util.tree_leaves(w)[0].shape[0]
        if chunk is None or b <= chunk or b % chunk:
            return vf(rs, w)
        n = b // chunk
        split = lambda a: a.reshape((n, chunk) + a.shape[1:])  # noqa: E731  (explicit: some leaves are empty)
        out = jax.lax.map(lambda a: vf(*a), jax.tree_util.tree_map(split, (rs, w)))
        return jax.tree_util.tree_map(lambda a: a.reshape((b,) + a.shape[2:]), out)

    return shard_batch(chunked, devices)


def rollout(scene, weights: Weights, config: RolloutConfig, steps: int | None = None) -> RolloutResult:
    """Run one closed-loop rollout (see the module docstring); jitted once per ``(config, steps)``.

    Args:
        scene: A :class:`RolloutScene` (or a :class:`~legibot_jax.scenario.Scenario`, converted with
            :func:`rollout_scene`).
        weights: Weights (dynamic: a new λ never recompiles).
        config: Static rollout settings.
        steps: Control-tick bound (static; default :func:`default_steps` of a Scenario, else the scene's
            ``max_time``).

    Returns:
        RolloutResult (device arrays).
    """
    if isinstance(scene, Scenario):
        if steps is None:
            steps = default_steps(scene, config)
        scene = rollout_scene(scene, config)
    if not isinstance(scene, RolloutScene):
        raise InputError("scene", "a RolloutScene or a Scenario", type(scene).__name__)
    if steps is None:
        steps = int(math.ceil(float(scene.max_time) * config.control_rate) + 1)
    return rollout_fn(config, _check_steps(steps))(scene, weights)


def rollout_batch(scenes: RolloutScene, weights: Weights, config: RolloutConfig, steps: int,
                  devices=None) -> RolloutResult:
    """Rollouts of a batch: every leaf of ``scenes`` and ``weights`` has a leading axis B (see :func:`stack`).

    With several devices (``devices`` as in :func:`legibot_jax.sweep.resolve_devices`), B must be a
    multiple of their number; the batch is sharded across them.
    """
    devs = resolve_devices(devices)
    return rollout_fn(config, _check_steps(steps), True, tuple(devs) if len(devs) > 1 else ())(scenes, weights)


def trajectory(result: RolloutResult, index=None) -> np.ndarray:
    """The valid ``(n_rows, 4)`` rows of one rollout as host numpy (``index`` into a batch)."""
    r = jax.tree_util.tree_map(np.asarray, jax.device_get(result))
    if index is not None:
        r = jax.tree_util.tree_map(lambda a: a[index], r)
    return np.asarray(r.trajectory[: int(r.n_rows)], np.float64)


# ---- the closed-loop objective and its gradient (forward mode) -----------------------------------

#: The weights :func:`objective` varies by default.
OBJECTIVE_AXES = ("lambda_sim", "lambda_fov")


def axis_indices(axes) -> jax.Array:
    """``(A,)`` int32 field indices in :class:`~legibot_jax.types.Weights` of the weight names ``axes``.

    Raises:
        InputError: ``axes``, empty, repeated, or a name that is not a registered weight.
    """
    axes = tuple(axes)
    if not axes or len(set(axes)) != len(axes) or any(a not in Weights._fields for a in axes):
        raise InputError("axes", f"distinct registered weights ({', '.join(Weights._fields)})", list(axes))
    return jnp.asarray([Weights._fields.index(a) for a in axes], jnp.int32)


def _set_weights(weights: Weights, theta: jax.Array, idx: jax.Array, n: int) -> Weights:
    """``weights`` (leading axis n) with field ``idx[a]`` set to ``theta[a]``; ``idx`` may be traced, so one
    compiled program serves every choice of axes."""
    vals = []
    for k, name in enumerate(Weights._fields):
        v = jnp.broadcast_to(jnp.asarray(getattr(weights, name), theta.dtype), (n,))
        for a in range(theta.shape[0]):
            v = jnp.where(idx[a] == k, theta[a], v)
        vals.append(v)
    return weights._replace(**dict(zip(Weights._fields, vals)))


def objective(theta: jax.Array, scenes: RolloutScene, weights: Weights, base_detour: jax.Array, *,
              config: RolloutConfig, steps: int, mu: float, beta: float = 1.0, axes=OBJECTIVE_AXES):
    r"""Closed-loop objective of two weights (default λ_sim, λ_fov) over a batch of scenes: mean soft legibility
    minus μ·overhead.

    .. math:: J(\lambda) = \frac{1}{S} \sum_s \Big( L^{soft}_s(\lambda) - \mu\,
        \Big(\frac{\ell_s(\lambda) / p_s(\lambda)}{\ell^{base}_s / p^{base}_s} - 1\Big) \Big)

    with :math:`\ell` the executed path length and :math:`p` the progress toward G* (the sweep's detour
    overhead, against the closed-loop baseline's detour ``base_detour``).

    Args:
        theta: ``(A,)`` the values of ``axes``.
        scenes: RolloutScenes with a leading axis S.
        weights: Weights with a leading axis S (their ``axes`` fields are replaced by ``theta``).
        base_detour: ``(S,)`` the baseline runs' length / progress.
        config, steps: As :func:`rollout`; mu: the overhead's weight; beta: the observer's β, 1/m.
        axes: Names of the :class:`~legibot_jax.types.Weights` fields ``theta`` sets (any registered weights), or
            their :func:`axis_indices` (an array: may be traced).

    Returns:
        ``(J, aux)`` with aux ``{"L_soft", "L_hard", "overhead", "arrived", "collisions"}``, each ``(S,)``.
    """
    n = base_detour.shape[0]
    idx = axes if isinstance(axes, jax.Array) else axis_indices(axes)
    w = _set_weights(weights, theta, idx, n)
    res = jax.vmap(lambda rs, ww: _run(rs, ww, config, steps))(scenes, w)
    hard, soft = jax.vmap(lambda rs, r: legibility(rs, r, beta))(scenes, res)
    goal = jax.vmap(lambda sc: sc.goals[sc.target])(scenes.scene)
    start = res.trajectory[:, 0, 1:3]
    end = jnp.take_along_axis(res.trajectory, (res.n_rows - 1)[:, None, None], axis=1)[:, 0, 1:3]
    dist = lambda a: jnp.sqrt(jnp.sum((a - goal) ** 2, -1) + 1e-18)  # noqa: E731
    prog = dist(start) - dist(end)
    overhead = res.path_length / jnp.maximum(prog, 1e-3) / base_detour - 1.0
    J = jnp.mean(soft - mu * overhead)
    return J, {"L_soft": soft, "L_hard": hard, "overhead": overhead, "arrived": res.arrived,
               "collisions": res.collisions}


@lru_cache(maxsize=8)
def _objective_grad(config: RolloutConfig, steps: int, mu: float, beta: float):
    def f(theta, idx, scenes, weights, base_detour):
        J, aux = objective(theta, scenes, weights, base_detour, config=config, steps=steps, mu=mu, beta=beta,
                           axes=idx)
        return J, (J, aux)

    def vg(theta, idx, scenes, weights, base_detour):
        g, (J, aux) = jax.jacfwd(f, has_aux=True)(theta, idx, scenes, weights, base_detour)
        return J, g, aux

    return xla.jit(vg)


def objective_grad_fn(config: RolloutConfig, steps: int, mu: float, beta: float = 1.0, axes=OBJECTIVE_AXES):
    """Jitted ``(theta, scenes, weights, base_detour) -> (J, dJ/dθ (A,), aux)`` of :func:`objective` over the weights
    ``axes`` (any registered weights), by forward mode (``jax.jacfwd``).

    The planner's optimiser is a ``while_loop``, which only forward-mode differentiation goes through;
    with two parameters, ``jacfwd`` costs about two more rollouts and no stored intermediate states. The axes
    are a traced argument: one compiled program per ``(config, steps, mu, beta)`` serves every pair.

    Raises:
        InputError: ``axes`` (:func:`axis_indices`).
    """
    _check_steps(steps)
    idx = axis_indices(axes)
    core = _objective_grad(config, steps, mu, beta)
    return lambda theta, scenes, weights, base_detour: core(theta, idx, scenes, weights, base_detour)
