"""Offline replay: re-plan from a recorded ROS 2 bag.

:func:`replay_bag` reads a rosbag2 recording (an MCAP or sqlite3 file, or a bag
directory) with ``/odom``, ``/scan`` (optional), ``/map`` (optional) and people
detections as a ``geometry_msgs/PoseArray`` (``/humans``; orientation = head
heading), optionally ``/observer`` (``PoseStamped``) and ``/tf``. It runs the
perception that applies to those inputs — LIDAR log-odds mapping and the
planner's distance grid (:mod:`legibot_jax.perception.occupancy`) — and the
planner at a fixed replanning period of bag time, and writes the plans as JSON
beside the bag.

The mapping from bag to planner is deliberately thin:

* without a scenario, every person is a candidate goal (the table in front of
  them) and an observer; the target is ``target`` (an index into the PoseArray)
  or, when the bag has ``/observer``, the person nearest to it;
* with a scenario, goals, target, observers and static obstacles come from it,
  and the people in the bag are moving obstacles;
* scans (and ``/map``) become the distance grid, unless the scenario has its own.

Camera keypoints are not read from bags: turning them into people needs images,
depth and camera calibration (:mod:`legibot_jax.perception.people`), which a
bag of ``/odom`` and ``/scan`` does not have.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import jax
import numpy as np

from legibot_jax.errors import InputError
from legibot_jax.maps import distance_grid
from legibot_jax.outputs import write_json
from legibot_jax.perception.occupancy import LogOddsGrid
from legibot_jax.planner import LegibilityPlanner, plan_to_numpy
from legibot_jax.ros2.convert import RosDecoder, typestore
from legibot_jax.scenario import Scenario, load_scenario, make_scene
from legibot_jax.types import PlannerConfig, make_weights

#: Largest LIDAR grid built when the bag has no /map (the resolution is coarsened to fit).
_MAX_GRID_CELLS = 400 * 400


def default_out_path(bag: str | Path) -> Path:
    """``BAG_STEM.plans.json`` beside the bag (a file's stem, or a bag directory's name)."""
    bag = Path(bag)
    stem = bag.name if bag.is_dir() else bag.stem
    return bag.parent / f"{stem}.plans.json"


class DamagedBagError(InputError):
    """A bag that cannot be read to its end: corrupted bytes, a truncated file, or fewer messages than its index lists."""


@dataclasses.dataclass(frozen=True)
class BagContents:
    """What :func:`load_bag` read.

    Attributes:
        events: Time-ordered ``(bag time s, bus topic, bus message)``.
        messages_read: Messages of the wanted topics read and decoded.
        messages_indexed: Messages of those topics that the bag's index lists.
        damage: ``None`` for a bag read to its end; else what stopped the read (with ``salvage``).
        read_until_s: Bag time of the last message read (``None`` if none was).
    """

    events: list
    messages_read: int
    messages_indexed: int
    damage: str | None = None
    read_until_s: float | None = None

    def report(self) -> dict:
        """The read as a JSON-able dict (``plans.json``'s ``"bag_read"``)."""
        return {"messages_read": self.messages_read, "messages_indexed": self.messages_indexed,
                "complete": self.damage is None, "damage": self.damage, "read_until_s": self.read_until_s}


def read_bag(path: str | Path, people_topic: str = "/humans", *, salvage: bool = False
             ) -> list[tuple[float, str, object]]:
    """Decode the bag's relevant topics into time-ordered ``(bag time s, bus topic, bus message)``.

    See :func:`load_bag` (this returns its ``events``).

    Raises:
        InputError: The bag is missing or unreadable; :class:`DamagedBagError` for a damaged one.
    """
    return load_bag(path, people_topic, salvage=salvage).events


def load_bag(path: str | Path, people_topic: str = "/humans", *, salvage: bool = False) -> BagContents:
    """Read and decode a bag's relevant topics, and check that it was read to its end.

    A damaged bag (corrupted bytes, a truncated file) makes the reader fail part-way, in whatever way the
    damage leads it to (rosbags raises ``OverflowError``, ``MemoryError``, its ``ReaderError``, CDR errors…),
    or, where a damaged index hides messages, yield fewer messages than the index lists. Either way, with
    ``salvage`` the messages read before the damage are kept and the damage is reported in the result;
    without it, that is a :class:`DamagedBagError` naming the file and how far the read got. Flipped bytes
    inside a message's payload go unnoticed where the file has no checksums (rosbags writes MCAP chunks
    without CRCs).

    Args:
        path: A ``.mcap`` or ``.db3`` file, or a rosbag2 directory.
        people_topic: The PoseArray topic with the people.
        salvage: Keep what was read before damage instead of failing.

    Raises:
        InputError: The bag is missing, cannot be opened (with or without ``salvage``: nothing could be
            read), or ``people_topic`` has the wrong type. :class:`DamagedBagError`: damage, without ``salvage``.
    """
    try:
        from rosbags.highlevel import AnyReader
    except ImportError:
        raise ModuleNotFoundError("replay needs the 'rosbags' package: pip install 'legibot-jax[ros]'") from None

    path = Path(path)
    src = str(path)
    if not path.exists():
        raise InputError("bag", "an existing .mcap/.db3 file or rosbag2 directory", src)
    wanted = {"/tf", "/tf_static", "/odom", "/scan", "/map", "/observer", people_topic}
    dec = RosDecoder()
    out: list[tuple[float, str, object]] = []
    reader = AnyReader([path], default_typestore=typestore())
    try:
        reader.open()
    except Exception as e:  # noqa: BLE001 - a damaged file makes rosbags fail in many ways; all mean "unreadable"
        raise InputError("bag", "a readable ROS 2 bag (MCAP or sqlite3)", f"{type(e).__name__}: {e}",
                         source=src) from None
    n_read, last_ts, damage = 0, None, None
    try:
        conns = [c for c in reader.connections if c.topic in wanted]
        for c in conns:
            if c.topic == people_topic and c.msgtype != "geometry_msgs/msg/PoseArray":
                raise InputError(people_topic, "a geometry_msgs/msg/PoseArray topic", c.msgtype, source=src)
        n_indexed = sum(int(c.msgcount or 0) for c in conns)
        t0 = reader.start_time
        try:
            for conn, ts, raw in reader.messages(connections=conns):
                msg = reader.deserialize(raw, conn.msgtype)
                decoded = [(topic, bus_msg) for topic, bus_msg in dec.decode(conn.topic, msg)
                           if not (conn.topic == "/observer" and topic != "/observer")]
                out.extend(((ts - t0) * 1e-9, topic, bus_msg) for topic, bus_msg in decoded)
                n_read += 1
                last_ts = ts
        except Exception as e:  # noqa: BLE001 - see the docstring: damage surfaces as any exception
            damage = f"{type(e).__name__}: {e}"
        if damage is None and n_read < n_indexed:
            damage = f"the bag's index lists {n_indexed} messages but only {n_read} could be read"
    finally:
        try:
            reader.close()
        except Exception:  # noqa: BLE001 - closing a damaged file may fail too; the read is what matters
            pass
    until = None if last_ts is None else round((last_ts - t0) * 1e-9, 6)
    if damage is not None and not salvage:
        where = "before any message" if until is None else f"after {n_read} messages (bag time {until:g} s)"
        raise DamagedBagError("bag", f"an undamaged ROS 2 bag ({n_indexed} messages indexed; --salvage keeps "
                              "those read before the damage)", f"damaged {where}: {damage}", source=src)
    return BagContents(out, n_read, n_indexed, damage, until)


def _grid_for(events, scenario):
    """A LogOddsGrid for the bag (from /map's geometry, or covering odometry ± scan reach), or None."""
    if scenario is not None and scenario.grid is not None:
        return None
    maps = [m for _, t, m in events if t == "/map"]
    scans = [m for _, t, m in events if t == "/scan"]
    if maps:
        g = maps[0]
        grid = LogOddsGrid(g.origin, g.resolution, np.asarray(g.occupancy).shape)
        grid.seed(g)
        return grid
    if not scans:
        return None
    pts = np.array([m.pose[:2] for m in scans])
    reach = min(max(float(max(s.range_max for s in scans)), 1.0), 8.0)
    lo, hi = pts.min(axis=0) - reach, pts.max(axis=0) + reach
    res = 0.1
    while np.prod(np.ceil((hi - lo + 2.0) / res)) > _MAX_GRID_CELLS:
        res *= 1.5
    return LogOddsGrid.covering(lo, hi, res, margin=1.0)


def _finite(x):
    x = float(x)
    return x if math.isfinite(x) else None


def replay_bag(path: str | Path, out_path: str | Path | None = None, *, scenario=None, target: int = 0,
               planner: str = "legible", people_topic: str = "/humans", period: float | None = None,
               max_plans: int | None = None, config_overrides: dict | None = None, salvage: bool = False) -> dict:
    """Re-plan offline from a bag and write the plans as JSON.

    Args:
        path: The bag: a ``.mcap`` or ``.db3`` file, or a rosbag2 directory.
        out_path: Output JSON; default :func:`default_out_path`.
        scenario: Optional scenario (name, path or :class:`~legibot_jax.scenario.Scenario`) for goals,
            target, observers and static obstacles.
        target: Without a scenario, index of the target person in the PoseArray.
        planner: ``"legible"`` or ``"baseline"`` (λ_sim = λ_fov = 0).
        people_topic: The PoseArray topic with the people.
        period: Replanning period in bag time, s; default the planner's ``dt``.
        max_plans: Stop after this many plans.
        config_overrides: :class:`~legibot_jax.types.PlannerConfig` fields to override (e.g. a shorter horizon).
        salvage: Re-plan from the messages read before damage in the bag instead of failing (see
            :func:`load_bag`); the document's ``"bag_read"`` says how much was read.

    Returns:
        The JSON document written, plus ``"out"``: the path written.

    Raises:
        InputError: Unreadable bag, no ``/odom``, or bad arguments; :class:`DamagedBagError` for a damaged
            bag without ``salvage``. Nothing is written then.
    """
    if planner not in ("legible", "baseline"):
        raise InputError("planner", '"legible" or "baseline"', planner)
    if isinstance(scenario, (str, Path)):
        scenario = load_scenario(str(scenario))
    if scenario is not None and not isinstance(scenario, Scenario):
        raise InputError("scenario", "a scenario name, path or Scenario", type(scenario).__name__)
    if isinstance(target, bool) or not isinstance(target, int) or target < 0:
        raise InputError("target", "a person index ≥ 0", target)
    if max_plans is not None and (isinstance(max_plans, bool) or not isinstance(max_plans, int) or max_plans < 1):
        raise InputError("max_plans", "a positive integer", max_plans)
    contents = load_bag(path, people_topic, salvage=salvage)
    events = contents.events
    if not any(t == "/odom" for _, t, _ in events):
        before = "" if contents.damage is None else f" before the damage ({contents.damage})"
        raise InputError("bag", f"a bag with /odom (nav_msgs/msg/Odometry){before}", str(path))
    people = [m for _, t, m in events if t == "/humans"]
    if scenario is None and not any(len(h.xy) for h in people):
        raise InputError("bag", f"people on {people_topic} (needed for goals without --scenario)", str(path))

    grid = _grid_for(events, scenario)
    n_people = max((len(h.xy) for h in people), default=0)
    kw = dict(config_overrides or {})
    if scenario is not None:
        base = scenario.config
        kw.setdefault("max_circles", max(base.max_circles, len(scenario.circles) + n_people))
        cfg = dataclasses.replace(base, **kw)
        weights = scenario.weights
    else:
        kw.setdefault("max_goals", max(PlannerConfig().max_goals, n_people))
        kw.setdefault("max_observers", max(PlannerConfig().max_observers, n_people))
        kw.setdefault("max_speed", 0.35)  # Pepper's default MaxVelXY
        kw.setdefault("max_accel", 0.3)
        cfg = PlannerConfig(**kw)
        weights = make_weights()
    if grid is not None:
        cfg = dataclasses.replace(cfg, grid_shape=grid.shape)
    period = cfg.dt if period is None else float(period)
    if not period > 0:
        raise InputError("period", "a positive replanning period in s", period)
    lp = LegibilityPlanner(cfg)

    humans = observer = None
    last_t = -math.inf
    prev_plan = None
    plans = []
    for t, topic, msg in events:
        if topic == "/scan" and grid is not None:
            grid.update(msg)
        elif topic == "/humans":
            humans = msg
        elif topic == "/observer":
            observer = msg
        elif topic == "/odom" and t - last_t >= period - 1e-9:
            scene, tgt = _scene(cfg, scenario, msg, humans, observer, target, grid, distance_grid, make_scene)
            if scene is None:
                continue
            if prev_plan is None:
                lp.warmup(scene, weights)  # compile outside the timed call
            t_wall = time.perf_counter()
            plan = lp.plan(scene, weights, warm_start=prev_plan,
                           elapsed=None if prev_plan is None else t - last_t, baseline=planner == "baseline")
            plan = jax.block_until_ready(plan)
            latency = time.perf_counter() - t_wall
            prev_plan, last_t = plan, t
            p = plan_to_numpy(plan)
            plans.append({
                "t": round(t, 6), "stamp": msg.stamp,
                "robot": [float(msg.xy[0]), float(msg.xy[1]), float(msg.yaw)],
                "target": tgt, "goals": np.asarray(scene.goals)[np.asarray(scene.goal_mask)].tolist(),
                "path": np.asarray(p.path, float).tolist(), "status": int(p.status),
                "iterations": int(p.iterations), "latency_s": latency,
                "costs": {k: _finite(v) for k, v in p.costs.items()},
            })
            if max_plans is not None and len(plans) >= max_plans:
                break
    doc = {
        "bag": str(path), "planner": planner, "people_topic": people_topic, "period_s": period,
        "scenario": scenario.name if scenario is not None else None,
        "config": {"horizon": cfg.horizon, "dt": cfg.dt, "grid_shape": list(cfg.grid_shape)},
        "bag_read": contents.report(),
        "plans": plans,
    }
    out = Path(out_path) if out_path is not None else default_out_path(path)
    write_json(out, doc)
    doc["out"] = str(out)
    return doc


def _scene(cfg, scenario, odom, humans, observer, target, grid, distance_grid, make_scene):
    """The planner Scene at one odometry message, and the target index; (None, None) if no goal yet."""
    pxy = np.zeros((0, 2)) if humans is None else np.asarray(humans.xy, float).reshape(-1, 2)
    pvel = np.zeros((0, 2)) if humans is None else np.asarray(humans.vel, float).reshape(-1, 2)
    phead = np.zeros(0) if humans is None else np.asarray(humans.heading, float).reshape(-1)
    g = None
    if grid is not None:
        d = distance_grid(grid.to_occupancy_map(odom.stamp))
        g = (d.distance, np.asarray(d.origin, float) + 0.5 * d.resolution, d.resolution)
    common = dict(robot_xy=odom.xy, robot_yaw=odom.yaw, robot_vel=odom.vel_world)
    if scenario is not None:
        obs = scenario.observers_at(odom.stamp)
        circles = np.concatenate([scenario.circles.reshape(-1, 3), np.c_[pxy, np.full(len(pxy), 0.3)]])
        vel = np.concatenate([np.zeros((len(scenario.circles), 2)), pvel])
        tgt = scenario.target_index
        scene = make_scene(
            cfg, goals=np.array([gl.xy for gl in scenario.goals]), target=tgt,
            observers=np.array([[o.xy[0], o.xy[1], o.heading, o.fov] for o in obs]).reshape(-1, 4),
            target_observer=next((i for i, o in enumerate(obs) if o.target), -1), circles=circles,
            circle_vel=vel, segments=scenario.segments, grid=scenario.grid if scenario.grid is not None else g,
            robot_radius=scenario.robot.radius, arrive_distance=scenario.robot.arrive_distance, **common)
        return scene, tgt
    if len(pxy) == 0:
        return None, None
    tgt = target
    if observer is not None:
        tgt = int(np.argmin(np.linalg.norm(pxy - np.asarray(observer.xy, float), axis=1)))
    if tgt >= len(pxy):
        return None, None
    heading = np.where(np.isfinite(phead), phead, 0.0)
    observers = np.c_[pxy, heading, np.full(len(pxy), math.radians(120.0))]
    scene = make_scene(cfg, goals=pxy, target=tgt, observers=observers, target_observer=tgt, grid=g, **common)
    return scene, tgt
