"""The planner: no recompiles, capacities, invariance, behaviour of the paper's figures, statuses."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import legibot_jax as lj
from legibot_jax import costs
from legibot_jax.optimize import plan_step
from legibot_jax.scenario import Goal
from legibot_jax.types import Status


def _plan(planner, scn, **kw):
    return lj.plan_to_numpy(planner.plan(scn.build_scene(planner.config), scn.weights, **kw))


def test_plan_shapes_and_start(planner, restaurant):
    plan = _plan(planner, restaurant)
    w = planner.config.horizon
    assert plan.path.shape == (w + 1, 2)
    assert plan.expected_paths.shape == (planner.config.max_goals, w + 1, 2)
    np.testing.assert_allclose(plan.path[0], restaurant.robot.xy, atol=1e-5)
    assert int(plan.status) in (Status.CONVERGED, Status.MAX_ITERATIONS)
    assert {"total", "task", "sim", "fov", "goal", "obstacle", "min_clearance"} <= set(plan.costs)


def test_changing_counts_and_weights_does_not_recompile(planner, restaurant):
    """Goals, observers, obstacles and weights change within capacity: one compiled program serves all."""
    cfg = planner.config
    planner.plan(restaurant.scene, restaurant.weights)
    before = plan_step._cache_size()
    rng = np.random.default_rng(0)
    for k in range(4):
        n_goals = 1 + k % cfg.max_goals
        scene = lj.make_scene(cfg, goals=rng.uniform(-3, 3, (n_goals, 2)), target=0, robot_xy=(0.0, 0.0),
                              observers=rng.uniform(-3, 3, (k % (cfg.max_observers + 1), 4)) * [1, 1, 1, 0] + [0, 0, 0, 2],
                              circles=np.c_[rng.uniform(-3, 3, (n_c := (k * 2) % (cfg.max_circles + 1), 2)),
                                            np.full(n_c, 0.3)],
                              segments=rng.uniform(-3, 3, (k * 3, 4)))
        weights = lj.make_weights(lambda_sim=float(k), lambda_fov=0.5 * k)
        plan = jax.block_until_ready(planner.plan(scene, weights))
        assert np.all(np.isfinite(np.asarray(plan.path)))
        warm = jax.block_until_ready(planner.plan(scene, weights, warm_start=plan, elapsed=0.2))
        assert np.all(np.isfinite(np.asarray(warm.path)))
    assert plan_step._cache_size() == before


def test_over_capacity_is_a_clear_error(planner, restaurant):
    too_many = dataclasses.replace(restaurant, goals=restaurant.goals + tuple(
        Goal(f"extra-{i}", np.array([float(i), 0.0])) for i in range(planner.config.max_goals)))
    with pytest.raises(lj.CapacityError, match="goals"):
        too_many.build_scene(planner.config)


def test_scene_built_for_another_config_is_rejected(planner, restaurant):
    other = restaurant.build_scene(restaurant.config.replace(max_circles=planner.config.max_circles + 4))
    with pytest.raises(lj.InputError, match="circles"):
        planner.plan(other, restaurant.weights)


def _transform(scn, R, t):
    def tf(xy):
        return R @ np.asarray(xy) + t

    ang = math.atan2(R[1, 0], R[0, 0])
    segs = np.c_[(scn.segments[:, :2] @ R.T) + t, (scn.segments[:, 2:] @ R.T) + t] if len(scn.segments) else scn.segments
    return dataclasses.replace(
        scn,
        robot=dataclasses.replace(scn.robot, xy=tf(scn.robot.xy), yaw=scn.robot.yaw + ang),
        goals=tuple(dataclasses.replace(g, xy=tf(g.xy)) for g in scn.goals),
        observers=tuple(dataclasses.replace(o, xy=tf(o.xy), heading=o.heading + ang) for o in scn.observers),
        circles=np.c_[(scn.circles[:, :2] @ R.T) + t, scn.circles[:, 2]],
        segments=segs,
    )


@pytest.mark.parametrize("angle_deg", [0.0, 90.0, 180.0, -90.0])
def test_translating_and_rotating_the_scene_moves_the_plan_with_it(planner, angle_deg):
    """Exact (float32) invariance for translations and quarter turns.

    Adam normalises each coordinate separately, so it is equivariant under translations and under
    rotations that permute or flip the axes, but not under arbitrary rotations (see the next test).
    """
    scn = lj.load_scenario("fig1-two-goals")
    p = lj.LegibilityPlanner(scn.config)
    base = _plan(p, scn).path
    a = math.radians(angle_deg)
    R = np.round(np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]))
    t = np.array([3.0, -2.0])
    moved = _plan(p, _transform(scn, R, t)).path
    np.testing.assert_allclose(moved, base @ R.T + t, atol=2e-3)


def test_arbitrary_rotation_keeps_the_plan_close(planner):
    scn = lj.load_scenario("fig1-two-goals")
    p = lj.LegibilityPlanner(scn.config)
    base = _plan(p, scn).path
    a = 0.7
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    moved = _plan(p, _transform(scn, R, np.zeros(2))).path
    assert np.max(np.linalg.norm(moved - base @ R.T, axis=1)) < 0.4


def _lean(path, scn, other):
    """Signed lateral displacement (m) of the first half of the path toward ``other`` goal."""
    start = scn.robot.xy
    d = scn.target_goal.xy - start
    n = np.array([-d[1], d[0]]) / np.linalg.norm(d)
    if np.dot(scn.goals[other].xy - start, n) < 0:
        n = -n
    half = path[: len(path) // 2]
    return float(np.mean((half - start) @ n))


def test_fig1_legible_path_leans_away_from_the_unintended_goal(planner):
    scn = lj.load_scenario("fig1-two-goals")
    p = lj.LegibilityPlanner(scn.config)
    legible = _plan(p, scn).path
    baseline = _plan(p, scn, baseline=True).path
    assert _lean(legible, scn, 1) < _lean(baseline, scn, 1) - 0.1
    # early heading: the first metre bends away from "right"
    h_leg = math.atan2(*(legible[3] - legible[0])[::-1])
    h_base = math.atan2(*(baseline[3] - baseline[0])[::-1])
    assert h_leg > h_base + math.radians(5)


def test_fig5_legible_path_passes_the_obstacle_on_the_other_side(planner):
    scn = lj.load_scenario("fig5-obstacle")
    p = lj.LegibilityPlanner(scn.config)
    cx, cy, _ = scn.circles[0]
    legible = _plan(p, scn).path
    baseline = _plan(p, scn, baseline=True).path
    y_leg = np.interp(cx, legible[:, 0], legible[:, 1])
    y_base = np.interp(cx, baseline[:, 0], baseline[:, 1])
    assert y_base < cy < y_leg


def test_fig6_path_follows_the_head(planner):
    ends = {}
    for h in (110, 90, 70):
        scn = lj.load_scenario(f"fig6-head-{h}")
        p = lj.LegibilityPlanner(scn.config)
        ends[h] = float(np.mean(_plan(p, scn).path[:, 0]))
    # The head turning toward +x (110° → 70°) pulls the path toward +x.
    assert ends[110] < ends[90] < ends[70]


@pytest.mark.parametrize("name", ["restaurant-s1-target0", "restaurant-s2-target1", "fig1-two-goals"])
def test_legible_plan_has_lower_sim_cost_than_baseline(name, planner):
    scn = lj.load_scenario(name)
    p = planner if scn.config == planner.config else lj.LegibilityPlanner(scn.config)
    leg = _plan(p, scn)
    base = _plan(p, scn, baseline=True)
    assert leg.costs["sim"] < base.costs["sim"]


@pytest.mark.parametrize("name", [n for n in lj.builtin_scenarios()])
def test_no_plan_enters_an_obstacle(name, planner):
    scn = lj.load_scenario(name)
    p = planner if scn.config == planner.config else lj.LegibilityPlanner(scn.config)
    for baseline in (False, True):
        plan = _plan(p, scn, baseline=baseline)
        assert plan.costs["min_clearance"] >= 0.0, (name, baseline)
        assert np.all(np.isfinite(plan.path))


def test_warm_start_shifts_the_previous_plan(planner, restaurant):
    cold = planner.plan(restaurant.scene, restaurant.weights)
    # Move the robot along its own plan by one step and replan warm: the new plan starts there and
    # continues the old one closely.
    p = np.asarray(cold.path)
    scene = restaurant.build_scene(planner.config, robot_xy=p[1], robot_vel=(p[2] - p[1]) / planner.config.dt)
    warm = lj.plan_to_numpy(planner.plan(scene, restaurant.weights, warm_start=cold))
    np.testing.assert_allclose(warm.path[0], p[1], atol=1e-5)
    assert np.max(np.linalg.norm(warm.path[1:8] - p[2:9], axis=1)) < 0.4


def test_non_finite_weights_give_a_fallback_status_not_nan(planner, restaurant):
    bad = restaurant.weights._replace(lambda_sim=jnp.float32(np.nan))
    plan = lj.plan_to_numpy(planner.plan(restaurant.scene, bad))
    assert int(plan.status) == Status.NONFINITE_FALLBACK
    assert np.all(np.isfinite(plan.path))


def test_baseline_is_the_same_pipeline_with_zero_lambdas(planner, restaurant):
    zero = restaurant.weights._replace(lambda_sim=jnp.float32(0.0), lambda_fov=jnp.float32(0.0))
    a = _plan(planner, restaurant, baseline=True).path
    b = lj.plan_to_numpy(planner.plan(restaurant.scene, zero)).path
    np.testing.assert_allclose(a, b, atol=1e-6)


def test_target_observer_defaults_to_the_one_nearest_the_target(restaurant):
    assert restaurant.target_observer_index == 0
    assert lj.load_scenario("restaurant-s1-target1").target_observer_index == 1
    scene = restaurant.scene
    obs, has = costs.target_observer(scene)
    assert bool(has)
    np.testing.assert_allclose(np.asarray(obs[:2]), restaurant.observers[0].xy, atol=1e-6)


def test_lbfgs_option_plans_finite_paths():
    scn = lj.load_scenario("fig1-two-goals")
    p = lj.LegibilityPlanner(scn.config.replace(optimizer="lbfgs", horizon=8, task_iters=15, legible_iters=15,
                                                n_starts=3))
    plan = lj.plan_to_numpy(p.plan(scn.scene, scn.weights))
    assert np.all(np.isfinite(plan.path)) and int(plan.status) != Status.NONFINITE_FALLBACK
    assert np.linalg.norm(plan.path[-1] - scn.target_goal.xy) < np.linalg.norm(scn.robot.xy - scn.target_goal.xy)


def test_warm_iteration_cap_bounds_warm_replans_only():
    scn = lj.load_scenario("fig1-two-goals")
    p = lj.LegibilityPlanner(scn.config.replace(warm_iters=5, tol=1e-9))
    cold = p.plan(scn.scene, scn.weights)
    moving = scn.scene._replace(robot_vel=(cold.path[1] - cold.path[0]) / p.config.dt)
    warm = p.plan(moving, scn.weights, warm_start=cold, elapsed=0.2)
    assert int(cold.iterations) > 5
    assert int(warm.iterations) <= 5
    assert np.all(np.isfinite(np.asarray(warm.path)))


def test_lane_pruning_runs_the_best_lanes_and_the_protected_one_to_the_end():
    """optimize._adam_lanes with keep: every lane for ceil(prune_at · iters), then only the keep lowest (the
    protected lane always among them); the kept lanes follow the same iterates as without pruning."""
    from legibot_jax.optimize import _adam_lanes

    cfg = lj.PlannerConfig(prune_at=0.25, tol=1e-12)
    centre = jnp.array([0.0, 1.0, 2.0, 3.0, 4.0], jnp.float32)  # lane b's minimum is at c_b, of value 10·c_b

    def f(x, c):
        return jnp.sum((x - c) ** 2) + 10.0 * c

    x0 = jnp.zeros((5, 6, 2), jnp.float32)
    x, its, st, fx = _adam_lanes(f, x0, centre, cfg, 40, 0.1, keep=2, protect=jnp.int32(4))
    assert np.asarray(its).tolist() == [40, 10, 10, 10, 40]  # lane 0 is the best, lane 4 the protected worst
    full, its_full, _, fx_full = _adam_lanes(f, x0, centre, cfg, 40, 0.1)
    assert np.asarray(its_full).tolist() == [40] * 5
    np.testing.assert_allclose(np.asarray(x)[[0, 4]], np.asarray(full)[[0, 4]], rtol=1e-6, atol=1e-6)
    pruned = np.abs(np.asarray(x)[1:4] - np.asarray(centre)[1:4, None, None]).max()
    assert pruned > np.abs(np.asarray(full)[1:4] - np.asarray(centre)[1:4, None, None]).max()  # stopped short
    assert np.all(np.isfinite(np.asarray(fx))) and np.all(np.asarray(st) != Status.NONFINITE_FALLBACK)
    none, its_none, _, _ = _adam_lanes(f, x0, centre, cfg, 40, 0.1, keep=2, protect=jnp.int32(-1))
    assert np.asarray(its_none).tolist() == [40, 40, 10, 10, 10]  # no protected lane: the two lowest


def test_adam_lanes_returns_f_at_its_returned_iterate_and_takes_n_adam_steps():
    """optimize._adam_lanes carries f from the loop's own value_and_grad: its last trip only evaluates, so the
    returned f is f at the returned iterate (kept and pruned lanes alike, and the start with 0 iterations), and N
    iterations are N of optax's Adam steps on the preconditioned gradient, no more."""
    from legibot_jax.optimize import _adam_lanes, smoothing_preconditioner

    cfg = lj.PlannerConfig(prune_at=0.25, tol=1e-12)
    centre = jnp.array([0.0, 1.0, 2.0, 3.0, 4.0], jnp.float32)

    def f(x, c):  # not quadratic: the value moves with every step
        return jnp.sum((x - c) ** 2 * (1.0 + 0.1 * x ** 2)) + 10.0 * c

    x0 = jnp.linspace(-1.0, 1.0, 5 * 6 * 2, dtype=jnp.float32).reshape(5, 6, 2)
    f_lanes = jax.vmap(f)
    for keep in (None, 2):
        x, its, _, fx = _adam_lanes(f, x0, centre, cfg, 40, 0.1, keep=keep, protect=jnp.int32(4))
        np.testing.assert_allclose(np.asarray(fx), np.asarray(f_lanes(x, centre)), rtol=1e-5)
        assert not np.allclose(np.asarray(fx), np.asarray(f_lanes(x0, centre)))
    opt, precond = optax.scale_by_adam(), smoothing_preconditioner(6)
    ref, state = x0[1], opt.init(x0[1])
    for i in range(40):
        u, state = opt.update(precond @ jax.grad(f)(ref, centre[1]), state, ref)
        ref = ref - 0.1 * 0.05 ** (i / 40) * u
    full = _adam_lanes(f, x0, centre, cfg, 40, 0.1)[0]
    np.testing.assert_allclose(np.asarray(full)[1], np.asarray(ref), rtol=1e-5, atol=1e-6)
    x, its, st, fx = _adam_lanes(f, x0, centre, cfg, 0, 0.1)
    np.testing.assert_array_equal(np.asarray(x), np.asarray(x0))
    np.testing.assert_allclose(np.asarray(fx), np.asarray(f_lanes(x0, centre)), rtol=1e-6)
    assert np.asarray(its).tolist() == [0] * 5


