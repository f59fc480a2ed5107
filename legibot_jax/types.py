"""The planner's pytrees: Scene (dynamic, fixed capacity), Weights (dynamic), PlannerConfig (static), Plan."""

from __future__ import annotations

import dataclasses
import enum
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from legibot_jax import registry
from legibot_jax.errors import InputError


class Status(enum.IntEnum):
    """Outcome of a planner call, returned as an int32 array leaf inside jit."""

    CONVERGED = 0  #: the update norm fell below ``PlannerConfig.tol``
    MAX_ITERATIONS = 1  #: the iteration cap was reached first (the plan is still usable)
    NONFINITE_FALLBACK = 2  #: the optimiser produced a non-finite value; the initial path is returned
    #: the robot had stalled and the legible plan stood still: the plan is the expected path to G*
    #: (:func:`legibot_jax.optimize.stall_exit`; usable, followed like any plan)
    STALL_EXIT = 3

    @property
    def label(self) -> str:
        """The name the JSON outputs use: ``"converged"``, ``"max_iterations"``, ``"nonfinite_fallback"``,
        ``"stall_exit"``."""
        return self.name.lower()


class Scene(NamedTuple):
    """Everything the planner sees, padded to static capacities, with masks.

    Shapes use ``G, O, C`` for the goal, observer and circle capacities of
    :class:`PlannerConfig`, and ``(H, W)`` for its grid shape. Static obstacles (walls, tables, the
    map) live in the distance grid, baked once per static part by
    :func:`legibot_jax.scenario.make_scene`; the circles are the moving people.
    All lengths are metres, angles radians, world frame.

    Attributes:
        goals: ``(G, 2)`` goal positions.
        goal_mask: ``(G,)`` bool, which goal slots are real.
        target: ``()`` int32 index of the true goal G*.
        observers: ``(O, 4)`` rows (x, y, heading, fov).
        observer_mask: ``(O,)`` bool.
        target_observer: ``()`` int32 index of O*, or -1 to use the observer nearest G*.
        circles: ``(C, 3)`` rows (x, y, r) at time 0: moving people (and any circle handled exactly).
        circle_vel: ``(C, 2)`` constant velocity of each circle (moving people), m/s.
        circle_mask: ``(C,)`` bool.
        grid_sdf: ``(H, W)`` signed distance to the nearest static obstacle, m; row i is y, column j is x.
        grid_origin: ``(2,)`` world xy of cell (0, 0)'s centre.
        grid_resolution: ``()`` cell size, m.
        grid_enabled: ``()`` bool.
        robot_xy: ``(2,)`` robot position.
        robot_yaw: ``()`` robot yaw.
        robot_vel: ``(2,)`` robot velocity in the world frame, m/s.
        robot_radius: ``()`` m.
        arrive_distance: ``()`` m; arrival is ``d(q, G*) ≤ arrive_distance``.
        origin_xy: ``(2,)`` where the robot was when the current delivery began (its target was set):
            the observer judges intent from there (C_Sim's confidence gate).
        detour: ``()`` how far the current delivery is over its shortest route, as a fraction:
            (distance driven since ``origin_xy`` + geodesic distance still to go to G*) / geodesic distance
            from ``origin_xy`` − 1 (the planner node and the JAX rollout track it; 0 where nobody does). The
            belief form's budget (``PlannerConfig.belief_budget``) reads it.
        route: ``(ROUTE_VERTICES, 2)`` the delivery's legible route, m (:func:`legibot_jax.route.legible_route`;
            ``PlannerConfig.route = "legible"``): the polyline C_route tracks at the preferred speed.
        route_on: ``()`` bool, whether ``route`` holds a route (False: C_route is 0).
    """

    goals: jax.Array
    goal_mask: jax.Array
    target: jax.Array
    observers: jax.Array
    observer_mask: jax.Array
    target_observer: jax.Array
    circles: jax.Array
    circle_vel: jax.Array
    circle_mask: jax.Array
    grid_sdf: jax.Array
    grid_origin: jax.Array
    grid_resolution: jax.Array
    grid_enabled: jax.Array
    robot_xy: jax.Array
    robot_yaw: jax.Array
    robot_vel: jax.Array
    robot_radius: jax.Array
    arrive_distance: jax.Array
    origin_xy: jax.Array
    detour: jax.Array
    route: jax.Array
    route_on: jax.Array


