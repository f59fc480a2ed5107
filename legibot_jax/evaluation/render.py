r"""Study stimuli: what an observer sees from their seat, and a bird's-eye view, as GIF videos.

A pinhole camera at the observer's eyes (seated: 1.2 m) looks along the observer's heading at time t.
It is the package's one camera model (:mod:`legibot_jax.perception.camera`, the robot's head camera)
posed at the seat: :class:`Camera`.
World frame: x, y on the floor, z up (m). The camera basis for yaw :math:`\psi` and pitch :math:`\theta` is

.. math::

    f = (\cos\theta\cos\psi,\ \cos\theta\sin\psi,\ \sin\theta), \quad
    r = (\sin\psi,\ -\cos\psi,\ 0), \quad u = r \times f,

and a point :math:`X` (optical-frame coordinates :math:`x_c = r\cdot(X - E)`, :math:`y_c = -u\cdot(X - E)`,
:math:`z_c = f\cdot(X - E)`) projects to the pixel

.. math::

    (p_x, p_y) = \Big(\tfrac{W}{2} + F\,\tfrac{x_c}{z_c},\ \tfrac{H}{2} + F\,\tfrac{y_c}{z_c}\Big),
    \qquad F = \frac{W/2}{\tan(\mathrm{hfov}/2)},

with :math:`p_x` from the image's left edge and :math:`p_y` from its top edge (pixel ``[row, col]`` =
``[floor(p_y), floor(p_x)]``). The scene is drawn with matplotlib, far to near (painter's algorithm):
floor and back wall, walls (2.2 m quads), tables (the obstacle circles, 0.75 m cylinders), seated
observers and moving people (cylinders with a head), and the robot (a 1.0 m white cylinder with a head,
Pepper-sized). Objects that reach behind the camera's near plane are left out. Videos are GIFs written
with Pillow (no ffmpeg needed).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from legibot_jax.errors import InputError
from legibot_jax.evaluation._inputs import as_trajectory, positive
from legibot_jax.evaluation.legibility import PARTIAL_ENDS
from legibot_jax.evaluation.observer import observer_index
from legibot_jax.outputs import atomic_path, write_json
from legibot_jax.perception.camera import R_BODY_FROM_OPTICAL, PinholeCamera, Transform, rot_y, rot_z

EYE_HEIGHT = 1.2          #: seated observer's eye height, m
TABLE_HEIGHT = 0.75       #: m
WALL_HEIGHT = 2.2         #: m
ROBOT_HEIGHT = 1.0        #: body; the head sits above it (Pepper is 1.2 m), m
SEATED_HEIGHT = 1.0       #: seated person's body, m
STANDING_HEIGHT = 1.55    #: standing person's body, m
HEAD_RADIUS = 0.11        #: m
MAX_HFOV = math.radians(120.0)  #: widest rendered field of view (the default is the observer's FOV, capped here)
DEFAULT_SIZE = (400, 240)  #: observer-view image size, px

COLOURS = {"sky": "#c7cfd6", "floor": "#d8ccb4", "grid": "#c2b59b", "wall": "#e9e4da", "wall_edge": "#9e978a",
           "table": "#8b5a2b", "table_top": "#b07a45", "person": "#4a6fa5", "moving": "#7a4aa5", "head": "#e0b48c",
           "robot": "#f4f4f4", "robot_edge": "#202020", "robot_head": "#fbfbfb", "path": "#1b9e77"}


@dataclasses.dataclass(frozen=True)
class Camera:
    """A posed pinhole camera: :mod:`legibot_jax.perception.camera`'s model at a seat's eyes.

    The intrinsics are a :class:`~legibot_jax.perception.camera.PinholeCamera` with square pixels of
    focal length :attr:`focal`, the principal point at the image centre and no distortion; the pose is
    that of :class:`~legibot_jax.perception.camera.HeadCameraMount` with pan = ``yaw`` and tilt =
    ``-pitch`` (a head looking down has positive tilt), at ``position`` in the world. Pixels here are
    measured from the image's left / top edge, which is the perception model's pixel-centre coordinate
    plus 0.5.

    Attributes:
        position: ``(3,)`` eye position, m.
        yaw: Heading of the optical axis in the floor plane, rad.
        pitch: Elevation of the optical axis, rad (negative looks down).
        hfov: Horizontal field of view, rad, in (0, π).
        width, height: Image size, px.
        near: Near-plane distance, m.
    """

    position: np.ndarray
    yaw: float
    pitch: float = 0.0
    hfov: float = math.radians(90.0)
    width: int = 320
    height: int = 240
    near: float = 0.05

    @property
    def focal(self) -> float:
        """Focal length in pixels, ``(W/2) / tan(hfov/2)``."""
        return 0.5 * self.width / math.tan(0.5 * self.hfov)

    @functools.cached_property
    def intrinsics(self) -> PinholeCamera:
        """The perception model's intrinsics of this camera (pixel centres at integers)."""
        f = self.focal
        return PinholeCamera(fx=f, fy=f, cx=0.5 * (self.width - 1), cy=0.5 * (self.height - 1),
                             width=int(self.width), height=int(self.height))

    @functools.cached_property
    def world_from_optical(self) -> Transform:
        """The optical frame (x right, y down, z forward) in the world: ``R_z(yaw) R_y(-pitch) R_body←optical``."""
        return Transform(rot_z(float(self.yaw)) @ rot_y(-float(self.pitch)) @ R_BODY_FROM_OPTICAL,
                         np.asarray(self.position, dtype=np.float64))

    def basis(self) -> np.ndarray:
        """``(3, 3)`` rows right, up, forward (world frame)."""
        R = self.world_from_optical.R
        return np.stack([R[:, 0], -R[:, 1], R[:, 2]])

    def to_camera(self, xyz) -> np.ndarray:
        """World points ``(..., 3)`` to optical-frame coordinates ``(..., 3)`` (x right, y down, z forward)."""
        return self._optical_from_world.apply(np.asarray(xyz, dtype=np.float64))

    @functools.cached_property
    def _optical_from_world(self) -> Transform:
        return self.world_from_optical.inverse()

    def pixels(self, cam: np.ndarray) -> np.ndarray:
        """Optical-frame points ``(..., 3)`` (z > 0) to pixels ``(..., 2)`` from the image edges."""
        uv, _ = self.intrinsics.project(cam)
        return uv + 0.5