def test_a_pruned_cold_plan_is_the_unpruned_plan_when_its_start_is_kept():
    """prune_keep = 2: the winning lane ran the full count with the unpruned iterates, so the plan is the same
    path bit for bit (fig5: the start that passes the obstacle on the far side wins in both); warm replans
    prune only with prune_warm (optimize.prune_iteration)."""
    from legibot_jax.optimize import prune_iteration

    scn = lj.load_scenario("fig5-obstacle")
    cfg = scn.config.replace(horizon=12, task_iters=40, legible_iters=40, warm_iters=12)
    assert cfg.prune_keep == 0  # off by default
    pruned = cfg.replace(prune_keep=2)
    a = lj.plan_to_numpy(lj.LegibilityPlanner(pruned).plan(scn.build_scene(cfg), scn.weights))
    b = lj.plan_to_numpy(lj.LegibilityPlanner(cfg).plan(scn.build_scene(cfg), scn.weights))
    assert int(a.start) == int(b.start) and int(a.iterations) == cfg.legible_iters
    np.testing.assert_array_equal(a.path, b.path)
    assert np.all(np.isfinite(a.candidates)) and not np.array_equal(a.candidates, b.candidates)  # others stopped
    assert int(prune_iteration(pruned, 40)) == 10 and int(prune_iteration(pruned, 12, jnp.asarray(True))) == 12
    assert int(prune_iteration(pruned.replace(prune_warm=True), 12, jnp.asarray(True))) == 3