class _FieldsDescriptor:
    """``Weights._fields`` on the class and on instances: the registered weight names, in order."""

    def __get__(self, obj, cls=None) -> tuple[str, ...]:
        return obj._names if obj is not None else registry.weight_names()


@jax.tree_util.register_pytree_with_keys_class
class Weights:
    """Every weight and tunable of C_LA as an array leaf (vmap over it for sweeps).

    The fields are the weights registered in :mod:`legibot_jax.registry` (the built-in ones by
    :mod:`legibot_jax.costs`; the README's parameter table lists them with defaults and units), read
    when a ``Weights`` is made, so a term registered later has its weight here too. A ``Weights``
    behaves like the ``NamedTuple`` it replaces: attribute access (``w.lambda_sim``), ``_replace``,
    ``_asdict``, ``_fields``, iteration over the values, and it is a pytree (one leaf per field,
    keyed by name).

    Built-in fields: ``lambda_sim``, ``lambda_fov`` (λ of Eq. 8); ``goal``, ``obstacle``,
    ``approach``, ``accel``, ``jerk``, ``speed``, ``limits`` (C_Task's weights); ``preferred_speed``,
    ``clearance``, ``sim_early``, ``sim_confident`` (tunables).

    Args:
        **values: One value (an array, or anything a leaf may be inside a JAX transformation) per
            registered weight.

    Raises:
        TypeError: when a registered weight is missing or an unknown one is given (as a NamedTuple would).
    """

    __slots__ = ("_names", "_values")
    _fields = _FieldsDescriptor()

    def __init__(self, **values):
        names = registry.weight_names()
        extra = set(values) - set(names)
        missing = [n for n in names if n not in values]
        if extra or missing:
            raise TypeError(f"Weights: missing {missing}, unexpected {sorted(extra)}")
        object.__setattr__(self, "_names", names)
        object.__setattr__(self, "_values", tuple(values[n] for n in names))

    @classmethod
    def _make(cls, names: tuple[str, ...], values) -> "Weights":
        w = object.__new__(cls)
        object.__setattr__(w, "_names", tuple(names))
        object.__setattr__(w, "_values", tuple(values))
        return w

    def __getattr__(self, name: str):
        names = object.__getattribute__(self, "_names")
        if name in names:
            return object.__getattribute__(self, "_values")[names.index(name)]
        raise AttributeError(f"'Weights' has no weight {name!r} (registered: {list(names)})")

    def __setattr__(self, name, value):
        raise AttributeError("Weights is immutable; use _replace")

    def _replace(self, **kw) -> "Weights":
        """A copy with the given fields replaced.

        Raises:
            ValueError: on a name that is not a field (as ``NamedTuple._replace``).
        """
        unknown = set(kw) - set(self._names)
        if unknown:
            raise ValueError(f"Got unexpected field names: {sorted(unknown)}")
        return Weights._make(self._names, (kw.get(n, v) for n, v in zip(self._names, self._values)))

    def _asdict(self) -> dict:
        return dict(zip(self._names, self._values))

    def __iter__(self):
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def __getitem__(self, i):
        return self._values[i]

    def __reduce__(self):
        return Weights._make, (self._names, self._values)

    def __repr__(self) -> str:
        return "Weights(" + ", ".join(f"{n}={v!r}" for n, v in zip(self._names, self._values)) + ")"

    def tree_flatten_with_keys(self):
        return tuple((jax.tree_util.GetAttrKey(n), v) for n, v in zip(self._names, self._values)), self._names

    @classmethod
    def tree_unflatten(cls, names, values) -> "Weights":
        return cls._make(names, values)


#: Default values of :class:`Weights`: a live, read-only view of the registry (the README's
#: parameter table lists units).
DEFAULT_WEIGHTS = registry.DEFAULTS