def project_point(camera: Camera, xyz) -> np.ndarray:
    """Project world points to pixel coordinates.

    Args:
        camera: The camera.
        xyz: ``(3,)`` or ``(N, 3)`` world points, m.

    Returns:
        ``(2,)`` or ``(N, 2)`` pixels ``(p_x, p_y)`` (from the left / top edge); NaN for points closer
        than the near plane or behind the camera.
    """
    cam = camera.to_camera(xyz)
    return np.where((cam[..., 2] >= camera.near)[..., None], camera.pixels(cam), np.nan)


def observer_camera(scenario, observer=None, t: float = 0.0, *, eye_height: float = EYE_HEIGHT,
                    pitch: float = math.radians(-5.0), hfov: float | None = None, width: int = DEFAULT_SIZE[0],
                    height: int = DEFAULT_SIZE[1]) -> Camera:
    """The camera at an observer's eyes, looking along their heading at time ``t`` (head turns applied).

    ``hfov=None`` renders the observer's own field of view, capped at 120° (:data:`MAX_HFOV`), so the
    robot is in the picture whenever the simulated observer counts it as seen.
    """
    k = observer_index(scenario, observer)
    o = scenario.observers_at(float(t))[k]
    fov = min(float(o.fov), MAX_HFOV) if hfov is None else float(hfov)
    return Camera(np.array([o.xy[0], o.xy[1], eye_height], dtype=np.float64), float(o.heading), float(pitch),
                  fov, int(width), int(height))


# ---- geometry helpers ----------------------------------------------------------------------------