def test_lane_pruning_options_are_validated():
    for kw, field in ((dict(prune_keep=-1), "planner.prune_keep"), (dict(prune_keep=1.5), "planner.prune_keep"),
                      (dict(prune_keep=True), "planner.prune_keep"), (dict(prune_at=0.0), "planner.prune_at"),
                      (dict(prune_at=1.5), "planner.prune_at"), (dict(prune_warm=1), "planner.prune_warm")):
        with pytest.raises(lj.InputError, match=field):
            lj.PlannerConfig(**kw)
    assert lj.PlannerConfig(optimizer="lbfgs", prune_keep=2).prune_keep == 2  # documented: only Adam's fixed loop prunes


def test_a_stalled_robot_gets_a_cold_replan():
    """At rest, short of the goal: the warm start is ignored and the full cold count runs (optimize.stalled)."""
    from legibot_jax.optimize import stalled

    scn = lj.load_scenario("fig1-two-goals")
    p = lj.LegibilityPlanner(scn.config.replace(warm_iters=5, tol=1e-9))
    cold = p.plan(scn.scene, scn.weights)
    assert bool(stalled(scn.scene))  # at rest, far from G*
    again = p.plan(scn.scene, scn.weights, warm_start=cold, elapsed=0.2)
    assert int(again.iterations) == int(cold.iterations) > 5
    g = scn.scene.goals[scn.scene.target]
    arrived = scn.scene._replace(robot_xy=g + jnp.array([0.0, 0.5 * float(scn.scene.arrive_distance)]))
    assert not bool(stalled(arrived))  # at rest inside the arrival radius: done, not stalled
    moving = scn.scene._replace(robot_vel=jnp.array([0.3, 0.0]))
    assert not bool(stalled(moving))


