"""Planner benchmarks: cold start, warm replan latency, batched plans per second.

Run ``python benchmarks/bench_planner.py``; it prints a markdown table. ``run()`` returns the rows.

* **cold first plan** — a fresh process with the persistent compilation cache off: import, load the
  scenario, trace + compile + first plan (``LegibilityPlanner.warmup``). Also with a warm cache, before
  (tracing and lowering ``plan_step`` again) and after the exported program (:mod:`legibot_jax.aot`).
* **warm replan** — ``planner.plan(scene, weights, warm_start=prev, elapsed=0.2)`` on
  restaurant-s1-target0 (w = 20 and w = 40) and on scenes with 2, 4 and 8 goals, median and p95.
* **batched plans/s** — ``jax.vmap`` of the planner over 256 (λ_sim, λ_fov) pairs, cold starts; also with the
  legible starts pruned to 3 and 2 lanes (``prune_keep``).
* **goals rows** (issue 11, :func:`goals_rows`) — the default against core v3 (7bca162: every circle slot
  computed, :class:`_CoreV3`), the previous core and the Newton / scan levers on
  restaurant-s1, interleaved round by round in one process; toy-two-goals; 0/25/100/400 wall segments
  (baked grid: flat); one isolated Adam iteration of each kind of lane, core v3 against the default
  (:func:`step_rows`); the trace / lower / compile split.
* **split rows** (:func:`split_rows`, ``--split-only``) — a warm replan's fixed work against one warm
  iteration, from ``warm_iters`` = 1 and 20 run in alternated blocks.
* **XLA rows** (:func:`xla_rows`, ``--xla-only``) — first plan, backend compile and warm replan under XLA's
  defaults, the package's compile options (:mod:`legibot_jax.xla`) and those with ``-O0``, in fresh alternated
  processes.
* **shared rows** (:func:`shared_rows`, ``--shared-only``) — the terms reading the path's clearances and O*'s view
  once (``CostContext.clearance`` / ``view``) against each term reading its own: warm replans on toy-two-goals and
  restaurant-s1 and batched cold plans, the two programs alternated in one process.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import legibot_jax as lj
from legibot_jax.optimize import plan_step

COLD = r"""
import time, os
t0 = time.perf_counter()
import legibot_jax as lj
scn = lj.load_scenario("restaurant-s1-target0")
p = lj.LegibilityPlanner(scn.config)
t1 = time.perf_counter()
p.warmup(scn.scene, scn.weights)
t2 = time.perf_counter()
print(t1 - t0, t2 - t1)
"""


def _cold(cache: str | None, exported: bool = True) -> tuple[float, float]:
    """(import + load s, first plan s) of a fresh process; with ``cache`` the persistent cache (and, if
    ``exported``, the planner's exported programs, :mod:`legibot_jax.aot`) in that folder."""
    env = dict(os.environ, LEGIBOT_JAX_CACHE="off")
    code = COLD
    if cache:
        off = "" if exported else "from legibot_jax import aot\naot.disable()\n"
        code = COLD.replace("import legibot_jax as lj\n", "import legibot_jax as lj\nfrom legibot_jax.cli import enable_compilation_cache\n"
                            f"os.environ['LEGIBOT_JAX_CACHE'] = {cache!r}\nenable_compilation_cache()\n{off}", 1)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    a, b = map(float, out.stdout.split())
    return a, b


def _latency(planner, scene, weights, n=60):
    prev = jax.block_until_ready(planner.plan(scene, weights))
    scene = scene._replace(robot_vel=(prev.path[1] - prev.path[0]) / planner.config.dt)  # moving: not stalled
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        prev = jax.block_until_ready(planner.plan(scene, weights, warm_start=prev, elapsed=0.2))
        ts.append(time.perf_counter() - t0)
    return np.median(ts) * 1e3, np.percentile(ts, 95) * 1e3


def _goals_scene(n_goals: int):
    scn = lj.load_scenario("restaurant-s1-target0")
    xs = np.linspace(-2.5, 2.5, n_goals)
    goals = tuple(lj.scenario.Goal(f"g{i}", np.array([x, -5.2]), i == 0) for i, x in enumerate(xs))
    import dataclasses

    scn = dataclasses.replace(scn, goals=goals, planner={"max_goals": max(4, n_goals)})
    return scn


def _walls_scene(n_walls: int):
    """toy-two-goals inside a 12 m room with ``n_walls`` short random wall segments outside the robot's corridor."""
    import dataclasses

    scn = lj.load_scenario("toy-two-goals")
    rng = np.random.default_rng(n_walls)
    room = np.array([[-6, -6, 6, -6], [6, -6, 6, 6], [6, 6, -6, 6], [-6, 6, -6, -6]], float)
    a = rng.uniform(-5.5, 5.5, (max(n_walls - 4, 0), 2))
    a[:, 1] = np.where(np.abs(a[:, 1]) < 2.5, a[:, 1] + np.sign(a[:, 1] + 1e-9) * 2.5, a[:, 1])
    b = a + rng.normal(0, 0.4, a.shape)
    segs = np.concatenate([room, np.c_[a, b]])[:n_walls] if n_walls else np.zeros((0, 4))
    return dataclasses.replace(scn, segments=segs, planner={"max_segments": 512})


def _split(cfg, scene, weights) -> tuple[float, float, float]:
    """Trace, lower and compile seconds of ``plan_step`` for ``cfg`` (in-process, no cache)."""
    t1 = cfg.horizon + 1
    args = (scene, weights, jnp.zeros((t1, 2)), jnp.zeros((cfg.max_goals, t1, 2)), jnp.asarray(False),
            jnp.asarray(0.0))
    t0 = time.perf_counter()
    tr = plan_step.trace(*args, config=cfg)
    t1_ = time.perf_counter()
    lo = tr.lower()
    t2 = time.perf_counter()
    lo.compile()
    return t1_ - t0, t2 - t1_, time.perf_counter() - t2


class _Legacy:
    """The previous core's warm replan: no per-lane warm starts (one extra lane holds the shifted previous
    path; the other starts are fresh), per-lane ``while_loop`` convergence, 80 warm iterations."""

    def __init__(self, cfg):
        self.config = cfg.replace(loop="while", warm_iters=80)
        t1 = cfg.horizon + 1
        self._cold = (jnp.zeros((t1, 2)), jnp.zeros((cfg.max_goals, t1, 2)), jnp.asarray(False), jnp.asarray(0.0))

    def plan(self, scene, weights, warm_start=None, elapsed=0.0):
        if warm_start is None:
            return plan_step(scene, weights, *self._cold, config=self.config)
        return plan_step(scene, weights, warm_start.path, warm_start.expected_paths, jnp.asarray(True),
                         jnp.asarray(elapsed, jnp.float32), config=self.config)


_V3_STEP = jax.jit(plan_step.__wrapped__, static_argnames=("config",))  # its own cache: traced with every circle slot


class _CoreV3(lj.LegibilityPlanner):
    """The core at 7bca162 (planner core v3): the same program, but every circle slot of the clearances is computed
    masked, forward and backward, whether or not one is live. Reproduced by tracing a separate ``jit`` of
    ``plan_step`` with :func:`legibot_jax.cost_primitives.any_circle` forced to True: the terms then take the
    circle branch of their ``lax.cond`` always, the previous arithmetic (plus one cond)."""

    def plan(self, scene, weights, warm_start=None, elapsed=None):
        import legibot_jax.costs as costs_mod
        import legibot_jax.cost_primitives as prim

        if warm_start is None:
            args = (self._cold_path, self._cold_expected, self._false, jnp.asarray(0.0, jnp.float32),
                    self._cold_lanes, self._zero)
        else:
            args = (warm_start.path, warm_start.expected_paths, self._true,
                    jnp.asarray(self.config.dt if elapsed is None else elapsed, jnp.float32),
                    warm_start.candidates, warm_start.start)
        saved = prim.any_circle, costs_mod.any_circle
        prim.any_circle = costs_mod.any_circle = lambda scene: jnp.asarray(True)
        try:
            return _V3_STEP(scene, weights, *args, config=self.config)
        finally:
            prim.any_circle, costs_mod.any_circle = saved


def _interleaved(planners: dict, scene, weights, rounds: int = 30) -> dict:
    """Warm-replan latency of several planners on one scene (or a dict: name → that planner's scene, for other
    capacities), interleaved round by round: name → (median ms, p95 ms, iters).

    The robot moves at the first plan's initial velocity (a robot at rest short of its goal has stalled and
    gets a cold replan, :func:`legibot_jax.optimize.stalled`).
    """
    scenes = scene if isinstance(scene, dict) else {k: scene for k in planners}  # a scene per capacity
    prev = {k: jax.block_until_ready(p.plan(scenes[k], weights)) for k, p in planners.items()}
    first = next(iter(prev.values()))
    dt = next(iter(planners.values())).config.dt
    scenes = {k: s._replace(robot_vel=(first.path[1] - first.path[0]) / dt) for k, s in scenes.items()}
    ts = {k: [] for k in planners}
    its = {k: [] for k in planners}
    for r in range(rounds + 1):  # round 0 is not timed: a first warm call may compile (the previous core's does)
        for k, p in planners.items():
            t0 = time.perf_counter()
            prev[k] = jax.block_until_ready(p.plan(scenes[k], weights, warm_start=prev[k], elapsed=0.2))
            if r:
                ts[k].append(time.perf_counter() - t0)
                its[k].append(int(prev[k].iterations))
    return {k: (np.median(ts[k]) * 1e3, np.percentile(ts[k], 95) * 1e3, float(np.median(its[k]))) for k in planners}


BEFORE = "before: previous core (while, 80 warm iterations, one warm lane)"
V3 = "before: core v3 at 7bca162 (every circle slot computed)"
CAP4 = "before: goal capacity 4 (PlannerConfig's default; the scenario's config now fits its 2 goals)"
WARM24 = "lever: warm_iters=24, the default before 2026-12-21"


def step_rows(name: str = "restaurant-s1-target0", n: int = 100, rounds: int = 15) -> list[dict]:
    """Cost of one Adam iteration, isolated: ``n`` iterations of the legible lanes (fresh starts + the warm lane) and
    of the task lanes in a jitted ``fori_loop`` with the scene traced, core v3 (every circle slot) against the
    default, alternated; min and median over ``rounds`` per iteration."""
    import legibot_jax.cost_primitives as prim
    import legibot_jax.costs as costs_mod
    from legibot_jax.optimize import _adam_lanes, _with_robot

    scn = lj.load_scenario(name)
    cfg = scn.config
    sc, w = scn.build_scene(cfg), scn.weights
    plan = jax.block_until_ready(lj.LegibilityPlanner(cfg).plan(sc, w))
    xl = jnp.concatenate([plan.candidates, plan.path[None]])[:, 1:]
    xt = plan.expected_paths[:, 1:]
    empty = jnp.zeros((0, cfg.horizon + 1, 2), jnp.float32)

    def make():
        @jax.jit
        def legible(x, sc, w, exp):
            ctx = costs_mod.CostContext(sc.goals[sc.target], exp)
            return _adam_lanes(lambda y, a: costs_mod.legible_cost(_with_robot(sc, y), sc, w, ctx, cfg), x, None, cfg, n)[0]

        @jax.jit
        def task(x, sc, w, exp):
            return _adam_lanes(lambda y, g: costs_mod.task_cost(_with_robot(sc, y), sc, w, costs_mod.CostContext(g, empty),
                                                                cfg), x, sc.goals, cfg, n)[0]
        return legible, task

    fns = {}
    for label in ("core v3", "after"):
        leg, task = make()
        saved = prim.any_circle, costs_mod.any_circle
        if label == "core v3":
            prim.any_circle = costs_mod.any_circle = lambda scene: jnp.asarray(True)
        try:  # trace (and compile) now, under the patch
            jax.block_until_ready(leg(xl, sc, w, plan.expected_paths))
            jax.block_until_ready(task(xt, sc, w, plan.expected_paths))
        finally:
            prim.any_circle, costs_mod.any_circle = saved
        fns[f"legible lanes ({xl.shape[0]}), {label}"] = (leg, xl)
        fns[f"task lanes ({xt.shape[0]}), {label}"] = (task, xt)
    ts = {k: [] for k in fns}
    for _ in range(rounds):
        for k, (f, x) in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f(x, sc, w, plan.expected_paths))
            ts[k].append((time.perf_counter() - t0) / n * 1e6)
    return [{"benchmark": f"one Adam iteration, isolated, {name}, {k}", "value": float(np.min(v)), "unit": "µs",
             "note": f"min of {rounds} × {n} iterations; median {np.median(v):.0f} µs (alternated with core v3)"}
            for k, v in ts.items()]


