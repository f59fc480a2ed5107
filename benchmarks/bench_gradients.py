"""The closed-loop objective's gradient, through the plans' iterations against implicit plan derivatives.

The objective is the one ``legibot tune --refine gradient`` climbs (:func:`legibot_jax.rollout.objective`,
J = mean L_soft − μ·overhead, μ = 0.5), on ``tests/test_sweep.py``'s two scenes and small planner
(head-turn and crossing-pedestrian, w = 8, 30 iterations), base detour 1. For each
``PlannerConfig.derivative`` it prints the trace / lower / compile split of ``objective_grad_fn``'s program
(no persistent cache), the time of one call, and dJ/d(λ_sim, λ_fov) at three points, with central differences
of J (steps 0.3, 0.03, 0.003) from the same program beside them.

Usage: ``python benchmarks/bench_gradients.py [implicit] [unrolled]`` (default both, in this order, in one
process: the second traces with the first one's caches warm).
"""

from __future__ import annotations

import os
import sys
import time

os.environ.setdefault("LEGIBOT_JAX_CACHE", "off")

POINTS = ((3.0, 0.5), (1.5, 0.5), (3.0, 1.0))
STEPS = (0.3, 0.03, 0.003)


def run(mode: str) -> list[str]:
    import jax
    import jax.numpy as jnp
    import numpy as np

    import legibot_jax as lj
    from legibot_jax.rollout import RolloutConfig, _objective_grad, axis_indices, default_steps, rollout_scene, stack
    from legibot_jax.sweep import common_config

    scns = [lj.load_scenario(n) for n in ("head-turn", "crossing-pedestrian")]
    cfg = common_config(scns).replace(horizon=8, task_iters=30, legible_iters=30, derivative=mode)
    rcfg = RolloutConfig(cfg)
    steps = int(default_steps(scns, rcfg))
    scenes, weights = stack([rollout_scene(s, rcfg) for s in scns]), stack([s.weights for s in scns])
    base, idx = jnp.ones(len(scns), jnp.float32), axis_indices(("lambda_sim", "lambda_fov"))
    core = _objective_grad(rcfg, steps, 0.5, 1.0)
    theta = jnp.asarray(POINTS[0], jnp.float32)
    t0 = time.perf_counter()
    traced = core.trace(theta, idx, scenes, weights, base)
    t1 = time.perf_counter()
    lowered = traced.lower()
    t2 = time.perf_counter()
    fn = lowered.compile()
    t3 = time.perf_counter()
    rows = []
    for th in POINTS:
        t = time.perf_counter()
        J, g, _ = fn(jnp.asarray(th, jnp.float32), idx, scenes, weights, base)
        g = np.asarray(jax.block_until_ready(g), np.float64)
        dt = time.perf_counter() - t
        e = np.array([1.0, 0.0], np.float32)
        fd = [(float(fn(jnp.asarray(th + h * e), idx, scenes, weights, base)[0])
               - float(fn(jnp.asarray(th - h * e), idx, scenes, weights, base)[0])) / (2 * h) for h in STEPS]
        rows.append(f"| {mode} | ({th[0]}, {th[1]}) | {float(J):.4f} | ({g[0]:+.3g}, {g[1]:+.3g}) | "
                    + " / ".join(f"{v:+.3g}" for v in fd) + f" | {dt:.2f} s |")
    head = f"| {mode} | trace {t1 - t0:.1f} s, lower {t2 - t1:.1f} s, compile {t3 - t2:.1f} s | | | | |"
    return [head] + rows


def main(argv: list[str]) -> int:
    modes = argv or ["implicit", "unrolled"]
    bad = [m for m in modes if m not in ("implicit", "unrolled")]
    if bad:
        print(f"bench_gradients: modes are 'implicit' and 'unrolled', got {bad[0]!r}", file=sys.stderr)
        return 2
    print("| derivative | (λ_sim, λ_fov) | J | dJ/dθ | central differences of J in λ_sim, steps "
          + " / ".join(map(str, STEPS)) + " | one call |")
    print("|---|---|---|---|---|---|")
    for m in modes:
        for line in run(m):
            print(line, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