#: Valid range ``(low, high)`` of every weight, both ends included (the README's Limits table): a
#: live, read-only view of the registry. Checked by :func:`make_weights` (so by scenario files,
#: ``--weight``/``--lambda-sim``/``--lambda-fov`` and the Python API); outside it the optimiser's cost
#: is dominated by one term (λ_sim = 10⁹) or rewards what it should penalise (a negative weight).
WEIGHT_RANGES = registry.RANGES

check_weight = registry.check_weight


def make_weights(**overrides: float) -> Weights:
    """Weights with defaults, overridden by keyword; every leaf a float32 scalar array.

    Raises:
        InputError: on an unknown weight name, a non-finite value or one outside ``WEIGHT_RANGES``.
    """
    vals = dict(DEFAULT_WEIGHTS)
    for k, v in overrides.items():
        if k not in vals:
            raise InputError(f"weights.{k}", f"one of {sorted(vals)}", k)
        vals[k] = check_weight(k, v)
    return Weights(**{k: jnp.asarray(v, jnp.float32) for k, v in vals.items()})


#: Iteration counts (task_iters, legible_iters, warm_iters) of each optimiser when the config leaves them None.
#: Adam's warm replans start every lane (and every expected path) from its own previous solution, so 20
#: iterations track the moving optimum where a cold plan needs 80 (README, Benchmarks: planner core v3; 20 rather
#: than 24 since 2026-12-21: more legible on the unseen random restaurants, README "Twenty warm iterations").
#: Newton needs ~15–20 iterations where Adam needs ~80, each ~5 gradients' worth.
DEFAULT_ITERS = {"adam": (80, 80, 20), "lbfgs": (80, 80, 80), "newton": (20, 20, 12)}

#: ε of the belief form's detour budget by default (``PlannerConfig.belief_budget``): chosen on the random tuning
#: range (seed 2000) among 0.12, 0.18 and 0.25 (README, "The belief form's detour budget").
BELIEF_BUDGET = 0.18
#: Values of ``PlannerConfig.sim_form``: the C_Sim the planner optimises (README, Parameters).
SIM_FORMS = ("default", "paper", "belief")
#: Values of ``PlannerConfig.observers``: who must read the robot's intent.
OBSERVER_SETS = ("target", "all")
#: Values of ``PlannerConfig.belief_cap_from``: where the belief form's cap c is measured from.
BELIEF_CAP_FROM = ("absolute", "prior")
#: Values of ``PlannerConfig.belief_budget_from``: which detour the belief form's budget reads.
BELIEF_BUDGET_FROM = ("driven", "plan")
#: The base models, one set for the planner (:attr:`PlannerConfig.kinematics`), a scenario's
#: ``robot.kinematics`` and the command limits (:class:`~legibot_jax.control.limits.RobotLimits`).
KINEMATICS = ("holonomic", "unicycle")
#: Values of ``PlannerConfig.route``: whether the planner node searches a legible route per delivery and tracks it.
ROUTES = ("none", "legible")
#: Vertices of a delivery's route in a :class:`Scene` (:func:`legibot_jax.route.legible_route`: S → w₁ → w₂ → E).
ROUTE_VERTICES = 4
#: Ends of Eq. 11's three partials as fractions of the run's duration (the evaluator and the route search).
PARTIAL_ENDS = (0.25, 0.50, 0.75)
#: Eq. 11 weights 1/k.
EQ11_WEIGHTS = np.array([1.0, 1.0 / 2.0, 1.0 / 3.0])


def check_choice(value, allowed, field: str):
    """Return ``value`` if it is one of ``allowed`` (a sequence of words).

    Raises:
        InputError: naming ``field`` and the allowed words (``"a", "b" or "c"``), otherwise.
    """
    if value not in allowed:
        words = [f'"{a}"' for a in allowed]
        raise InputError(field, " or ".join(filter(None, (", ".join(words[:-1]), words[-1]))), value)
    return value


def check_kinematics(value, field: str = "planner.kinematics") -> str:
    """Return ``value`` if it is one of :data:`KINEMATICS`.

    Raises:
        InputError: naming ``field``, otherwise.
    """
    return check_choice(value, KINEMATICS, field)

