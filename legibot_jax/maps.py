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

_MAP_KEYS = {"image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode"}


def _parse_scalar(text: str):
    text = text.strip()
    if len(text) >= 2 and text[0] == text[-1] and text[0] in "'\"":
        return text[1:-1]
    if text.startswith("[") and text.endswith("]"):
        inner = text[1:-1].strip()
        return [] if not inner else [_parse_scalar(x) for x in inner.split(",")]
    low = text.lower()
    if low in ("true", "yes", "on"):
        return True
    if low in ("false", "no", "off"):
        return False
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def _strip_comment(line: str) -> str:
    quote = None
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i]
    return line


def parse_flat_yaml(text: str, source: str = "<yaml>") -> dict:
    """Parse the flat ``key: value`` YAML subset that map_server files use.

    Supports comments, quoted and bare strings, numbers, booleans and flow lists
    (``[x, y, yaw]``). Nested mappings and block lists are rejected.

    Raises:
        InputError: naming the line that is not ``key: value``.
    """
    out: dict = {}
    for n, raw in enumerate(text.splitlines(), start=1):
        line = _strip_comment(raw).rstrip()
        if not line.strip() or line.strip() == "---":
            continue
        if line[:1].isspace() or ":" not in line:
            raise InputError(f"line {n}", "a flat 'key: value' line (map_server YAML)", raw.strip(), source=source)
        key, val = line.split(":", 1)
        key = key.strip().strip("'\"")
        if not val.strip():
            raise InputError(key, "a value on the same line (nested YAML is not a map_server file)", "", source=source)
        out[key] = _parse_scalar(val)
    return out


def read_pgm(path: str | Path) -> np.ndarray:
    """Read a PGM image (binary P5 or ASCII P2, 8 or 16 bit) as an ``(H, W)`` integer array.

    Raises:
        InputError: for a missing or malformed file (the path is named).
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise InputError("image", "a readable PGM file", str(e), source=str(path)) from None
    magic = data[:2]
    if magic not in (b"P5", b"P2"):
        raise InputError("image", "a PGM file (P5 or P2 header)", data[:2], source=str(path))
    # Header: magic, width, height, maxval, separated by whitespace, with # comments.
    tokens, pos = [], 2
    while len(tokens) < 3:
        while pos < len(data) and data[pos:pos + 1].isspace():
            pos += 1
        if data[pos:pos + 1] == b"#":
            while pos < len(data) and data[pos:pos + 1] not in (b"\n", b"\r"):
                pos += 1
            continue
        start = pos
        while pos < len(data) and not data[pos:pos + 1].isspace() and data[pos:pos + 1] != b"#":
            pos += 1
        if start == pos:
            raise InputError("image", "a complete PGM header (width height maxval)", "truncated", source=str(path))
        tokens.append(data[start:pos])
    try:
        w, h, maxval = (int(t) for t in tokens)
    except ValueError:
        raise InputError("image", "integer PGM width, height and maxval", tokens, source=str(path)) from None
    if w <= 0 or h <= 0 or not 0 < maxval < 65536:
        raise InputError("image", "a PGM with positive size and 0 < maxval < 65536", (w, h, maxval), source=str(path))
    if magic == b"P5":
        pos += 1  # exactly one whitespace byte before the raster
        dtype = np.dtype(">u2") if maxval > 255 else np.dtype(np.uint8)
        need = w * h * dtype.itemsize
        raster = data[pos:pos + need]
        if len(raster) < need:
            raise InputError("image", f"{need} bytes of PGM raster", len(raster), source=str(path))
        img = np.frombuffer(raster, dtype=dtype).reshape(h, w).astype(np.int64)
    else:
        vals = data[pos:].split()
        if len(vals) < w * h:
            raise InputError("image", f"{w * h} PGM values", len(vals), source=str(path))
        img = np.array([int(v) for v in vals[: w * h]], dtype=np.int64).reshape(h, w)
    if maxval != 255:
        img = np.rint(img * (255.0 / maxval)).astype(np.int64)
    return img


def _read_image(path: Path, source: str) -> np.ndarray:
    if not path.is_file():
        raise InputError("image", "an existing image file next to the YAML", str(path), source=source)
    if path.suffix.lower() == ".pgm":
        return read_pgm(path)
    try:  # other formats (PNG, BMP, ...) need Pillow; PGM needs nothing.
        from PIL import Image  # noqa: PLC0415
    except ImportError:
        raise InputError("image", "a .pgm image (other formats need Pillow installed)", str(path),
                         source=source) from None
    with Image.open(path) as im:
        arr = np.asarray(im)
    if arr.ndim == 3:
        arr = arr[..., :3].mean(axis=-1)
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
    h, w = px.shape
    (path.parent / image).write_bytes(f"P5\n# legibot_jax map\n{w} {h}\n255\n".encode() + px.tobytes())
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
