"""``legibot perceive``: the front end of the perception stack on one camera frame.

``legibot perceive IMAGE (--depth DEPTH.npy | --distance M) [--camera pepper-top | --intrinsics
fx,fy,cx,cy] [--pan RAD --tilt RAD] [--detector mediapipe|ultralytics --weights PATH] --out
people.json [--plot overlay.png]`` runs a pose detector on the image, samples depth at the
keypoints (5 × 5 median), places the people in the robot's base frame from their leg joints (torso,
then head, as fallbacks) and estimates their head pose (heading). It prints a table, writes JSON
(schema in :func:`perceive_frame`) and optionally an overlay PNG.

Every input is checked before the detector runs; bad input is an
:class:`~legibot_jax.errors.InputError` naming the option or file (exit status 2) and nothing is
written. An image without a person is not an error: ``people`` is an empty list (exit status 0).
"""

from __future__ import annotations

import io
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle, Wedge
from PIL import Image, UnidentifiedImageError

from legibot_jax.argtypes import finite_float, positive_float
from legibot_jax.errors import InputError
from legibot_jax.geometry import wrap_angle
from legibot_jax.outputs import atomic_path, write_json
from legibot_jax.perception import keypoints as K
from legibot_jax.perception.camera import HeadCamera, HeadCameraMount, PinholeCamera, pepper_head_camera
from legibot_jax.perception.detector import UltralyticsPoseDetector
from legibot_jax.perception.keypoints import PoseDetections
from legibot_jax.perception.mediapipe_detector import MediaPipePoseDetector
from legibot_jax.perception.people import (SOURCE_HEAD, SOURCE_LEGS, SOURCE_TORSO, PeopleMeasurement,
                                           PeopleParams, measure_people)
from legibot_jax.tables import format_table

#: Names of the position sources in the JSON (``PeopleMeasurement.source``).
SOURCE_NAMES = {SOURCE_LEGS: "legs", SOURCE_TORSO: "torso", SOURCE_HEAD: "head"}
#: Names of the heading methods in the JSON (``PeopleMeasurement.heading_method``).
METHOD_NAMES = {0: "face", 1: "shoulders"}
#: The frame every position and angle in the output is in.
FRAME = "base_footprint (robot base: x forward, y left, z up; m; angles rad counter-clockwise from +x)"


# ---- inputs ----------------------------------------------------------------------------------------

def load_image(path: str | Path) -> np.ndarray:
    """Read an image file as ``(H, W, 3)`` uint8 RGB.

    Raises:
        InputError: naming the path, if it is missing or not an image Pillow can decode.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(str(p), "an existing image file", "no such file")
    try:
        with Image.open(p) as im:
            im.load()
            rgb = np.asarray(im.convert("RGB"))
    except (UnidentifiedImageError, OSError, ValueError) as e:
        raise InputError(str(p), "an image file Pillow can read (PNG, JPEG, ...)", type(e).__name__) from None
    if rgb.ndim != 3 or rgb.shape[0] < 1 or rgb.shape[1] < 1:
        raise InputError(str(p), "a non-empty image", rgb.shape)
    return np.ascontiguousarray(rgb, dtype=np.uint8)


def load_depth(path: str | Path, shape: tuple[int, int]) -> tuple[np.ndarray, str]:
    """Read a registered depth image saved with ``numpy.save``.

    Args:
        path: A ``.npy`` file holding an ``(H, W)`` (or ``(H, W, 1)``) array: float depth in metres,
            or integer depth in millimetres (ROS ``16UC1``); 0 and NaN are invalid pixels.
        shape: ``(H, W)`` of the colour image; the depth must be registered to it.

    Returns:
        ``(depth (H, W) float64 m, units "m" or "mm")``.

    Raises:
        InputError: naming the path, if it is missing, not a ``.npy`` array, not numeric, or not of
            shape ``shape``.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(str(p), "an existing .npy depth file", "no such file")
    try:
        d = np.load(p, allow_pickle=False)
    except (ValueError, OSError, EOFError) as e:
        raise InputError(str(p), "a depth image saved with numpy.save (.npy)", type(e).__name__) from None
    if not isinstance(d, np.ndarray):
        raise InputError(str(p), "a single array (.npy), not an archive (.npz)", type(d).__name__)
    if d.ndim == 3 and d.shape[2] == 1:
        d = d[..., 0]
    if d.shape != tuple(shape):
        raise InputError(str(p), f"a depth image of the colour image's shape {tuple(shape)} (registered depth)",
                         d.shape)
    if np.issubdtype(d.dtype, np.integer):
        return d.astype(float) / 1000.0, "mm"
    if not np.issubdtype(d.dtype, np.floating):
        raise InputError(str(p), "float depth in metres or integer depth in millimetres", str(d.dtype))
    return d.astype(float), "m"


