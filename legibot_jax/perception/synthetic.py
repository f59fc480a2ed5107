"""A synthetic RGB-D camera + pose detector + LIDAR, rendered from a scenario's ground truth.

Every person of the scenario (its observers, seated at their tables, and its moving people,
standing and facing their direction of travel) is a 3D COCO-17 skeleton with a body made of
capsules (head sphere, neck, two torso capsules, upper arms, forearms, thighs, shins). Each
frame the sensor

* projects the skeletons through the head camera (odometry ∘ pan/tilt, Brown–Conrady
  distortion) into keypoints; a keypoint is *visible* when it is in the image and the camera ray
  to it is not blocked (by nearer people, the person's own body — so a face turned away hides
  its nose and eyes — walls, or the static round obstacles, as 0.75 m high cylinders); it then
  adds Gaussian pixel noise and drops keypoints at random (dropped and hidden keypoints get a
  confidence below 0.1; their pixels are left as projected, since consumers must mask by
  confidence);
* returns a per-pixel depth lookup ``depth(u, v)`` that ray-casts the same scene (floor, walls
  up to 2.5 m, cylinders, bodies) and adds depth-dependent noise ``σ = depth_noise · Z²``
  (deterministic per pixel and frame, like a depth image);
* casts a planar LIDAR scan against the walls, all circles, the people (discs) and, if the
  scenario has one, its static map (sphere tracing on the distance grid), with Gaussian range
  noise; no return is ``inf``.

Frames: world (REP-103, z up); the camera is at :class:`~legibot_jax.perception.camera.HeadCamera`'s
mount on the robot; the LIDAR at the robot's centre, scanning counter-clockwise from ``angle_min``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from legibot_jax.perception import keypoints as K
from legibot_jax.perception.camera import HeadCamera, Transform, pepper_head_camera, rot_z
from legibot_jax.perception.raycast import (ray_capsules, ray_circles_2d, ray_cylinders, ray_floor,
                                            ray_segments_2d, ray_walls)
from legibot_jax.perception.head_pose import FACE_HEIGHTS, FACE_OFFSETS
from legibot_jax.perception.keypoints import PoseDetections
from legibot_jax.stack.messages import LaserScan

# ---- body model (body frame: x forward, y the person's left, z up; origin on the floor) ----------

_FACE_3D = np.c_[FACE_OFFSETS, FACE_HEIGHTS]  # relative to the head centre, head frame
#: How far in front of a keypoint's surface another surface may be before it hides it, m.
_SLACK = np.where(np.isin(np.arange(17), K.FACE), 0.06, 0.04)


def _body_joints(posture: str) -> tuple[np.ndarray, np.ndarray]:
    """(head centre (3,), body joints (17, 3) with the face rows zero) in the body frame."""
    j = np.zeros((17, 3))
    if posture == "standing":
        head = np.array([0.0, 0.0, 1.60])
        rows = {K.LEFT_SHOULDER: (0, 0.19, 1.42), K.LEFT_ELBOW: (0, 0.21, 1.12), K.LEFT_WRIST: (0.03, 0.21, 0.85),
                K.LEFT_HIP: (0, 0.10, 0.92), K.LEFT_KNEE: (0, 0.10, 0.50), K.LEFT_ANKLE: (0, 0.10, 0.08)}
    elif posture == "seated":
        head = np.array([0.0, 0.0, 1.22])
        rows = {K.LEFT_SHOULDER: (0, 0.19, 1.04), K.LEFT_ELBOW: (0.05, 0.22, 0.78), K.LEFT_WRIST: (0.30, 0.18, 0.76),
                K.LEFT_HIP: (0, 0.10, 0.50), K.LEFT_KNEE: (0.45, 0.10, 0.50), K.LEFT_ANKLE: (0.45, 0.10, 0.08)}
    else:
        raise ValueError(f"posture must be 'standing' or 'seated', got {posture!r}")
    for k, p in rows.items():
        j[k] = p
        j[K.FLIP_INDEX[k]] = (p[0], -p[1], p[2])
    return head, j


#: Capsules as (start, end, radius) over named points; see :func:`person_geometry`.
_CAPSULES = (
    ("head", "head", 0.09), ("neck_base", "shoulder_mid", 0.05),
    ("torso_top_l", "torso_bot_l", 0.10), ("torso_top_r", "torso_bot_r", 0.10),
    (K.LEFT_SHOULDER, K.LEFT_ELBOW, 0.045), (K.RIGHT_SHOULDER, K.RIGHT_ELBOW, 0.045),
    (K.LEFT_ELBOW, K.LEFT_WRIST, 0.04), (K.RIGHT_ELBOW, K.RIGHT_WRIST, 0.04),
    (K.LEFT_HIP, K.LEFT_KNEE, 0.075), (K.RIGHT_HIP, K.RIGHT_KNEE, 0.075),
    (K.LEFT_KNEE, K.LEFT_ANKLE, 0.055), (K.RIGHT_KNEE, K.RIGHT_ANKLE, 0.055),
)


@dataclass(frozen=True)
class SyntheticPerson:
    """One person's ground truth at a time.

    Attributes:
        name: From the scenario.
        xy: ``(2,)`` body position (the observer's head position for observers), m.
        vel: ``(2,)`` m/s.
        body_yaw: rad.
        heading: Head heading, rad.
        posture: ``"standing"`` or ``"seated"``.
        radius: Disc radius for the LIDAR, m.
        is_observer: Whether it is one of the scenario's observers.
    """

    name: str
    xy: np.ndarray
    vel: np.ndarray
    body_yaw: float
    heading: float
    posture: str
    radius: float
    is_observer: bool

    def geometry(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """World ``keypoints (17, 3)``, ``head centre (3,)``, capsules ``a (12, 3)``, ``b (12, 3)``, ``r (12,)``."""
        head_b, joints_b = _body_joints(self.posture)
        Rb = rot_z(self.body_yaw)
        Rh = rot_z(self.heading)
        base = np.array([self.xy[0], self.xy[1], 0.0])
        head = base + Rb @ head_b
        pts = base + joints_b @ Rb.T
        pts[list(K.FACE)] = head + _FACE_3D @ Rh.T
        sh_mid = 0.5 * (pts[K.LEFT_SHOULDER] + pts[K.RIGHT_SHOULDER])
        named = {"head": head, "neck_base": head - np.array([0, 0, 0.09]), "shoulder_mid": sh_mid}
        for side, s in (("l", 1.0), ("r", -1.0)):
            sh_z = joints_b[K.LEFT_SHOULDER, 2]
            hip_z = joints_b[K.LEFT_HIP, 2]
            named[f"torso_top_{side}"] = base + Rb @ np.array([0.0, 0.09 * s, sh_z - 0.06])
            named[f"torso_bot_{side}"] = base + Rb @ np.array([0.0, 0.09 * s, hip_z])
        get = lambda key: named[key] if isinstance(key, str) else pts[key]  # noqa: E731
        a = np.array([get(c[0]) for c in _CAPSULES])
        b = np.array([get(c[1]) for c in _CAPSULES])
        r = np.array([c[2] for c in _CAPSULES])
        return pts, head, a, b, r

    @property
    def head_xy(self) -> np.ndarray:
        return self.geometry()[1][:2]


def _hash_normal(seed: int, frame: int, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Deterministic standard normals per (seed, frame, u, v) (splitmix64 + Box–Muller)."""
    with np.errstate(over="ignore"):
        key = np.uint64((seed * 1_000_003 + frame) & 0xFFFFFFFFFFFF)
        x = (u.astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)) ^ (v.astype(np.uint64) * np.uint64(0xC2B2AE3D27D4EB4F)) ^ key

        def mix(z):
            z = z + np.uint64(0x9E3779B97F4A7C15)
            z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
            z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
            return z ^ (z >> np.uint64(31))

        a = mix(x)
        b = mix(a)
    u1 = ((a >> np.uint64(11)).astype(np.float64) + 0.5) / float(1 << 53)
    u2 = ((b >> np.uint64(11)).astype(np.float64) + 0.5) / float(1 << 53)
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2 * np.pi * u2)