def goals_rows(quick: bool = False) -> list[dict]:
    """Issue 11's goals table: warm replans (before/after pair in one process, interleaved), the levers, walls
    flatness, the trace / lower / compile split."""
    rows = []
    rounds = 10 if quick else 30
    for name in ("restaurant-s1-target0", "toy-two-goals"):
        scn = lj.load_scenario(name)
        cfg = scn.config
        variants = {BEFORE: _Legacy(cfg), V3: _CoreV3(cfg.replace(warm_iters=24)),  # core v3 ran 24 warm iterations
                    "after: default": lj.LegibilityPlanner(cfg)}
        if not quick and name.startswith("restaurant"):
            variants.update({
                "lever: warm_start=lanes (every lane from its own previous result)": lj.LegibilityPlanner(cfg.replace(warm_start="lanes")),
                "lever: default but warm_iters=80 (no iteration cut)": lj.LegibilityPlanner(cfg.replace(warm_iters=80)),
                "lever: default but loop=while": lj.LegibilityPlanner(cfg.replace(loop="while")),
                "lever: default but loop=scan": lj.LegibilityPlanner(cfg.replace(loop="scan")),
                "reference: optimizer=newton": lj.LegibilityPlanner(cfg.replace(optimizer="newton")),
            })
        if not quick:
            variants[WARM24] = lj.LegibilityPlanner(cfg.replace(warm_iters=24))
        scene = scn.build_scene(cfg)
        scenes = {k: scene for k in variants}
        if not quick:  # the scenario's goal capacity (its own count) against the PlannerConfig default of 4
            variants[CAP4] = lj.LegibilityPlanner(cfg.replace(max_goals=4))
            scenes[CAP4] = scn.build_scene(variants[CAP4].config)
        res = _interleaved(variants, scenes, scn.weights, rounds=rounds)
        goal = "median ≤ 2 ms, p95 ≤ 4 ms" if name.startswith("restaurant") else "≤ 1 ms"
        for k, (med, p95, it) in res.items():
            rows.append({"benchmark": f"warm replan, {name}, w=20, {k}", "value": med, "unit": "ms",
                         "note": f"p95 {p95:.1f} ms, {it:.0f} iterations per optimisation; "
                                 f"×{res[BEFORE][0] / med:.1f} faster than before, ×{res[V3][0] / med:.2f} "
                                 f"than core v3 (goal: {goal})"})
    rows += step_rows(rounds=5 if quick else 15)
    walls = {n: _walls_scene(n) for n in (0, 25, 100, 400)}
    wcfg = walls[400].config  # one grid shape holds every wall count: one compiled program
    planner = lj.LegibilityPlanner(wcfg)
    lat = {}
    for n, s in walls.items():
        lat[n] = _interleaved({"p": planner}, s.build_scene(wcfg), s.weights, rounds=rounds)["p"]
    for n, (med, p95, it) in lat.items():
        rows.append({"benchmark": f"warm replan, {n} wall segments", "value": med, "unit": "ms",
                     "note": f"p95 {p95:.1f} ms; ×{med / lat[0][0]:.2f} of 0 walls (goal: ≤ 1.2× at 400)"})
    scn = lj.load_scenario("restaurant-s1-target0")
    cfg = scn.config
    for name, c in (("default", cfg), ("before (loop=while)", cfg.replace(loop="while"))):
        tr, lo, co = _split(c, scn.build_scene(cfg), scn.weights)
        rows.append({"benchmark": f"plan_step trace / lower / compile, {name}", "value": tr + lo + co, "unit": "s",
                     "note": f"trace {tr:.2f} s, lower {lo:.2f} s, compile {co:.2f} s"})
    return rows