def parse_intrinsics(text: str) -> tuple[float, float, float, float]:
    """``"fx,fy,cx,cy"`` (px) → four floats.

    Raises:
        InputError: naming ``--intrinsics`` unless there are four finite numbers with fx, fy > 0.
    """
    try:
        vals = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise InputError("--intrinsics", "four numbers fx,fy,cx,cy (px)", text) from None
    if len(vals) != 4 or not all(math.isfinite(v) for v in vals) or not (vals[0] > 0 and vals[1] > 0):
        raise InputError("--intrinsics", "four finite numbers fx,fy,cx,cy (px) with fx, fy > 0", text)
    return vals  # type: ignore[return-value]


def make_camera(width: int, height: int, intrinsics: tuple[float, float, float, float] | None = None) -> HeadCamera:
    """The head camera for an image of ``width`` × ``height``.

    Without ``intrinsics``: Pepper's top camera (:func:`pepper_head_camera`, its focal length scaled
    to the image width). With them: those intrinsics on Pepper's head mount.
    """
    if intrinsics is None:
        return pepper_head_camera(width, height)
    fx, fy, cx, cy = intrinsics
    return HeadCamera(PinholeCamera(fx, fy, cx, cy, width, height), HeadCameraMount())


def make_detector(name: str, weights: str | None = None):
    """A :class:`~legibot_jax.perception.keypoints.PoseDetector` by name.

    Args:
        name: ``"mediapipe"`` (BlazePose, single person, model in the package) or ``"ultralytics"``
            (YOLOv8-pose, several people, needs ``weights``).
        weights: The ``.pt`` file for ultralytics; not accepted for mediapipe.

    Raises:
        InputError: naming ``--detector`` / ``--weights``, or what the detector raises (a missing
            package, a missing weights file).
    """
    if name == "mediapipe":
        if weights is not None:
            raise InputError("--weights", "no weights with --detector mediapipe (its model ships in the package); "
                             "weights are for --detector ultralytics", weights)
        return MediaPipePoseDetector()
    if name == "ultralytics":
        if weights is None:
            raise InputError("--weights", "a YOLOv8-pose .pt file with --detector ultralytics (never downloaded)")
        return UltralyticsPoseDetector(weights)
    raise InputError("--detector", "mediapipe or ultralytics", name)


def _detect(detector, name: str, rgb: np.ndarray) -> PoseDetections:
    # ultralytics reads numpy images as BGR (OpenCV's order); MediaPipe takes RGB.
    image = np.ascontiguousarray(rgb[..., ::-1]) if name == "ultralytics" else rgb
    return detector(image, 0.0)


# ---- the frame -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class FrameResult:
    """What :func:`perceive_frame` found in one frame.

    Attributes:
        detections: The detector's :class:`PoseDetections` (N people).
        measurement: :class:`PeopleMeasurement` of the N people, robot base frame.
        depth_pixels: N arrays ``(k, 2)``: the keypoint pixels whose depth placed each person (the
            joints of its position source).
        head_uv: ``(N, 2)`` pixel of each head (mean of the face keypoints; NaN if none).
        camera: The camera used.
        camera_xyz: ``(3,)`` optical centre in the base frame, m.
        world_from_optical: Pose of the optical frame in the base frame.
        seconds: ``{"detector": s, "pipeline": s}`` wall time of the two stages.
    """

    detections: PoseDetections
    measurement: PeopleMeasurement
    depth_pixels: list
    head_uv: np.ndarray
    camera: HeadCamera
    camera_xyz: np.ndarray
    world_from_optical: Any
    seconds: dict