#: Largest accepted value of each size-like :class:`PlannerConfig` field (the README's Limits table),
#: chosen so that one planner's compile and memory stay modest on a 2-core / 24 GB machine: the
#: planner's arrays grow with horizon × capacities × n_starts, its time with the iteration counts.
PLANNER_MAXIMA = dict(
    horizon=100,
    task_iters=1000,
    legible_iters=1000,
    warm_iters=1000,
    n_starts=16,
    max_goals=16,
    max_observers=16,
    max_circles=128,
    max_segments=1024,
)
#: Largest distance grid, cells (``planner.grid_shape`` H × W; 4·10⁶ float32 cells are 16 MB).
MAX_GRID_CELLS = 4_000_000


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    """Static planner settings: hashable, passed as ``static_argnames``; a change recompiles.

    Attributes:
        horizon: Number of waypoints w after the robot's position.
        dt: Time between waypoints, s.
        task_iters: Optimiser iterations for each expected path ξ̃^G (None: the optimiser's default,
            :data:`DEFAULT_ITERS`).
        legible_iters: Optimiser iterations for each start of the legible path (None: default).
        warm_iters: Iteration cap of both optimisations when warm-started from the previous plan (None: default).
        optimizer: "adam" (default; optax, CHOMP-preconditioned), "lbfgs" (optax) or "newton" (saddle-free
            damped Newton on the banded finite-difference Hessian; see README, Benchmarks, for why it is not the default).
        loop: "fixed" (default: exactly the iteration count, one loop over every lane; see
            :func:`legibot_jax.optimize._minimise`), "while" (stop each lane at convergence or the cap)
            or "scan" (a static loop; reverse-mode differentiable through the iterations).
        derivative: How a plan is differentiated (``jax.jvp``, ``jax.grad``; the rollout's gradient tuning):
            "implicit" (default: the derivative of the minimiser, from its optimality condition,
            :func:`legibot_jax.optimize.solve_lanes`; any optimiser and loop, forward or reverse mode) or
            "unrolled" (through the optimiser's iterations; reverse mode only with ``loop = "scan"``).
        learning_rate: Adam's initial step size, m (it decays to 5 % over the iterations).
        warm_learning_rate: Adam's initial step size in warm-started replans, m: the shifted previous
            solution is close, so the first steps need not be as large.
        warm_start: How a warm replan starts its legible lanes: "path" (default: fresh starts plus one lane
            holding the previous path, shifted) or "lanes" (every lane from its own previous result,
            ``Plan.candidates``; duplicates reseeded). "lanes" converges in fewer iterations but loses the
            fresh starts' spread: in 2 of 50 random restaurants (tests/test_loop.py) it led the robot into a
            gap the safety filter then refused, so it is not the default.
        tol: Convergence threshold on the largest waypoint update, m.
        n_starts: Number of starts for the legible optimiser (odd: the target's path ± offsets).
        start_offset: Lateral offset between starts at mid-horizon, m.
        switch_margin: Relative cost margin by which a fresh start must beat the warm start to replace it.
        prune_keep: Successive pruning of the legible starts in a cold plan (0, the default: off). After
            ``prune_at`` of the iterations only this many lanes, the warm start and those of lowest C_LA, go on;
            the others stop there, so starts that cannot win cost a quarter (:func:`legibot_jax.optimize._adam_lanes`).
            A kept lane's iterates are the unpruned planner's, so the plan is the same whenever its start is kept.
            It pays where lanes cost arithmetic, in batches of cold plans (open-loop sweeps), and adds a
            second loop to the program (its compile). Only Adam's ``loop = "fixed"`` prunes; the other
            optimisers and loops ignore it.
        prune_at: Fraction of each pruned optimisation's iterations that every lane runs, in (0, 1] (default
            0.25: 20 of a cold plan's 80).
        prune_warm: Prune warm replans too (default False): 5 of their 20 iterations with ``prune_at = 0.25``.
            Closed-loop rollouts then run faster, at a cost in legibility measured in the README.
        vis_sharpness: Sharpness k of the visibility surrogate σ(k(θ_fov/2 − |θ_dev|)), 1/rad.
        h_floor: Floor of d(q, G) in h(q) = d(q, G*) / max(d(q, G), h_floor), m.
        sim_reference: Direction C_Sim compares the robot's velocity with: "goal" (default: the straight
            line from each waypoint to each goal, what the textbook observer expects from there) or
            "path" (the paper's time-aligned expected-path velocities, predicted from the robot's position).
        unseen_h: Where the default C_Sim takes h for motion the target observer cannot see (its 3h
            penalty): "start" (default: at the robot's position, h(q_0), a constant of the plan, so hiding
            still costs the most but no longer steers the robot away from the unintended tables: 100 %
            arrival on both random seed ranges against 88-94 % with "path"; README, "Generalisation") or
            "path" (at each waypoint, h(q_t), the previous default).
        sim_form: Which C_Sim the planner optimises (:mod:`legibot_jax.legibility_objectives`): "belief"
            (default since 2026-12-24: the FOV-gated observer's own belief, with its detour budget; chosen on the
            random tuning range, README "The belief form is the default"), "default" (:func:`legibot_jax.costs.sim_cost`,
            the paper's Eq. 2/7 with this project's departures; the default until then) or "paper" (Eq. 2/3/7
            literally, with Eq. 6's C_FOV).
        observers: Who must read the robot's intent: "target" (O* only, as in the paper) or "all" (also
            every other diner who sees the robot must read that it is not coming to them).
        belief_scale: κ of the "belief" form: the cost of a step that leaves the observer no belief in G*.
        belief_cap: c of the "belief" form, in (0, 1] (default 0.5): a step costs only the shortfall of P(G*)
            below the cap (1: no cap), which is c of the way from the uniform prior to certainty, or with
            ``belief_cap_from = "absolute"`` c itself (0.6 with "absolute" was the default until the twentieth
            session).
        belief_cap_from: Where ``belief_cap`` is measured from: "prior" (default since 2026-12-24, twentieth
            session: the cap is P_0 + c·(1 − P_0), with P_0 = 1/N the prior of a scene's N goals, so that c asks
            the same share of the observer's possible gain whatever the number of tables; 0.75 with two goals and
            c = 0.5) or "absolute" (the cap is c).
        belief_budget: ε of the "belief" form's detour budget (default :data:`BELIEF_BUDGET` = 0.18), or None
            (``false`` in TOML): no budget. The form's weight fades (smoothstep) from full at a detour of ε − 0.05
            to 0 at ε, where the detour is the scene's :attr:`Scene.detour`: (distance driven since the delivery
            began + geodesic distance still to go) / geodesic distance from the origin − 1, which the planner
            node and the JAX rollout track. Legibility then stops spending path once the delivery has spent its
            budget. The other forms have no budget (:attr:`budget` is None): they ignore the default, and any
            other value is an InputError.
        belief_budget_from: Which detour the budget reads: "plan" (default since 2026-12-24, twentieth session:
            :attr:`Scene.detour` plus what the plan itself commits to beyond the expected path to G*: its length
            plus the way back from its end to ξ̃^{G*}'s, less ξ̃^{G*}'s length, over the straight route from the
            delivery's origin; :func:`legibot_jax.legibility_objectives.plan_detour`) or "driven"
            (:attr:`Scene.detour` alone, a constant of each plan, so the budget closes only once the detour has
            been driven; the default until then). With "plan" the fade depends on the path, so
            the optimiser trades legibility against the path it commits to; past the budget a plan pays the
            larger of its own C_Sim and ξ̃^{G*}'s, so a longer path is never cheaper.
        route: "none" (default) or "legible" (beyond the paper): at the start of each delivery the planner node
            (:class:`legibot_jax.stack.nodes.PlannerNode`) and the JAX rollout search, once, the polyline that the
            FOV-gated observer reads best within +15 % of the geodesic route (:func:`legibot_jax.route.legible_route`),
            and every plan tracks it with C_route (:func:`legibot_jax.costs.route_cost`, weight ``lambda_route``),
            so what pays off beyond the horizon enters the objective.
        max_goals: Goal capacity G.
        max_observers: Observer capacity O.
        max_circles: Circle capacity C: moving people (static circles go to the grid).
        max_segments: Most wall segments a scene may bake into its grid (no effect on the compiled program's cost).
        grid_shape: Distance-grid shape (H, W); (1, 1) when no grid is used. Static obstacles (walls,
            tables, the map) are baked into this grid (:func:`legibot_jax.scenario.make_scene`).
        grid_resolution: Cell size of the baked grid, m (a map's own resolution wins).
        kinematics: "holonomic" (Pepper) or "unicycle".
        max_speed: Speed bound used by the hinge, m/s.
        max_accel: Acceleration bound used by the hinge, m/s².
    """

    horizon: int = 20
    dt: float = 0.4
    task_iters: int | None = None
    legible_iters: int | None = None
    warm_iters: int | None = None
    optimizer: str = "adam"
    loop: str = "fixed"
    derivative: str = "implicit"
    learning_rate: float = 0.05
    warm_learning_rate: float = 0.05
    warm_start: str = "path"
    tol: float = 1e-3
    n_starts: int = 5
    start_offset: float = 0.5
    switch_margin: float = 0.05
    prune_keep: int = 0
    prune_at: float = 0.25
    prune_warm: bool = False
    vis_sharpness: float = 80.0
    h_floor: float = 0.3
    sim_reference: str = "goal"
    unseen_h: str = "start"
    sim_form: str = "belief"
    observers: str = "target"
    belief_scale: float = 4.0
    belief_cap: float = 0.5
    belief_cap_from: str = "prior"
    belief_budget: float | None = BELIEF_BUDGET
    belief_budget_from: str = "plan"
    route: str = "none"
    max_goals: int = 4
    max_observers: int = 4
    max_circles: int = 16
    max_segments: int = 32
    grid_shape: tuple[int, int] = (1, 1)
    grid_resolution: float = 0.05
    kinematics: str = "holonomic"
    max_speed: float = 0.5
    max_accel: float = 0.5

    def __post_init__(self):
        check_choice(self.optimizer, tuple(DEFAULT_ITERS), "planner.optimizer")
        for name, default in zip(("task_iters", "legible_iters", "warm_iters"), DEFAULT_ITERS[self.optimizer]):
            if getattr(self, name) is None:
                object.__setattr__(self, name, default)
        check_choice(self.warm_start, ("path", "lanes"), "planner.warm_start")
        check_choice(self.derivative, ("implicit", "unrolled"), "planner.derivative")
        check_choice(self.loop, ("fixed", "while", "scan"), "planner.loop")

        ints = ("horizon", "task_iters", "legible_iters", "warm_iters", "n_starts", "max_goals", "max_observers",
                "max_circles", "max_segments")
        for name in ints:
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise InputError(f"planner.{name}", "a positive integer", v)
            if name in PLANNER_MAXIMA and v > PLANNER_MAXIMA[name]:
                raise InputError(f"planner.{name}", f"an integer ≤ {PLANNER_MAXIMA[name]} (its documented maximum)", v)
        k = self.prune_keep
        if not isinstance(k, int) or isinstance(k, bool) or k < 0:
            raise InputError("planner.prune_keep", "an integer ≥ 0 (the legible lanes kept; 0: no pruning)", k)
        if not isinstance(self.prune_warm, bool):
            raise InputError("planner.prune_warm", "true or false", self.prune_warm)
        if (not isinstance(self.prune_at, (int, float)) or isinstance(self.prune_at, bool)
                or not 0 < self.prune_at <= 1):
            raise InputError("planner.prune_at", "a number in (0, 1] (a fraction of the iterations)", self.prune_at)
        if not isinstance(self.switch_margin, (int, float)) or not 0 <= self.switch_margin < 1:
            raise InputError("planner.switch_margin", "a number in [0, 1)", self.switch_margin)
        for name in ("dt", "learning_rate", "warm_learning_rate", "tol", "start_offset", "vis_sharpness", "h_floor",
                     "max_speed", "max_accel", "grid_resolution"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not (v > 0) or v == float("inf"):
                raise InputError(f"planner.{name}", "a positive finite number", v)
        if self.horizon < 3:
            raise InputError("planner.horizon", "an integer ≥ 3", self.horizon)
        check_choice(self.sim_reference, ("goal", "path"), "planner.sim_reference")
        check_choice(self.unseen_h, ("path", "start"), "planner.unseen_h")
        check_choice(self.sim_form, SIM_FORMS, "planner.sim_form")
        check_choice(self.observers, OBSERVER_SETS, "planner.observers")
        if self.sim_form == "paper" and self.observers != "target":
            raise InputError("planner.observers", '"target" with planner.sim_form = "paper" (the paper '
                             "models one observer)", self.observers)
        if (not isinstance(self.belief_scale, (int, float)) or isinstance(self.belief_scale, bool)
                or not 0 <= self.belief_scale < float("inf")):
            raise InputError("planner.belief_scale", "a finite number ≥ 0", self.belief_scale)
        if (not isinstance(self.belief_cap, (int, float)) or isinstance(self.belief_cap, bool)
                or not 0 < self.belief_cap <= 1):
            raise InputError("planner.belief_cap", "a number in (0, 1]", self.belief_cap)
        check_choice(self.belief_cap_from, BELIEF_CAP_FROM, "planner.belief_cap_from")
        check_choice(self.belief_budget_from, BELIEF_BUDGET_FROM, "planner.belief_budget_from")
        check_choice(self.route, ROUTES, "planner.route")
        b = self.belief_budget
        if b is False:  # TOML has no null: `belief_budget = false` is no budget
            b = None
        if b is not None:
            if isinstance(b, bool) or not isinstance(b, (int, float)) or not 0 < b <= 10:
                raise InputError("planner.belief_budget", "false/None or a number in (0, 10] (a fraction of the route)",
                                 b)
            if self.sim_form != "belief" and b != BELIEF_BUDGET:  # the default is the belief form's: ignored
                raise InputError("planner.belief_budget", 'None unless planner.sim_form = "belief"', b)
        object.__setattr__(self, "belief_budget", b)
        check_kinematics(self.kinematics)
        gs = tuple(self.grid_shape)
        if len(gs) != 2 or not all(isinstance(g, int) and g >= 1 for g in gs):
            raise InputError("planner.grid_shape", "two positive integers", self.grid_shape)
        if gs[0] * gs[1] > MAX_GRID_CELLS:
            raise InputError("planner.grid_shape", f"at most {MAX_GRID_CELLS} cells (its documented maximum; "
                             "a coarser planner.grid_resolution or a smaller map)", gs)
        object.__setattr__(self, "grid_shape", gs)

    @property
    def budget(self) -> float | None:
        """The detour budget ε in force: :attr:`belief_budget` with the belief form, None with the others."""
        return self.belief_budget if self.sim_form == "belief" else None

    def replace(self, **kw) -> "PlannerConfig":
        return dataclasses.replace(self, **kw)


class Plan(NamedTuple):
    """The planner's answer.

    Attributes:
        path: ``(w+1, 2)`` legible path ξ, starting at the robot, m.
        expected_paths: ``(G, w+1, 2)`` the observer's expected path ξ̃^G for every goal slot.
        costs: name → ``()`` exact (reporting) value of every term of C_LA, plus "total".
        status: ``()`` int32 :class:`Status`.
        iterations: ``()`` int32 iterations used by the chosen start.
        start: ``()`` int32 index of the start that won.
        candidates: ``(n_starts, w+1, 2)`` every start lane's optimised path: with ``warm_start = "lanes"``
            the next replan warm-starts each lane from its own, and ``candidates[start]`` is ``path``; with
            ``"path"`` the extra warm lane (``start == n_starts``) is not among them. None for hand-made plans.
    """

    path: jax.Array
    expected_paths: jax.Array
    costs: dict
    status: jax.Array
    iterations: jax.Array
    start: jax.Array
    candidates: jax.Array | None = None
