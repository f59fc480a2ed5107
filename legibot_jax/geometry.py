"""Singularity-safe geometry on points, circles, segments and distance grids.

Every function here has finite first and second derivatives everywhere,
including at zero-length vectors, coincident points and degenerate segments.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

#: Smoothing length of :func:`safe_norm`, m. Small enough to be invisible in reports.
NORM_EPS = 1e-3


def safe_norm(x: jax.Array, axis: int = -1, eps: float = NORM_EPS) -> jax.Array:
    """Euclidean norm smoothed at zero, :math:`\\sqrt{\\lVert x\\rVert^2 + \\epsilon^2}`.

    Args:
        x: ``(*, n)`` vectors.
        axis: Reduction axis.
        eps: Smoothing length.

    Returns:
        ``(*)`` norms, ≥ eps, with finite gradients at x = 0.
    """
    if x.shape[axis] == 2:  # component-wise: reductions over a size-2 axis defeat XLA CPU fusion
        a, b = jnp.moveaxis(x, axis, 0)
        return jnp.sqrt(a * a + b * b + eps * eps)
    return jnp.sqrt(jnp.sum(x * x, axis=axis) + eps * eps)


def safe_atan2(y: jax.Array, x: jax.Array) -> jax.Array:
    """``atan2(y, x)`` that returns 0 with zero gradient at the origin instead of NaN.

    Uses the double-``where`` trick so that the untaken branch never sees (0, 0).
    """
    ok = (x * x + y * y) > 1e-20
    xs = jnp.where(ok, x, 1.0)
    ys = jnp.where(ok, y, 0.0)
    return jnp.where(ok, jnp.arctan2(ys, xs), 0.0)


def cross2(a: jax.Array, b: jax.Array) -> jax.Array:
    """z-component of the 2D cross product, ``(*, 2), (*, 2) -> (*)``."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def dot2(a: jax.Array, b: jax.Array) -> jax.Array:
    """2D dot product, ``(*, 2), (*, 2) -> (*)`` (component-wise)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


def signed_angle(a: jax.Array, b: jax.Array) -> jax.Array:
    """Signed angle from ``a`` to ``b`` in (−π, π], as atan2(a × b, a · b). Shapes ``(*, 2) -> (*)``."""
    return safe_atan2(cross2(a, b), dot2(a, b))


def wrap_angle(a):
    """Wrap angles to (−π, π], as π − ((π − a) mod 2π): the package's one angle wrap.

    Exact on angles already in range (no trigonometric round trip) and differentiable (slope 1) away
    from the cut at −π.

    Args:
        a: Radians: a JAX array or tracer (the result is a JAX array), or a number or numpy array (the
            result is numpy float64: a ``np.float64`` scalar for a number, which is a ``float``).

    Returns:
        The same shape, in (−π, π].
    """
    if isinstance(a, jax.Array):
        return jnp.pi - jnp.mod(jnp.pi - a, 2 * jnp.pi)
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=np.float64), 2 * np.pi)


def se2_compose(T_a_b: tuple[float, float, float], T_b_c: tuple[float, float, float]) -> tuple[float, float, float]:
    """SE(2) composition ``T_a_c = T_a_b ∘ T_b_c`` of ``(x, y, yaw)`` poses (host floats): the package's one.

    Args:
        T_a_b: Pose of frame b in frame a (m, m, rad).
        T_b_c: Pose of frame c in frame b.

    Returns:
        Pose of frame c in frame a, yaw wrapped by :func:`wrap_angle`.
    """
    c, s = math.cos(T_a_b[2]), math.sin(T_a_b[2])
    return (T_a_b[0] + c * T_b_c[0] - s * T_b_c[1], T_a_b[1] + s * T_b_c[0] + c * T_b_c[1],
            float(wrap_angle(T_a_b[2] + T_b_c[2])))


def se2_invert(T_a_b: tuple[float, float, float]) -> tuple[float, float, float]:
    """SE(2) inverse ``T_b_a`` of an ``(x, y, yaw)`` pose (host floats)."""
    c, s = math.cos(T_a_b[2]), math.sin(T_a_b[2])
    return -(c * T_a_b[0] + s * T_a_b[1]), -(-s * T_a_b[0] + c * T_a_b[1]), -T_a_b[2]


def min_last(a, xp=jnp):
    r"""Minimum over the last axis, :math:`\min_k a_{\ldots k}`; array-generic, exact.

    With ``jax.numpy`` it is a tree of elementwise ``minimum`` over halves of the axis, not a reduction:
    XLA:CPU hands small reductions under ``vmap`` to a library kernel that costs several times a fused
    loop (the safety filter's clearances over 11 discs, 32 walls and 22 braking steps: 60 against 15 µs
    per call for 8 rollouts). A minimum has no rounding, so the result is bitwise that of ``xp.min``
    (NaN included). ``numpy`` calls ``np.min``.

    Args:
        a: ``(..., K)`` values, K ≥ 1.
        xp: ``numpy`` or ``jax.numpy``.

    Returns:
        ``(...)`` minima.
    """
    if xp is np:
        return np.min(a, axis=-1)
    while a.shape[-1] > 1:
        h = a.shape[-1] // 2
        low = xp.minimum(a[..., :h], a[..., h:2 * h])
        a = xp.concatenate([low, a[..., 2 * h:]], axis=-1) if a.shape[-1] % 2 else low
    return a[..., 0]


def segment_distance(p, segments, *, eps: float = NORM_EPS, xp=jnp):
    r"""Distance from points to line segments (degenerate segments are points); array-generic.

    .. math:: d(q, \overline{ab}) = \sqrt{\lVert a + u\,(b - a) - q \rVert^2 + \epsilon^2},\quad
        u = \operatorname{clip}\Big(\frac{(q - a)\cdot(b - a)}{\lVert b - a\rVert^2}, 0, 1\Big)

    Written component-wise (no reductions over the size-2 axis), which keeps
    XLA's CPU fusion intact under ``vmap``.

    Args:
        p: ``(*, 2)`` points.
        segments: ``(S, 4)`` rows (x1, y1, x2, y2).
        eps: Smoothing length, m: the default keeps the gradient finite on the segment (the planner);
            0 is the exact distance (reports, the safety filter).
        xp: ``jax.numpy`` (default) or ``numpy``.

    Returns:
        ``(*, S)`` distances.
    """
    ax, ay = segments[:, 0], segments[:, 1]
    bx, by = segments[:, 2] - ax, segments[:, 3] - ay
    px = p[..., 0, None] - ax
    py = p[..., 1, None] - ay
    denom = xp.maximum(bx * bx + by * by, 1e-12)
    t = xp.clip((px * bx + py * by) / denom, 0.0, 1.0)
    dx = px - t * bx
    dy = py - t * by
    return xp.sqrt(dx * dx + dy * dy + eps * eps)


def circle_distance(p, circles, velocities, times, *, xp=jnp):
    r"""Signed distance from points to moving circles (negative inside); array-generic.

    .. math:: d_i(q, t) = \lVert q - (c_i + t\,v_i) \rVert - r_i

    Written component-wise, as :func:`segment_distance`: the same float64 numbers as a sum over the
    coordinate axis in numpy, and in XLA:CPU no library reduction over that size-2 axis (several times
    the cost of a fused loop under ``vmap``).

    Args:
        p: ``(P, 2)`` points.
        circles: ``(C, 3)`` rows (x, y, r) at time 0.
        velocities: ``(C, 2)`` circle velocities.
        times: ``(P,)`` time of each point after 0.
        xp: ``jax.numpy`` (default) or ``numpy``.

    Returns:
        ``(P, C)`` distances.
    """
    rx = p[:, 0, None] - (circles[:, 0] + times[:, None] * velocities[:, 0])
    ry = p[:, 1, None] - (circles[:, 1] + times[:, None] * velocities[:, 1])
    return xp.sqrt(rx * rx + ry * ry) - circles[None, :, 2]


def grid_distance(p, sdf, origin, resolution, *, xp=jnp):
    """Bilinear sample of a signed distance grid (differentiable; clamped at the border); array-generic.

    Args:
        p: ``(*, 2)`` world points.
        sdf: ``(H, W)`` distances; row i at y = origin_y + i·res, column j at x = origin_x + j·res.
        origin: ``(2,)`` world xy of cell (0, 0)'s centre.
        resolution: cell size, m.
        xp: ``jax.numpy`` (default) or ``numpy``.

    Returns:
        ``(*)`` interpolated distances, m.
    """
    h, w = sdf.shape
    u = xp.clip((p[..., 0] - origin[0]) / resolution, 0.0, w - 1.0)
    v = xp.clip((p[..., 1] - origin[1]) / resolution, 0.0, h - 1.0)
    j0 = xp.clip(xp.floor(u), 0, max(w - 2, 0)).astype(xp.int32)
    i0 = xp.clip(xp.floor(v), 0, max(h - 2, 0)).astype(xp.int32)
    fu = u - j0
    fv = v - i0
    # the four corners in one gather: (i0, j0), (i0, j0+1), (i0+1, j0), (i0+1, j0+1) of the flat grid
    di, dj = min(1, h - 1), min(1, w - 1)
    corner = xp.asarray([0, dj, di * w, di * w + dj], dtype=xp.int32)
    c = xp.take(sdf.reshape(-1), (i0 * w + j0)[..., None] + corner, mode="clip")  # (*, 4)
    top = c[..., 0] * (1 - fu) + c[..., 1] * fu
    bot = c[..., 2] * (1 - fu) + c[..., 3] * fu
    return top * (1 - fv) + bot * fv


def polyline_lane(route, xy, speed, dt: float, n: int, xp=jnp):
    r"""A polyline's points ahead of a position, at speed v: :math:`r_k = \rho(s_0 + k\,v\,\Delta t)`, k = 0..n−1.

    ρ(s) is the point at arc length s along the polyline (its end beyond it), s₀ the arc length of the
    polyline's point nearest ``xy``, and r₀ is ``xy`` itself. Zero-length segments (a polyline padded by
    repeating its end) are allowed. Piecewise smooth in ``speed`` (it is not differentiated in ``xy``, data
    to the planner); no division by a zero length.

    Args:
        route: ``(K, 2)`` polyline vertices, K ≥ 2, m.
        xy: ``(2,)`` the robot's position, m.
        speed: v, m/s (the preferred speed; may be traced).
        dt: Δt between points, s.
        n: Number of points (w + 1).
        xp: ``jax.numpy`` (default; C_route, :func:`legibot_jax.costs.route_cost`, calls it inside jit) or ``numpy``.

    Returns:
        ``(n, 2)`` points, m.
    """
    poly = xp.asarray(route).reshape(-1, 2)
    q = xp.asarray(xy).reshape(2).astype(poly.dtype)
    a, ab = poly[:-1], poly[1:] - poly[:-1]
    sq = xp.sum(ab * ab, axis=-1)
    length = xp.sqrt(xp.maximum(sq, 1e-18))
    u = xp.clip(xp.sum((q - a) * ab, axis=-1) / xp.maximum(sq, 1e-12), 0.0, 1.0)
    gap = q - (a + u[:, None] * ab)
    i = xp.argmin(xp.sum(gap * gap, axis=-1))
    cum = xp.concatenate([xp.zeros(1, poly.dtype), xp.cumsum(length)])
    s = xp.clip(cum[i] + u[i] * length[i] + speed * dt * xp.arange(n, dtype=poly.dtype), 0.0, cum[-1])
    j = xp.clip(xp.searchsorted(cum, s, side="right") - 1, 0, ab.shape[0] - 1)
    f = (s - cum[j]) / xp.maximum(length[j], 1e-9)
    lane = a[j] + f[:, None] * ab[j]
    return xp.concatenate([q[None], lane[1:]], axis=0)


def smooth_relu(x: jax.Array, eps: float = 0.02) -> jax.Array:
    """Smooth hinge :math:`\\tfrac12 (x + \\sqrt{x^2 + \\epsilon^2})` ≈ max(x, 0); ε in the input's unit."""
    return 0.5 * (x + jnp.sqrt(x * x + eps * eps))


def smooth_abs(x: jax.Array, eps: float = 1e-3) -> jax.Array:
    """Smooth :math:`\\sqrt{x^2+\\epsilon^2}` ≈ |x|."""
    return jnp.sqrt(x * x + eps * eps)