def _source_joints(source: int) -> tuple[int, ...]:
    if source == SOURCE_LEGS:
        return tuple(i for pair in K.LEG_PAIRS for i in pair)
    if source == SOURCE_TORSO:
        return K.SHOULDERS
    if source == SOURCE_HEAD:
        return K.FACE
    return ()


def perceive_frame(detections: PoseDetections, depth, camera: HeadCamera, pan: float = 0.0, tilt: float = 0.0,
                   params: PeopleParams = PeopleParams(), detector_seconds: float = float("nan")) -> FrameResult:
    """Keypoints + depth → people in the robot's base frame (the robot at the origin, facing +x).

    Args:
        detections: N people's keypoints.
        depth: ``(H, W)`` registered depth (m) or a lookup ``f(u, v)``.
        camera: Intrinsics and mount.
        pan, tilt: Head angles, rad.
        params: :class:`PeopleParams`.
        detector_seconds: Time the detector took, s (reported).

    Returns:
        :class:`FrameResult`.
    """
    t0 = time.perf_counter()
    T = camera.world_from_optical(np.zeros(2), 0.0, pan, tilt)
    m = measure_people(detections, depth, camera, T, params)
    seconds = {"detector": detector_seconds, "pipeline": time.perf_counter() - t0}
    valid = detections.valid(params.keypoint_threshold)
    depth_pixels = []
    for i in range(len(m)):
        joints = [j for j in _source_joints(int(m.source[i])) if np.isfinite(m.points[i, j, 0])]
        depth_pixels.append(detections.keypoints[i, joints].reshape(-1, 2))
    face = np.array(K.FACE)
    fv = valid[:, face]
    with np.errstate(invalid="ignore"):
        head_uv = (np.where(fv[..., None], detections.keypoints[:, face], 0.0).sum(1)
                   / fv.sum(1)[:, None]) if len(m) else np.zeros((0, 2))
    return FrameResult(detections, m, depth_pixels, np.asarray(head_uv, float).reshape(-1, 2), camera,
                       np.asarray(T.t, float), T, seconds)


def _num(x, nd: int = 4):
    x = float(x)
    return round(x, nd) if math.isfinite(x) else None


def _vec(v, nd: int = 4):
    v = np.asarray(v, float)
    return None if not np.all(np.isfinite(v)) else [round(float(a), nd) for a in v]


def people_records(res: FrameResult, threshold: float = 0.3) -> list[dict]:
    """The JSON record of each person (see the README's ``legibot perceive`` schema)."""
    m, det = res.measurement, res.detections
    cam_xy = res.camera_xyz[:2]
    valid = det.valid(threshold)
    out = []
    for i in range(len(m)):
        xy = m.xy[i]
        rel = xy - cam_xy
        head_xy = m.head_xy[i]
        h = float(m.heading[i])
        facing = None
        if math.isfinite(h) and np.all(np.isfinite(head_xy)):
            to_cam = math.atan2(cam_xy[1] - head_xy[1], cam_xy[0] - head_xy[0])
            facing = _num(math.degrees(abs(wrap_angle(h - to_cam))), 1)
        out.append({
            "xy": _vec(xy, 3),
            "distance_m": _num(np.hypot(*rel), 3),
            "bearing_deg": _num(math.degrees(math.atan2(rel[1], rel[0])), 1),
            "position_source": SOURCE_NAMES.get(int(m.source[i])),
            "confidence": _num(m.confidence[i], 3),
            "head_xy": _vec(head_xy, 3),
            "head_z": _num(m.head_z[i], 3),
            "heading_rad": _num(h, 4),
            "heading_deg": _num(math.degrees(h), 1) if math.isfinite(h) else None,
            "heading_sigma_deg": _num(math.degrees(m.heading_sigma[i]), 1),
            "heading_method": METHOD_NAMES.get(int(m.heading_method[i])),
            "facing_camera_deg": facing,
            "keypoints": {name: [round(float(det.keypoints[i, k, 0]), 1), round(float(det.keypoints[i, k, 1]), 1),
                                 round(float(det.confidence[i, k]), 3)]
                          for k, name in enumerate(K.KEYPOINT_NAMES)},
            "keypoints_used": [K.KEYPOINT_NAMES[k] for k in range(K.NUM_KEYPOINTS) if valid[i, k]],
            "depth_pixels": [[round(float(u), 1), round(float(v), 1)] for u, v in res.depth_pixels[i]],
            "joints_xyz": {name: _vec(m.points[i, k], 3) for k, name in enumerate(K.KEYPOINT_NAMES)},
        })
    return out