@dataclass(frozen=True)
class World:
    """A minimal scenario-like world for the synthetic sensor (tests, benchmarks, notebooks).

    Attributes:
        observers: :class:`~legibot_jax.scenario.Observer` objects (people standing or sitting still).
        people: :class:`~legibot_jax.scenario.Person` objects (moving along waypoints).
        circles: ``(C, 3)`` round obstacles (x, y, r), m.
        segments: ``(S, 4)`` walls, m.
        grid: Optional distance grid ``(sdf, origin_centre, resolution)``.
    """

    observers: tuple = ()
    people: tuple = ()
    circles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    segments: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    grid: tuple | None = None

    def observers_at(self, t: float) -> tuple:
        return tuple(dataclasses.replace(o, heading=o.heading_at(t)) for o in self.observers)

    def people_at(self, t: float):
        if not self.people:
            return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0,))
        st = [p.state_at(t) for p in self.people]
        return (np.array([s[0] for s in st]), np.array([s[1] for s in st]),
                np.array([p.radius for p in self.people], float))


class _Scene3D:
    """Static + dynamic geometry of one frame for camera rays."""

    def __init__(self, segments, cylinders, cyl_heights, wall_height, people_caps, people_bounds):
        self.segments = segments
        self.cylinders = cylinders
        self.cyl_heights = cyl_heights
        self.wall_height = wall_height
        self.caps = people_caps  # list of (a, b, r)
        self.bounds = people_bounds  # (P, 3) xy + bounding radius

    def cast(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """First-hit ``t`` of rays ``o + t d`` (``o`` (3,) or (R, 3); ``d`` (R, 3))."""
        o = np.broadcast_to(np.asarray(o, float), d.shape)
        t = ray_floor(o, d)
        t = np.minimum(t, ray_walls(o, d, self.segments, self.wall_height))
        t = np.minimum(t, ray_cylinders(o, d, self.cylinders, self.cyl_heights))
        if len(self.bounds):
            cand = np.isfinite(ray_circles_2d(o[:, :2], d[:, :2], self.bounds, all_hits=True))  # (R, P)
            for p, (a, b, r) in enumerate(self.caps):
                sel = np.flatnonzero(cand[:, p])
                if len(sel):
                    t[sel] = np.minimum(t[sel], ray_capsules(o[sel], d[sel], a, b, r))
        return t


class SyntheticSensor:
    """Synthetic RGB-D keypoints, depth lookups and LIDAR scans from a scenario's ground truth.

    Args:
        scenario: A :class:`~legibot_jax.scenario.Scenario` (or anything with ``observers``,
            ``observers_at(t)``, ``people``/``people_at(t)``, ``circles``, ``segments``, ``grid``).
        camera: The head camera (default :func:`~legibot_jax.perception.camera.pepper_head_camera`).
        seed: RNG seed (noise, drops, detection order).
        pixel_noise: Keypoint pixel noise σ, px.
        drop_prob: Probability that a visible keypoint is dropped.
        range_noise: LIDAR range noise σ, m.
        depth_noise: Depth noise coefficient: σ = depth_noise · Z² (m at Z = 1 m).
        observer_posture: ``"seated"`` (restaurant diners) or ``"standing"``.
        n_beams: LIDAR beams over ``[angle_min, angle_min + 2π)``.
        range_min, range_max: LIDAR limits, m.
        min_keypoints: Fewest visible keypoints for a detection.
        wall_height: Height of the walls for the camera, m.
        circle_height: Height of the static round obstacles for the camera, m.
        observer_radius: LIDAR disc radius of an observer, m.
    """

    def __init__(self, scenario, camera: HeadCamera | None = None, seed: int = 0, pixel_noise: float = 1.0,
                 drop_prob: float = 0.05, range_noise: float = 0.01, depth_noise: float = 0.002,
                 observer_posture: str = "seated", n_beams: int = 360, angle_min: float = -math.pi,
                 range_min: float = 0.05, range_max: float = 10.0, min_keypoints: int = 4,
                 wall_height: float = 2.5, circle_height: float = 0.75, observer_radius: float = 0.2):
        self.scenario = scenario
        self.camera = camera or pepper_head_camera()
        self.seed = int(seed)
        self.rng = np.random.default_rng(seed)
        self.pixel_noise = float(pixel_noise)
        self.drop_prob = float(drop_prob)
        self.range_noise = float(range_noise)
        self.depth_noise = float(depth_noise)
        self.observer_posture = observer_posture
        self.n_beams = int(n_beams)
        self.angle_min = float(angle_min)
        self.range_min, self.range_max = float(range_min), float(range_max)
        self.min_keypoints = int(min_keypoints)
        self.wall_height = float(wall_height)
        self.observer_radius = float(observer_radius)
        self.frame = 0
        self.last_truth: dict = {}
        self.segments = np.asarray(getattr(scenario, "segments", np.zeros((0, 4))), float).reshape(-1, 4)
        self.circles = np.asarray(getattr(scenario, "circles", np.zeros((0, 3))), float).reshape(-1, 3)
        # Circles that are an observer's own footprint are not rendered for the camera.
        obs_xy = np.array([o.xy for o in getattr(scenario, "observers", ())]).reshape(-1, 2)
        if len(self.circles) and len(obs_xy):
            dd = np.linalg.norm(self.circles[:, None, :2] - obs_xy[None], axis=-1)
            footprint = (dd <= self.circles[:, 2:3] + 0.05).any(1)
        else:
            footprint = np.zeros(len(self.circles), bool)
        self.camera_cylinders = self.circles[~footprint]
        self.cyl_heights = np.full(len(self.camera_cylinders), float(circle_height))
        self._body_yaw0 = [o.heading_at(0.0) if hasattr(o, "heading_at") else o.heading
                           for o in getattr(scenario, "observers", ())]
        self._last_yaw: dict[int, float] = {}

    # ---- ground truth ------------------------------------------------------------------------
    def people(self, t: float) -> list[SyntheticPerson]:
        """Everybody at time ``t``: the observers (``observer_posture``) then the moving people (standing)."""
        out = []
        for i, o in enumerate(self.scenario.observers_at(t)):
            out.append(SyntheticPerson(o.name, np.asarray(o.xy, float), np.zeros(2), float(self._body_yaw0[i]),
                                       float(o.heading), self.observer_posture, self.observer_radius, True))
        pxy, pvel, prad = self.scenario.people_at(t)
        names = [p.name for p in getattr(self.scenario, "people", ())] or [f"person-{i}" for i in range(len(pxy))]
        for i in range(len(pxy)):
            v = np.asarray(pvel[i], float)
            if np.linalg.norm(v) > 0.05:
                yaw = math.atan2(v[1], v[0])
            else:
                yaw = self._last_yaw.get(i, self._initial_yaw(i))
            self._last_yaw[i] = yaw
            out.append(SyntheticPerson(names[i], np.asarray(pxy[i], float), v, yaw, yaw, "standing",
                                       float(prad[i]), False))
        return out

    def _initial_yaw(self, i: int) -> float:
        people = getattr(self.scenario, "people", ())
        if i < len(people) and hasattr(people[i], "waypoints"):
            w = np.asarray(people[i].waypoints, float)
            d = np.diff(w[:, 1:], axis=0)
            moving = np.flatnonzero(np.linalg.norm(d, axis=1) > 1e-6)
            if len(moving):
                return float(math.atan2(d[moving[0], 1], d[moving[0], 0]))
        return 0.0

    def _scene(self, people: list[SyntheticPerson]):
        caps, bounds, kps, heads = [], [], [], []
        for p in people:
            pts, head, a, b, r = p.geometry()
            caps.append((a, b, r))
            bounds.append([p.xy[0], p.xy[1], 0.75])
            kps.append(pts)
            heads.append(head)
        scene = _Scene3D(self.segments, self.camera_cylinders, self.cyl_heights, self.wall_height, caps,
                         np.array(bounds).reshape(-1, 3))
        return scene, np.array(kps).reshape(-1, 17, 3), np.array(heads).reshape(-1, 3)

    # ---- sensing -----------------------------------------------------------------------------
    def observe(self, t: float, robot_xy, robot_yaw: float, pan: float = 0.0, tilt: float = 0.0):
        """Render one frame.

        Args:
            t: Scenario time, s.
            robot_xy: ``(2,)`` robot position, world, m.
            robot_yaw: rad.
            pan, tilt: Head angles, rad (tilt positive looks down).

        Returns:
            ``(detections, depth_fn, scan)``: :class:`PoseDetections` (shuffled, with
            ``meta["truth_index"]`` the index in :meth:`people` of each detection), the depth
            lookup ``depth_fn(u, v) -> (…,)`` optical-frame depth in m (NaN where invalid), and
            a :class:`LaserScan`. Ground truth of the frame is in :attr:`last_truth`.
        """
        self.frame += 1
        people = self.people(t)
        scene, kps, heads = self._scene(people)
        T = self.camera.world_from_optical(robot_xy, robot_yaw, pan, tilt)
        dets = self._keypoints(t, scene, kps, T)
        depth_fn = self._depth_fn(scene, T, self.frame)
        scan = self._scan(t, people, robot_xy, robot_yaw)
        self.last_truth = {
            "names": [p.name for p in people],
            "xy": np.array([p.xy for p in people]).reshape(-1, 2),
            "vel": np.array([p.vel for p in people]).reshape(-1, 2),
            "heading": np.array([p.heading for p in people]),
            "head_xy": heads[:, :2].copy(),
            "is_observer": np.array([p.is_observer for p in people], bool),
            "truth_index": dets.meta["truth_index"],
            "world_from_optical": T,
        }
        return dets, depth_fn, scan

    def _keypoints(self, t, scene: _Scene3D, kps: np.ndarray, T: Transform) -> PoseDetections:
        intr = self.camera.intrinsics
        n = len(kps)
        if n == 0:
            d = PoseDetections.empty(t)
            d.meta["truth_index"] = np.zeros(0, np.int64)
            return d
        p_cam = T.inverse().apply(kps.reshape(-1, 3))
        uv, front = intr.project(p_cam)
        inimg = front & intr.in_image(np.nan_to_num(uv, nan=-1e9)) & (p_cam[:, 2] > 0.1)
        # Occlusion: the first hit along the ray to the keypoint must be (almost) the keypoint.
        o = T.t
        dvec = kps.reshape(-1, 3) - o
        dist = np.linalg.norm(dvec, axis=1)
        vis = inimg.copy()
        idx = np.flatnonzero(inimg)
        if len(idx):
            th = scene.cast(o, dvec[idx])  # in units of the keypoint distance
            slack = (np.tile(K.SURFACE_TO_JOINT + _SLACK, n)[idx]) / dist[idx]
            vis[idx] = th >= 1.0 - slack
        vis = vis.reshape(n, 17)
        uv = uv.reshape(n, 17, 2)
        rng = self.rng
        noisy = uv + rng.normal(0.0, self.pixel_noise, uv.shape) if self.pixel_noise > 0 else uv.copy()
        dropped = rng.random(vis.shape) < self.drop_prob
        seen = vis & ~dropped
        conf = np.where(seen, rng.uniform(0.6, 1.0, vis.shape), rng.uniform(0.0, 0.1, vis.shape))
        noisy = np.where(np.isfinite(noisy), noisy, 0.0)  # masked by confidence, whatever the pixel
        keep = np.flatnonzero(seen.sum(1) >= self.min_keypoints)
        keep = keep[rng.permutation(len(keep))]
        d = PoseDetections(noisy[keep], conf[keep], t)
        d.meta["truth_index"] = keep
        return d

    def _depth_fn(self, scene: _Scene3D, T: Transform, frame: int) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        intr = self.camera.intrinsics
        cam = self.camera
        seed, noise = self.seed, self.depth_noise

        def depth(u, v):
            u = np.asarray(u)
            v = np.asarray(v)
            shape = u.shape
            uf, vf = u.reshape(-1), v.reshape(-1)
            out = np.full(uf.shape, np.nan)
            inside = (uf >= 0) & (uf < intr.width) & (vf >= 0) & (vf < intr.height)
            if inside.any():
                uv = np.stack([uf[inside], vf[inside]], axis=1).astype(float)
                rays = T.rotate(intr.rays(uv))  # world directions whose optical z is 1
                z = scene.cast(T.t, rays)
                if noise > 0:
                    fin = np.isfinite(z)
                    z[fin] += noise * z[fin] ** 2 * _hash_normal(seed, frame, uf[inside][fin], vf[inside][fin])
                z = np.where((z >= cam.min_depth) & (z <= cam.max_depth), z, np.nan)
                out[inside] = z
            return out.reshape(shape)

        return depth

    def render_depth_image(self, t: float, robot_xy, robot_yaw: float, pan: float = 0.0, tilt: float = 0.0,
                           noise: bool = True) -> np.ndarray:
        """A full ``(H, W)`` depth image (m, NaN invalid) for the frame — slow, for benchmarks and plots."""
        people = self.people(t)
        scene, _, _ = self._scene(people)
        T = self.camera.world_from_optical(robot_xy, robot_yaw, pan, tilt)
        intr = self.camera.intrinsics
        save = self.depth_noise
        if not noise:
            self.depth_noise = 0.0
        try:
            fn = self._depth_fn(scene, T, self.frame)
        finally:
            self.depth_noise = save
        vv, uu = np.mgrid[0:intr.height, 0:intr.width]
        img = np.empty((intr.height, intr.width))
        for r0 in range(0, intr.height, 60):
            img[r0:r0 + 60] = fn(uu[r0:r0 + 60], vv[r0:r0 + 60])
        return img

    def _scan(self, t: float, people: list[SyntheticPerson], robot_xy, robot_yaw: float) -> LaserScan:
        inc = 2 * math.pi / self.n_beams
        ang = robot_yaw + self.angle_min + inc * np.arange(self.n_beams)
        d = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        o = np.broadcast_to(np.asarray(robot_xy, float).reshape(1, 2), d.shape)
        r = ray_segments_2d(o, d, self.segments) if len(self.segments) else np.full(self.n_beams, np.inf)
        discs = np.array([[p.xy[0], p.xy[1], p.radius] for p in people]).reshape(-1, 3)
        circ = np.concatenate([self.circles, discs])
        if len(circ):
            r = np.minimum(r, ray_circles_2d(o, d, circ))
        grid = getattr(self.scenario, "grid", None)
        if grid is not None:
            r = np.minimum(r, _sphere_trace(grid, np.asarray(robot_xy, float), d, self.range_max))
        if self.range_noise > 0:
            r = r + self.rng.normal(0.0, self.range_noise, r.shape)
        r = np.where(r >= self.range_max, np.inf, r)
        pose = np.array([float(robot_xy[0]), float(robot_xy[1]), float(robot_yaw)])
        return LaserScan(stamp=float(t), angle_min=self.angle_min, angle_increment=inc, range_min=self.range_min,
                         range_max=self.range_max, ranges=r, pose=pose)


def _sphere_trace(grid, o: np.ndarray, d: np.ndarray, max_range: float, iters: int = 256) -> np.ndarray:
    """Ray lengths to the zero level of a distance grid ``(sdf (H, W), origin_centre (2,), res)``."""
    sdf, origin_c, res = grid
    sdf = np.asarray(sdf, float)
    h, w = sdf.shape
    t = np.zeros(len(d))
    done = np.zeros(len(d), bool)
    hit = np.zeros(len(d), bool)
    for _ in range(iters):
        p = o + t[:, None] * d
        j = np.rint((p[:, 0] - origin_c[0]) / res).astype(np.int64)
        i = np.rint((p[:, 1] - origin_c[1]) / res).astype(np.int64)
        out = (i < 0) | (i >= h) | (j < 0) | (j >= w)
        s = sdf[np.clip(i, 0, h - 1), np.clip(j, 0, w - 1)]
        s = np.where(out, np.inf, s)
        newhit = ~done & (s <= 0.0)
        hit |= newhit
        done |= newhit | out | (t > max_range)
        if done.all():
            break
        t = np.where(done, t, t + np.maximum(s, 0.5 * res))
    return np.where(hit, t, np.inf)
