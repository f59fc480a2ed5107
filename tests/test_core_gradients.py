"""Gradient checks (x64, orders 1–2, forward and reverse) on every cost term and C_LA, and NaN regressions."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import legibot_jax as lj
from legibot_jax import costs, optimize

#: route = "legible": C_route is in the program and every case's scene carries a route (see ``make``).
CFG = lj.PlannerConfig(horizon=6, max_goals=3, max_observers=2, max_circles=3, max_segments=2, grid_shape=(240, 240),
                       route="legible")


def _f64(tree):
    return jax.tree_util.tree_map(lambda a: a.astype(jnp.float64) if jnp.issubdtype(a.dtype, jnp.floating) else a,
                                  tree)


def _scene(kind: str):
    rng = np.random.default_rng(3)
    goals = np.array([[4.0, 1.0], [4.0, -1.0], [1.0, 3.0]])
    robot = np.array([0.0, 0.0])
    observers = np.array([[5.0, 0.5, np.pi, np.radians(120)], [3.0, 3.0, -2.0, 1.5]])
    circles = np.array([[2.0, 0.3, 0.4], [3.0, -1.5, 0.3]])
    segments = np.array([[1.0, -2.0, 3.0, -2.2]])
    target_observer = -1
    if kind == "robot_on_goal":
        robot = goals[0].copy()
    elif kind == "coincident_goals":
        goals[1] = goals[0]
    elif kind == "robot_on_observer":
        robot = observers[0, :2].copy()
    elif kind == "empty":
        observers, circles, segments = np.zeros((0, 4)), np.zeros((0, 3)), np.zeros((0, 4))
    elif kind == "degenerate_segment":
        segments = np.array([[1.0, 0.5, 1.0, 0.5]])
    elif kind == "random":
        goals = rng.uniform(-3, 3, (3, 2))
    return make(goals, robot, observers, circles, segments, target_observer)


def make(goals, robot, observers, circles, segments, target_observer):
    static = np.array([[2.5, 1.2, 0.3]]) if len(segments) else np.zeros((0, 3))  # baked with the walls
    return lj.make_scene(CFG, goals=goals, target=0, robot_xy=robot, robot_vel=(0.1, 0.0), observers=observers,
                         target_observer=target_observer, circles=circles,
                         circle_vel=np.zeros((len(circles), 2)), static_circles=static, segments=segments,
                         route=[robot, robot + [0.6, 0.4], goals[0]])  # C_route's lane bends at the second vertex


def _path(scene, kind):
    rng = np.random.default_rng(7)
    start = np.asarray(scene.robot_xy)
    if kind == "zero_steps":
        return np.repeat(start[None], CFG.horizon + 1, axis=0)  # every velocity is zero
    steps = rng.normal(0.15, 0.1, (CFG.horizon, 2))
    return np.concatenate([start[None], start + np.cumsum(steps, axis=0)])


CASES = ["random", "robot_on_goal", "coincident_goals", "robot_on_observer", "empty", "degenerate_segment",
         "zero_steps"]


@functools.lru_cache(maxsize=None)
def _jitted(name: str):
    """The term (or C_LA) jitted with the scene as an argument: check_grads' derivatives of it compile once per
    term and run for every case."""
    fn = costs.legible_cost if name == "C_LA" else costs.TERMS[name].fn
    return jax.jit(lambda p, scene, weights, ctx: fn(p, scene, weights, ctx, CFG))


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("name", list(costs.TERMS) + ["C_LA"])
def test_check_grads_every_term(case, name):
    """check_grads of every term to order 2, forward and reverse; C_LA to order 1.

    C_LA is the weighted sum of the terms (``costs.legible_cost``, asserted by
    ``test_c_la_is_the_weighted_sum_of_the_terms``), so its second derivatives are the weighted sums of the
    terms' checked here one by one; its own order-2 program (the Hessian of every term at once) took 50 s to
    compile alone and 150 s beside another CI worker, for no check the terms' do not make.
    """
    with jax.enable_x64(True):
        scene = _f64(_scene(case if case != "zero_steps" else "random"))
        weights = _f64(lj.make_weights())
        path = jnp.asarray(_path(scene, case), jnp.float64)
        exp = jnp.stack([path + 0.05 * k for k in range(CFG.max_goals)])
        ctx = costs.CostContext(scene.goals[0], exp)
        fn = _jitted(name)

        def f(p):
            return fn(p, scene, weights, ctx)

        value = f(path)
        assert np.isfinite(float(value))
        check_grads(f, (path,), order=1 if name == "C_LA" else 2, modes=("fwd", "rev"), atol=2e-3, rtol=2e-3,
                    eps=1e-6)


def test_c_la_is_the_weighted_sum_of_the_terms():
    """``legible_cost`` is Σ_k w_k·term_k over the registry (so every derivative of C_LA is the terms' sum)."""
    scene = _scene("random")
    weights = lj.make_weights(lambda_sim=3.0, lambda_fov=0.5)
    path = jnp.asarray(_path(scene, "random"), jnp.float32)
    ctx = costs.CostContext(scene.goals[0], jnp.stack([path + 0.05 * k for k in range(CFG.max_goals)]))

    @jax.jit  # one program (eager, each op would compile on its own: 10 s)
    def values(path, scene, weights, ctx):
        return (costs.legible_cost(path, scene, weights, ctx, CFG),
                [getattr(weights, t.weight) * t.fn(path, scene, weights, ctx, CFG) for t in costs.TERMS.values()])

    total, parts = jax.device_get(values(path, scene, weights, ctx))
    total, parts = float(total), [float(p) for p in parts]
    assert len(parts) == len(costs.TERMS) >= 9 and sum(abs(p) > 0 for p in parts) >= 5
    assert total == pytest.approx(sum(parts), rel=1e-5, abs=1e-6)


@pytest.mark.parametrize("case", CASES)
def test_hessian_finite_at_singular_points(case):
    scene = _scene(case if case != "zero_steps" else "random")
    weights = lj.make_weights()
    path = jnp.asarray(_path(scene, case), jnp.float32)
    ctx = costs.CostContext(scene.goals[0], jnp.stack([path] * CFG.max_goals))
    g, h = _grad_and_hessian(path, scene, weights, ctx)
    assert np.all(np.isfinite(np.asarray(g))) and np.all(np.isfinite(np.asarray(h)))


@jax.jit
def _grad_and_hessian(path, scene, weights, ctx):
    """∇C_LA and ∇²C_LA at ``path``; the scene is an argument, so every case runs one compiled program."""
    def f(p):
        return costs.legible_cost(p, scene, weights, ctx, CFG)
    return jax.grad(f)(path), jax.hessian(f)(path)


def test_exact_and_surrogate_agree_away_from_kinks():
    """The surrogate is close to the exact form when the robot is well inside the FOV and far from obstacles."""
    scene = _scene("random")
    weights = lj.make_weights()
    path = jnp.asarray(_path(scene, "random"), jnp.float32)
    ctx = costs.CostContext(scene.goals[0], jnp.stack([path] * CFG.max_goals))
    exact = costs.breakdown(path, scene, weights, ctx, CFG, exact=True)
    smooth = costs.breakdown(path, scene, weights, ctx, CFG, exact=False)
    assert abs(float(exact["goal"]) - float(smooth["goal"])) < 0.05 * max(1.0, float(exact["goal"]))
    assert abs(float(exact["accel"]) - float(smooth["accel"])) < 1e-5


def test_visibility_step_and_sigmoid():
    obs = jnp.array([0.0, 0.0, 0.0, np.radians(120)])
    inside = jnp.array([[1.0, 0.1]])
    outside = jnp.array([[-1.0, 0.1]])
    assert float(costs.visibility(inside, obs, 12.0, True)[0]) == 1.0
    assert float(costs.visibility(outside, obs, 12.0, True)[0]) == 0.0
    assert float(costs.visibility(inside, obs, 12.0, False)[0]) > 0.99
    assert float(costs.visibility(outside, obs, 12.0, False)[0]) < 1e-6


def test_deviation_angle_is_atan2_of_cross_and_dot():
    obs = jnp.array([1.0, 1.0, np.pi / 2, 2.0])
    q = jnp.array([[1.0, 3.0], [0.0, 1.0], [2.0, 2.0]])
    dev = np.asarray(costs.deviation_angle(q, obs))
    np.testing.assert_allclose(dev, [0.0, np.pi / 2, -np.pi / 4], atol=1e-6)
    assert float(costs.deviation_angle(obs[None, :2], obs)[0]) == 0.0  # at the eye: 0, not NaN


def test_fov_cost_counts_steps_out_of_view():
    scene = make(np.array([[20.0, 20.0], [20.0, -20.0]]), np.zeros(2), np.array([[5.0, 0.0, np.pi, 2.0]]),
                 np.zeros((0, 3)), np.zeros((0, 4)), 0)
    weights = lj.make_weights()
    ctx = costs.CostContext(scene.goals[0], jnp.zeros((CFG.max_goals, CFG.horizon + 1, 2)))
    toward = jnp.linspace(jnp.array([0.0, 0.0]), jnp.array([4.0, 0.0]), CFG.horizon + 1)  # in front of O*
    behind = toward.at[1:].set(jnp.array([8.0, 0.0]))  # straight behind O*: |θ_dev| = π
    assert float(costs.fov_cost(toward, scene, weights, ctx, CFG, exact=True)) < 1e-4
    expected = CFG.horizon * np.tanh(np.pi / 1.0)
    assert abs(float(costs.fov_cost(behind, scene, weights, ctx, CFG, exact=True)) - expected) < 1e-3


def test_term_table_drives_breakdown_and_total():
    scene = _scene("random")
    weights = lj.make_weights(lambda_sim=2.0, lambda_fov=3.0)
    path = jnp.asarray(_path(scene, "random"), jnp.float32)
    ctx = costs.CostContext(scene.goals[0], jnp.stack([path] * CFG.max_goals))
    b = costs.breakdown(path, scene, weights, ctx, CFG, exact=False)
    assert set(costs.TERMS) <= set(b)
    manual = sum(float(getattr(weights, t.weight)) * float(b[n]) for n, t in costs.TERMS.items())
    assert abs(manual - float(b["total"])) < 1e-3 * max(1.0, abs(manual))
    assert abs(float(costs.legible_cost(path, scene, weights, ctx, CFG)) - manual) < 1e-3 * max(1.0, abs(manual))


def test_straight_paths_stop_at_arrival():
    scene = _scene("random")
    w = lj.make_weights()
    paths = np.asarray(optimize.straight_paths(scene, w, CFG.replace(horizon=60)))
    d = np.linalg.norm(paths[:, -1] - np.asarray(scene.goals), axis=1)
    np.testing.assert_allclose(d, float(scene.arrive_distance), atol=1e-4)


def _cold_plan(scene, cfg, weights):
    t1 = cfg.horizon + 1
    return optimize.plan_step(scene, weights, jnp.zeros((t1, 2)), jnp.zeros((cfg.max_goals, t1, 2)),
                              jnp.asarray(False), jnp.asarray(0.0), config=cfg)


def test_implicit_plan_derivative_is_the_minimisers_in_both_modes():
    """``derivative = "implicit"`` (default): d path / d(λ_sim, λ_fov) from the optimality condition equals central
    differences of a converged plan (damped Newton to 10⁻⁶ m, one start, so no lane switches), and reverse
    mode runs through the solver's ``while_loop`` (which only the implicit rule makes possible) and agrees
    with forward mode."""
    scn = lj.load_scenario("fig1-two-goals")
    # The "default" form: at this converged plan the belief form's λ_fov column was 40 % off the central differences
    # at every step (0.25-1) while its λ_sim column was within 6 %; the implicit rule solves with the floored |H| of
    # the damped Newton step, which is not the Hessian where the belief term is not convex (README, "The belief form
    # with its budget is the default").
    cfg = scn.config.replace(horizon=6, n_starts=1, optimizer="newton", loop="while", task_iters=60,
                             legible_iters=60, tol=1e-6, sim_form="default")
    assert cfg.derivative == "implicit"
    scene = scn.scene

    def path(theta, c=cfg):
        w = scn.weights._replace(lambda_sim=theta[0], lambda_fov=theta[1])
        return _cold_plan(scene, c, w).path

    theta = jnp.array([float(scn.weights.lambda_sim), float(scn.weights.lambda_fov)], jnp.float32)
    probe = jnp.asarray(np.random.default_rng(3).normal(size=(cfg.horizon + 1, 2)), jnp.float32)
    # one program: the path, its forward-mode jacobian and a reverse-mode gradient
    every = jax.jit(lambda th: (path(th), jax.jacfwd(path)(th), jax.grad(lambda t: jnp.sum(probe * path(t)))(th)))
    _, jac, rev = map(np.asarray, every(theta))  # (w+1, 2, 2) forward mode, (2,) reverse mode
    assert np.all(np.isfinite(jac)) and np.abs(jac).max() > 1e-4  # λ moves the plan
    # Steps whose plan changes are ≫ the float32 solve's residual (~1e-4 m): at (λ_sim, λ_fov) = (40, 1) the
    # columns' relative error fell from 0.08 / 0.26 at steps 0.5 / 0.1 to 0.006 / 0.06 at these (and an
    # element-wise 10 % bound at steps 1.0 / 0.3 held on one machine and failed on another).
    for k, eps in ((0, 2.0), (1, 1.0)):
        e = np.eye(2, dtype=np.float32)[k] * eps
        fd = (np.asarray(every(theta + e)[0]) - np.asarray(every(theta - e)[0])) / (2 * eps)
        assert np.linalg.norm(jac[..., k] - fd) <= 0.15 * np.linalg.norm(jac[..., k]), (k, jac[..., k], fd)
    np.testing.assert_allclose(rev, np.einsum("td,tdk->k", np.asarray(probe), jac), rtol=1e-3,
                               atol=1e-5 * np.abs(jac).max())