def test_a_stalled_robot_whose_legible_plan_stands_still_follows_the_task_path():
    """optimize.stall_exit: stalled, and the chosen legible path's first step slower than STILL_SPEED, the plan is
    the expected path to G* (and the chosen lane holds it for the next warm replan); a moving robot, or a plan
    that moves, keeps the legible path. The standing plan is forced: every lane starts on the robot and runs
    no iterations."""
    from legibot_jax.optimize import (STILL_SPEED, optimize_legible, predict_expected_paths, stall_exit, stalled)

    scn = lj.load_scenario("fig1-two-goals")
    cfg = scn.config
    at_rest, w = scn.scene, scn.weights
    moving = at_rest._replace(robot_vel=jnp.array([0.3, 0.0]))
    expected, _ = predict_expected_paths(at_rest, w, cfg)
    task = np.asarray(expected[at_rest.target])
    assert np.hypot(*(task[1] - task[0])) > STILL_SPEED * cfg.dt  # the task path moves
    standing = jnp.broadcast_to(at_rest.robot_xy, (cfg.n_starts, cfg.horizon + 1, 2))
    solve = jax.jit(lambda sc, lanes: optimize_legible(sc, w, expected, cfg, iters=0, warm_lanes=lanes,
                                                       warm_lane=jnp.int32(-1)))
    got = solve(at_rest, standing)
    assert bool(stalled(at_rest)) and bool(stall_exit(at_rest, standing[0], cfg))
    np.testing.assert_array_equal(np.asarray(got.path), task)
    assert int(got.status) == lj.Status.STALL_EXIT and lj.Status(int(got.status)).label == "stall_exit"
    np.testing.assert_array_equal(np.asarray(got.candidates)[int(got.start)], task)
    assert float(got.costs["total"]) > 0 and np.isfinite(float(got.costs["total"]))  # the path it returns
    kept = solve(moving, standing)  # not stalled: the legible path, standing or not
    assert not bool(stall_exit(moving, standing[0], cfg))
    np.testing.assert_array_equal(np.asarray(kept.path), np.asarray(standing[0]))
    assert int(kept.status) != lj.Status.STALL_EXIT
    lanes = jnp.asarray(np.broadcast_to(task, standing.shape).copy())  # a plan that moves is kept
    assert not bool(stall_exit(at_rest, lanes[0], cfg))
    np.testing.assert_allclose(np.asarray(solve(at_rest, lanes).path), task)
