"""Random (and deliberately degenerate) scenes for fuzzing the vmapped planner."""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from legibot_jax import xla
from legibot_jax.optimize import plan_step
from legibot_jax.scenario import make_scene
from legibot_jax.types import PlannerConfig, Scene, Status, make_weights


#: The fuzzer's capacities; walls (segments in ±6 m) are baked into a grid that holds them all.
FUZZ_CONFIG = PlannerConfig(max_goals=4, max_observers=3, max_circles=6, max_segments=6, grid_shape=(232, 232),
                            grid_resolution=0.08)


def random_scene(rng: np.random.Generator, config: PlannerConfig) -> Scene:
    """One random scene within ``config``'s capacities.

    With some probability each, the scene is degenerate: the robot on a goal or
    an observer, coincident goals, zero FOV margin, no observers, no obstacles,
    the robot inside an obstacle, a goal inside an obstacle.
    """
    n_goals = int(rng.integers(1, config.max_goals + 1))
    goals = rng.uniform(-6, 6, (n_goals, 2))
    robot = rng.uniform(-6, 6, 2)
    roll = rng.random(8)
    if roll[0] < 0.1:
        robot = goals[0].copy()  # robot on a goal
    if roll[1] < 0.1 and n_goals > 1:
        goals[1] = goals[0]  # coincident goals
    n_obs = int(rng.integers(0, config.max_observers + 1)) if roll[2] > 0.1 else 0
    observers = np.c_[rng.uniform(-6, 6, (n_obs, 2)), rng.uniform(-np.pi, np.pi, n_obs),
                      rng.uniform(0.05, 2 * np.pi, n_obs)]
    if roll[3] < 0.1 and n_obs:
        observers[0, :2] = robot  # robot on the observer
    n_c = int(rng.integers(0, config.max_circles + 1)) if roll[4] > 0.1 else 0
    circles = np.c_[rng.uniform(-6, 6, (n_c, 2)), rng.uniform(0.0, 1.0, n_c)]
    if roll[5] < 0.1 and n_c:
        circles[0, :2] = robot  # robot inside an obstacle
    n_s = int(rng.integers(0, config.max_segments + 1)) if roll[6] > 0.1 else 0
    segs = rng.uniform(-6, 6, (n_s, 4))
    if n_s and roll[7] < 0.2:
        segs[0, 2:] = segs[0, :2]  # a zero-length wall
    cvel = rng.normal(0, 0.3, (n_c, 2)) * (rng.random((n_c, 1)) < 0.3)
    # where the delivery began: here, somewhere behind, or on a goal
    origin = robot if roll[0] < 0.4 else (goals[0] if roll[0] > 0.9 else robot + rng.normal(0, 3, 2))
    return make_scene(config, goals=goals, target=int(rng.integers(0, n_goals)), robot_xy=robot,
                      robot_yaw=float(rng.uniform(-np.pi, np.pi)),
                      robot_vel=rng.normal(0, 0.2, 2) if rng.random() < 0.5 else np.zeros(2),
                      observers=observers, circles=circles, circle_vel=cvel, segments=segs,
                      robot_radius=float(rng.uniform(0.0, 0.5)), arrive_distance=float(rng.uniform(0.05, 1.5)),
                      origin_xy=origin)


def stack_scenes(scenes: list[Scene]) -> Scene:
    """Stack scenes of one config along a new leading axis (for ``vmap``)."""
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *scenes)


def batched_planner(config: PlannerConfig):
    """``f(scenes, weights) -> Plan`` vmapped over a stacked batch of scenes (cold starts)."""
    t1 = config.horizon + 1
    wp = jnp.zeros((t1, 2), jnp.float32)
    we = jnp.zeros((config.max_goals, t1, 2), jnp.float32)

    @xla.jit
    def f(scenes, weights):
        return jax.vmap(lambda s: plan_step(s, weights, wp, we, jnp.asarray(False), jnp.asarray(0.0),
                                            config=config))(scenes)

    return f


def fuzz_planner(n: int, *, seed: int = 0, batch: int = 256, config: PlannerConfig | None = None,
                 progress: bool = False) -> dict:
    """Run ``n`` random scenes through the vmapped planner and count non-finite outputs.

    Returns:
        dict with ``n``, ``nonfinite`` (plans with any non-finite path or cost), ``fallback``
        (plans whose status is NONFINITE_FALLBACK), ``seconds`` and ``rate`` (plans/s, after compiling).
    """
    config = config or FUZZ_CONFIG
    rng = np.random.default_rng(seed)
    weights = make_weights()
    f = batched_planner(config)
    nonfinite = fallback = 0
    done = 0
    elapsed = 0.0
    bar = tqdm(total=-(-n // batch), desc="fuzz", unit="batch", disable=not progress, dynamic_ncols=True)
    while done < n:
        k = min(batch, n - done)
        scenes = stack_scenes([random_scene(rng, config) for _ in range(batch)])  # fixed batch: one compile
        t0 = time.perf_counter()
        plans = jax.block_until_ready(f(scenes, weights))
        if done > 0:
            elapsed += time.perf_counter() - t0
        path = np.asarray(plans.path)[:k]
        costs_ok = np.all(np.stack([np.isfinite(np.asarray(v)[:k]) for v in plans.costs.values()]), axis=0)
        finite = np.all(np.isfinite(path), axis=(1, 2)) & costs_ok
        nonfinite += int(np.sum(~finite))
        fallback += int(np.sum(np.asarray(plans.status)[:k] == Status.NONFINITE_FALLBACK))
        done += k
        bar.set_postfix_str(f"{done}/{n} scenes, {nonfinite} non-finite", refresh=False)
        bar.update(1)
    bar.close()
    timed = max(done - batch, 1)
    return {"n": done, "nonfinite": nonfinite, "fallback": fallback, "seconds": elapsed,
            "rate": timed / elapsed if elapsed > 0 else float("nan")}
