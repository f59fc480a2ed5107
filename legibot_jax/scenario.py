"""Scenario files (TOML, schema v1): loading, field-by-field validation, and Scene building.

A scenario is for people: angles are degrees and say so in the key. Internally
everything is SI (radians). See the README's "Scenario schema" section.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import jax
import jax.numpy as jnp

from legibot_jax.errors import CapacityError, InputError
from legibot_jax.geometry import wrap_angle
from legibot_jax.maps import distance_grid, load_map_yaml
from legibot_jax.route import legible_route, pad_route
from legibot_jax.types import (DEFAULT_WEIGHTS, ROUTE_VERTICES, PlannerConfig, Scene, Weights, check_kinematics,
                               make_weights)

_TOP_KEYS = {"name", "description", "robot", "goals", "observers", "obstacles", "planner", "people"}
_ROBOT_KEYS = {"xy", "yaw_deg", "radius", "max_speed", "max_accel", "arrive_distance", "kinematics"}
_GOAL_KEYS = {"name", "xy", "target"}
_OBSERVER_KEYS = {"name", "xy", "heading_deg", "fov_deg", "target", "heading_schedule"}
_OBSTACLE_KEYS = {"circles", "segments", "map"}
_PEOPLE_KEYS = {"name", "xy", "velocity", "waypoints", "radius"}
_CONFIG_KEYS = {f.name for f in dataclasses.fields(PlannerConfig)} - {"kinematics", "max_speed", "max_accel", "grid_shape"}


def planner_keys() -> set[str]:
    """The keys a ``[planner]`` table accepts: the config fields plus every registered weight (now)."""
    return _CONFIG_KEYS | set(DEFAULT_WEIGHTS)


@dataclasses.dataclass(frozen=True)
class RobotSpec:
    """The robot of a scenario. Lengths m, angles rad."""

    xy: np.ndarray
    yaw: float
    radius: float = 0.3
    max_speed: float = 0.5
    max_accel: float = 0.5
    arrive_distance: float = 1.0
    kinematics: str = "holonomic"


@dataclasses.dataclass(frozen=True)
class Goal:
    """A candidate goal (a table in front of a diner)."""

    name: str
    xy: np.ndarray
    target: bool = False


@dataclasses.dataclass(frozen=True)
class Observer:
    """A person watching the robot.

    Attributes:
        name: Unique name.
        xy: Head position, m.
        heading: Gaze heading, rad (at t = 0).
        fov: Full field of view, rad.
        target: Whether this is the target observer O*.
        heading_schedule: ``(K, 2)`` rows (t s, heading rad), piecewise-linear over time; empty if static.
    """

    name: str
    xy: np.ndarray
    heading: float
    fov: float = math.radians(120.0)
    target: bool = False
    heading_schedule: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))

    def heading_at(self, t: float) -> float:
        """Heading at time ``t`` (s): the schedule, interpolated on the unit circle, held at the ends."""
        sch = self.heading_schedule
        if len(sch) == 0:
            return self.heading
        s = np.interp(t, sch[:, 0], np.sin(sch[:, 1]))
        c = np.interp(t, sch[:, 0], np.cos(sch[:, 1]))
        return float(math.atan2(s, c))

    def headings_at(self, times) -> np.ndarray:
        """Headings at ``times`` (any shape, s), rad: :meth:`heading_at` at each."""
        t = np.asarray(times, np.float64)
        if len(self.heading_schedule) == 0:
            return np.full(t.shape, float(self.heading))
        return np.array([self.heading_at(float(x)) for x in t.ravel()]).reshape(t.shape)

    def sees(self, points, times) -> np.ndarray:
        r"""Whether each point is inside the field of view at its time (no range limit).

        .. math:: \big|\operatorname{wrap}\big(\operatorname{atan2}(q_y - o_y, q_x - o_x) - \psi_o(t)\big)\big|
                  \le \theta_{fov}/2

        A point at the observer's own position counts as seen.

        Args:
            points: ``(…, 2)`` positions, m.
            times: ``(…)`` when each is there, s (the head schedule's time).

        Returns:
            ``(…)`` bool.
        """
        d = np.asarray(points, np.float64) - np.asarray(self.xy, np.float64)
        dev = np.abs(wrap_angle(np.arctan2(d[..., 1], d[..., 0]) - self.headings_at(times)))
        return (dev <= 0.5 * float(self.fov) + 1e-12) | (np.hypot(d[..., 0], d[..., 1]) < 1e-9)


@dataclasses.dataclass(frozen=True)
class Person:
    """A moving person: an obstacle that the planner predicts at constant velocity.

    Attributes:
        name: Unique name.
        radius: Disc radius, m.
        waypoints: ``(K, 3)`` rows (t s, x m, y m); positions are interpolated and held at the ends.
    """

    name: str
    radius: float
    waypoints: np.ndarray

    def state_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Position ``(2,)`` and velocity ``(2,)`` at time ``t``."""
        w = self.waypoints
        xy = np.array([np.interp(t, w[:, 0], w[:, 1]), np.interp(t, w[:, 0], w[:, 2])])
        if len(w) < 2 or t < w[0, 0] or t >= w[-1, 0]:
            return xy, np.zeros(2)
        k = int(np.searchsorted(w[:, 0], t, side="right")) - 1
        k = min(max(k, 0), len(w) - 2)
        dt = w[k + 1, 0] - w[k, 0]
        return xy, (w[k + 1, 1:] - w[k, 1:]) / dt if dt > 0 else np.zeros(2)


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A validated scenario. Build the planner inputs with :attr:`config`, :attr:`weights`, :meth:`build_scene`.

    Attributes:
        name: Scenario name.
        robot: The robot.
        goals: Candidate goals; exactly one has ``target=True``.
        observers: People watching.
        circles: ``(C, 3)`` static round obstacles (x, y, r), m.
        segments: ``(S, 4)`` wall segments, m.
        people: Moving people (dynamic obstacles).
        planner: The ``[planner]`` overrides as given.
        grid: Optional distance grid ``(sdf (H, W), origin_centre (2,), resolution)`` from a map.
        description: Free text.
        source: The file it came from, or the built-in name.
    """

    name: str
    robot: RobotSpec
    goals: tuple[Goal, ...]
    observers: tuple[Observer, ...] = ()
    circles: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    segments: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 4)))
    people: tuple[Person, ...] = ()
    planner: dict = dataclasses.field(default_factory=dict)
    grid: tuple | None = None
    description: str = ""
    source: str = ""

    # ---- derived -------------------------------------------------------------------------
    @property
    def target_index(self) -> int:
        return next(i for i, g in enumerate(self.goals) if g.target)

    @property
    def target_goal(self) -> Goal:
        return self.goals[self.target_index]

    @property
    def target_observer_index(self) -> int:
        """O*: the observer marked ``target``, else the one nearest G*; -1 without observers."""
        for i, o in enumerate(self.observers):
            if o.target:
                return i
        if not self.observers:
            return -1
        g = self.target_goal.xy
        return int(np.argmin([np.linalg.norm(o.xy - g) for o in self.observers]))

    @property
    def config(self) -> PlannerConfig:
        """The planner config this scenario asks for: its ``[planner]`` table over the defaults.

        The goal capacity fits the scenario's own goals: ``max_goals`` is their count unless the table sets it.
        A delivery's goals are known when it starts, and every goal slot costs an expected-path lane and a
        C_Sim column in every iteration, filled or not (2 goals in 4 slots cost a warm replan ≈ 1.1–1.4× more).

        The circle capacity fits the scenario's moving discs: :func:`circle_capacity` of its people plus its
        observers (an observer away from every table walks), so 4 slots for every built-in scenario, instead
        of the 16 of :class:`PlannerConfig`. Each slot is computed in every iteration of every lane; 16 empty
        ones cost a warm replan ≈ 1.1× and a batch of plans ≈ 1.4× (README, Benchmarks). A closed loop fed by
        perception, whose tracks are not the scenario's, plans with at least the default 16
        (:func:`legibot_jax.stack.loop.run_closed_loop`). The observer and segment capacities keep their
        defaults, raised to fit the scenario. A ``[planner]`` key wins over each of these.
        """
        kw = {k: v for k, v in self.planner.items() if k in _CONFIG_KEYS}
        defaults = PlannerConfig()
        kw.setdefault("max_goals", len(self.goals))
        kw.setdefault("max_observers", max(defaults.max_observers, len(self.observers)))
        kw.setdefault("max_circles", circle_capacity(len(self.people) + len(self.observers)))
        kw.setdefault("max_segments", max(defaults.max_segments, len(self.segments)))
        res = float(kw.get("grid_resolution", defaults.grid_resolution))
        if self.grid is not None:
            grid_shape = tuple(self.grid[0].shape)
        elif "grid_shape" in self.planner:  # programmatic only (not a TOML key): share one compiled planner
            grid_shape = tuple(self.planner["grid_shape"])
        else:
            grid_shape = static_grid_shape(self.circles, self.segments, res)
        return PlannerConfig(kinematics=self.robot.kinematics, max_speed=self.robot.max_speed,
                             max_accel=self.robot.max_accel, grid_shape=grid_shape, **kw)

    @functools.cached_property
    def weights(self) -> Weights:
        """The scenario's weights: its ``[planner]`` table over the defaults (:func:`make_weights`).

        Built once per scenario object and then returned as is (its leaves are immutable arrays): building
        them costs ≈ 2 ms (one device array per weight), as much as a warm replan, so a control loop that
        passes ``scn.weights`` to every replan pays it only once.
        """
        return make_weights(**{k: v for k, v in self.planner.items() if k in DEFAULT_WEIGHTS})

    def observers_at(self, t: float) -> tuple[Observer, ...]:
        """Observers with their heading at time ``t`` (head-turn schedules applied)."""
        return tuple(dataclasses.replace(o, heading=o.heading_at(t)) for o in self.observers)

    def people_at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Moving people at time ``t``: xy ``(P, 2)``, velocity ``(P, 2)``, radius ``(P,)``."""
        if not self.people:
            return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0,))
        states = [p.state_at(t) for p in self.people]
        return (np.array([s[0] for s in states]), np.array([s[1] for s in states]),
                np.array([p.radius for p in self.people]))

    def with_target(self, index: int) -> "Scenario":
        """The same scene delivering to goal ``index`` (the target observer is re-derived)."""
        if not 0 <= index < len(self.goals):
            raise InputError("target", f"a goal index in [0, {len(self.goals)})", index)
        goals = tuple(dataclasses.replace(g, target=(i == index)) for i, g in enumerate(self.goals))
        obs = tuple(dataclasses.replace(o, target=False) for o in self.observers)
        return dataclasses.replace(self, goals=goals, observers=obs)

    def build_scene(self, config: PlannerConfig | None = None, *, t: float = 0.0,
                    robot_xy=None, robot_yaw: float | None = None, robot_vel=None, origin_xy=None) -> Scene:
        """The padded :class:`Scene` at time ``t`` (moving people at their position then).

        Args:
            config: Capacities; defaults to :attr:`config`.
            t: Scenario time, s (people and head schedules).
            robot_xy, robot_yaw, robot_vel: Robot state; defaults to the scenario's start at rest.
            origin_xy: Where the delivery began; defaults to the scenario's start.

        With ``config.route = "legible"`` the scene carries the delivery's legible route, searched from
        ``origin_xy`` with O*'s head schedule read from ``t`` (:func:`legibot_jax.route.legible_route`).

        Static obstacles (``circles``, ``segments``, the map) are baked into the scene's distance grid
        (:func:`bake_static_grid`, cached); the circle capacity holds the moving people.

        Raises:
            CapacityError: if the scene has more goals/observers/people than ``config`` holds.
        """
        cfg = config or self.config
        pxy, pvel, prad = self.people_at(t)
        circles = np.c_[pxy, prad]
        circle_vel = pvel
        obs = self.observers_at(t)
        grid = None
        if self.grid is not None:
            grid = self.grid
        origin = self.robot.xy if origin_xy is None else origin_xy
        return make_scene(
            cfg,
            goals=np.array([g.xy for g in self.goals]),
            target=self.target_index,
            observers=np.array([[o.xy[0], o.xy[1], o.heading, o.fov] for o in obs]).reshape(-1, 4),
            target_observer=next((i for i, o in enumerate(obs) if o.target), -1),
            circles=circles,
            circle_vel=circle_vel,
            static_circles=self.circles,
            segments=self.segments,
            grid=grid,
            robot_xy=self.robot.xy if robot_xy is None else robot_xy,
            robot_yaw=self.robot.yaw if robot_yaw is None else robot_yaw,
            robot_vel=np.zeros(2) if robot_vel is None else robot_vel,
            robot_radius=self.robot.radius,
            arrive_distance=self.robot.arrive_distance,
            origin_xy=origin,
            route=legible_route(self, start=origin, t0=t) if cfg.route == "legible" else None,
        )

    @property
    def scene(self) -> Scene:
        """The Scene at t = 0 with the robot at its start."""
        return self.build_scene()


