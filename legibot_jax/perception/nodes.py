"""Perception on the stack bus: pose → depth → world → tracker → head pose → ``/humans``, ``/observer``;
scan → log-odds grid → ``/map`` (with the distance grid).

* :class:`PerceptionPipeline` — the people chain, independent of any bus.
* :class:`PeopleNode` — runs the pipeline on frames handed to it, with the robot pose from
  ``/odom`` and the target from ``/target``; publishes ``/humans`` and ``/observer``.
* :class:`GridNode` — subscribes to ``/scan`` and publishes ``/map``.
* :class:`SyntheticPerception` — :class:`~legibot_jax.perception.synthetic.SyntheticSensor` +
  the pipeline + the grid, one :meth:`~SyntheticPerception.step` per control tick.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from legibot_jax.geometry import wrap_angle
from legibot_jax.perception.camera import HeadCamera, pepper_head_camera
from legibot_jax.perception.keypoints import PoseDetections
from legibot_jax.maps import distance_grid
from legibot_jax.perception.occupancy import LogOddsGrid
from legibot_jax.perception.people import PeopleMeasurement, PeopleParams, measure_people
from legibot_jax.perception.synthetic import SyntheticSensor
from legibot_jax.perception.tracker import Tracker, TrackerParams
from legibot_jax.stack.messages import Humans, LaserScan, ObserverMsg, OccupancyMap, Odom, TargetMsg

#: Default observer field of view (the paper's 120°), rad.
DEFAULT_FOV = math.radians(120.0)


class PerceptionPipeline:
    """Keypoints + depth → tracked people (``Humans``) and the target observer (``ObserverMsg``).

    Args:
        camera: The head camera (default Pepper's).
        people: :class:`PeopleParams`.
        tracker: :class:`TrackerParams`.
        fov: Field of view given to the observer O*, rad.
        target_max_distance: A target position farther than this from every track matches none, m.
        target_switch_margin: The matched track changes only if another is closer by this much, m.
    """

    def __init__(self, camera: HeadCamera | None = None, *, people: PeopleParams = PeopleParams(),
                 tracker: TrackerParams = TrackerParams(), fov: float = DEFAULT_FOV,
                 target_max_distance: float = 1.5, target_switch_margin: float = 0.3):
        self.camera = camera or pepper_head_camera()
        self.people_params = people
        self.tracker = Tracker(tracker)
        self.fov = float(fov)
        self.target_max_distance = float(target_max_distance)
        self.target_switch_margin = float(target_switch_margin)
        self.target_track = -1
        self.last_measurement: PeopleMeasurement | None = None

    def process(self, stamp: float, detections: PoseDetections, depth, robot_xy, robot_yaw: float,
                pan: float = 0.0, tilt: float = 0.0) -> Humans:
        """Run one camera frame through the chain and return the confirmed tracks.

        Args:
            stamp: Frame time, s.
            detections: 2D poses of the frame.
            depth: Registered depth image ``(H, W)`` (m) or a lookup ``f(u, v)``.
            robot_xy, robot_yaw: Odometry pose of the base at ``stamp`` (world).
            pan, tilt: Head angles at ``stamp``, rad.
        """
        T = self.camera.world_from_optical(robot_xy, robot_yaw, pan, tilt)
        m = measure_people(detections, depth, self.camera, T, self.people_params)
        self.last_measurement = m
        ok = m.ok
        self.tracker.predict(stamp)
        in_view = self.in_view(self.tracker.x[:, :2], T)
        self.tracker.step(stamp, m.xy[ok], m.confidence[ok], m.heading[ok], m.heading_sigma[ok],
                          m.head_xy[ok], m.head_z[ok], in_view=in_view)
        return self.tracker.humans(stamp)

    def in_view(self, xy: np.ndarray, world_from_optical, height: float = 1.0, margin: float | None = None) -> np.ndarray:
        """``(T,)`` bool: whether a person at world ``xy`` ``(T, 2)`` would be in the camera's view
        (a point at ``height`` m inside the image by ``margin`` px — default a tenth of the width,
        as a person at the very edge is cut off — and within the depth range)."""
        if margin is None:
            margin = 0.1 * self.camera.intrinsics.width
        if len(xy) == 0:
            return np.zeros(0, bool)
        p = np.c_[xy, np.full(len(xy), height)]
        pc = world_from_optical.inverse().apply(p)
        uv, front = self.camera.intrinsics.project(pc)
        ok = front & (pc[:, 2] >= self.camera.min_depth) & (pc[:, 2] <= self.camera.max_depth)
        return ok & self.camera.intrinsics.in_image(np.nan_to_num(uv, nan=-1e9), margin)

    def match_target(self, target: TargetMsg | None) -> int:
        """Track ID of the target G*: its ``track_id`` if alive, else the track nearest ``target.xy``."""
        tr = self.tracker
        conf = tr.confirmed
        if target is None or not conf.any():
            return -1
        if target.track_id >= 0 and tr.index_of(target.track_id) >= 0:
            self.target_track = int(target.track_id)
            return self.target_track
        if target.xy is None:
            return self.target_track if tr.index_of(self.target_track) >= 0 else -1
        xy = tr.x[conf, :2]
        ids = tr.ids[conf]
        d = np.linalg.norm(xy - np.asarray(target.xy, float).reshape(1, 2), axis=1)
        best = int(np.argmin(d))
        if d[best] > self.target_max_distance:
            return -1
        cur = np.flatnonzero(ids == self.target_track)
        if len(cur) and d[cur[0]] <= self.target_max_distance and d[cur[0]] - d[best] < self.target_switch_margin:
            return self.target_track
        self.target_track = int(ids[best])
        return self.target_track

    def observer(self, stamp: float, target: TargetMsg | None) -> ObserverMsg | None:
        """O* = (head x, head y, heading) of the target's track with :attr:`fov`; None until known."""
        tid = self.match_target(target)
        if tid < 0:
            return None
        i = self.tracker.index_of(tid)
        h = float(self.tracker.heading[i])
        if not math.isfinite(h):
            return None
        return ObserverMsg(stamp=float(stamp), xy=self.tracker.head_xy()[i].copy(), heading=h, fov=self.fov,
                           track_id=int(tid))


class PeopleNode:
    """Bus node: frames in (by :meth:`on_frame`), ``/humans`` and ``/observer`` out.

    The robot pose comes from the latest ``/odom`` unless given, the target from the latest
    ``/target`` (or ``default_target``).

    Args:
        bus: A :class:`~legibot_jax.stack.bus.Bus`.
        pipeline: The :class:`PerceptionPipeline`.
        default_target: Used while no ``/target`` has been published.
    """

    def __init__(self, bus, pipeline: PerceptionPipeline | None = None, default_target: TargetMsg | None = None):
        self.bus = bus
        self.pipeline = pipeline or PerceptionPipeline()
        self.default_target = default_target

    def on_frame(self, stamp: float, detections: PoseDetections, depth, pan: float = 0.0, tilt: float = 0.0,
                 robot_xy=None, robot_yaw: float | None = None) -> tuple[Humans, ObserverMsg | None]:
        if robot_xy is None or robot_yaw is None:
            odom: Odom | None = self.bus.latest("/odom")
            if odom is None:
                raise RuntimeError("PeopleNode.on_frame needs a robot pose: pass it or publish /odom first")
            robot_xy, robot_yaw = odom.xy, odom.yaw
        humans = self.pipeline.process(stamp, detections, depth, robot_xy, robot_yaw, pan, tilt)
        self.bus.publish("/humans", humans)
        obs = self.pipeline.observer(stamp, self.bus.latest("/target", self.default_target))
        if obs is not None:
            self.bus.publish("/observer", obs)
        return humans, obs


class GridNode:
    """Bus node: ``/scan`` → :class:`LogOddsGrid` → ``/map`` (with ``distance``) every ``publish_every`` scans.

    Args:
        bus: A bus.
        grid: The grid to update.
        publish_every: Publish after this many scans.
        subscribe: Subscribe to ``/scan`` now (else call :meth:`on_scan` yourself).
    """

    def __init__(self, bus, grid: LogOddsGrid, publish_every: int = 1, subscribe: bool = True):
        self.bus = bus
        self.grid = grid
        self.publish_every = max(int(publish_every), 1)
        self._unsub = bus.subscribe("/scan", self.on_scan) if subscribe else None

    def on_scan(self, scan: LaserScan) -> OccupancyMap | None:
        self.grid.update(scan)
        if self.grid.scans % self.publish_every:
            return None
        m = distance_grid(self.grid.to_occupancy_map(scan.stamp))
        self.bus.publish("/map", m)
        return m

    def close(self) -> None:
        if self._unsub:
            self._unsub()


def _scenario_bounds(scn) -> tuple[np.ndarray, np.ndarray]:
    pts = [np.asarray(scn.robot.xy, float).reshape(1, 2)]
    segs = np.asarray(getattr(scn, "segments", np.zeros((0, 4))), float).reshape(-1, 4)
    pts += [segs[:, :2], segs[:, 2:]]
    circ = np.asarray(getattr(scn, "circles", np.zeros((0, 3))), float).reshape(-1, 3)
    pts += [circ[:, :2] - circ[:, 2:3], circ[:, :2] + circ[:, 2:3]]
    pts += [np.array([g.xy for g in scn.goals]).reshape(-1, 2), np.array([o.xy for o in scn.observers]).reshape(-1, 2)]
    for p in getattr(scn, "people", ()):
        pts.append(np.asarray(p.waypoints, float)[:, 1:3])
    allp = np.concatenate([p for p in pts if len(p)])
    return allp.min(0), allp.max(0)


class SyntheticPerception:
    """The whole perception stack on synthetic sensor data: one call per control tick.

    Args:
        scenario: The scenario whose ground truth is rendered.
        seed: Noise seed.
        camera: Head camera (default Pepper's).
        resolution: Grid cell size, m. The grid covers the scenario's bounding box plus ``margin``;
            its shape (:attr:`grid_shape`) is fixed for the run.
        margin: m.
        gaze: ``"target"`` pans (and slightly tilts) the head towards the target's track (or the
            target goal before one exists), as a real robot would; None keeps the head still.
        target: Target G*; default the scenario's target goal position. A ``/target`` message on
            the bus overrides it.
        map_every: Publish ``/map`` every this many sensing steps.
        rate: Sense at most this often (Hz, e.g. 10 for a camera's frame rate); a :meth:`step` sooner
            than ``1/rate`` after the last sensing one publishes nothing and returns the last
            messages. None (default) senses on every call.
        sensor_kw: Extra :class:`SyntheticSensor` arguments (``pixel_noise``, ``drop_prob``, ...).
        pipeline_kw: Extra :class:`PerceptionPipeline` arguments.
    """

    def __init__(self, scenario, seed: int = 0, *, camera: HeadCamera | None = None, resolution: float = 0.1,
                 margin: float = 1.0, gaze: str | None = "target", target: TargetMsg | None = None,
                 map_every: int = 1, rate: float | None = None, sensor_kw: dict | None = None,
                 pipeline_kw: dict | None = None):
        self.scenario = scenario
        self.camera = camera or pepper_head_camera()
        self.sensor = SyntheticSensor(scenario, camera=self.camera, seed=seed, **(sensor_kw or {}))
        self.pipeline = PerceptionPipeline(self.camera, **(pipeline_kw or {}))
        lo, hi = _scenario_bounds(scenario)
        self.grid = LogOddsGrid.covering(lo, hi, resolution, margin=margin)
        self.gaze = gaze
        if target is None:
            g = scenario.target_goal if hasattr(scenario, "target_goal") else next(g for g in scenario.goals if g.target)
            target = TargetMsg(stamp=0.0, name=g.name, xy=np.asarray(g.xy, float))
        self.target = target
        self.map_every = max(int(map_every), 1)
        self.rate = None if rate is None else float(rate)
        self._last_sense: float | None = None
        self.pan = 0.0
        self.tilt = 0.0
        self.steps = 0
        self.last: dict[str, Any] = {}

    @property
    def grid_shape(self) -> tuple[int, int]:
        return self.grid.shape

    @property
    def grid_origin(self) -> np.ndarray:
        """World xy of cell (0, 0)'s outer corner."""
        return self.grid.origin.copy()

    @property
    def grid_resolution(self) -> float:
        return self.grid.resolution

    def _aim(self, robot_xy, robot_yaw: float, target: TargetMsg) -> tuple[float, float]:
        pt = None
        tid = self.pipeline.match_target(target)
        if tid >= 0:
            pt = self.pipeline.tracker.head_xy()[self.pipeline.tracker.index_of(tid)]
        elif target.xy is not None:
            pt = np.asarray(target.xy, float)
        if pt is None:
            return self.pan, self.tilt
        d = pt - np.asarray(robot_xy, float)
        lim = self.camera.mount.pan_limits
        pan = float(np.clip(wrap_angle(math.atan2(d[1], d[0]) - robot_yaw), *lim))
        cam_z = float(self.camera.mount.pivot[2] + self.camera.mount.offset[2])
        tilt = float(np.clip(math.atan2(cam_z - 0.9, max(np.linalg.norm(d), 0.5)), *self.camera.mount.tilt_limits))
        return pan, tilt

    def step(self, t: float, robot_xy, robot_yaw: float, bus) -> dict[str, Any]:
        """Sense at time ``t`` from the robot pose and publish ``/humans``, ``/observer`` (once known), ``/map``.

        Args:
            t: Scenario time, s (non-decreasing).
            robot_xy: ``(2,)`` robot position, m.
            robot_yaw: rad.
            bus: The :class:`~legibot_jax.stack.bus.Bus` to publish on.

        Returns:
            ``{"humans": Humans, "observer": ObserverMsg | None, "map": OccupancyMap | None,
            "detections": PoseDetections, "scan": LaserScan}`` of this step.
        """
        if (self.rate is not None and self._last_sense is not None
                and t - self._last_sense < 1.0 / self.rate - 1e-9):
            return self.last
        self._last_sense = float(t)
        target = bus.latest("/target", None) or self.target
        if self.gaze == "target":
            self.pan, self.tilt = self._aim(robot_xy, float(robot_yaw), target)
        dets, depth, scan = self.sensor.observe(t, robot_xy, robot_yaw, self.pan, self.tilt)
        humans = self.pipeline.process(t, dets, depth, robot_xy, robot_yaw, self.pan, self.tilt)
        bus.publish("/humans", humans)
        obs = self.pipeline.observer(t, target)
        if obs is not None:
            bus.publish("/observer", obs)
        self.grid.update(scan)
        occ = None
        if self.steps % self.map_every == 0:
            occ = distance_grid(self.grid.to_occupancy_map(t))
            bus.publish("/map", occ)
        self.steps += 1
        self.last = {"humans": humans, "observer": obs, "map": occ, "detections": dets, "scan": scan}
        return self.last
