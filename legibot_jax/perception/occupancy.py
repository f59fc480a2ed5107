"""LIDAR log-odds occupancy mapping (the map's type, files and distance grid live in :mod:`legibot_jax.maps`).

Grid convention (:class:`~legibot_jax.maps.OccupancyMap`): ``occupancy[i, j]`` is the
cell whose centre is at world ``x = origin_x + (j + 0.5) * resolution``,
``y = origin_y + (i + 0.5) * resolution``; values -1 unknown, 0 free, 100 occupied. Note that a
map_server image's first row is the *top* of the map (largest y), so images are flipped on load.
"""

from __future__ import annotations

import math

import numpy as np

from legibot_jax.errors import InputError
from legibot_jax.maps import OccupancyMap, distance_grid
from legibot_jax.stack.messages import LaserScan

# ---- LIDAR log-odds mapping ------------------------------------------------------------------

def _logit(p: float) -> float:
    return math.log(p / (1.0 - p))


class LogOddsGrid:
    """A log-odds occupancy grid updated by ray casting planar LIDAR scans.

    Each scan casts every beam from the sensor pose through the grid with an exact cell traversal
    (every cell the beam passes through). Per scan, a cell is updated once: ``+l_occ`` if some beam
    ends in it, else ``+l_free`` if some beam passes through it. Beams with
    ``range_min ≤ r < range_max`` end in a hit; ``+inf`` or ``r ≥ range_max`` (no return) clear
    free space up to ``range_max`` without a hit; NaN, ``-inf`` and ``r < range_min`` are
    ignored (REP-117).

    Args:
        origin: ``(2,)`` world xy of cell (0, 0)'s outer corner, m.
        resolution: Cell size, m.
        shape: ``(H, W)`` cells (rows are y, columns x).
        p_hit: Inverse-sensor probability of a hit cell (``l_occ = logit(p_hit)``).
        p_miss: Probability of a traversed cell (``l_free = logit(p_miss)``).
        l_min, l_max: Clamping of the log-odds (keeps the map responsive to change).
        occupied_thresh, free_thresh: Probabilities for :meth:`to_occupancy_map`.
        clear_max_range: Whether no-return beams clear free space up to ``range_max``.
    """

    def __init__(self, origin, resolution: float, shape, *, p_hit: float = 0.7, p_miss: float = 0.4,
                 l_min: float = -2.0, l_max: float = 3.5, occupied_thresh: float = 0.65,
                 free_thresh: float = 0.35, clear_max_range: bool = True):
        shape = tuple(int(s) for s in shape)
        if len(shape) != 2 or min(shape) <= 0:
            raise InputError("grid.shape", "(H, W) with positive sizes", shape)
        if not resolution > 0:
            raise InputError("grid.resolution", "a positive cell size in m", resolution)
        if not (0.5 < p_hit < 1.0 and 0.0 < p_miss < 0.5):
            raise InputError("grid.p_hit/p_miss", "0.5 < p_hit < 1 and 0 < p_miss < 0.5", (p_hit, p_miss))
        self.origin = np.asarray(origin, float).reshape(2)
        self.resolution = float(resolution)
        self.shape = shape
        self.l_occ = _logit(p_hit)
        self.l_free = _logit(p_miss)
        self.l_min, self.l_max = float(l_min), float(l_max)
        self.occupied_thresh, self.free_thresh = float(occupied_thresh), float(free_thresh)
        self.clear_max_range = bool(clear_max_range)
        self.logodds = np.zeros(shape, np.float32)
        self.scans = 0

    @classmethod
    def covering(cls, lo, hi, resolution: float, margin: float = 1.0, **kw) -> "LogOddsGrid":
        """A grid covering the world box ``lo``–``hi`` (each ``(2,)``) plus ``margin`` m."""
        lo = np.asarray(lo, float) - margin
        hi = np.asarray(hi, float) + margin
        w, h = np.ceil((hi - lo) / resolution).astype(int)
        return cls(lo, resolution, (int(h), int(w)), **kw)

    def reset(self) -> None:
        self.logodds[:] = 0.0
        self.scans = 0

    def probability(self) -> np.ndarray:
        """``(H, W)`` occupancy probability."""
        return 1.0 / (1.0 + np.exp(-self.logodds.astype(float)))

    def cell_of(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(row, col) integer cells of world points ``(..., 2)`` (may lie outside the grid)."""
        g = (np.asarray(xy, float) - self.origin) / self.resolution
        return np.floor(g[..., 1]).astype(np.int64), np.floor(g[..., 0]).astype(np.int64)

    def traverse(self, scan: LaserScan) -> tuple[np.ndarray, np.ndarray]:
        """Flat ``(H·W,)`` bool masks of the cells a scan marks free and hit (hits win over free)."""
        h, w = self.shape
        r = np.asarray(scan.ranges, float).reshape(-1)
        ang = float(scan.pose[2]) + scan.angle_min + scan.angle_increment * np.arange(len(r))
        hit = np.isfinite(r) & (r >= scan.range_min) & (r < scan.range_max)
        nohit = (np.isposinf(r) | (np.isfinite(r) & (r >= scan.range_max))) & self.clear_max_range
        use = hit | nohit
        if not use.any():
            return np.zeros(h * w, bool), np.zeros(h * w, bool)
        length = np.where(hit, r, scan.range_max)[use] / self.resolution  # cells
        ang = ang[use]
        hit = hit[use]
        ux, uy = np.cos(ang), np.sin(ang)
        s = (np.asarray(scan.pose[:2], float) - self.origin) / self.resolution
        sx, sy = s
        m = int(np.ceil(length.max())) + 2
        k = np.arange(m)[None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            ox = np.where(ux > 0, np.floor(sx) + 1 - sx, sx - np.floor(sx))
            oy = np.where(uy > 0, np.floor(sy) + 1 - sy, sy - np.floor(sy))
            tx = np.where(np.abs(ux[:, None]) > 1e-12, (ox[:, None] + k) / np.abs(ux)[:, None], np.inf)
            ty = np.where(np.abs(uy[:, None]) > 1e-12, (oy[:, None] + k) / np.abs(uy)[:, None], np.inf)
        L = length[:, None]
        t = np.concatenate([np.zeros_like(L), np.minimum(tx, L), np.minimum(ty, L), L], axis=1)
        t.sort(axis=1)
        seg = np.diff(t, axis=1)
        mid = 0.5 * (t[:, 1:] + t[:, :-1])
        valid = seg > 1e-9
        cx = np.floor(sx + mid * ux[:, None]).astype(np.int64)
        cy = np.floor(sy + mid * uy[:, None]).astype(np.int64)
        inside = valid & (cx >= 0) & (cx < w) & (cy >= 0) & (cy < h)
        # End cells of hit beams.
        ex = np.floor(sx + length * ux).astype(np.int64)
        ey = np.floor(sy + length * uy).astype(np.int64)
        end_in = hit & (ex >= 0) & (ex < w) & (ey >= 0) & (ey < h)
        hit_mask = np.zeros(h * w, bool)
        hit_mask[(ey * w + ex)[end_in]] = True
        free_mask = np.zeros(h * w, bool)
        free_mask[(cy * w + cx)[inside]] = True
        free_mask &= ~hit_mask  # a hit beam's last traversed cell is its end cell: not free
        return free_mask, hit_mask

    def update(self, scan: LaserScan) -> None:
        """Integrate one scan taken at ``scan.pose`` (world x, y, yaw of the sensor)."""
        free, hit = self.traverse(scan)
        flat = self.logodds.reshape(-1)
        flat[free] += self.l_free
        flat[hit] += self.l_occ
        np.clip(self.logodds, self.l_min, self.l_max, out=self.logodds)
        self.scans += 1

    def to_occupancy_map(self, stamp: float = 0.0, with_distance: bool = False) -> OccupancyMap:
        """The grid as an :class:`OccupancyMap` (100 where p > occupied_thresh, 0 where p < free_thresh,
        -1 otherwise), optionally with :func:`distance_grid` applied."""
        occ = np.full(self.shape, -1, np.int8)
        occ[self.logodds > _logit(self.occupied_thresh)] = 100
        occ[self.logodds < _logit(self.free_thresh)] = 0
        m = OccupancyMap(float(stamp), occ, self.origin.copy(), self.resolution)
        return distance_grid(m) if with_distance else m

    def seed(self, occ: OccupancyMap, confidence: float = 2.0) -> None:
        """Initialise from a static map on the same grid: occupied → +confidence, free → −confidence."""
        o = np.asarray(occ.occupancy)
        if o.shape != self.shape or not np.allclose(occ.origin, self.origin) or occ.resolution != self.resolution:
            raise InputError("map", f"a map on this grid ({self.shape}, origin {self.origin.tolist()}, "
                             f"resolution {self.resolution})", (o.shape, np.asarray(occ.origin).tolist(), occ.resolution))
        self.logodds[o >= 50] = min(confidence, self.l_max)
        self.logodds[o == 0] = max(-confidence, self.l_min)
