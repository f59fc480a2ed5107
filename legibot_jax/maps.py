"""Occupancy maps: the grid type, ROS map_server files (YAML + PGM) and the planner's distance grid.

The one home of a static map's format, used by the scenario loader (``[obstacles] map``), the
perception stack (LIDAR mapping seeds from and publishes these maps) and the ROS 2 bridge. Core-level:
it imports nothing from perception, the stack or the robot.

Grid convention (:class:`OccupancyMap`): ``occupancy[i, j]`` is the cell whose centre is at world
``x = origin_x + (j + 0.5) * resolution``, ``y = origin_y + (i + 0.5) * resolution``; values -1
unknown, 0 free, 100 occupied. Note that a map_server image's first row is the *top* of the map
(largest y), so images are flipped on load.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from PIL import Image
from scipy import ndimage

from legibot_jax.errors import InputError


@dataclass(frozen=True)
class OccupancyMap:
    """An occupancy grid in the ROS convention, plus the planner's distance grid.

    Attributes:
        stamp: s.
        occupancy: ``(H, W)`` int8; -1 unknown, 0 free, 100 occupied. Row ``i`` is
            y = origin_y + (i + 0.5) * resolution, column ``j`` is x.
        origin: World xy of the grid's corner (cell (0, 0)'s outer corner), m.
        resolution: Cell size, m.
        distance: Optional ``(H, W)`` signed distance to the nearest occupied cell, m.
    """

    stamp: float
    occupancy: np.ndarray
    origin: np.ndarray
    resolution: float
    distance: np.ndarray | None = None


# ---- map_server YAML + PGM ------------------------------------------------------------------

def parse_flat_yaml(text: str, source: str = "<yaml>") -> dict:
    """Parse a map_server YAML document (PyYAML ``safe_load``) and check that it is flat.

    A map_server file is one mapping of ``key: value`` pairs whose values are scalars or flat
    lists (``origin: [x, y, yaw]``); nested mappings are rejected.

    Raises:
        InputError: not YAML (naming the line), not a mapping, or a nested value (naming the key).
    """
    try:
        d = yaml.safe_load(text)
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        where = f"line {mark.line + 1}" if mark is not None else "yaml"
        raise InputError(where, "valid YAML (map_server file)", str(e.problem or e), source=source) from None
    except yaml.YAMLError as e:
        raise InputError("yaml", "valid YAML (map_server file)", str(e), source=source) from None
    if d is None:
        return {}
    if not isinstance(d, dict):
        raise InputError("yaml", "a mapping of 'key: value' lines (map_server YAML)", type(d).__name__, source=source)
    for key, val in d.items():
        if isinstance(val, dict) or (isinstance(val, list) and any(isinstance(x, (dict, list)) for x in val)):
            raise InputError(str(key), "a scalar or a flat list (nested YAML is not a map_server file)", val,
                             source=source)
    return {str(k): v for k, v in d.items()}


def read_pgm(path: str | Path) -> np.ndarray:
    """Read a grayscale PGM image (binary P5 or ASCII P2, 8 or 16 bit) with Pillow, scaled to 0..255.

    Returns:
        ``(H, W)`` int64, ``0`` black … ``255`` white (a 16-bit image is rescaled from its maxval).

    Raises:
        InputError: for a missing, unreadable or non-grayscale file (the path is named).
    """
    return _read_image(Path(path), str(path), pgm_only=True)


def _read_image(path: Path, source: str, pgm_only: bool = False) -> np.ndarray:
    """A map image as ``(H, W)`` int64 in 0..255 (PGM, or any grayscale/colour format Pillow reads)."""
    if not path.is_file():
        raise InputError("image", "an existing image file next to the YAML", str(path), source=source)
    pgm = pgm_only or path.suffix.lower() == ".pgm"
    try:
        with Image.open(path) as im:
            im.load()
            fmt, mode = im.format, im.mode
            arr = np.asarray(im)
    except (OSError, ValueError, Image.DecompressionBombError) as e:
        what = "a PGM file (P5 or P2)" if pgm else "an image file Pillow can read"
        raise InputError("image", what, f"{path}: {e}", source=source) from None
    if pgm and (fmt != "PPM" or mode not in ("L", "I", "I;16", "I;16B")):
        raise InputError("image", "a grayscale PGM file (P5 or P2, 8 or 16 bit)", f"{fmt} {mode}", source=source)
    if arr.ndim == 3:
        arr = arr[..., :3].mean(axis=-1)
    if mode in ("I", "I;16", "I;16B"):  # Pillow scales a 16-bit PGM to 0..65535
        arr = np.rint(np.asarray(arr, np.float64) * (255.0 / 65535.0))
    return np.asarray(arr, dtype=np.int64)


def load_map_yaml(path: str | Path, stamp: float = 0.0) -> OccupancyMap:
    """Load a ROS map_server map (YAML + image) as an :class:`OccupancyMap`.

    Keys: ``image`` (relative to the YAML's folder), ``resolution`` (m/cell), ``origin``
    ``[x, y, yaw]`` (the world pose of the lower-left pixel's outer corner; yaw must be 0),
    ``negate`` (0/1), ``occupied_thresh`` and ``free_thresh`` (probabilities, default 0.65 and
    0.196), ``mode`` (``trinary``, default, or ``scale``). As map_server: with ``p = (255 − value)
    / 255`` (or ``value / 255`` when negated), ``p > occupied_thresh`` → 100, ``p < free_thresh``
    → 0, otherwise -1 (trinary) or a linear 1..99 (scale).

    Args:
        path: The YAML file.
        stamp: Stamp of the returned map, s.

    Raises:
        InputError: a missing file or a bad field; the field and the file are named.
    """
    path = Path(path)
    src = str(path)
    if not path.is_file():
        raise InputError("map", "an existing map_server YAML file", src, source=src)
    try:
        d = parse_flat_yaml(path.read_text(encoding="utf-8"), src)
    except (OSError, UnicodeDecodeError) as e:
        raise InputError("map", "a readable UTF-8 YAML file", str(e), source=src) from None

    def need(key):
        if key not in d:
            raise InputError(key, "a value (required map_server key)", "missing", source=src)
        return d[key]

    def number(key, default=None, lo=None, hi=None, lo_open=False):
        v = d.get(key, default) if default is not None else need(key)
        if isinstance(v, str):  # as yaml-cpp's as<double>() in map_server: "1e-3" (a string to PyYAML) reads
            try:
                v = float(v)
            except ValueError:
                pass
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(key, "a finite number", v, source=src)
        if (lo is not None and (v < lo or (lo_open and v == lo))) or (hi is not None and v > hi):
            raise InputError(key, f"a number in {'(' if lo_open else '['}{lo}, {hi}]", v, source=src)
        return float(v)

    image = need("image")
    if not isinstance(image, str) or not image:
        raise InputError("image", "an image file name", image, source=src)
    res = number("resolution", lo=0.0, hi=math.inf, lo_open=True)
    origin = need("origin")
    if (not isinstance(origin, list) or len(origin) not in (2, 3)
            or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) for x in origin)):
        raise InputError("origin", "a list [x, y, yaw] of finite numbers", origin, source=src)
    if len(origin) == 3 and abs(origin[2]) > 1e-9:
        raise InputError("origin", "yaw = 0 (rotated maps are not supported)", origin, source=src)
    negate = d.get("negate", 0)
    if isinstance(negate, bool):
        negate = int(negate)
    if negate not in (0, 1):
        raise InputError("negate", "0 or 1", negate, source=src)
    occ_th = number("occupied_thresh", 0.65, 0.0, 1.0)
    free_th = number("free_thresh", 0.196, 0.0, 1.0)
    if not free_th < occ_th:
        raise InputError("free_thresh", f"a probability below occupied_thresh ({occ_th})", free_th, source=src)
    mode = d.get("mode", "trinary")
    if mode not in ("trinary", "scale"):
        raise InputError("mode", '"trinary" or "scale"', mode, source=src)

    ipath = Path(image) if Path(image).is_absolute() else path.parent / image
    img = _read_image(ipath, src).astype(float)
    p = img / 255.0 if negate else (255.0 - img) / 255.0
    occ = np.full(img.shape, -1, np.int8)
    occ[p > occ_th] = 100
    occ[p < free_th] = 0
    if mode == "scale":
        mid = (p >= free_th) & (p <= occ_th)
        occ[mid] = np.clip(np.rint(1 + 98 * (p[mid] - free_th) / (occ_th - free_th)), 1, 99).astype(np.int8)
    return OccupancyMap(stamp=float(stamp), occupancy=np.flipud(occ).copy(),
                        origin=np.array([float(origin[0]), float(origin[1])]), resolution=res)


def write_map_yaml(occ: OccupancyMap, path: str | Path, image: str | None = None) -> Path:
    """Save a map in map_saver's format: trinary PGM (0 occupied, 254 free, 205 unknown) + YAML.

    Args:
        occ: The map.
        path: YAML path to write; the image goes next to it.
        image: Image file name (default: the YAML's stem + ``.pgm``).

    Returns:
        The YAML path.
    """
    path = Path(path)
    image = image or path.with_suffix(".pgm").name
    o = np.asarray(occ.occupancy)
    px = np.full(o.shape, 205, np.uint8)
    px[o == 0] = 254
    px[o >= 65] = 0  # scale-mode values at or above the default threshold count as occupied
    px = np.flipud(px)
    Image.fromarray(px).save(path.parent / image, format="PPM")  # uint8 (H, W) is mode L: a binary P5 PGM
    ox, oy = (float(x) for x in occ.origin)
    path.write_text(
        f"image: {image}\nresolution: {float(occ.resolution)!r}\norigin: [{ox!r}, {oy!r}, 0.0]\n"
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\n", encoding="utf-8")
    return path


# ---- distance grid ---------------------------------------------------------------------------

def distance_grid(occ: OccupancyMap, occupied_min: int = 50) -> OccupancyMap:
    """The same map with ``.distance`` filled: signed distance to the nearest occupied cell, m.

    For a free (or unknown) cell it is the Euclidean distance from the cell centre to the nearest
    occupied cell's centre minus half a cell (so the cell next to a wall reads ``+res/2``, the
    distance to the wall cell's edge); inside obstacles it is minus the distance to the nearest
    free cell's centre plus half a cell (``-res/2`` on the boundary). Computed with
    :func:`scipy.ndimage.distance_transform_edt`; unknown cells count as free. A map with no
    occupied cell gets ``hypot(H, W) * res`` everywhere (a finite "far").

    Args:
        occ: The map.
        occupied_min: Cells with ``occupancy ≥ occupied_min`` are obstacles.

    Returns:
        A new :class:`OccupancyMap` with ``distance`` ``(H, W)`` float32.
    """
    o = np.asarray(occ.occupancy)
    res = float(occ.resolution)
    obst = o >= occupied_min
    far = float(np.hypot(*o.shape) * res)
    if not obst.any():
        sdf = np.full(o.shape, far, np.float32)
    elif obst.all():
        sdf = np.full(o.shape, -far, np.float32)
    else:
        d_out = ndimage.distance_transform_edt(~obst)
        d_in = ndimage.distance_transform_edt(obst)
        sdf = (np.where(obst, 0.5 - d_in, d_out - 0.5) * res).astype(np.float32)
    return OccupancyMap(occ.stamp, occ.occupancy, np.asarray(occ.origin, float), res, sdf)