def _clip_polygon(cam: np.ndarray, near: float) -> np.ndarray:
    """Sutherland–Hodgman clip of a camera-space polygon ``(n, 3)`` to ``z ≥ near``."""
    out = []
    n = len(cam)
    for i in range(n):
        a, b = cam[i], cam[(i + 1) % n]
        ina, inb = a[2] >= near, b[2] >= near
        if ina:
            out.append(a)
        if ina != inb:
            out.append(a + (near - a[2]) / (b[2] - a[2]) * (b - a))
    return np.array(out).reshape(-1, 3)


def _hull(points: np.ndarray) -> np.ndarray:
    """2-D convex hull of ``(k, 2)`` points, counter-clockwise ``(h, 2)`` (:class:`scipy.spatial.ConvexHull`).

    Fewer than three distinct points come back as they are; collinear points give the segment's two ends.
    """
    pts = np.unique(np.asarray(points, dtype=float), axis=0)
    if len(pts) < 3:
        return pts
    try:
        return pts[ConvexHull(pts).vertices]  # in 2-D, Qhull lists the vertices counter-clockwise
    except QhullError:  # flat: every point on one line
        return pts[[0, -1]]


_RING = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)


def _cylinder(camera: Camera, xy, radius: float, z0: float, z1: float):
    """Projected outline ``(h, 2)`` and top ring ``(24, 2)`` of a vertical cylinder, or None if it reaches
    behind the near plane; plus its depth (m)."""
    ring = np.c_[xy[0] + radius * np.cos(_RING), xy[1] + radius * np.sin(_RING)]
    pts = np.concatenate([np.c_[ring, np.full(24, z0)], np.c_[ring, np.full(24, z1)]])
    cam = camera.to_camera(pts)
    if np.any(cam[:, 2] < camera.near):
        return None
    px = camera.pixels(cam)
    depth = float(np.linalg.norm(np.r_[xy, 0.5 * (z0 + z1)] - camera.position))
    return _hull(px), px[24:], depth


def _in_view(camera: Camera, px: np.ndarray) -> bool:
    return bool(np.any((px[:, 0] > -camera.width) & (px[:, 0] < 2 * camera.width)
                       & (px[:, 1] > -camera.height) & (px[:, 1] < 2 * camera.height)))


def pose_at(trajectory: np.ndarray, t: float) -> tuple[np.ndarray, float]:
    """Robot position ``(2,)`` and yaw at time ``t`` (linear interpolation, held at the ends)."""
    tt = trajectory[:, 0]
    xy = np.array([np.interp(t, tt, trajectory[:, 1]), np.interp(t, tt, trajectory[:, 2])])
    yaw = float(np.interp(t, tt, np.unwrap(trajectory[:, 3])))
    return xy, yaw


def frame_times(trajectory: np.ndarray, fps: float, t_range=None) -> np.ndarray:
    """Frame times at ``fps`` over ``t_range`` (default: the whole run), the end included."""
    t0, t1 = (trajectory[0, 0], trajectory[-1, 0]) if t_range is None else t_range
    n = int(math.floor((t1 - t0) * fps + 1e-9)) + 1
    times = t0 + np.arange(n) / fps
    if t1 - times[-1] > 1e-9:
        times = np.r_[times, t1]
    return times


# ---- the observer's view -----------------------------------------------------------------------------