def batched_rows(scn, n: int = 256) -> list[dict]:
    """Plans per second of ``jax.vmap`` over ``n`` (λ_sim, λ_fov) pairs from cold starts, before and after, and
    with the legible starts pruned (``PlannerConfig.prune_keep``; alternated, best of 3 each)."""
    cfg = scn.config
    t1 = cfg.horizon + 1
    wp, we = jnp.zeros((t1, 2)), jnp.zeros((cfg.max_goals, t1, 2))
    side = int(round(n ** 0.5))
    grid = jnp.stack(jnp.meshgrid(jnp.linspace(0.0, 60.0, side), jnp.linspace(0.0, 20.0, side)), -1).reshape(-1, 2)
    base = scn.weights

    def make(c):
        @jax.jit
        def batched(scene, lam):
            ws = jax.vmap(lambda l: base._replace(lambda_sim=l[0], lambda_fov=l[1]))(lam)
            return jax.vmap(lambda w: plan_step(scene, w, wp, we, jnp.asarray(False), jnp.asarray(0.0), config=c))(ws)
        return batched

    c16 = cfg.replace(max_circles=16)
    fns = {BEFORE: (make(cfg.replace(loop="while")), scn.scene),
           "16 circle slots (the capacity before Scenario.config fitted it, 2026-12-21)": (make(c16), scn.build_scene(c16)),
           f"after: default ({cfg.max_circles} circle slots)": (make(cfg), scn.scene),
           "prune_keep = 3 (cold starts pruned to 3 lanes after 20 of 80 iterations)": (make(cfg.replace(prune_keep=3)),
                                                                                      scn.scene),
           "prune_keep = 2": (make(cfg.replace(prune_keep=2)), scn.scene)}
    best = {k: np.inf for k in fns}
    for k, (f, sc) in fns.items():
        jax.block_until_ready(f(sc, grid))
    for _ in range(3):
        for k, (f, sc) in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f(sc, grid))
            best[k] = min(best[k], time.perf_counter() - t0)
    return [{"benchmark": f"batched plans/s, vmap over {grid.shape[0]} (λ_sim, λ_fov), {k}", "value": grid.shape[0] / t,
             "unit": "plans/s", "note": f"cold starts ({cfg.task_iters} + {cfg.legible_iters} iterations), w=20 "
                                        "(goal ≥ 2,000)"} for k, t in best.items()]


