r"""Geodesic cost-to-go on a scenario's static map: the shortest collision-free route of the robot's disc.

:class:`GeodesicField` is the distance the robot still has to drive to each goal, around tables, diners,
clutter and walls. The evaluator's ``geodesic`` observer (:mod:`legibot_jax.evaluation.observer`) reads its
expected cost-to-go from it, and the planner node and the JAX rollout read the delivery's detour from it
(``planner.belief_budget``: :class:`legibot_jax.stack.nodes.PlannerNode`, :mod:`legibot_jax.rollout`), through
:func:`field_at` and :func:`delivery_detour`, written once for numpy and ``jax.numpy``.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage, sparse
from scipy.sparse import csgraph

from legibot_jax.obstacles import clearance

#: Cell size of the geodesic observer's grid, m.
GEODESIC_RESOLUTION = 0.1
#: The 16-neighbourhood (king + knight moves): grid paths within 2.7 % of the Euclidean length in the open.
_MOVES = [(di, dj) for di in range(-2, 3) for dj in range(-2, 3)
          if (di, dj) != (0, 0) and np.gcd(abs(di), abs(dj)) == 1]


class GeodesicField:
    r"""Geodesic cost-to-go :math:`V_G(x)` of every goal on an occupancy grid of the scenario.

    .. math:: V_G(x) = \min_{y:\ \lVert y - G\rVert \le d_{arrive}} \big(\ell_{free}(x, y) + \lVert y - G\rVert\big)

    with :math:`\ell_{free}` the shortest path of the robot's centre that keeps its disc clear of the static
    obstacles (circles, walls, the map; :func:`~legibot_jax.obstacles.clearance` ≥ 0 at the
    cell centres). A goal is a table's centre, inside an obstacle, so paths end anywhere in the arrival
    disc and add the straight distance from there. Computed by Dijkstra over the 16-neighbourhood of a
    grid of :data:`GEODESIC_RESOLUTION` cells (within 2.7 % of the Euclidean length in open space) from
    one virtual source per goal. Queries interpolate bilinearly; a point in an occupied or unreachable
    cell takes the nearest reachable cell's value plus the distance to it, and a point off the grid is
    clamped to it plus the distance to it.

    Attributes:
        origin: ``(2,)`` centre of cell (0, 0), m.
        resolution: Cell size, m.
        dist: ``(G, H, W)`` cost-to-go at the cell centres (every cell finite), m; row i is y, column j is x.
    """

    def __init__(self, scenario, resolution: float = GEODESIC_RESOLUTION, margin: float = 1.0):
        goals = np.array([g.xy for g in scenario.goals], dtype=np.float64).reshape(-1, 2)
        pts = [goals, np.asarray(scenario.robot.xy, float).reshape(1, 2)]
        pts += [np.array([o.xy for o in scenario.observers]).reshape(-1, 2)]
        pts += [np.asarray(scenario.circles, float).reshape(-1, 3)[:, :2]]
        seg = np.asarray(scenario.segments, float).reshape(-1, 4)
        pts += [seg[:, :2], seg[:, 2:]]
        allp = np.concatenate(pts)
        lo, hi = allp.min(0) - margin, allp.max(0) + margin
        self.resolution = float(resolution)
        self.origin = lo
        w, h = (np.ceil((hi - lo) / resolution).astype(int) + 1)
        xs, ys = lo[0] + resolution * np.arange(w), lo[1] + resolution * np.arange(h)
        cx, cy = np.meshgrid(xs, ys)  # (H, W)
        centres = np.c_[cx.ravel(), cy.ravel()]
        free = clearance(scenario, centres) >= 0.0  # (H·W,): the static map
        n = h * w
        idx = np.arange(n).reshape(h, w)
        rows, cols, vals = [], [], []
        for di, dj in _MOVES:  # edges between free cells (both directions are in the move set)
            a = idx[max(0, -di):h - max(0, di), max(0, -dj):w - max(0, dj)].ravel()
            b = a + di * w + dj
            ok = free[a] & free[b]
            if max(abs(di), abs(dj)) == 2:  # a knight move also needs the two cells beside its midpoint
                m1, m2 = ((di // 2, 0), (di // 2, dj)) if abs(di) == 2 else ((0, dj // 2), (di, dj // 2))
                ok &= free[a + m1[0] * w + m1[1]] & free[a + m2[0] * w + m2[1]]
            rows.append(a[ok])
            cols.append(b[ok])
            vals.append(np.full(int(ok.sum()), resolution * np.hypot(di, dj)))
        d_goal = np.linalg.norm(centres[None] - goals[:, None], axis=-1)  # (G, H·W)
        arrive = float(scenario.robot.arrive_distance)
        for g in range(len(goals)):  # virtual source n + g → free cells of the arrival disc
            seeds = np.flatnonzero(free & (d_goal[g] <= arrive))
            rows.append(np.full(len(seeds), n + g))
            cols.append(seeds)
            vals.append(d_goal[g, seeds] + 1e-9)
        graph = sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                                  shape=(n + len(goals), n + len(goals)))
        dist = csgraph.dijkstra(graph, directed=True, indices=np.arange(n, n + len(goals)))[:, :n]  # (G, n)
        out = np.empty((len(goals), h, w))
        for g in range(len(goals)):
            d = dist[g].reshape(h, w)
            bad = ~np.isfinite(d)
            if bad.all():  # no reachable cell at all: the straight line
                out[g] = d_goal[g].reshape(h, w)
                continue
            _, (ii, jj) = ndimage.distance_transform_edt(bad, return_indices=True)
            out[g] = np.where(bad, d[ii, jj] + resolution * np.hypot(ii - np.arange(h)[:, None],
                                                                    jj - np.arange(w)[None]), d)
        self.dist = out

    def __call__(self, points) -> np.ndarray:
        """:math:`V_G` at ``points (N, 2)`` → ``(N, G)``, m (:func:`field_at`)."""
        return field_at(self.dist, self.origin, self.resolution, np.asarray(points, dtype=np.float64))


def field_at(dist, origin, resolution, points, size=None, xp=np):
    r"""A :class:`GeodesicField`'s grid read at ``points``: bilinear inside, clamped plus the distance outside.

    One implementation for the host (numpy, float64: the evaluator's observer and the planner node) and the
    traced rollout (``xp = jax.numpy``), whose grids are padded to a common shape when scenes are stacked.

    .. math:: V(p) = \mathrm{bilinear}(V, \Pi(p)) + \lVert p - \Pi(p)\rVert

    with :math:`\Pi` the projection onto the rectangle of cell centres.

    Args:
        dist: ``(G, H, W)`` values at the cell centres (row i is y, column j is x).
        origin: ``(2,)`` centre of cell (0, 0), m.
        resolution: Cell size, m.
        points: ``(N, 2)`` query points, m.
        size: ``(2,)`` the grid's own ``(W, H)`` where ``dist`` is padded beyond it (default: its shape).
        xp: ``numpy`` or ``jax.numpy``.

    Returns:
        ``(N, G)`` values, m.
    """
    p = points.reshape(-1, 2)
    w, h = (dist.shape[2], dist.shape[1]) if size is None else (size[0], size[1])
    u = (p - origin) / resolution  # fractional (col, row)
    uc = xp.clip(u, 0.0, xp.stack([w - 1, h - 1]) if xp is not np else [w - 1, h - 1])
    if xp is np:
        off = resolution * np.linalg.norm(u - uc, axis=1)
    else:  # the same value, with a finite derivative inside the grid (where u = uc)
        e2 = xp.sum((u - uc) ** 2, axis=1)
        off = resolution * xp.where(e2 > 0, xp.sqrt(xp.where(e2 > 0, e2, 1.0)), 0.0)
    j0 = xp.clip(xp.floor(uc[:, 0]).astype(int), 0, xp.maximum(w - 2, 0))
    i0 = xp.clip(xp.floor(uc[:, 1]).astype(int), 0, xp.maximum(h - 2, 0))
    fx, fy = uc[:, 0] - j0, uc[:, 1] - i0
    j1, i1 = xp.minimum(j0 + 1, w - 1), xp.minimum(i0 + 1, h - 1)
    d = dist
    v = (d[:, i0, j0] * (1 - fx) * (1 - fy) + d[:, i0, j1] * fx * (1 - fy)
         + d[:, i1, j0] * (1 - fx) * fy + d[:, i1, j1] * fx * fy)  # (G, N)
    return v.T + off[:, None]


def delivery_detour(driven, left, route, xp=np):
    r"""A delivery's detour so far, as a fraction of its shortest route (:attr:`legibot_jax.types.Scene.detour`).

    .. math:: \frac{D + [V(q) - d_{arrive}]_+}{\max(V(S) - d_{arrive}, 10^{-6})} - 1

    Args:
        driven: D, the distance driven since the delivery's origin S, m.
        left: :math:`V(q) - d_{arrive}`, the geodesic distance still to go to the arrival disc, m.
        route: :math:`V(S) - d_{arrive}`, the route's length from S, m.
        xp: ``numpy`` or ``jax.numpy``.

    Returns:
        ``()`` the fraction (0 on the shortest route).
    """
    return (driven + xp.maximum(left, 0.0)) / xp.maximum(route, 1e-6) - 1.0


_FIELDS: dict = {}


def geodesic_field(scenario) -> GeodesicField:
    """The :class:`GeodesicField` of a scenario, cached per scenario object (the last 64)."""
    key = id(scenario)
    hit = _FIELDS.get(key)
    if hit is not None and hit[0] is scenario:
        return hit[1]
    if len(_FIELDS) >= 64:
        _FIELDS.pop(next(iter(_FIELDS)))
    field = GeodesicField(scenario)
    _FIELDS[key] = (scenario, field)
    return field