class ObserverView:
    """Renders frames from one observer's eyes. The static scene is rebuilt only when the head turns."""

    def __init__(self, scenario, observer=None, *, eye_height: float = EYE_HEIGHT, pitch: float = math.radians(-5.0),
                 hfov: float | None = None, width: int = DEFAULT_SIZE[0], height: int = DEFAULT_SIZE[1]):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        if not (isinstance(width, int) and isinstance(height, int) and 16 <= width <= 4096 and 16 <= height <= 4096):
            raise InputError("size", "a width and height in [16, 4096] px", (width, height))
        if hfov is not None and not (0 < hfov < math.pi):
            raise InputError("hfov", "a horizontal field of view in (0, π) rad", hfov)
        positive(eye_height, "eye_height")
        self.scenario = scenario
        self.k = observer_index(scenario, observer)
        self.opts = dict(eye_height=eye_height, pitch=pitch, hfov=hfov, width=width, height=height)
        dpi = 100
        self.fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
        self.canvas = FigureCanvasAgg(self.fig)
        self.ax = self.fig.add_axes((0, 0, 1, 1))
        self.ax.set_xlim(0, width)
        self.ax.set_ylim(height, 0)
        self.ax.set_axis_off()
        self._camera = None
        self._static: list = []
        self._dynamic: list = []
        observers = scenario.observers
        self._circles = [c for c in np.asarray(scenario.circles, dtype=float).reshape(-1, 3)
                         if not any(np.hypot(*(c[:2] - o.xy)) < 0.05 for o in observers)]

    def camera(self, t: float) -> Camera:
        return observer_camera(self.scenario, self.k, t, **self.opts)

    # drawing primitives (zorder: larger is nearer)
    def _poly(self, px, colour, z, edge=None, lw=0.6, store=None):
        from matplotlib.patches import Polygon

        p = Polygon(px, closed=True, facecolor=colour, edgecolor=edge or colour, linewidth=lw, zorder=z)
        self.ax.add_patch(p)
        store.append(p)

    def _solid(self, cam: Camera, xy, radius, height, colour, store, *, edge=None, top=None, head=None,
               head_colour=None):
        cyl = _cylinder(cam, xy, radius, 0.0, height)
        if cyl is None:
            return
        outline, top_ring, depth = cyl
        if not _in_view(cam, outline):
            return
        z = 100.0 - depth
        self._poly(outline, colour, z, edge=edge, store=store)
        if top is not None and cam.position[2] > height:
            self._poly(top_ring, top, z + 1e-3, store=store)
        if head is not None:
            from matplotlib.patches import Ellipse

            c = np.r_[xy, height + head]
            cc = cam.to_camera(c)
            if cc[2] > cam.near:
                u, v = cam.pixels(cc)
                r = cam.focal * HEAD_RADIUS / cc[2]
                e = Ellipse((u, v), 2 * r, 2 * r, facecolor=head_colour or COLOURS["head"], edgecolor=edge or "none",
                            linewidth=0.6, zorder=z + 2e-3)
                self.ax.add_patch(e)
                store.append(e)

    def _build_static(self, cam: Camera) -> None:
        from matplotlib.patches import Rectangle

        for a in self._static:
            a.remove()
        self._static = []
        w, h = cam.width, cam.height
        # horizon: the image row of a far point at eye height straight ahead (pitch moves it)
        far = cam.position + 1e4 * np.array([math.cos(cam.yaw), math.sin(cam.yaw), 0.0])
        v_h = float(np.clip(cam.pixels(cam.to_camera(far))[1], -h, 2 * h))
        for rect in (Rectangle((0, -h), w, v_h + h, facecolor=COLOURS["sky"], zorder=-10),
                     Rectangle((0, v_h), w, 2 * h, facecolor=COLOURS["floor"], zorder=-10)):
            self.ax.add_patch(rect)
            self._static.append(rect)
        # floor grid, 1 m, within 15 m of the eye
        ex, ey = np.floor(cam.position[:2])
        for s in np.arange(-15, 16):
            for a, b in ((np.array([ex + s, ey - 15, 0]), np.array([ex + s, ey + 15, 0])),
                         (np.array([ex - 15, ey + s, 0]), np.array([ex + 15, ey + s, 0]))):
                ca, cb = cam.to_camera(np.stack([a, b]))
                if ca[2] < cam.near and cb[2] < cam.near:
                    continue
                if ca[2] < cam.near:
                    ca = ca + (cam.near - ca[2]) / (cb[2] - ca[2]) * (cb - ca)
                if cb[2] < cam.near:
                    cb = cb + (cam.near - cb[2]) / (ca[2] - cb[2]) * (ca - cb)
                px = cam.pixels(np.stack([ca, cb]))
                (ln,) = self.ax.plot(px[:, 0], px[:, 1], color=COLOURS["grid"], linewidth=0.5, zorder=-9)
                self._static.append(ln)
        # walls: behind everything else, far ones first
        segs = np.asarray(self.scenario.segments, dtype=float).reshape(-1, 4)
        for x1, y1, x2, y2 in segs:
            quad = np.array([[x1, y1, 0], [x2, y2, 0], [x2, y2, WALL_HEIGHT], [x1, y1, WALL_HEIGHT]])
            cq = _clip_polygon(cam.to_camera(quad), cam.near)
            if len(cq) < 3:
                continue
            px = cam.pixels(cq)
            if not _in_view(cam, px):
                continue
            mid = np.array([(x1 + x2) / 2, (y1 + y2) / 2, WALL_HEIGHT / 2])
            z = -5.0 + 1.0 / (1.0 + np.linalg.norm(mid - cam.position))
            self._poly(px, COLOURS["wall"], z, edge=COLOURS["wall_edge"], store=self._static)
        for c in self._circles:
            self._solid(cam, c[:2], c[2], TABLE_HEIGHT, COLOURS["table"], self._static, top=COLOURS["table_top"])
        for i, o in enumerate(self.scenario.observers):
            if i != self.k:
                self._solid(cam, o.xy, 0.22, SEATED_HEIGHT, COLOURS["person"], self._static, head=HEAD_RADIUS)

    def render(self, trajectory: np.ndarray, t: float) -> np.ndarray:
        """The frame at time ``t``: ``(H, W, 3)`` uint8 RGB."""
        cam = self.camera(t)
        if self._camera is None or cam.yaw != self._camera.yaw:
            self._build_static(cam)
            self._camera = cam
        for a in self._dynamic:
            a.remove()
        self._dynamic = []
        pxy, _, prad = self.scenario.people_at(float(t))
        for xy, r in zip(pxy, prad):
            self._solid(cam, xy, max(float(r), 0.15), STANDING_HEIGHT, COLOURS["moving"], self._dynamic,
                        head=HEAD_RADIUS)
        xy, _ = pose_at(trajectory, t)
        self._solid(cam, xy, float(self.scenario.robot.radius), ROBOT_HEIGHT, COLOURS["robot"], self._dynamic,
                    edge=COLOURS["robot_edge"], head=0.15, head_colour=COLOURS["robot_head"])
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()