@contextlib.contextmanager
def _terms_read_their_own():
    """While active, traces see the terms of before 2026-12-25 (twenty-sixth session): each reads the path's
    clearances and O*'s view itself (``costs._shared`` hands them nothing)."""
    import legibot_jax.costs as costs_mod

    saved = costs_mod._shared
    costs_mod._shared = lambda path, scene, weights, ctx, *rest: ctx
    try:
        yield
    finally:
        costs_mod._shared = saved


def _cold_args(cfg) -> tuple:
    """``plan_step``'s arguments after ``(scene, weights)`` for a cold plan, as ``LegibilityPlanner.plan`` passes them."""
    p = lj.LegibilityPlanner(cfg)
    return p._cold_path, p._cold_expected, p._false, np.float32(0.0), p._cold_lanes, p._zero


def shared_rows(names=("toy-two-goals", "restaurant-s1-target0"), rounds: int = 10, block: int = 50,
                n: int = 256) -> list[dict]:
    """The terms reading the clearances and the view once (``CostContext.clearance`` / ``view``) against each term
    reading its own: ``plan_step`` traced twice in one process, warm replans alternated block by block (medians of
    ``block``, the robot moving), and batched cold plans (vmap over ``n`` (λ_sim, λ_fov)) alternated round by round."""
    from legibot_jax import xla

    raw = plan_step._fun
    variants = {"terms read their own (before)": _terms_read_their_own, "shared (now)": contextlib.nullcontext}

    def fresh():  # a new jit of the same function: its own trace, under the context active at its first call
        return jax.jit(lambda *a, **k: raw(*a, **k), static_argnames=("config",),
                       compiler_options=xla.compiler_options())

    rows = []
    for name in names:
        scn = lj.load_scenario(name)
        cfg, w = scn.config, scn.weights
        cold = _cold_args(cfg)
        fns, first = {}, None
        for k, ctx in variants.items():
            with ctx():
                fns[k] = fresh()
                first = jax.block_until_ready(fns[k](scn.scene, w, *cold, config=cfg))
        scene = scn.scene._replace(robot_vel=(first.path[1] - first.path[0]) / cfg.dt)  # moving: not stalled
        meds = {k: [] for k in fns}
        prev = {k: first for k in fns}
        for _ in range(rounds):
            for k, f in fns.items():
                ts = []
                for i in range(block):
                    q = prev[k] if i % 10 else first  # back to the first plan now and then: the robot stays put
                    t0 = time.perf_counter()
                    prev[k] = jax.block_until_ready(f(scene, w, q.path, q.expected_paths, np.bool_(True),
                                                      np.float32(0.2), q.candidates, q.start, config=cfg))
                    ts.append(time.perf_counter() - t0)
                meds[k].append(np.median(ts) * 1e3)
        for k in fns:
            rows.append({"benchmark": f"warm replan, {name}, {k}", "value": float(np.median(meds[k])), "unit": "ms",
                         "note": f"median of {rounds} block medians ({block} replans each), range "
                                 f"{min(meds[k]):.3f}–{max(meds[k]):.3f}"})
    scn = lj.load_scenario("restaurant-s1-target0")
    cfg, base = scn.config, scn.weights
    cold = _cold_args(cfg)
    side = int(round(n ** 0.5))
    lam = jnp.stack(jnp.meshgrid(jnp.linspace(0.0, 80.0, side), jnp.linspace(0.0, 4.0, side)), -1).reshape(-1, 2)
    batched = {}
    for k, ctx in variants.items():
        def plans(lam):  # a new function per variant: its own trace
            return jax.vmap(lambda l: raw(scn.scene, base._replace(lambda_sim=l[0], lambda_fov=l[1]), *cold,
                                          config=cfg).path)(lam)
        with ctx():
            batched[k] = jax.jit(plans, compiler_options=xla.compiler_options())
            jax.block_until_ready(batched[k](lam))
    rates = {k: [] for k in batched}
    for _ in range(max(3, rounds // 2)):
        for k, f in batched.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f(lam))
            rates[k].append(lam.shape[0] / (time.perf_counter() - t0))
    for k, r in rates.items():
        rows.append({"benchmark": f"batched plans/s, vmap over {lam.shape[0]} (λ_sim, λ_fov), {k}",
                     "value": float(np.median(r)), "unit": "plans/s",
                     "note": f"cold ({cfg.task_iters} + {cfg.legible_iters} iterations), range {min(r):.0f}–{max(r):.0f}"})
    return rows


def cold_rows() -> list[dict]:
    """Fresh processes: the first plan without a cache, then with a warm persistent cache before (tracing and
    lowering again) and after the exported program (:mod:`legibot_jax.aot`), alternated."""
    import tempfile

    rows = []
    with tempfile.TemporaryDirectory() as cache:
        imp, first = _cold(None)
        rows.append({"benchmark": "cold first plan (no cache)", "value": first, "unit": "s",
                     "note": f"trace+compile+plan; import+load {imp:.2f} s"})
        _cold(cache)  # fill the cache (both the exported program and the executable)
        _cold(cache, exported=False)
        second = {True: [], False: []}
        for _ in range(3):  # alternated: before (trace + lower + cache fetch) and after (the stored executable)
            for e in (False, True):
                second[e].append(_cold(cache, exported=e)[1])
        for e, label in ((False, "before: trace + lower + cache fetch"),
                         (True, "after: exported program and its executable (aot)")):
            rows.append({"benchmark": f"first plan, persistent cache warm, {label}", "value": float(np.median(second[e])),
                         "unit": "s", "note": "what a second CLI run pays (median of 3, alternated; goal ≤ 0.5 s)"})
    return rows


def split_rows(names=("restaurant-s1-target0", "toy-two-goals"), rounds: int = 6, block: int = 50) -> list[dict]:
    """A warm replan's fixed work against its iterations: ``warm_iters`` = 1 and 20, in blocks.

    Each planner runs ``block`` warm replans in a row (:func:`_latency`), the two alternate block by block
    ``rounds`` times, and the medians of the block medians give t(1) and t(20). Then one iteration (task and
    legible lanes) costs (t(20) − t(1)) / 19 and the fixed work (straight lines, starts, shifts, each loop's
    last trip, which only evaluates f, the exact breakdown, clearances, dispatch) t(1) minus one iteration.
    Blocks, not call-by-call interleaving: switching programs on every call leaves each call's caches cold and
    inflates the fixed part.
    """
    rows = []
    for name in names:
        scn = lj.load_scenario(name)
        planners = {k: lj.LegibilityPlanner(scn.config.replace(warm_iters=k)) for k in (1, 20)}
        meds = {k: [] for k in planners}
        for _ in range(rounds):
            for k, p in planners.items():
                meds[k].append(_latency(p, scn.scene, scn.weights, n=block)[0])
        t1, t20 = (float(np.median(meds[k])) for k in (1, 20))
        it = (t20 - t1) / 19
        rows.append({"benchmark": f"warm replan split, {name}: fixed work", "value": t1 - it, "unit": "ms",
                     "note": f"{100 * (t1 - it) / t20:.0f} % of the default's {t20:.2f} ms (20 warm iterations); "
                             f"t(1) = {t1:.3f} ms, block medians of {block}, {rounds} rounds alternated"})
        rows.append({"benchmark": f"warm replan split, {name}: one warm iteration (task + legible lanes)",
                     "value": it * 1e3, "unit": "µs", "note": "(t(20) − t(1)) / 19"})
    return rows


XLA_PROBE = r"""
import sys, time
import jax
from jax import monitoring
compile_s = []
monitoring.register_event_duration_secs_listener(
    lambda name, d, **kw: compile_s.append(d) if name.endswith("backend_compile_duration") else None)
sys.path.insert(0, BENCH_DIR)
from bench_planner import _latency, lj
scn = lj.load_scenario("restaurant-s1-target0")
p = lj.LegibilityPlanner(scn.config)
t1 = time.perf_counter()
jax.block_until_ready(p.plan(scn.scene, scn.weights))
t2 = time.perf_counter()
print(t2 - t1, sum(compile_s), _latency(p, scn.scene, scn.weights, n=200)[0] / 1e3)
"""

#: XLA:CPU settings measured by :func:`xla_rows` (README "Benchmarks"): ``(label, environment)``. The package's
#: default is ``LEGIBOT_JAX_XLA=fast-compile`` (:mod:`legibot_jax.xla`: fusion emitters off, per program); the last
#: adds ``-O0`` through ``XLA_FLAGS`` and compiles fastest and plans slowest.
XLA_SETTINGS = (
    ("XLA's defaults (LEGIBOT_JAX_XLA=default)", {"LEGIBOT_JAX_XLA": "default"}),
    ("fusion emitters off (LEGIBOT_JAX_XLA=fast-compile, the default)", {"LEGIBOT_JAX_XLA": "fast-compile"}),
    ("fusion emitters off and --xla_backend_optimization_level=0",
     {"LEGIBOT_JAX_XLA": "fast-compile", "XLA_FLAGS": "--xla_backend_optimization_level=0"}),
)


def xla_rows(settings=XLA_SETTINGS, rounds: int = 3) -> list[dict]:
    """First plan, its backend compile and the warm replan under each XLA:CPU setting.

    Each setting runs in fresh processes (``XLA_FLAGS`` is read when the backend starts), cache off,
    alternated ``rounds`` times on restaurant-s1-target0; medians of the rounds, and the warm replan is the
    median of 200 in each process. An option the installed jaxlib does not know aborts its process; its row
    then says so.
    """
    runs = {label: [] for label, _ in settings}
    for _ in range(rounds):
        for label, over in settings:
            env = dict(os.environ, LEGIBOT_JAX_CACHE="off", **{k: v for k, v in over.items() if k != "XLA_FLAGS"})
            env["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + over.get("XLA_FLAGS", "")).strip()
            code = XLA_PROBE.replace("BENCH_DIR", repr(os.path.dirname(os.path.abspath(__file__))))
            out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
            runs[label].append(tuple(map(float, out.stdout.split())) if out.returncode == 0 else None)
    rows = []
    for label, rs in runs.items():
        ok = [r for r in rs if r is not None]
        if not ok:
            rows.append({"benchmark": f"XLA setting {label}", "value": float("nan"), "unit": "s",
                         "note": "the process failed (an option this jaxlib does not know aborts it)"})
            continue
        first, comp, warm = (float(np.median([r[i] for r in ok])) for i in range(3))
        rows.append({"benchmark": f"first plan, {label}", "value": first, "unit": "s",
                     "note": f"backend compile {comp:.2f} s; warm replan median {warm * 1e3:.2f} ms; "
                             f"{len(ok)} fresh processes, alternated, cache off"})
    return rows


def run(quick: bool = False) -> list[dict]:
    dev = jax.devices()[0].device_kind
    rows = goals_rows(quick)
    rows += split_rows(rounds=3 if quick else 6)
    rows += cold_rows()
    rows += xla_rows(rounds=2 if quick else 3)
    rows += shared_rows(rounds=4 if quick else 10)
    scn = lj.load_scenario("restaurant-s1-target0")
    for w in (20, 40):
        cfg = scn.config.replace(horizon=w)
        p = lj.LegibilityPlanner(cfg)
        med, p95 = _latency(p, scn.build_scene(cfg), scn.weights)
        rows.append({"benchmark": f"warm replan, restaurant-s1, w={w}", "value": med, "unit": "ms",
                     "note": f"p95 {p95:.1f} ms"})
    for g in (2, 4, 8):
        s = _goals_scene(g)
        p = lj.LegibilityPlanner(s.config)
        med, p95 = _latency(p, s.scene, s.weights)
        rows.append({"benchmark": f"warm replan, {g} goals (capacity {s.config.max_goals})", "value": med,
                     "unit": "ms", "note": f"p95 {p95:.1f} ms"})
    rows += batched_rows(scn)
    for r in rows:
        r["device"] = dev
    return rows


if __name__ == "__main__":
    import argparse

    from _table import markdown

    ap = argparse.ArgumentParser()
    ap.add_argument("--goals-only", action="store_true", help="only issue 11's goals rows")
    ap.add_argument("--quick", action="store_true", help="fewer rounds and variants")
    ap.add_argument("--split-only", action="store_true", help="only the fixed-work / per-iteration split")
    ap.add_argument("--xla-only", action="store_true", help="only the XLA:CPU options (fresh processes)")
    ap.add_argument("--shared-only", action="store_true",
                    help="only the terms reading the clearances and the view once, against each reading its own")
    a = ap.parse_args()
    if a.shared_only:
        print(markdown(shared_rows(rounds=4 if a.quick else 10)))
    elif a.xla_only:
        print(markdown(xla_rows(rounds=2 if a.quick else 3)))
    elif a.split_only:
        print(markdown(split_rows(rounds=3 if a.quick else 6)))
    else:
        print(markdown(goals_rows(a.quick) + cold_rows() if a.goals_only else run(a.quick)))
