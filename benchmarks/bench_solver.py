"""Solver comparison on fuzzed scenes: iterations and final C_LA of the old core's cold plan against the current one.

Run ``python benchmarks/bench_solver.py [--n 200] [--newton]``. Every solver minimises the same C_LA on the
same scenes: the expected paths are predicted once (the old configuration) and each solver then runs
:func:`~legibot_jax.optimize.optimize_legible` from the same starts (a cold plan).

* **old** — the previous core: Adam, per-lane ``while_loop`` (stops at ``tol`` or 80 iterations);
* **new** — the current default: Adam, one ``fori_loop`` of exactly ``legible_iters`` (80) over every lane;
* **pruned** — the same with ``prune_keep = 2`` (``--keep``): every lane for the first quarter (``prune_at``),
  then only the 2 lanes of lowest C_LA; ``--against new`` compares it with the default instead of with **old**;
* **newton** (``--newton``) — the damped-Newton reference, 20 iterations.

Prints, for each solver against the reference (``--against``, default the old one), the share of scenes where
its final surrogate C_LA is equal or lower within a relative tolerance ``--rtol`` (default 1e-3, i.e. 0.1 %),
strictly (rtol = 0) and bit for bit, the median and worst cost ratio, and the iterations of the winning start
(median and p95; the fixed loop always runs its cap).
"""

from __future__ import annotations

import argparse

import jax
import numpy as np

from legibot_jax import costs
from legibot_jax.fuzz import FUZZ_CONFIG, random_scene, stack_scenes
from legibot_jax.optimize import optimize_legible, predict_expected_paths
from legibot_jax.types import make_weights


def configs(newton: bool = False, newton_iters: int = 20, keep: int = 2) -> dict:
    """name → PlannerConfig of the solvers compared; ``keep`` is the pruned solver's ``prune_keep``."""
    base = FUZZ_CONFIG.replace(optimizer="adam", task_iters=80, legible_iters=80, warm_iters=20)
    out = {"old": base.replace(loop="while", warm_iters=80), "new": base, "pruned": base.replace(prune_keep=keep)}
    if newton:
        out["newton"] = FUZZ_CONFIG.replace(optimizer="newton", task_iters=newton_iters, legible_iters=newton_iters)
    return out


def compare(n: int = 200, seed: int = 1, rtol: float = 1e-3, newton: bool = False, against: str = "old",
            keep: int = 2) -> dict:
    cfgs = configs(newton, keep=keep)
    ref = cfgs["old"]  # the expected paths: one prediction for every solver
    rng = np.random.default_rng(seed)
    scenes = stack_scenes([random_scene(rng, ref) for _ in range(n)])
    weights = make_weights()

    @jax.jit
    def expected(s):
        return jax.vmap(lambda sc: predict_expected_paths(sc, weights, ref)[0])(s)

    def solve(cfg):
        @jax.jit
        def f(s, e):
            def one(sc, ex):
                plan = optimize_legible(sc, weights, ex, cfg)
                ctx = costs.CostContext(sc.goals[sc.target], ex)
                return costs.legible_cost(plan.path, sc, weights, ctx, cfg), plan.iterations, plan.status
            return jax.vmap(one)(s, e)
        return f

    exp = expected(scenes)
    res = {k: tuple(map(np.asarray, solve(c)(scenes, exp))) for k, c in cfgs.items()}
    c_old, it_old, _ = res[against]
    out = {"n": n, "rtol": rtol, "against": against, f"{against}_iters_median": float(np.median(it_old)),
           f"{against}_iters_p95": float(np.percentile(it_old, 95))}
    for k, (c, it, st) in res.items():
        if k == against:
            continue
        ok = np.isfinite(c_old) & np.isfinite(c)
        out[f"{k}_finite"] = int(ok.sum())
        out[f"{k}_equal_or_lower_pct"] = 100.0 * float(np.mean((c <= c_old + rtol * np.abs(c_old))[ok]))
        out[f"{k}_strictly_equal_or_lower_pct"] = 100.0 * float(np.mean((c <= c_old)[ok]))
        out[f"{k}_median_cost_ratio"] = float(np.median(c[ok] / np.maximum(c_old[ok], 1e-9)))
        out[f"{k}_worst_cost_ratio"] = float(np.max(c[ok] / np.maximum(c_old[ok], 1e-9)))
        out[f"{k}_iters_median"] = float(np.median(it))
        out[f"{k}_iters_p95"] = float(np.percentile(it, 95))
        out[f"{k}_bitwise_equal_pct"] = 100.0 * float(np.mean((c == c_old)[ok]))
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--rtol", type=float, default=1e-3)
    ap.add_argument("--newton", action="store_true", help="also the damped-Newton reference")
    ap.add_argument("--against", default="old", choices=("old", "new", "pruned"),
                    help="the reference solver (default old)")
    ap.add_argument("--keep", type=int, default=2, help="prune_keep of the pruned solver (default 2)")
    a = ap.parse_args()
    for k, v in compare(a.n, a.seed, a.rtol, a.newton, a.against, a.keep).items():
        print(f"{k}: {v}")