# ---- bird's-eye view ------------------------------------------------------------------------------------

class BirdsEyeView:
    """Renders top-down frames: walls, tables, observers with their field of view, people, the robot and its
    path so far. The target is not marked (the view is a study stimulus)."""

    def __init__(self, scenario, trajectory: np.ndarray, *, width: int = 320, height: int = 320, margin: float = 1.0):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.patches import Circle, Wedge

        self.scenario = scenario
        dpi = 100
        self.fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
        self.canvas = FigureCanvasAgg(self.fig)
        ax = self.ax = self.fig.add_axes((0, 0, 1, 1))
        ax.set_aspect("equal")
        ax.set_axis_off()
        ax.set_facecolor(COLOURS["floor"])
        self.fig.set_facecolor(COLOURS["floor"])
        pts = [trajectory[:, 1:3], np.array([g.xy for g in scenario.goals]).reshape(-1, 2)]
        if scenario.observers:
            pts.append(np.array([o.xy for o in scenario.observers]))
        pts = np.concatenate(pts)
        lo, hi = pts.min(0) - margin - 0.5, pts.max(0) + margin + 0.5
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        for x1, y1, x2, y2 in np.asarray(scenario.segments, dtype=float).reshape(-1, 4):
            ax.plot([x1, x2], [y1, y2], color="#555555", linewidth=2.0)
        obs = scenario.observers
        for c in np.asarray(scenario.circles, dtype=float).reshape(-1, 3):
            if any(np.hypot(*(c[:2] - o.xy)) < 0.05 for o in obs):
                continue
            ax.add_patch(Circle(c[:2], c[2], facecolor=COLOURS["table_top"], edgecolor=COLOURS["table"]))
        for g in scenario.goals:
            ax.text(g.xy[0], g.xy[1], g.name, fontsize=6, ha="center", va="center")
        self._wedges = []
        for o in obs:
            ax.add_patch(Circle(o.xy, 0.22, facecolor=COLOURS["person"], zorder=3))
            wdg = Wedge(o.xy, 2.5, 0, 1, facecolor=COLOURS["person"], alpha=0.12, zorder=2)
            ax.add_patch(wdg)
            self._wedges.append(wdg)
        (self._trail,) = ax.plot([], [], color=COLOURS["path"], linewidth=1.5, zorder=4)
        self._robot = Circle((0, 0), float(scenario.robot.radius), facecolor=COLOURS["robot"],
                             edgecolor=COLOURS["robot_edge"], zorder=6)
        ax.add_patch(self._robot)
        (self._nose,) = ax.plot([], [], color=COLOURS["robot_edge"], linewidth=1.2, zorder=7)
        self._people = [Circle((0, 0), max(p.radius, 0.15), facecolor=COLOURS["moving"], zorder=5)
                        for p in scenario.people]
        for p in self._people:
            ax.add_patch(p)

    def render(self, trajectory: np.ndarray, t: float) -> np.ndarray:
        """The frame at time ``t``: ``(H, W, 3)`` uint8 RGB."""
        xy, yaw = pose_at(trajectory, t)
        done = trajectory[trajectory[:, 0] <= t, 1:3]
        trail = np.concatenate([done, xy[None]])
        self._trail.set_data(trail[:, 0], trail[:, 1])
        self._robot.center = tuple(xy)
        r = float(self.scenario.robot.radius)
        self._nose.set_data([xy[0], xy[0] + r * math.cos(yaw)], [xy[1], xy[1] + r * math.sin(yaw)])
        for w, o in zip(self._wedges, self.scenario.observers_at(float(t))):
            half = math.degrees(o.fov) / 2
            w.set_theta1(math.degrees(o.heading) - half)
            w.set_theta2(math.degrees(o.heading) + half)
        pxy, _, _ = self.scenario.people_at(float(t))
        for patch, p in zip(self._people, pxy):
            patch.center = tuple(p)
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()


