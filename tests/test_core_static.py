"""Planner core v2: the baked static-obstacle grid, capacity errors, the banded Hessian and the Newton/scan options."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import legibot_jax as lj
from legibot_jax import costs, optimize
from legibot_jax.geometry import grid_distance
from legibot_jax.scenario import (MAX_GRID_ERROR, Person, bake_static_grid, grid_error_bound, make_scene,
                                  static_grid_shape)

SEGMENTS = np.array([[-2.0, -1.0, 2.0, -1.0], [2.0, -1.0, 2.5, 2.0], [0.0, 1.0, 0.0, 1.0]])
CIRCLES = np.array([[0.5, 0.5, 0.3], [-1.5, 1.5, 0.6]])


def _exact(p):
    d = [np.hypot(*(p - c[:2]).T) - c[2] for c in CIRCLES]
    for x1, y1, x2, y2 in SEGMENTS:
        a, b = np.array([x1, y1]), np.array([x2, y2])
        t = np.clip(((p - a) @ (b - a)) / max((b - a) @ (b - a), 1e-12), 0, 1)
        d.append(np.linalg.norm(p - (a + t[:, None] * (b - a)), axis=1))
    return np.min(d, axis=0)


def _cfg(res=0.05):
    return lj.PlannerConfig(horizon=6, max_goals=2, max_observers=1, max_circles=2, max_segments=4,
                            grid_shape=static_grid_shape(CIRCLES, SEGMENTS, res), grid_resolution=res)


def _scene(cfg, robot_radius=0.3, **kw):
    return make_scene(cfg, goals=[[3.0, 3.0]], target=0, robot_xy=[-3.0, -3.0], static_circles=CIRCLES,
                      segments=SEGMENTS, robot_radius=robot_radius, **kw)


def test_baked_grid_matches_the_exact_distance_within_the_stated_bound():
    cfg = _cfg()
    scene = _scene(cfg)
    rng = np.random.default_rng(0)
    p = rng.uniform(-4, 4, (4000, 2))
    exact = _exact(p)
    grid = np.asarray(grid_distance(jnp.asarray(p, jnp.float32), scene.grid_sdf, scene.grid_origin,
                                    scene.grid_resolution))
    where = exact >= 0.3  # the robot's centre is at least its radius from every obstacle
    over = grid[where] - exact[where]
    assert np.max(over) <= grid_error_bound(cfg.grid_resolution, 0.3) + 1e-5
    assert np.max(np.abs(grid - exact)) < cfg.grid_resolution  # and never off by more than a cell


def test_scenes_share_one_device_copy_of_a_baked_grid_but_never_a_stale_map():
    """make_scene copies an unchanged baked static part to the device once (it is read-only); a caller's map, which
    it may update in place between replans, is copied every time; every leaf is a device array of its own dtype."""
    cfg = _cfg()
    a = _scene(cfg)
    b = make_scene(cfg, goals=[[3.0, 3.0]], target=0, robot_xy=[-2.5, -3.0], static_circles=CIRCLES, segments=SEGMENTS)
    assert a.grid_sdf is b.grid_sdf
    baked, _, _ = bake_static_grid(tuple(cfg.grid_shape), cfg.grid_resolution, CIRCLES, SEGMENTS)
    assert not baked.flags.writeable  # the shared numpy grid cannot be changed under the scenes that read it
    assert float(b.robot_xy[0]) == -2.5 and float(a.robot_xy[0]) == -3.0  # the small leaves are the scene's own
    assert all(isinstance(x, jax.Array) and not x.weak_type for x in a)
    assert [x.dtype for x in a] == [x.dtype for x in jax.tree_util.tree_map(jnp.asarray, jax.device_get(a))]
    sdf = np.full(cfg.grid_shape, 2.0, np.float32)  # a perceived map, updated in place by its owner
    grid = (sdf, np.zeros(2), cfg.grid_resolution)
    first = make_scene(cfg, goals=[[3.0, 3.0]], target=0, robot_xy=[-3.0, -3.0], grid=grid)
    sdf[:] = 0.5
    second = make_scene(cfg, goals=[[3.0, 3.0]], target=0, robot_xy=[-3.0, -3.0], grid=grid)
    assert float(first.grid_sdf.max()) == 2.0 and float(second.grid_sdf.max()) == 0.5


def test_grid_too_coarse_or_too_small_is_an_error_naming_the_field():
    with pytest.raises(lj.InputError, match="planner.grid_resolution"):
        _scene(_cfg(0.5))
    assert grid_error_bound(0.5, 0.3) > MAX_GRID_ERROR
    small = _cfg().replace(grid_shape=(20, 20))
    with pytest.raises(lj.InputError, match="planner.grid_shape"):
        _scene(small)
    with pytest.raises(lj.CapacityError, match="segments"):
        _scene(_cfg().replace(max_segments=2))


def test_static_circles_do_not_use_the_circle_capacity_but_people_do():
    cfg = _cfg().replace(max_circles=1)
    scene = _scene(cfg, circles=[[1.0, -2.0, 0.3]], circle_vel=[[0.2, 0.0]])
    assert int(scene.circle_mask.sum()) == 1 and bool(scene.grid_enabled)
    with pytest.raises(lj.CapacityError, match="circles"):
        _scene(cfg, circles=[[1.0, -2.0, 0.3], [2.0, -2.0, 0.3]])
    # min_clearance still sees the person: a path through them has negative clearance
    path = jnp.tile(jnp.array([[1.0, -2.0]]), (cfg.horizon + 1, 1))
    assert float(costs.min_clearance(path, scene._replace(circle_vel=jnp.zeros_like(scene.circle_vel)), cfg)) < 0


def test_people_over_capacity_are_rejected_when_the_planner_node_is_built():
    from legibot_jax.stack.nodes import PlannerNode
    from legibot_jax.stack.bus import Bus

    scn = lj.load_scenario("fig1-two-goals")
    people = tuple(Person(f"p{i}", 0.3, np.array([[0.0, 1.0 + i, 0.0], [10.0, 2.0 + i, 0.0]])) for i in range(3))
    scn = dataclasses.replace(scn, people=people)
    planner = lj.LegibilityPlanner(scn.config.replace(max_circles=2))
    with pytest.raises(lj.CapacityError, match="people"):
        PlannerNode(scn, Bus(), planner, scn.weights)


def test_banded_hessian_equals_the_dense_hessian():
    """Every term couples at most HESSIAN_BANDWIDTH + 1 consecutive waypoints: the coloured Hessian is exact."""
    cfg = _cfg().replace(horizon=12, kinematics="unicycle")
    scene = _scene(cfg, observers=[[2.0, 0.0, 2.5, 2.0]], circles=[[0.0, -2.5, 0.3]], circle_vel=[[0.1, 0.0]])
    w = lj.make_weights()
    rng = np.random.default_rng(1)
    x = jnp.asarray(np.asarray(scene.robot_xy) + np.cumsum(rng.normal(0.3, 0.1, (cfg.horizon, 2)), 0), jnp.float32)
    exp = jnp.stack([optimize._with_robot(scene, x)] * cfg.max_goals)
    ctx = costs.CostContext(scene.goals[0], exp)
    f = lambda y: costs.legible_cost(optimize._with_robot(scene, y), scene, w, ctx, cfg)
    _, _, band = jax.jit(lambda y: optimize.banded_hessian(f, y))(x)  # jitted: one compile, not op-by-op
    dense = jax.jit(jax.hessian(lambda v: f(v.reshape(-1, 2))))(x.reshape(-1))
    scale = float(jnp.max(jnp.abs(dense)))
    np.testing.assert_allclose(np.asarray(band), np.asarray(dense), atol=1e-4 * scale)


def test_newton_and_scan_options_plan_finite_paths_and_scan_is_reverse_differentiable():
    scn = lj.load_scenario("fig1-two-goals")
    cfg = scn.config.replace(horizon=8, n_starts=3, optimizer="newton", loop="scan", task_iters=6,
                             legible_iters=6, warm_iters=4, derivative="unrolled")  # through the iterations
    plan = lj.plan_to_numpy(lj.LegibilityPlanner(cfg).plan(scn.scene, scn.weights))
    assert np.all(np.isfinite(plan.path)) and int(plan.status) != lj.Status.NONFINITE_FALLBACK
    assert np.linalg.norm(plan.path[-1] - scn.target_goal.xy) < np.linalg.norm(scn.robot.xy - scn.target_goal.xy)
    t1 = cfg.horizon + 1

    def total(lam):
        w = scn.weights._replace(lambda_sim=lam)
        p = optimize.plan_step(scn.scene, w, jnp.zeros((t1, 2)), jnp.zeros((cfg.max_goals, t1, 2)),
                               jnp.asarray(False), jnp.asarray(0.0), config=cfg)
        return jnp.sum(p.path[:, 1])

    g = jax.grad(total)(jnp.float32(40.0))
    assert np.isfinite(float(g))


def test_unknown_optimizer_or_loop_is_an_error():
    with pytest.raises(lj.InputError, match="planner.optimizer"):
        lj.PlannerConfig(optimizer="sgd")
    with pytest.raises(lj.InputError, match="planner.loop"):
        lj.PlannerConfig(loop="for")
    with pytest.raises(lj.InputError, match="planner.derivative"):
        lj.PlannerConfig(derivative="finite-differences")
    assert lj.PlannerConfig(optimizer="newton").legible_iters == 20
    assert lj.PlannerConfig().legible_iters == 80


@pytest.mark.parametrize("people", [False, True])
def test_the_sums_of_the_terms_read_the_clearances_and_the_view_once(people, monkeypatch):
    """C_obs and C_app come from one reading of the path's clearances (costs.clearance_costs), C_FOV and the belief
    form of C_Sim from one reading of O*'s view of it (cost_primitives.target_view): the sums give the values of
    the terms evaluated one by one, and a gradient of C_LA reads the grid, the circles and the view once."""
    cfg = _cfg().replace(horizon=10)
    kw = dict(circles=[[-1.0, -1.6, 0.3]], circle_vel=[[0.1, 0.0]]) if people else {}
    scene = _scene(cfg, observers=[[2.0, 0.0, 2.5, 2.0]], **kw)
    w = lj.make_weights()
    x = jnp.asarray(np.linspace([-2.6, -2.6], [1.0, 0.5], cfg.horizon), jnp.float32)  # past the tables and walls
    path = optimize._with_robot(scene, x)
    ctx = costs.CostContext(scene.goals[0], jnp.stack([path] * cfg.max_goals))
    for exact in (False, True):
        one_by_one = {k: float(t.fn(path, scene, w, ctx, cfg, exact)) for k, t in costs.TERMS.items()}
        assert one_by_one["obstacle"] > 0 and one_by_one["approach"] > 0  # the path comes close: both terms count
        got = costs.breakdown(path, scene, w, ctx, cfg, exact=exact)
        for k, v in one_by_one.items():
            np.testing.assert_allclose(float(got[k]), v, rtol=1e-6, err_msg=k)
        want = sum(getattr(w, t.weight) * one_by_one[k] for k, t in costs.TERMS.items())
        np.testing.assert_allclose(float(costs.legible_cost(path, scene, w, ctx, cfg, exact)), want, rtol=1e-5)
    assert cfg.sim_form == "belief" and cfg.belief_budget_from == "plan"  # the default: it also reads ξ̃^{G*}'s view
    reads = {"grid": 0, "circles": 0, "view": 0}

    def counted(name, fn):
        def wrapper(*a, **k):
            reads[name] += 1
            return fn(*a, **k)
        return wrapper

    monkeypatch.setattr(costs, "grid_clearance", counted("grid", costs.grid_clearance))
    monkeypatch.setattr(costs, "circle_clearance", counted("circles", costs.circle_clearance))
    view = counted("view", costs.target_view)
    monkeypatch.setattr(costs, "target_view", view)
    monkeypatch.setattr(costs.lo.cp, "target_view", view)
    jax.make_jaxpr(jax.grad(lambda y: costs.legible_cost(optimize._with_robot(scene, y), scene, w, ctx, cfg)))(x)
    # traced: the circles' cond traces both branches once; the view is the path's and the expected path's (the budget)
    assert reads == {"grid": 1, "circles": 1, "view": 2}, reads
