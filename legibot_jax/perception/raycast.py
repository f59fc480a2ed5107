"""Vectorised ray casting for the synthetic sensor (numpy).

All functions take ``R`` rays and ``K`` primitives and return the distance along each ray to
its first hit, ``(R,)`` (``inf`` where it misses), in units of the ray direction's length.
"""

from __future__ import annotations

import numpy as np


def ray_capsules(o: np.ndarray, d: np.ndarray, a: np.ndarray, b: np.ndarray, r: np.ndarray) -> np.ndarray:
    """First hit of 3D rays with capsules (segment ``a``–``b`` swept by a sphere of radius ``r``).

    Args:
        o: ``(R, 3)`` ray origins.
        d: ``(R, 3)`` ray directions (any non-zero length; the result is in units of it).
        a, b: ``(K, 3)`` capsule end points (``a == b`` gives a sphere).
        r: ``(K,)`` radii.

    Returns:
        ``(R,)`` smallest ``t ≥ 0`` with ``o + t d`` on a capsule surface, ``inf`` if none.
    """
    if len(a) == 0 or len(o) == 0:
        return np.full(len(o), np.inf)
    o = o[:, None, :]
    d = d[:, None, :]
    dn = np.linalg.norm(d, axis=-1)
    u = d / dn[..., None]  # unit directions
    ba = (b - a)[None]
    oa = o - a[None]
    baba = np.sum(ba * ba, -1)
    bard = np.sum(ba * u, -1)
    baoa = np.sum(ba * oa, -1)
    rdoa = np.sum(u * oa, -1)
    oaoa = np.sum(oa * oa, -1)
    rr = (r * r)[None]
    # Cylinder body (Quilez's capsule intersection).
    A = baba - bard * bard
    B = baba * rdoa - baoa * bard
    C = baba * oaoa - baoa * baoa - rr * baba
    h = B * B - A * C
    ok = (h >= 0) & (A > 1e-12)
    with np.errstate(invalid="ignore", divide="ignore"):
        t_body = (-B - np.sqrt(np.where(ok, h, 0.0))) / np.where(ok, A, 1.0)
    y = baoa + t_body * bard
    body = ok & (y > 0) & (y < baba) & (t_body >= 0)
    t = np.where(body, t_body, np.inf)
    # End spheres.
    for cen in (a, b):
        oc = o - cen[None]
        bb = np.sum(u * oc, -1)
        cc = np.sum(oc * oc, -1) - rr
        hh = bb * bb - cc
        hit = hh >= 0
        ts = -bb - np.sqrt(np.where(hit, hh, 0.0))
        ts = np.where(hit & (ts >= 0), ts, np.where(hit & (cc < 0), 0.0, np.inf))  # inside → 0
        t = np.minimum(t, ts)
    return np.min(t, axis=1) / dn[:, 0]


def ray_walls(o: np.ndarray, d: np.ndarray, segs: np.ndarray, height: float) -> np.ndarray:
    """First hit of 3D rays with vertical walls: floor segments ``(K, 4)`` extruded from z = 0 to ``height``."""
    if len(segs) == 0 or len(o) == 0:
        return np.full(len(o), np.inf)
    t, _ = ray_segments_2d(o[:, :2], d[:, :2], segs, all_hits=True)
    z = o[:, None, 2] + t * d[:, None, 2]
    t = np.where((z >= 0) & (z <= height), t, np.inf)
    return np.min(t, axis=1)


def ray_cylinders(o: np.ndarray, d: np.ndarray, circles: np.ndarray, heights: np.ndarray) -> np.ndarray:
    """First hit of 3D rays with vertical cylinders (x, y, r) from z = 0 to ``heights`` (side and top)."""
    if len(circles) == 0 or len(o) == 0:
        return np.full(len(o), np.inf)
    t_side = ray_circles_2d(o[:, :2], d[:, :2], circles, all_hits=True)
    z = o[:, None, 2] + t_side * d[:, None, 2]
    t_side = np.where((z >= 0) & (z <= heights[None]), t_side, np.inf)
    # Top disc.
    with np.errstate(divide="ignore", invalid="ignore"):
        t_top = (heights[None] - o[:, None, 2]) / d[:, None, 2]
    p = o[:, None, :2] + t_top[..., None] * d[:, None, :2]
    inside = np.sum((p - circles[None, :, :2]) ** 2, -1) <= circles[None, :, 2] ** 2
    t_top = np.where(inside & (t_top >= 0) & np.isfinite(t_top), t_top, np.inf)
    return np.min(np.minimum(t_side, t_top), axis=1)


def ray_floor(o: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Hit of 3D rays with the floor plane z = 0 (``inf`` for rays not going down)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -o[:, 2] / d[:, 2]
    return np.where((d[:, 2] < 0) & (t >= 0), t, np.inf)


def ray_segments_2d(o: np.ndarray, d: np.ndarray, segs: np.ndarray, all_hits: bool = False):
    """2D rays ``o + t d`` against segments ``(K, 4)`` (x1, y1, x2, y2).

    Returns:
        ``(R,)`` first-hit ``t`` (``inf`` if none); with ``all_hits`` the ``(R, K)`` matrix instead,
        plus the segment parameter ``s`` in [0, 1] of each hit.
    """
    p = segs[None, :, 0:2]
    e = segs[None, :, 2:4] - p
    w = p - o[:, None, :]
    dd = d[:, None, :]
    den = dd[..., 0] * e[..., 1] - dd[..., 1] * e[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[..., 0] * e[..., 1] - w[..., 1] * e[..., 0]) / den
        s = (w[..., 0] * dd[..., 1] - w[..., 1] * dd[..., 0]) / den
    ok = (np.abs(den) > 1e-12) & (t >= 0) & (s >= 0) & (s <= 1)
    t = np.where(ok, t, np.inf)
    if all_hits:
        return t, s
    return np.min(t, axis=1) if t.shape[1] else np.full(len(o), np.inf)


def ray_circles_2d(o: np.ndarray, d: np.ndarray, circles: np.ndarray, all_hits: bool = False) -> np.ndarray:
    """2D rays against circles ``(K, 3)`` (x, y, r): first entry ``t`` (0 if the origin is inside)."""
    if len(circles) == 0:
        return np.full((len(o), 0) if all_hits else len(o), np.inf)
    oc = o[:, None, :] - circles[None, :, :2]
    aa = np.sum(d * d, -1)[:, None]
    bb = np.sum(oc * d[:, None, :], -1)
    cc = np.sum(oc * oc, -1) - circles[None, :, 2] ** 2
    disc = bb * bb - aa * cc
    hit = disc >= 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (-bb - np.sqrt(np.where(hit, disc, 0.0))) / aa
    t = np.where(hit & (t >= 0), t, np.where(hit & (cc < 0), 0.0, np.inf))
    if all_hits:
        return t
    return np.min(t, axis=1)