# ---- writing ----------------------------------------------------------------------------------------------

def write_gif(path, frames, fps: float) -> None:
    """Write RGB frames ``(H, W, 3)`` as a looping GIF with Pillow, atomically."""
    from PIL import Image

    if not frames:
        raise InputError("frames", "at least one frame", 0)
    images = [Image.fromarray(f) for f in frames]
    with atomic_path(path) as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                       duration=max(int(round(1000.0 / fps)), 20), loop=0)


def check_fps(fps) -> float:
    fps = positive(fps, "fps")
    if fps > 60:
        raise InputError("fps", "a frame rate in (0, 60] frames/s", fps)
    return fps


def render_observer_view(scenario, trajectory, observer_index, out_path, *, t: float | None = None,
                         t_range=None, fps: float = 10.0, width: int = DEFAULT_SIZE[0], height: int = DEFAULT_SIZE[1],
                         eye_height: float = EYE_HEIGHT, hfov: float | None = None,
                         pitch: float = math.radians(-5.0)) -> dict:
    """Render the run as seen from an observer's eyes.

    A ``.png`` (or ``.jpg``) ``out_path`` gets one frame at ``t`` (default: the start); a ``.gif`` gets the
    video over ``t_range`` (default: the whole run) at ``fps``.

    Args:
        scenario: The scenario.
        trajectory: ``(T, 4)`` rows ``[t, x, y, yaw]``.
        observer_index: Index or name of the observer whose eyes are the camera.
        out_path: Output file.
        t: Frame time for a still, s.
        t_range: ``(t0, t1)`` for a video, s.
        fps: Frames per second.
        width, height: Image size, px.
        eye_height: m (1.2 seated).
        hfov: Horizontal field of view of the rendering, rad; ``None``: the observer's, capped at 120°.
        pitch: Camera pitch, rad.

    Returns:
        ``{"path", "frames", "t": [first, last]}``.
    """
    traj = as_trajectory(trajectory)
    fps = check_fps(fps)
    out = Path(out_path)
    view = ObserverView(scenario, observer_index, eye_height=eye_height, pitch=pitch, hfov=hfov, width=width,
                        height=height)
    suffix = out.suffix.lower()
    if suffix in (".png", ".jpg", ".jpeg"):
        tt = float(traj[0, 0] if t is None else t)
        frame = view.render(traj, tt)
        from PIL import Image

        with atomic_path(out) as tmp:
            Image.fromarray(frame).save(tmp)
        return {"path": str(out), "frames": 1, "t": [tt, tt]}
    if suffix != ".gif":
        raise InputError("out", "a .gif (video) or .png (still) path", str(out))
    times = frame_times(traj, fps, t_range)
    write_gif(out, [view.render(traj, float(x)) for x in times], fps)
    return {"path": str(out), "frames": len(times), "t": [float(times[0]), float(times[-1])]}


