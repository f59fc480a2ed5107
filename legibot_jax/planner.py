"""LegibilityPlanner: the user-facing, compile-once planner object."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np

from legibot_jax import aot
from legibot_jax.errors import InputError
from legibot_jax.optimize import baseline_weights, plan_step
from legibot_jax.types import Plan, PlannerConfig, Scene, Weights


class LegibilityPlanner:
    """Plans legible paths for one static :class:`PlannerConfig`.

    The jitted step is shared by every planner with an equal config, and is
    compiled on the first call (or by :meth:`warmup`). Scenes with any number of
    goals, observers and obstacles within the config's capacities, and any
    weights, reuse the same compiled code.

    Example:
        >>> planner = LegibilityPlanner(scn.config)
        >>> plan = planner.plan(scn.scene, scn.weights)
        >>> plan = planner.plan(scene, weights, warm_start=plan, elapsed=0.2)

    Args:
        config: Static planner settings.
    """

    def __init__(self, config: PlannerConfig | None = None):
        self.config = config or PlannerConfig()
        t1 = self.config.horizon + 1
        self._cold_path = jnp.zeros((t1, 2), jnp.float32)
        self._cold_expected = jnp.zeros((self.config.max_goals, t1, 2), jnp.float32)
        self._cold_lanes = jnp.zeros((self.config.n_starts, t1, 2), jnp.float32)
        self._false, self._true, self._zero = jnp.asarray(False), jnp.asarray(True), jnp.asarray(0, jnp.int32)

    def check_scene(self, scene: Scene) -> None:
        """Raise InputError if ``scene`` was not built for this planner's capacities."""
        c = self.config
        want = {"goals": (c.max_goals, 2), "observers": (c.max_observers, 4), "circles": (c.max_circles, 3),
                "grid_sdf": tuple(c.grid_shape)}
        for name, shape in want.items():
            try:
                chex.assert_shape(getattr(scene, name), shape)
            except AssertionError:
                raise InputError(f"scene.{name}", f"shape {shape} (the planner's capacity)",
                                 tuple(getattr(scene, name).shape)) from None

    def plan(self, scene: Scene, weights: Weights, warm_start: Plan | None = None,
             elapsed: float | None = None, *, baseline: bool = False) -> Plan:
        """Plan from the scene's robot state.

        Args:
            scene: A Scene built with this planner's config (see :meth:`Scenario.build_scene`).
            weights: Weights; λ and task weights are dynamic.
            warm_start: The previous Plan, used as an extra start after shifting by ``elapsed``.
            elapsed: Seconds since ``warm_start`` was planned (default: one step, ``config.dt``).
            baseline: Plan with λ_sim = λ_fov = 0 (the paper's baseline).

        Returns:
            Plan with device arrays; its ``status`` says whether it converged.
        """
        self.check_scene(scene)
        if baseline:
            weights = baseline_weights(weights)
        if warm_start is None:
            wp, we, has, lanes, lane = self._cold_path, self._cold_expected, self._false, self._cold_lanes, self._zero
            elapsed = 0.0
        else:
            wp, we, has = warm_start.path, warm_start.expected_paths, self._true
            lanes, lane = warm_start.candidates, warm_start.start
            if lanes is None or tuple(lanes.shape) != tuple(self._cold_lanes.shape):  # a plan from elsewhere
                lanes, lane = jnp.broadcast_to(jnp.asarray(wp, jnp.float32), self._cold_lanes.shape), self._zero
            elapsed = self.config.dt if elapsed is None else float(elapsed)
        args = (scene, weights, wp, we, has, np.float32(elapsed), lanes, lane)  # numpy: jit moves it in C++
        if aot.directory() is not None:  # the exported program: a later process skips tracing (legibot_jax.aot)
            return aot.plan_step(args, self.config)
        return plan_step(*args, config=self.config)

    def warmup(self, scene: Scene, weights: Weights) -> Plan:
        """Compile (or load from the persistent cache) and return one plan, blocking until done."""
        return jax.block_until_ready(self.plan(scene, weights))


def plan_to_numpy(plan: Plan) -> Plan:
    """Copy a Plan's arrays to host numpy (one transfer)."""
    return jax.tree_util.tree_map(np.asarray, jax.device_get(plan))