def table_rows(records: list[dict]) -> list[dict]:
    """One printable row per person."""
    rows = []
    for i, r in enumerate(records):
        xy = r["xy"] or [None, None]
        rows.append({"person": i, "x_m": xy[0], "y_m": xy[1], "distance_m": r["distance_m"],
                     "from": r["position_source"], "conf": r["confidence"], "heading_deg": r["heading_deg"],
                     "by": r["heading_method"], "off_camera_deg": r["facing_camera_deg"]})
    return rows


# ---- overlay ---------------------------------------------------------------------------------------

def render_overlay(rgb: np.ndarray, res: FrameResult, records: list[dict], threshold: float = 0.3,
                   patch: int = 5, title: str | None = None) -> bytes:
    """The overlay as PNG bytes: skeleton, depth pixels and heading over the image, plus a top view.

    Left: the image with each person's COCO skeleton (confident keypoints only), the ``patch`` ×
    ``patch`` depth windows that placed the person (cyan squares) and the heading as an arrow from
    the head (the heading's horizontal direction drawn in the image: right = the camera's right,
    down = towards the camera). Right: the base frame seen from above, with the camera's field of
    view, each person's position and a heading arrow.
    """
    h, w = rgb.shape[:2]
    det, m = res.detections, res.measurement
    valid = det.valid(threshold)
    fig = Figure(figsize=(10.5, 5.2))
    FigureCanvasAgg(fig)
    ax, top = fig.subplots(1, 2, gridspec_kw={"width_ratios": [w / h, 1.0]})
    ax.imshow(rgb)
    colours = matplotlib.colormaps["tab10"].colors
    for i in range(len(det)):
        c = colours[i % 10]
        kp = det.keypoints[i]
        for a, b in K.SKELETON_EDGES:
            if valid[i, a] and valid[i, b]:
                ax.plot([kp[a, 0], kp[b, 0]], [kp[a, 1], kp[b, 1]], "-", color=c, lw=2.2, alpha=0.9)
        left = np.array([("left" in n) for n in K.KEYPOINT_NAMES])
        ax.scatter(kp[valid[i] & left, 0], kp[valid[i] & left, 1], s=28, c="yellow", edgecolors="k", zorder=3,
                   label="left keypoints (person's own)" if i == 0 else None)
        ax.scatter(kp[valid[i] & ~left, 0], kp[valid[i] & ~left, 1], s=28, c="w", edgecolors="k", zorder=3,
                   label="right / nose" if i == 0 else None)
        for k, (u, v) in enumerate(res.depth_pixels[i]):
            ax.add_patch(Rectangle((u - patch / 2, v - patch / 2), patch, patch, fill=False, ec="cyan", lw=1.5,
                                   zorder=4))
            ax.plot([u], [v], "o", ms=14, mfc="none", mec="cyan", mew=2.0, zorder=4,
                    label=f"depth pixels ({records[i]['position_source']}; {patch}×{patch} median)"
                    if (i == 0 and k == 0) else None)
        hd = float(m.heading[i])
        hu = res.head_uv[i]
        if math.isfinite(hd) and np.all(np.isfinite(hu)):
            # The heading in the camera's own terms: lateral (image right) and along the optical axis.
            d_world = np.array([math.cos(hd), math.sin(hd), 0.0])
            d_opt = res.world_from_optical.inverse().rotate(d_world)
            vec = np.array([d_opt[0], -d_opt[2]])  # image right; down the image = towards the camera
            L = 0.22 * min(w, h)
            ax.annotate("", xy=(hu[0] + L * vec[0], hu[1] + L * vec[1]), xytext=(hu[0], hu[1]),
                        arrowprops=dict(arrowstyle="-|>", color="orangered", lw=2.5, mutation_scale=18), zorder=5)
            ax.plot([], [], "-", color="orangered", lw=2.5, label="heading (down = towards the camera)")
        r = records[i]
        if r["xy"] is not None:
            txt = f"{r['distance_m']:.2f} m, {r['position_source']}"
            if r["heading_deg"] is not None:
                txt += f"\nheading {r['heading_deg']:.0f}° ({r['facing_camera_deg']:.0f}° off the camera)"
            ax.text(kp[valid[i], 0].min() if valid[i].any() else 5, max(kp[valid[i], 1].min() - 12, 14)
                    if valid[i].any() else 14, txt, color="w", fontsize=8, va="bottom",
                    bbox=dict(fc=c, alpha=0.75, lw=0))
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_axis_off()
    if ax.get_legend_handles_labels()[0]:  # nothing to explain without a person
        ax.legend(loc="lower left", fontsize=7, framealpha=0.8)
    ax.set_title(title or f"{len(det)} person(s) detected", fontsize=10)

    # Top view in the base frame.
    cam = res.camera_xyz
    intr = res.camera.intrinsics
    half = math.atan2(intr.width / 2.0, intr.fx)
    yaw0 = math.atan2(res.world_from_optical.R[1, 2], res.world_from_optical.R[0, 2])
    xs = [r["xy"][0] for r in records if r["xy"]] + [1.0]
    reach = max(max(xs) + 1.0, 3.0)
    top.add_patch(Wedge((cam[0], cam[1]), reach, math.degrees(yaw0 - half), math.degrees(yaw0 + half),
                        fc="0.9", ec="0.6", label="camera field of view"))
    top.plot([0.0], [0.0], "s", color="k", ms=9, label="robot (base frame origin)")
    for i, r in enumerate(records):
        if r["xy"] is None:
            continue
        c = colours[i % 10]
        top.plot(*r["xy"], "o", color=c, ms=10, label=f"person {i} ({r['position_source']})")
        if r["heading_rad"] is not None and r["head_xy"] is not None:
            hx, hy = r["head_xy"]
            top.annotate("", xy=(hx + 0.6 * math.cos(r["heading_rad"]), hy + 0.6 * math.sin(r["heading_rad"])),
                         xytext=(hx, hy), arrowprops=dict(arrowstyle="-|>", color="orangered", lw=2.5,
                                                          mutation_scale=18))
        top.text(r["xy"][0] + 0.1, r["xy"][1] + 0.15, f"({r['xy'][0]:.2f}, {r['xy'][1]:.2f}) m", fontsize=8)
    top.set_aspect("equal")
    top.set_xlim(-0.5, reach)
    top.set_ylim(-reach / 2, reach / 2)
    top.set_xlabel("x forward (m)")
    top.set_ylabel("y left (m)")
    top.grid(alpha=0.3)
    top.legend(loc="upper left", fontsize=7)
    top.set_title("top view, robot base frame", fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    # An adaptive 256-colour palette keeps the PNG small (a third of the RGB file) at no visible cost.
    buf.seek(0)
    with Image.open(buf) as im:
        small = im.convert("RGB").quantize(256, method=Image.Quantize.MEDIANCUT)
    out = io.BytesIO()
    small.save(out, format="PNG", optimize=True)
    return out.getvalue()


# ---- the command -----------------------------------------------------------------------------------



def cmd_perceive(args) -> int:
    """``legibot perceive IMAGE ...``: see the module docstring."""
    # Validate everything before running the detector.
    rgb = load_image(args.image)
    hgt, wid = rgb.shape[:2]
    intr = parse_intrinsics(args.intrinsics) if args.intrinsics is not None else None
    camera = make_camera(wid, hgt, intr)
    for name in ("pan", "tilt"):
        v = getattr(args, name)
        if not math.isfinite(v):
            raise InputError(f"--{name}", "a finite angle in rad", v)
    if args.depth is not None:
        depth, units = load_depth(args.depth, (hgt, wid))
        depth_doc = {"source": str(args.depth), "units": units}
    else:
        d = float(args.distance)
        if not (math.isfinite(d) and camera.min_depth <= d <= camera.max_depth):
            raise InputError("--distance", f"a depth in [{camera.min_depth}, {camera.max_depth}] m "
                             "(the camera's valid range)", args.distance)
        depth = np.full((hgt, wid), d)
        depth_doc = {"source": "constant", "distance_m": d}
    detector = make_detector(args.detector, args.weights)

    t0 = time.perf_counter()
    try:
        dets = _detect(detector, args.detector, rgb)
    finally:
        close = getattr(detector, "close", None)
        if close is not None:
            close()
    t_det = time.perf_counter() - t0
    res = perceive_frame(dets, depth, camera, args.pan, args.tilt, detector_seconds=t_det)
    records = people_records(res)
    ci = camera.intrinsics
    doc = {
        "image": str(args.image), "width": wid, "height": hgt,
        "detector": {"name": args.detector, "weights": args.weights,
                     "model": ("BlazePose pose_landmark_full (mediapipe "
                               f"{getattr(detector, 'version', '?')})") if args.detector == "mediapipe"
                     else "YOLOv8-pose",
                     "seconds": round(t_det, 4)},
        "camera": {"name": "intrinsics" if intr is not None else "pepper-top", "fx": ci.fx, "fy": ci.fy,
                   "cx": ci.cx, "cy": ci.cy, "pan_rad": args.pan, "tilt_rad": args.tilt,
                   "xyz": _vec(res.camera_xyz, 4)},
        "depth": depth_doc,
        "frame": FRAME,
        "people": records,
    }
    png = None
    if args.plot:
        png = render_overlay(rgb, res, records, title=f"{Path(args.image).name}: {len(records)} person(s), "
                                                      f"{args.detector}")
    write_json(args.out, doc)
    if png is not None:
        with atomic_path(args.plot) as tmp:
            tmp.write_bytes(png)
    if records:
        print(format_table(table_rows(records)))
    else:
        print(f"{args.image}: no person found")
    print(f"detector {args.detector}: {1e3 * t_det:.0f} ms (one cold frame); depth → position → head pose: "
          f"{1e3 * res.seconds['pipeline']:.1f} ms")
    print(f"wrote {args.out}" + (f" and {args.plot}" if args.plot else ""))
    return 0


def register(sub) -> None:
    """Add ``perceive`` to the CLI's subparsers."""
    p = sub.add_parser("perceive", help="people (position, heading) in one camera frame: detector → depth → "
                                        "robot frame → head pose; JSON and an overlay")
    p.add_argument("image", help="the colour image (PNG, JPEG, ...)")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--depth", metavar="DEPTH.npy",
                   help="registered depth image, (H, W) like the image: float m, or integer mm")
    g.add_argument("--distance", type=positive_float, metavar="M", help="a constant depth for every pixel, m")
    c = p.add_mutually_exclusive_group()
    c.add_argument("--camera", choices=("pepper-top",), default="pepper-top",
                   help="Pepper's top camera (focal length scaled to the image width; the default)")
    c.add_argument("--intrinsics", metavar="fx,fy,cx,cy", help="pinhole intrinsics in px (on Pepper's head mount)")
    p.add_argument("--pan", type=finite_float, default=0.0, metavar="RAD", help="head yaw, rad (default 0)")
    p.add_argument("--tilt", type=finite_float, default=0.0, metavar="RAD",
                   help="head pitch, rad, positive looks down (default 0)")
    p.add_argument("--detector", choices=("mediapipe", "ultralytics"), default="mediapipe",
                   help="mediapipe: BlazePose, one person, model in the package (default); "
                        "ultralytics: YOLOv8-pose, several people, needs --weights")
    p.add_argument("--weights", metavar="PATH", help="YOLOv8-pose .pt weights (--detector ultralytics)")
    p.add_argument("--out", required=True, help="people.json to write")
    p.add_argument("--plot", help="overlay.png to write")
    p.set_defaults(func=cmd_perceive)