#: Circle slots come in multiples of this (:func:`circle_capacity`), so that scenarios with a few more or fewer
#: people share one compiled planner.
CIRCLE_BUCKET = 4


def circle_capacity(n_discs: int) -> int:
    """Circle slots for ``n_discs`` moving discs: the next multiple of :data:`CIRCLE_BUCKET`, at least one bucket."""
    return CIRCLE_BUCKET * max(1, -(-int(n_discs) // CIRCLE_BUCKET))


def _pad(a: np.ndarray, n: int, width: int, field: str) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(a, dtype=np.float32).reshape(-1, width)
    if len(a) > n:
        raise CapacityError(field, f"at most {n} entries (the planner's capacity; raise planner.max_{field})",
                            len(a))
    if not np.all(np.isfinite(a)):
        raise InputError(field, "finite numbers", a.tolist())
    out = np.zeros((n, width), np.float32)
    out[: len(a)] = a
    mask = np.zeros(n, bool)
    mask[: len(a)] = True
    return out, mask


#: Margin of the baked grid around the static obstacles, m: beyond it the grid reads its border value
#: (≥ this margin), where the clearance hinge is off and the approach term's proximity weight is < 0.5 %.
GRID_MARGIN = 3.0
#: Largest bilinear overestimate of the clearance the baked grid may have where it matters, m (see
#: :func:`grid_error_bound`); a coarser grid is an InputError at build time.
MAX_GRID_ERROR = 0.01
#: Largest baked grid, cells (a larger one is an InputError naming ``planner.grid_resolution``).
MAX_GRID_CELLS = 4_000_000


def _static_bounds(circles: np.ndarray, segments: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    c = np.asarray(circles, float).reshape(-1, 3)
    s = np.asarray(segments, float).reshape(-1, 4)
    if len(c) == 0 and len(s) == 0:
        return None
    pts_lo = [c[:, :2] - c[:, 2:3], s[:, :2], s[:, 2:]]
    pts_hi = [c[:, :2] + c[:, 2:3], s[:, :2], s[:, 2:]]
    lo = np.min(np.concatenate([p.reshape(-1, 2) for p in pts_lo]), axis=0)
    hi = np.max(np.concatenate([p.reshape(-1, 2) for p in pts_hi]), axis=0)
    return lo - GRID_MARGIN, hi + GRID_MARGIN


def static_grid_shape(circles, segments, resolution: float) -> tuple[int, int]:
    """Grid shape (H, W) that holds the static obstacles plus ``GRID_MARGIN`` at ``resolution``; (1, 1) if none.

    Raises:
        InputError: ``planner.grid_resolution`` when the grid would exceed ``MAX_GRID_CELLS``.
    """
    bounds = _static_bounds(circles, segments)
    if bounds is None:
        return (1, 1)
    lo, hi = bounds
    w, h = (np.ceil((hi - lo) / resolution).astype(int) + 1).tolist()
    if w * h > MAX_GRID_CELLS:
        raise InputError("planner.grid_resolution",
                         f"a resolution that keeps the baked grid under {MAX_GRID_CELLS} cells", f"{resolution} ({h}×{w})")
    return (int(h), int(w))


def grid_error_bound(resolution: float, robot_radius: float) -> float:
    r"""Worst bilinear overestimate of the clearance read from the baked grid, m.

    Each obstacle's distance (``‖p − c‖ − r`` for a circle, the distance to a segment) is convex
    with Laplacian :math:`1/\rho`, ρ the distance from p to the circle's centre or the segment.
    Bilinear interpolation on a cell of size h then overestimates it by at most
    :math:`h^2/(8\rho)`, and the minimum over obstacles by no more than the worst of them (where
    two obstacles' distances meet the grid underestimates: conservative). Where the clearance
    matters the robot's centre is at least its radius from every obstacle, so
    :math:`\rho \ge \max(r_{robot}, 0.1\,\mathrm{m})`.
    """
    return resolution ** 2 / (8.0 * max(float(robot_radius), 0.1))


def _exact_static_distance(xs: np.ndarray, ys: np.ndarray, circles: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Exact signed distance ``(len(ys), len(xs))`` to static circles and unsigned to segments, m (float64)."""
    gx, gy = np.meshgrid(xs, ys)
    out = np.full(gx.shape, 1e3)
    for cx, cy, r in np.asarray(circles, float).reshape(-1, 3):
        out = np.minimum(out, np.hypot(gx - cx, gy - cy) - r)
    for x1, y1, x2, y2 in np.asarray(segments, float).reshape(-1, 4):
        bx, by = x2 - x1, y2 - y1
        px, py = gx - x1, gy - y1
        t = np.clip((px * bx + py * by) / max(bx * bx + by * by, 1e-12), 0.0, 1.0)
        out = np.minimum(out, np.hypot(px - t * bx, py - t * by))
    return out


_BAKED: dict = {}


def bake_static_grid(shape: tuple[int, int], resolution: float, circles, segments, grid=None):
    r"""One signed-distance grid for every static obstacle: ``(sdf (H, W), origin_centre (2,), resolution)``.

    The exact distance to the static circles and segments is sampled at the cell centres and, with a
    map, combined with the map's distance grid by a minimum (on the map's cells and resolution).
    Without a map the obstacles' bounding box plus ``GRID_MARGIN`` is centred in a grid of ``shape``.
    The planner reads it bilinearly (:func:`~legibot_jax.geometry.grid_distance`), so the obstacle
    cost no longer depends on how many walls there are. Results are cached by content: a replan with
    an unchanged static part reuses the grid.

    Args:
        shape: ``(H, W)`` the planner's ``grid_shape``.
        resolution: Cell size, m (ignored with a map).
        circles: ``(K, 3)`` static circles.
        segments: ``(L, 4)`` walls.
        grid: Optional map grid ``(sdf, origin_centre, resolution)`` of ``shape``.

    Raises:
        InputError: ``planner.grid_shape`` if the obstacles do not fit (no silent clipping).
    """
    c = np.asarray(circles, np.float64).reshape(-1, 3)
    s = np.asarray(segments, np.float64).reshape(-1, 4)
    key = (tuple(shape), float(resolution), c.tobytes(), s.tobytes(),
           None if grid is None else (id(grid[0]), np.asarray(grid[1]).tobytes(), float(grid[2])))
    hit = _BAKED.get(key)
    if hit is not None and (grid is None or hit[3] is grid[0]):
        return hit[:3]
    h, w = shape
    bounds = _static_bounds(c, s)
    if grid is not None:
        base, origin, res = np.asarray(grid[0], np.float32), np.asarray(grid[1], float).reshape(2), float(grid[2])
        if bounds is not None:
            lo, hi = bounds[0] + GRID_MARGIN, bounds[1] - GRID_MARGIN
            top = origin + res * (np.array([w, h]) - 1)
            if np.any(lo < origin - 0.5 * res) or np.any(hi > top + 0.5 * res):
                raise InputError("obstacles", "static circles and segments inside the map's extent",
                                 f"{lo.tolist()}..{hi.tolist()}")
            xs = origin[0] + res * np.arange(w)
            ys = origin[1] + res * np.arange(h)
            base = np.minimum(base, _exact_static_distance(xs, ys, c, s).astype(np.float32))
        out = (base, origin.astype(np.float32), np.float32(res))
    else:
        lo, hi = bounds
        need = np.ceil((hi - lo) / resolution).astype(int) + 1
        if need[0] > w or need[1] > h:
            raise InputError("planner.grid_shape", f"at least ({need[1]}, {need[0]}) cells at planner.grid_resolution "
                             f"{resolution} m for the static obstacles", tuple(shape))
        centre = 0.5 * (lo + hi)
        origin = centre - 0.5 * resolution * (np.array([w, h]) - 1)
        xs = origin[0] + resolution * np.arange(w)
        ys = origin[1] + resolution * np.arange(h)
        out = (_exact_static_distance(xs, ys, c, s).astype(np.float32), origin.astype(np.float32),
               np.float32(resolution))
    out[0].setflags(write=False)  # shared by every replan with this static part (and by its device copy)
    if len(_BAKED) > 16:
        _BAKED.clear()
    _BAKED[key] = out + (None if grid is None else grid[0],)
    return out


def make_scene(config: PlannerConfig, *, goals, target: int, robot_xy, robot_yaw: float = 0.0,
               robot_vel=(0.0, 0.0), observers=None, target_observer: int = -1, circles=None,
               circle_vel=None, static_circles=None, segments=None, grid=None, robot_radius: float = 0.3,
               arrive_distance: float = 1.0, origin_xy=None, detour: float = 0.0, route=None) -> Scene:
    """Build a padded :class:`Scene` from plain arrays, checking capacities and values.

    Static obstacles (``static_circles``, ``segments`` and the map ``grid``) are baked into one
    distance grid of ``config.grid_shape`` (:func:`bake_static_grid`, cached by content); the circle
    capacity ``config.max_circles`` is for ``circles``, the moving people (and any circle a caller
    wants handled exactly). Nothing is ever dropped: over capacity is an error.

    Args:
        config: Supplies the static capacities and the grid's shape and resolution.
        goals: ``(N, 2)`` goal positions (N ≥ 1).
        target: Index of G* in ``goals``.
        robot_xy: ``(2,)``.
        robot_yaw: rad.
        robot_vel: ``(2,)`` world-frame velocity.
        observers: ``(M, 4)`` rows (x, y, heading rad, fov rad).
        target_observer: Index of O*, or -1 for the observer nearest G*.
        circles: ``(K, 3)`` rows (x, y, r): moving people, at most ``config.max_circles``.
        circle_vel: ``(K, 2)`` or None (at rest).
        static_circles: ``(K', 3)`` tables, pillars: baked into the grid.
        segments: ``(L, 4)`` walls, at most ``config.max_segments``: baked into the grid.
        grid: Optional map ``(sdf (H, W), origin_centre (2,), resolution)``; shape must equal ``config.grid_shape``.
        robot_radius: m.
        arrive_distance: m.
        origin_xy: ``(2,)`` where the current delivery began; None is ``robot_xy``.
        detour: The delivery's detour so far, a fraction of its shortest route (:attr:`Scene.detour`).
        route: ``(K, 2)`` the delivery's legible route, 2 ≤ K ≤ ``ROUTE_VERTICES`` vertices
            (:func:`legibot_jax.route.legible_route`; padded by repeating its end), which C_route tracks, or None
            (no route: C_route is 0).

    Raises:
        InputError / CapacityError naming the field; ``planner.grid_resolution`` for a grid too coarse
        (:func:`grid_error_bound` above ``MAX_GRID_ERROR``), ``planner.grid_shape`` for one too small.
    """
    g, gm = _pad(goals, config.max_goals, 2, "goals")
    if gm.sum() == 0:
        raise InputError("goals", "at least one goal", 0)
    if not (isinstance(target, (int, np.integer)) and 0 <= int(target) < int(gm.sum())):
        raise InputError("target", f"a goal index in [0, {int(gm.sum())})", target)
    o, om = _pad(np.zeros((0, 4)) if observers is None else observers, config.max_observers, 4, "observers")
    if om.any() and not np.all((o[om, 3] > 0) & (o[om, 3] <= 2 * np.pi + 1e-6)):
        raise InputError("observers.fov", "a field of view in (0, 2π] rad", o[om, 3].tolist())
    if not (-1 <= int(target_observer) < max(int(om.sum()), 1)) or (target_observer >= 0 and not om.any()):
        raise InputError("target_observer", f"-1 or an observer index < {int(om.sum())}", target_observer)
    c, cm = _pad(np.zeros((0, 3)) if circles is None else circles, config.max_circles, 3, "circles")
    if np.any(c[cm, 2] < 0):
        raise InputError("circles.radius", "radii ≥ 0", c[cm, 2].tolist())
    cv = np.zeros((config.max_circles, 2), np.float32)
    if circle_vel is not None:
        v = np.asarray(circle_vel, np.float32).reshape(-1, 2)
        if len(v) != int(cm.sum()) or not np.all(np.isfinite(v)):
            raise InputError("circle_vel", f"{int(cm.sum())} finite (vx, vy) rows", v.shape)
        cv[: len(v)] = v
    sc = np.asarray(np.zeros((0, 3)) if static_circles is None else static_circles, np.float64).reshape(-1, 3)
    if not np.all(np.isfinite(sc)):
        raise InputError("static_circles", "finite numbers", sc.tolist())
    if np.any(sc[:, 2] < 0):
        raise InputError("static_circles.radius", "radii ≥ 0", sc[:, 2].tolist())
    s = np.asarray(np.zeros((0, 4)) if segments is None else segments, np.float64).reshape(-1, 4)
    if len(s) > config.max_segments:
        raise CapacityError("segments", f"at most {config.max_segments} entries (raise planner.max_segments)", len(s))
    if not np.all(np.isfinite(s)):
        raise InputError("segments", "finite numbers", s.tolist())
    rxy = np.asarray(robot_xy, np.float32).reshape(2)
    rv = np.asarray(robot_vel, np.float32).reshape(2)
    oxy = rxy if origin_xy is None else np.asarray(origin_xy, np.float32).reshape(2)
    for name, val in (("robot.xy", rxy), ("robot.vel", rv), ("origin_xy", oxy), ("detour", np.float32(detour)),
                      ("robot.yaw", np.float32(robot_yaw)),
                      ("robot.radius", np.float32(robot_radius)), ("robot.arrive_distance", np.float32(arrive_distance))):
        if not np.all(np.isfinite(val)):
            raise InputError(name, "finite numbers", np.asarray(val).tolist())
    if robot_radius < 0:
        raise InputError("robot.radius", "a radius ≥ 0", robot_radius)
    lane = np.zeros((ROUTE_VERTICES, 2), np.float32) if route is None else pad_route(route)
    if grid is not None:
        sdf, origin, res = grid
        sdf = np.asarray(sdf, np.float32)
        if sdf.shape != tuple(config.grid_shape):
            raise InputError("grid", f"a distance grid of shape {config.grid_shape} (planner.grid_shape)", sdf.shape)
        if not np.all(np.isfinite(sdf)) or not (res > 0):
            raise InputError("grid", "finite distances and a positive resolution", res)
    has_static = len(sc) > 0 or len(s) > 0
    if grid is None and not has_static:
        sdf = _far_grid(tuple(config.grid_shape))
        origin, res, enabled = np.zeros(2, np.float32), np.float32(1.0), False
    else:
        res_used = float(grid[2]) if grid is not None else float(config.grid_resolution)
        if grid_error_bound(res_used, robot_radius) > MAX_GRID_ERROR:
            field = "grid.resolution" if grid is not None else "planner.grid_resolution"
            raise InputError(field, f"a cell size whose bilinear error h²/(8·max(r, 0.1 m)) is ≤ {MAX_GRID_ERROR} m",
                             res_used)
        if grid is None and tuple(config.grid_shape) == (1, 1):
            need = static_grid_shape(sc, s, config.grid_resolution)
            raise InputError("planner.grid_shape", f"a grid for the static obstacles, e.g. {need} "
                             "(Scenario.config sizes it)", config.grid_shape)
        if has_static:
            sdf, origin, res = bake_static_grid(tuple(config.grid_shape), config.grid_resolution, sc, s, grid)
        else:  # a map alone is used as it is
            origin, res = np.asarray(origin, np.float32).reshape(2), np.float32(res)
        enabled = True
    # every array below is make_scene's own (the caller's may be updated in place while the transfer runs)
    small = (g, gm, np.int32(target), o, om, np.int32(target_observer), c, cv, cm,
             np.array(origin, np.float32).reshape(2), np.float32(res), np.bool_(enabled), rxy.copy(),
             np.float32(robot_yaw), rv.copy(), np.float32(robot_radius), np.float32(arrive_distance), oxy.copy(),
             np.float32(detour), lane, np.bool_(route is not None))
    d = _to_device(small)
    return Scene(*d[:9], _device_grid(sdf), *d[9:])


#: Moves a scene's small leaves to the device in one dispatch: a jitted identity transfers numpy inputs in C++
#: (≈ 0.1 ms for 18 leaves on the project's 2-core CPU, where ``jax.device_put`` of the same tuple takes
#: ≈ 0.7 ms, as much as a third of a warm replan). The outputs are uncommitted device arrays, as device_put's.
_to_device = jax.jit(lambda leaves: leaves)


@functools.lru_cache(maxsize=8)
def _far_grid(shape: tuple[int, int]) -> np.ndarray:
    """The distance grid of a scene without static obstacles or map (disabled: every cell reads 1 km)."""
    out = np.full(shape, 1e3, np.float32)
    out.setflags(write=False)
    return out


#: The device copy of the last few read-only distance grids make_scene used, by the identity of their numpy
#: array (:func:`bake_static_grid` returns the same read-only array for an unchanged static part).
_DEVICE_GRIDS: dict = {}


def _device_grid(sdf: np.ndarray) -> jax.Array:
    """``sdf`` on the device. A read-only grid (a baked static part, or the disabled grid) is copied once, not
    at every replan (a restaurant's is ~0.7 MB); a writeable one (a caller's map, which it may update in
    place) is copied every time, from a copy of its own (on CPU ``device_put`` may share an aligned numpy
    buffer instead of copying it). Device arrays are immutable, so scenes share the copy."""
    if sdf.flags.writeable:
        return jax.device_put(sdf.copy())
    hit = _DEVICE_GRIDS.get(id(sdf))
    if hit is not None and hit[0] is sdf:
        return hit[1]
    if len(_DEVICE_GRIDS) > 16:
        _DEVICE_GRIDS.clear()
    dev = jax.device_put(sdf)  # float32 on every path: baked, disabled or a validated map
    _DEVICE_GRIDS[id(sdf)] = (sdf, dev)
    return dev


# ---- parsing --------------------------------------------------------------------------------

#: Largest magnitude of any number in a scenario file (coordinates m, speeds m/s, angles deg, times s):
#: beyond it float32 loses centimetres, and 1e300 would overflow to inf in the planner.
MAX_ABS_VALUE = 1e4


class _Parser:
    def __init__(self, source: str):
        self.source = source

    def err(self, field: str, expected: str, got: Any = None) -> InputError:
        return InputError(field, expected, got, source=self.source)

    def table(self, d: Any, field: str, keys: set[str]) -> dict:
        if not isinstance(d, dict):
            raise self.err(field, "a table", type(d).__name__)
        for k in d:
            if k not in keys:
                raise self.err(f"{field}.{k}" if field else k, f"a known key ({', '.join(sorted(keys))})",
                               "unknown key")
        return d

    def num(self, d: dict, key: str, field: str, default: float | None = None, *, lo: float | None = None,
            hi: float | None = None, lo_open: bool = False) -> float:
        name = f"{field}.{key}"
        if key not in d:
            if default is None:
                raise self.err(name, "a number (required)", "missing")
            return float(default)
        v = d[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.err(name, "a number", v)
        v = float(v)
        if not math.isfinite(v):
            raise self.err(name, "a finite number", v)
        if abs(v) > MAX_ABS_VALUE:
            raise self.err(name, f"a number within ±{MAX_ABS_VALUE:g} (the documented maximum)", v)
        if lo is not None and (v < lo or (lo_open and v == lo)):
            raise self.err(name, f"a number {'>' if lo_open else '≥'} {lo}" + (f" and ≤ {hi}" if hi is not None else ""), v)
        if hi is not None and v > hi:
            raise self.err(name, f"a number ≤ {hi}", v)
        return v

    def vec(self, v: Any, n: int, field: str) -> np.ndarray:
        if (not isinstance(v, list) or len(v) != n
                or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in v)):
            raise self.err(field, f"a list of {n} numbers", v)
        a = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(a)):
            raise self.err(field, "finite numbers", v)
        if np.any(np.abs(a) > MAX_ABS_VALUE):
            raise self.err(field, f"numbers within ±{MAX_ABS_VALUE:g} (the documented maximum)", [float(x) for x in v])
        return a

    def rows(self, v: Any, n: int, field: str) -> np.ndarray:
        if not isinstance(v, list):
            raise self.err(field, f"a list of [{n} numbers] rows", v)
        return np.array([self.vec(r, n, f"{field}[{i}]") for i, r in enumerate(v)]).reshape(-1, n)

    def string(self, d: dict, key: str, field: str, default: str | None = None) -> str:
        if key not in d:
            if default is None:
                raise self.err(f"{field}{key}", "a string (required)", "missing")
            return default
        if not isinstance(d[key], str) or not d[key]:
            raise self.err(f"{field}{key}", "a non-empty string", d[key])
        return d[key]

    def boolean(self, d: dict, key: str, field: str) -> bool:
        v = d.get(key, False)
        if not isinstance(v, bool):
            raise self.err(f"{field}.{key}", "true or false", v)
        return v


def parse_scenario(data: dict, source: str = "<scenario>", base_dir: Path | None = None) -> Scenario:
    """Validate a parsed TOML document and build a :class:`Scenario`.

    Raises:
        InputError: naming the first offending field (and the source file).
    """
    p = _Parser(source)
    p.table(data, "", _TOP_KEYS)
    name = p.string(data, "name", "")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise p.err("description", "a string", description)

    if "robot" not in data:
        raise p.err("robot", "a [robot] table (required)", "missing")
    r = p.table(data["robot"], "robot", _ROBOT_KEYS)
    if "xy" not in r:
        raise p.err("robot.xy", "a list of 2 numbers (required)", "missing")
    kin = r.get("kinematics", "holonomic")
    try:
        check_kinematics(kin, "robot.kinematics")
    except InputError as e:
        raise p.err(e.field, e.expected, kin) from None
    robot = RobotSpec(
        xy=p.vec(r["xy"], 2, "robot.xy"),
        yaw=math.radians(p.num(r, "yaw_deg", "robot", 0.0)),
        radius=p.num(r, "radius", "robot", 0.3, lo=0.0),
        max_speed=p.num(r, "max_speed", "robot", 0.5, lo=0.0, hi=0.55, lo_open=True),
        max_accel=p.num(r, "max_accel", "robot", 0.5, lo=0.0, hi=0.55, lo_open=True),
        arrive_distance=p.num(r, "arrive_distance", "robot", 1.0, lo=0.0, lo_open=True),
        kinematics=kin,
    )

    goals_raw = data.get("goals")
    if not isinstance(goals_raw, list) or not goals_raw:
        raise p.err("goals", "one or more [[goals]] tables", "none" if goals_raw is None else goals_raw)
    goals = []
    for i, gd in enumerate(goals_raw):
        f = f"goals[{i}]"
        p.table(gd, f, _GOAL_KEYS)
        if "xy" not in gd:
            raise p.err(f"{f}.xy", "a list of 2 numbers (required)", "missing")
        goals.append(Goal(p.string(gd, "name", f"{f}.", f"goal-{i}"), p.vec(gd["xy"], 2, f"{f}.xy"),
                          p.boolean(gd, "target", f)))
    n_targets = sum(g.target for g in goals)
    if n_targets != 1:
        raise p.err("goals.target", "exactly one goal with target = true", f"{n_targets} targets")
    _unique([g.name for g in goals], "goals.name", p)

    observers = []
    for i, od in enumerate(data.get("observers", [])):
        f = f"observers[{i}]"
        p.table(od, f, _OBSERVER_KEYS)
        if "xy" not in od:
            raise p.err(f"{f}.xy", "a list of 2 numbers (required)", "missing")
        sched = p.rows(od.get("heading_schedule", []), 2, f"{f}.heading_schedule")
        if len(sched) and np.any(np.diff(sched[:, 0]) <= 0):
            raise p.err(f"{f}.heading_schedule", "rows [t_s, heading_deg] with increasing t", sched.tolist())
        sched = np.c_[sched[:, 0], np.radians(sched[:, 1])] if len(sched) else np.zeros((0, 2))
        observers.append(Observer(
            name=p.string(od, "name", f"{f}.", f"observer-{i}"),
            xy=p.vec(od["xy"], 2, f"{f}.xy"),
            heading=math.radians(p.num(od, "heading_deg", f, None)),
            fov=math.radians(p.num(od, "fov_deg", f, 120.0, lo=0.0, hi=360.0, lo_open=True)),
            target=p.boolean(od, "target", f),
            heading_schedule=sched,
        ))
    if sum(o.target for o in observers) > 1:
        raise p.err("observers.target", "at most one observer with target = true", "several")
    _unique([o.name for o in observers], "observers.name", p)

    obst = p.table(data.get("obstacles", {}), "obstacles", _OBSTACLE_KEYS)
    circles = p.rows(obst.get("circles", []), 3, "obstacles.circles")
    for i, c in enumerate(circles):
        if c[2] < 0:
            raise p.err(f"obstacles.circles[{i}]", "a radius ≥ 0 (third number)", float(c[2]))
    segments = p.rows(obst.get("segments", []), 4, "obstacles.segments")
    grid = None
    if "map" in obst:
        mp = obst["map"]
        if not isinstance(mp, str):
            raise p.err("obstacles.map", "a path to a map_server YAML file", mp)
        path = (base_dir or Path.cwd()) / mp
        grid = _load_grid(path, p)

    people = []
    for i, pd in enumerate(data.get("people", [])):
        f = f"people[{i}]"
        p.table(pd, f, _PEOPLE_KEYS)
        radius = p.num(pd, "radius", f, 0.3, lo=0.0)
        if "waypoints" in pd:
            w = p.rows(pd["waypoints"], 3, f"{f}.waypoints")
            if len(w) == 0 or np.any(np.diff(w[:, 0]) <= 0):
                raise p.err(f"{f}.waypoints", "rows [t_s, x, y] with increasing t", w.tolist())
        elif "xy" in pd:
            xy = p.vec(pd["xy"], 2, f"{f}.xy")
            v = p.vec(pd.get("velocity", [0.0, 0.0]), 2, f"{f}.velocity")
            w = np.array([[0.0, *xy], [600.0, *(xy + 600.0 * v)]])
        else:
            raise p.err(f"{f}", "either waypoints = [[t, x, y], ...] or xy (+ velocity)", "neither")
        people.append(Person(p.string(pd, "name", f"{f}.", f"person-{i}"), radius, w))

    planner = p.table(data.get("planner", {}), "planner", planner_keys())
    scn = Scenario(name=name, robot=robot, goals=tuple(goals), observers=tuple(observers),
                   circles=circles, segments=segments, people=tuple(people), planner=dict(planner),
                   grid=grid, description=description, source=source)
    try:  # validate the planner overrides now, with the file named
        scn.config
        scn.weights
    except InputError as e:  # weights live in the [planner] table: name the TOML key
        field = "planner." + e.field[len("weights."):] if e.field.startswith("weights.") else e.field
        raise InputError(field, e.expected, e.got, source=source) from None
    return scn


def _unique(names: list[str], field: str, p: _Parser) -> None:
    seen = set()
    for n in names:
        if n in seen:
            raise p.err(field, "unique names", n)
        seen.add(n)


def _load_grid(path: Path, p: _Parser):
    if not path.is_file():
        raise p.err("obstacles.map", "an existing map_server YAML file", str(path))
    occ = distance_grid(load_map_yaml(path))
    res = float(occ.resolution)
    return (np.asarray(occ.distance, np.float32), np.asarray(occ.origin, float) + 0.5 * res, res)


def builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped in ``legibot_jax/scenarios/``."""
    root = resources.files("legibot_jax") / "scenarios"
    return sorted(f.name[:-5] for f in root.iterdir() if f.name.endswith(".toml"))


def restaurant_scenarios() -> tuple[str, ...]:
    """The paper's restaurant set: the built-in ``restaurant-*`` scenarios (S1 and S2, both targets), sorted.

    The default of ``legibot demo`` and ``legibot compare``, and the set the quality tests and
    benchmarks report on.
    """
    return tuple(s for s in builtin_scenarios() if s.startswith("restaurant-"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a scenario from a TOML file or by built-in name (see :func:`builtin_scenarios`).

    Raises:
        InputError: a missing file, a TOML syntax error, or an invalid field (named).
    """
    s = str(name_or_path)
    path = Path(s)
    if not path.is_file():
        if s in builtin_scenarios():
            path = Path(str(resources.files("legibot_jax") / "scenarios" / f"{s}.toml"))
        else:
            raise InputError("scenario", f"an existing .toml file or a built-in name ({', '.join(builtin_scenarios())})",
                             s)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise InputError("TOML syntax", "a valid TOML document", str(e), source=str(path)) from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError("scenario", "a readable UTF-8 file", str(e), source=str(path)) from None
    return parse_scenario(data, source=str(path), base_dir=path.parent)
