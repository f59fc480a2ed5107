"""chex checks of the core: every term with and without jit (chex.variants), shapes and finiteness of a plan."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import legibot_jax as lj
from legibot_jax import costs
from legibot_jax.errors import InputError

CFG = lj.PlannerConfig(horizon=6, max_goals=3, max_observers=2, max_circles=3, max_segments=2, n_starts=3,
                       task_iters=20, legible_iters=20, warm_iters=5, grid_shape=(200, 200))


def _scene():
    return lj.make_scene(CFG, goals=np.array([[3.0, 1.0], [3.0, -1.0]]), target=0, robot_xy=(0.0, 0.0),
                         robot_vel=(0.1, 0.0), observers=np.array([[4.0, 0.5, np.pi, np.radians(120)]]),
                         circles=np.array([[1.5, 0.2, 0.3]]), circle_vel=np.array([[0.0, 0.1]]),
                         static_circles=np.array([[2.0, -1.5, 0.3]]), segments=np.array([[0.5, -2.0, 2.5, -2.2]]))


SCENE = _scene()
WEIGHTS = lj.make_weights()
PATH = jnp.asarray(np.linspace([0.0, 0.0], [2.6, 0.8], CFG.horizon + 1), jnp.float32)
CTX = costs.CostContext(SCENE.goals[0], jnp.stack([PATH] * CFG.max_goals))


class TermVariants(chex.TestCase):
    """Each registered term gives the same finite scalar traced under jit and run eagerly."""

    @chex.variants(with_jit=True, without_jit=True)
    def test_every_term_is_a_finite_scalar_equal_to_the_breakdown(self):
        ref = costs.breakdown(PATH, SCENE, WEIGHTS, CTX, CFG, exact=False)
        for name, term in costs.TERMS.items():
            fn = self.variant(lambda p, t=term: t.fn(p, SCENE, WEIGHTS, CTX, CFG, False))
            v = fn(PATH)
            chex.assert_shape(v, ())
            chex.assert_tree_all_finite(v)
            np.testing.assert_allclose(float(v), float(ref[name]), rtol=1e-5, atol=1e-6, err_msg=name)

    @chex.variants(with_jit=True, without_jit=True)
    def test_the_gradient_of_c_la_has_the_path_shape_and_is_finite(self):
        grad = self.variant(jax.grad(lambda p: costs.legible_cost(p, SCENE, WEIGHTS, CTX, CFG)))
        g = grad(PATH)
        chex.assert_shape(g, PATH.shape)
        chex.assert_tree_all_finite(g)


@pytest.fixture(scope="module")
def planner():
    return lj.LegibilityPlanner(CFG)


def test_a_plan_has_the_documented_shapes_and_no_nan(planner):
    plan = planner.plan(SCENE, WEIGHTS)
    chex.assert_shape(plan.path, (CFG.horizon + 1, 2))
    chex.assert_shape(plan.expected_paths, (CFG.max_goals, CFG.horizon + 1, 2))
    chex.assert_shape(plan.candidates, (CFG.n_starts, CFG.horizon + 1, 2))
    chex.assert_shape([plan.status, plan.iterations, plan.start], ())
    chex.assert_tree_all_finite((plan.path, plan.expected_paths, plan.candidates, plan.costs))
    np.testing.assert_allclose(np.asarray(plan.path), np.asarray(plan.candidates[plan.start]))
    moving = SCENE._replace(robot_vel=(plan.path[1] - plan.path[0]) / CFG.dt)
    warm = planner.plan(moving, WEIGHTS, warm_start=plan, elapsed=0.2)
    chex.assert_trees_all_equal_shapes(plan, warm)
    assert int(warm.iterations) == CFG.warm_iters


def test_the_scene_boundary_names_the_field_whose_shape_is_wrong(planner):
    bad = SCENE._replace(circles=jnp.zeros((CFG.max_circles + 1, 3)))
    with pytest.raises(InputError, match="scene.circles"):
        planner.plan(bad, WEIGHTS)