def render_study_stimuli(scenario, trajectory, viewpoint, out_dir, *, fps: float = 10.0,
                         width: int = DEFAULT_SIZE[0], height: int = DEFAULT_SIZE[1], eye_height: float = EYE_HEIGHT,
                         hfov: float | None = None,
                         cumulative: bool = False, birdseye: bool = True) -> dict:
    """Write the study stimuli of one run: the observer-eye video, its three cuts, a bird's-eye video.

    Files in ``out_dir``: ``observer_full.gif``; ``observer_cut1_0-25.gif``, ``observer_cut2_25-50.gif``,
    ``observer_cut3_50-75.gif`` (the partials of Eq. 11; with ``cumulative`` each cut starts at 0 %:
    ``observer_cut2_0-50.gif`` …); ``birdseye.gif``; and ``stimuli.json`` (files, frame counts, time
    windows, viewpoint). Every frame is rendered once and shared by the videos.

    Args:
        scenario: The scenario.
        trajectory: ``(T, 4)`` rows ``[t, x, y, yaw]``.
        viewpoint: Observer index or name.
        out_dir: Output folder.
        fps: Frames per second (default 10).
        width, height: Observer-view size, px.
        eye_height: m.
        hfov: Rendering field of view, rad; ``None``: the observer's, capped at 120°.
        cumulative: Cuts from the start instead of consecutive quarters.
        birdseye: Also write the bird's-eye video.

    Returns:
        The manifest written to ``stimuli.json``.
    """
    traj = as_trajectory(trajectory)
    if len(traj) < 2 or traj[-1, 0] <= traj[0, 0]:
        raise InputError("trajectory", "a run of positive duration (≥ 2 samples)", len(traj))
    fps = check_fps(fps)
    k = observer_index(scenario, viewpoint)
    view = ObserverView(scenario, k, eye_height=eye_height, hfov=hfov, width=width, height=height)
    times = frame_times(traj, fps)
    frames = [view.render(traj, float(x)) for x in times]
    t0, dur = traj[0, 0], traj[-1, 0] - traj[0, 0]
    videos = [("observer_full.gif", 0.0, 1.0)]
    bounds = (0.0,) + PARTIAL_ENDS
    for i in range(3):
        a, b = (0.0 if cumulative else bounds[i]), bounds[i + 1]
        videos.append((f"observer_cut{i + 1}_{round(a * 100)}-{round(b * 100)}.gif", a, b))
    out = Path(out_dir)
    manifest = {"scenario": scenario.name, "viewpoint": scenario.observers[k].name, "fps": fps,
                "size_px": [width, height], "eye_height_m": eye_height, "hfov_rad": view.camera(traj[0, 0]).hfov,
                "duration_s": float(dur), "videos": []}
    for name, a, b in videos:
        lo, hi = t0 + a * dur - 1e-9, t0 + b * dur + 1e-9
        sel = [f for f, x in zip(frames, times) if lo <= x <= hi]
        write_gif(out / name, sel, fps)
        manifest["videos"].append({"file": name, "from_pct": a * 100, "to_pct": b * 100,
                                   "t": [float(lo + 1e-9 - t0), float(hi - 1e-9 - t0)], "frames": len(sel)})
    if birdseye:
        bev = BirdsEyeView(scenario, traj)
        write_gif(out / "birdseye.gif", [bev.render(traj, float(x)) for x in times], fps)
        manifest["videos"].append({"file": "birdseye.gif", "from_pct": 0.0, "to_pct": 100.0,
                                   "t": [0.0, float(dur)], "frames": len(times)})
    write_json(out / "stimuli.json", manifest)
    return manifest
