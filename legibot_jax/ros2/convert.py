"""The one mapping between stack-bus messages and real ROS 2 message types.

Recording (:mod:`legibot_jax.ros2.record`), replay (:mod:`legibot_jax.ros2.replay`)
and the live rclpy adapter (:mod:`legibot_jax.ros2.live`) all go through
:class:`RosEncoder` and :class:`RosDecoder`, so the topic/type table below is the
whole contract. Messages are the typed dataclasses of a ``rosbags`` typestore
(ROS 2 Humble definitions), which serialise to standard CDR.

=====================  ==================================  =====================
topic                  ROS 2 type                          frame
=====================  ==================================  =====================
``/odom``              nav_msgs/msg/Odometry               odom → base_link
``/cmd_vel``           geometry_msgs/msg/Twist             base_link
``/plan``              nav_msgs/msg/Path                   map
``/expected_paths``    visualization_msgs/msg/MarkerArray  map
``/humans``            geometry_msgs/msg/PoseArray         map
``/observer``          geometry_msgs/msg/PoseStamped       map
``/scan``              sensor_msgs/msg/LaserScan           laser
``/map``               nav_msgs/msg/OccupancyGrid          map
``/tf``                tf2_msgs/msg/TFMessage              map → odom → base_link → laser
=====================  ==================================  =====================

Frames follow REP-103/105: x forward, y left, z up, yaw counter-clockwise; the
stack's world frame is ``map``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from legibot_jax.geometry import se2_compose as compose, se2_invert as invert
from legibot_jax.stack import messages as m

#: Bus topic → ROS 2 message type written for it.
TOPIC_MSGTYPES: dict[str, str] = {
    "/odom": "nav_msgs/msg/Odometry",
    "/cmd_vel": "geometry_msgs/msg/Twist",
    "/plan": "nav_msgs/msg/Path",
    "/expected_paths": "visualization_msgs/msg/MarkerArray",
    "/humans": "geometry_msgs/msg/PoseArray",
    "/observer": "geometry_msgs/msg/PoseStamped",
    "/scan": "sensor_msgs/msg/LaserScan",
    "/map": "nav_msgs/msg/OccupancyGrid",
    "/tf": "tf2_msgs/msg/TFMessage",
}

#: Marker colours (r, g, b, a) of the expected paths, as in the paper's Fig. 1.
TARGET_RGBA = (0.0, 0.8, 0.0, 1.0)
OTHER_RGBA = (0.9, 0.0, 0.0, 1.0)
#: LINE_STRIP width of the expected paths, m.
LINE_WIDTH = 0.04
#: Marker namespace of the expected paths.
MARKER_NS = "expected_paths"
#: Field of view given to observers decoded from a PoseStamped (which has none), rad.
DEFAULT_FOV = math.radians(120.0)


@dataclass(frozen=True)
class Frames:
    """TF frame names."""

    map: str = "map"
    odom: str = "odom"
    base: str = "base_link"
    laser: str = "laser"


@functools.lru_cache(maxsize=None)
def typestore(store: str = "ros2_humble"):
    """The rosbags typestore with the ROS 2 message definitions (Humble by default)."""
    try:
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise ModuleNotFoundError("ROS 2 bags need the 'rosbags' package: pip install 'legibot-jax[ros]'") from None

    return get_typestore(Stores(store))


# ---- small geometry helpers ----------------------------------------------------------------------

def yaw_to_quat(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` about z."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def quat_to_yaw(x: float, y: float, z: float, w: float) -> float:
    """Yaw (rotation about z) of a quaternion; 0 for the all-zero quaternion."""
    if x == y == z == w == 0.0:
        return 0.0
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def stamp_to_ns(stamp: float, offset: float = 0.0) -> int:
    """Seconds (plus ``offset``) to non-negative integer nanoseconds."""
    return max(0, int(round((float(stamp) + offset) * 1e9)))


class RosEncoder:
    """Bus message → ROS 2 messages.

    Args:
        store: rosbags typestore name.
        frames: Frame names.
        map_from_odom: The ``map → odom`` transform (x, y, yaw); bus poses are in ``map``.
        time_offset: Seconds added to every bus stamp (e.g. the Unix time of the run's t = 0).
    """

    def __init__(self, store: str = "ros2_humble", frames: Frames = Frames(),
                 map_from_odom=(0.0, 0.0, 0.0), time_offset: float = 0.0):
        self.ts = typestore(store)
        self.frames = frames
        self.map_from_odom = tuple(float(v) for v in map_from_odom)
        self.time_offset = float(time_offset)
        self._last_odom: m.Odom | None = None
        T = self.ts.types
        self._T = T

    # -- building blocks ---------------------------------------------------------------------------------
    def _time(self, ns: int):
        return self._T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def _header(self, ns: int, frame: str):
        return self._T["std_msgs/msg/Header"](stamp=self._time(ns), frame_id=frame)

    def _point(self, x: float, y: float, z: float = 0.0):
        return self._T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=float(z))

    def _quat(self, yaw: float):
        qx, qy, qz, qw = yaw_to_quat(float(yaw))
        return self._T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw)

    def _pose(self, x: float, y: float, yaw: float):
        return self._T["geometry_msgs/msg/Pose"](position=self._point(x, y), orientation=self._quat(yaw))

    def _vec3(self, x: float = 0.0, y: float = 0.0, z: float = 0.0):
        return self._T["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))

    def _tf(self, ns: int, parent: str, child: str, pose: tuple[float, float, float]):
        T = self._T
        tr = T["geometry_msgs/msg/Transform"](translation=self._vec3(pose[0], pose[1]), rotation=self._quat(pose[2]))
        return T["geometry_msgs/msg/TransformStamped"](header=self._header(ns, parent), child_frame_id=child,
                                                       transform=tr)

    def _color(self, rgba):
        return self._T["std_msgs/msg/ColorRGBA"](r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])

    def _marker(self, ns: int, mid: int, mtype: int, action: int, points=(), rgba=(0.0, 0.0, 0.0, 0.0),
                text: str = ""):
        T = self._T
        u8 = np.zeros(0, np.uint8)
        return T["visualization_msgs/msg/Marker"](
            header=self._header(ns, self.frames.map), ns=MARKER_NS, id=int(mid), type=int(mtype),
            action=int(action), pose=self._pose(0.0, 0.0, 0.0), scale=self._vec3(LINE_WIDTH, 0.0, 0.0),
            color=self._color(rgba), lifetime=T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0),
            frame_locked=False, points=[self._point(x, y) for x, y in points], colors=[], texture_resource="",
            texture=T["sensor_msgs/msg/CompressedImage"](header=self._header(ns, ""), format="", data=u8),
            uv_coordinates=[], text=text, mesh_resource="",
            mesh_file=T["visualization_msgs/msg/MeshFile"](filename="", data=u8), mesh_use_embedded_materials=False)

    # -- the mapping -------------------------------------------------------------------------------------
    def encode(self, topic: str, msg) -> list[tuple[str, int, object]]:
        """Encode one bus message.

        Returns:
            ``(ros topic, timestamp ns, ROS message)`` triples: none for topics
            without a ROS mapping (``/target``), two for ``/odom`` and ``/scan`` (a ``/tf`` first).
        """
        fn = getattr(self, "_enc_" + topic.strip("/"), None)
        return [] if fn is None else fn(msg)

    def _enc_odom(self, o: m.Odom):
        T, f = self._T, self.frames
        ns = stamp_to_ns(o.stamp, self.time_offset)
        self._last_odom = o
        pose_odom = compose(invert(self.map_from_odom), (float(o.xy[0]), float(o.xy[1]), float(o.yaw)))
        c, s = math.cos(o.yaw), math.sin(o.yaw)
        vx, vy = float(o.vel_world[0]), float(o.vel_world[1])
        body = (c * vx + s * vy, -s * vx + c * vy)  # REP-105: Odometry.twist is in child_frame_id
        z36 = np.zeros(36, np.float64)
        odom = T["nav_msgs/msg/Odometry"](
            header=self._header(ns, f.odom), child_frame_id=f.base,
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=self._pose(*pose_odom), covariance=z36),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](
                twist=T["geometry_msgs/msg/Twist"](linear=self._vec3(*body), angular=self._vec3(0, 0, o.omega)),
                covariance=z36.copy()))
        tf = T["tf2_msgs/msg/TFMessage"](transforms=[self._tf(ns, f.map, f.odom, self.map_from_odom),
                                                     self._tf(ns, f.odom, f.base, pose_odom)])
        return [("/tf", ns, tf), ("/odom", ns, odom)]  # tf first: readers see map → odom before the pose

    def _enc_cmd_vel(self, c: m.CmdVel):
        ns = stamp_to_ns(c.stamp, self.time_offset)
        tw = self._T["geometry_msgs/msg/Twist"](linear=self._vec3(c.vx, c.vy), angular=self._vec3(0, 0, c.wz))
        return [("/cmd_vel", ns, tw)]

    def _enc_plan(self, p: m.PlanMsg):
        T = self._T
        ns = stamp_to_ns(p.stamp, self.time_offset)
        path = np.asarray(p.path, float).reshape(-1, 2)
        d = np.diff(path, axis=0)
        yaws = np.arctan2(d[:, 1], d[:, 0]) if len(d) else np.zeros(0)
        yaws = np.append(yaws, yaws[-1] if len(yaws) else 0.0)
        poses = [T["geometry_msgs/msg/PoseStamped"](
            header=self._header(stamp_to_ns(p.stamp + k * p.dt, self.time_offset), self.frames.map),
            pose=self._pose(x, y, yaw)) for k, ((x, y), yaw) in enumerate(zip(path, yaws))]
        return [("/plan", ns, T["nav_msgs/msg/Path"](header=self._header(ns, self.frames.map), poses=poses))]

    def _enc_expected_paths(self, e: m.ExpectedPaths):
        Mk = self._T["visualization_msgs/msg/Marker"]
        ns = stamp_to_ns(e.stamp, self.time_offset)
        markers = [self._marker(ns, 0, Mk.LINE_STRIP, Mk.DELETEALL)]
        paths = np.asarray(e.paths, float)
        for i, path in enumerate(paths):
            name = e.names[i] if i < len(e.names) else f"goal{i}"
            markers.append(self._marker(ns, i, Mk.LINE_STRIP, Mk.ADD, path.reshape(-1, 2),
                                        TARGET_RGBA if i == e.target else OTHER_RGBA, str(name)))
        return [("/expected_paths", ns, self._T["visualization_msgs/msg/MarkerArray"](markers=markers))]

    def _enc_humans(self, h: m.Humans):
        ns = stamp_to_ns(h.stamp, self.time_offset)
        poses = []
        for xy, vel, hd in zip(np.asarray(h.xy, float).reshape(-1, 2), np.asarray(h.vel, float).reshape(-1, 2),
                               np.asarray(h.heading, float).reshape(-1)):
            if not math.isfinite(hd):
                hd = math.atan2(vel[1], vel[0]) if math.hypot(*vel) > 0.05 else 0.0
            poses.append(self._pose(xy[0], xy[1], hd))
        return [("/humans", ns, self._T["geometry_msgs/msg/PoseArray"](header=self._header(ns, self.frames.map),
                                                                         poses=poses))]

    def _enc_observer(self, o: m.ObserverMsg):
        ns = stamp_to_ns(o.stamp, self.time_offset)
        ps = self._T["geometry_msgs/msg/PoseStamped"](header=self._header(ns, self.frames.map),
                                                       pose=self._pose(o.xy[0], o.xy[1], o.heading))
        return [("/observer", ns, ps)]

    def _enc_scan(self, s: m.LaserScan):
        T, f = self._T, self.frames
        ns = stamp_to_ns(s.stamp, self.time_offset)
        r = np.asarray(s.ranges, np.float32).reshape(-1)
        scan = T["sensor_msgs/msg/LaserScan"](
            header=self._header(ns, f.laser), angle_min=float(s.angle_min),
            angle_max=float(s.angle_min + max(len(r) - 1, 0) * s.angle_increment),
            angle_increment=float(s.angle_increment), time_increment=0.0, scan_time=0.0,
            range_min=float(s.range_min), range_max=float(s.range_max), ranges=r, intensities=np.zeros(0, np.float32))
        pose = tuple(float(v) for v in np.asarray(s.pose, float).reshape(3))
        if self._last_odom is not None:
            o = self._last_odom
            base = (float(o.xy[0]), float(o.xy[1]), float(o.yaw))
            tf = T["tf2_msgs/msg/TFMessage"](transforms=[self._tf(ns, f.base, f.laser, compose(invert(base), pose))])
        else:  # no odometry yet: place the laser directly in the map
            tf = T["tf2_msgs/msg/TFMessage"](transforms=[self._tf(ns, f.map, f.laser, pose)])
        return [("/tf", ns, tf), ("/scan", ns, scan)]

    def _enc_map(self, g: m.OccupancyMap):
        T = self._T
        ns = stamp_to_ns(g.stamp, self.time_offset)
        occ = np.asarray(g.occupancy)
        h, w = occ.shape
        info = T["nav_msgs/msg/MapMetaData"](map_load_time=self._time(ns), resolution=float(g.resolution),
                                             width=int(w), height=int(h),
                                             origin=self._pose(g.origin[0], g.origin[1], 0.0))
        grid = T["nav_msgs/msg/OccupancyGrid"](header=self._header(ns, self.frames.map), info=info,
                                               data=occ.astype(np.int8).reshape(-1))
        return [("/map", ns, grid)]


def _t(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


class RosDecoder:
    """ROS 2 messages → bus messages (the inverse of :class:`RosEncoder` on the topics it writes).

    Stateful: ``/tf`` updates the ``map → odom`` and ``base_link → laser``
    transforms, ``/odom`` gives the pose a ``/scan`` is taken from, and successive
    ``/humans`` PoseArrays of equal length give velocities by finite differences
    (track IDs are the indices; a PoseArray carries no IDs).

    Args:
        frames: Frame names.
        time_offset: Seconds subtracted from every ROS stamp.
    """

    def __init__(self, frames: Frames = Frames(), time_offset: float = 0.0):
        self.frames = frames
        self.time_offset = float(time_offset)
        self.map_from_odom = (0.0, 0.0, 0.0)
        self.base_from_laser = (0.0, 0.0, 0.0)
        self.map_from_laser: tuple[float, float, float] | None = None
        self.last_odom: m.Odom | None = None
        self._last_humans: m.Humans | None = None

    def decode(self, topic: str, msg) -> list[tuple[str, object]]:
        """Decode one ROS message by its type. Returns ``(bus topic, bus message)`` pairs (possibly none)."""
        kind = getattr(msg, "__msgtype__", type(msg).__name__)
        fn = {
            "tf2_msgs/msg/TFMessage": self._dec_tf,
            "nav_msgs/msg/Odometry": self._dec_odom,
            "geometry_msgs/msg/Twist": self._dec_twist,
            "nav_msgs/msg/Path": self._dec_path,
            "visualization_msgs/msg/MarkerArray": self._dec_markers,
            "geometry_msgs/msg/PoseArray": self._dec_posearray,
            "geometry_msgs/msg/PoseStamped": self._dec_posestamped,
            "sensor_msgs/msg/LaserScan": self._dec_scan,
            "nav_msgs/msg/OccupancyGrid": self._dec_grid,
        }.get(kind)
        return [] if fn is None else fn(topic, msg)

    def _s(self, header) -> float:
        return _t(header.stamp) - self.time_offset

    @staticmethod
    def _pose(p) -> tuple[float, float, float]:
        q = p.orientation
        return float(p.position.x), float(p.position.y), quat_to_yaw(q.x, q.y, q.z, q.w)

    def _dec_tf(self, topic, msg):
        f = self.frames
        for t in msg.transforms:
            tr, q = t.transform.translation, t.transform.rotation
            pose = (float(tr.x), float(tr.y), quat_to_yaw(q.x, q.y, q.z, q.w))
            parent, child = t.header.frame_id.lstrip("/"), t.child_frame_id.lstrip("/")
            if (parent, child) == (f.map, f.odom):
                self.map_from_odom = pose
            elif (parent, child) == (f.base, f.laser):
                self.base_from_laser, self.map_from_laser = pose, None
            elif (parent, child) == (f.map, f.laser):
                self.map_from_laser = pose
        return []

    def _dec_odom(self, topic, msg):
        x, y, yaw = compose(self.map_from_odom, self._pose(msg.pose.pose))
        tw = msg.twist.twist
        c, s = math.cos(yaw), math.sin(yaw)
        bx, by = float(tw.linear.x), float(tw.linear.y)
        o = m.Odom(self._s(msg.header), np.array([x, y]), yaw, np.array([c * bx - s * by, s * bx + c * by]),
                   float(tw.angular.z))
        self.last_odom = o
        return [("/odom", o)]

    def _dec_twist(self, topic, msg):
        stamp = self.last_odom.stamp if self.last_odom is not None else 0.0
        return [("/cmd_vel", m.CmdVel(stamp, float(msg.linear.x), float(msg.linear.y), float(msg.angular.z)))]

    def _dec_path(self, topic, msg):
        path = np.array([[p.pose.position.x, p.pose.position.y] for p in msg.poses], float).reshape(-1, 2)
        dt = _t(msg.poses[1].header.stamp) - _t(msg.poses[0].header.stamp) if len(msg.poses) > 1 else 0.0
        # A Path carries no planner status: -1 means "unknown".
        return [("/plan", m.PlanMsg(self._s(msg.header), path, float(dt), -1))]

    def _dec_markers(self, topic, msg):
        lines = sorted((mk for mk in msg.markers if mk.type == 4 and mk.action == 0 and mk.ns == MARKER_NS),
                       key=lambda mk: mk.id)
        if not lines:
            return []
        paths = [np.array([[p.x, p.y] for p in mk.points], float).reshape(-1, 2) for mk in lines]
        if len({len(p) for p in paths}) != 1:
            return []
        target = next((i for i, mk in enumerate(lines) if mk.color.g > mk.color.r), 0)
        return [("/expected_paths", m.ExpectedPaths(self._s(lines[0].header), np.stack(paths),
                                                     tuple(mk.text for mk in lines), target))]

    def _dec_posearray(self, topic, msg):
        poses = [self._pose(p) for p in msg.poses]
        stamp = self._s(msg.header)
        xy = np.array([[p[0], p[1]] for p in poses], float).reshape(-1, 2)
        vel = np.zeros_like(xy)
        prev = self._last_humans
        if prev is not None and len(prev.xy) == len(xy) and 0.0 < stamp - prev.stamp <= 1.0:
            vel = (xy - prev.xy) / (stamp - prev.stamp)
        h = m.Humans(stamp, np.arange(len(xy)), xy, vel, np.array([p[2] for p in poses], float),
                     np.ones(len(xy)))
        self._last_humans = h
        return [("/humans", h)]

    def _dec_posestamped(self, topic, msg):
        x, y, yaw = self._pose(msg.pose)
        return [("/observer", m.ObserverMsg(self._s(msg.header), np.array([x, y]), yaw, DEFAULT_FOV))]

    def _dec_scan(self, topic, msg):
        if self.map_from_laser is not None:
            pose = self.map_from_laser
        elif self.last_odom is not None:
            o = self.last_odom
            pose = compose((float(o.xy[0]), float(o.xy[1]), float(o.yaw)), self.base_from_laser)
        else:
            pose = self.base_from_laser
        s = m.LaserScan(self._s(msg.header), float(msg.angle_min), float(msg.angle_increment),
                        float(msg.range_min), float(msg.range_max), np.asarray(msg.ranges, float).copy(),
                        np.array(pose, float))
        return [("/scan", s)]

    def _dec_grid(self, topic, msg):
        info = msg.info
        occ = np.asarray(msg.data, np.int8).reshape(int(info.height), int(info.width)).copy()
        origin = np.array([info.origin.position.x, info.origin.position.y], float)
        return [("/map", m.OccupancyMap(self._s(msg.header), occ, origin, float(info.resolution)))]
