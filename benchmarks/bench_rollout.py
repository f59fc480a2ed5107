"""Closed-loop rollout benchmarks: batched rollouts per second, a 32 × 32 closed-loop sweep, tune on a restaurant.

``run()`` returns rows ``{benchmark, value, unit, note}``; run as a script it prints them as a markdown table.
Rates exclude the compile (the first batch) unless the row says otherwise.

Environment:
    LEGIBOT_BENCH_BATCH: rollouts per batch of the sweep and tune rows, and the largest rate row (default 64).
    LEGIBOT_BENCH_BATCHES: batch sizes of the rate rows (default ``"1,8,64"``, each capped at LEGIBOT_BENCH_BATCH).
    LEGIBOT_BENCH_SWEEP_GRID: points per axis of the timed closed-loop sweep (default 32). Below 32 the
        32 × 32 time is projected from the measured rate, and the row says so.
    LEGIBOT_BENCH_TUNE_GRID: ``"NS,NF"`` points of tune's coarse grid (default ``"9,5"``; the CLI's is 33,17).
    LEGIBOT_BENCH_TUNE: "0" skips the tune row.
    LEGIBOT_BENCH_PAIR: "1" (or "slots") also times, in the same process, the rollout before its planner
        scenes were cut to ``circle_slots = 4`` discs (``RolloutConfig(circle_slots=None)``: the loop's 16) at
        every batch size of the rate rows up to 8; "safety" times the rollout without the safety filter
        (``RolloutConfig(safety=False)``, the rollout before the filter was ported); "goals" times it with the
        goal capacity of 4 that every built-in scenario planned with before its config fitted its 2 goals;
        "clearance" compiles, in the same process, the rollout with the clearance kernels of before 2026-12-22
        (fourteenth session: circle distances summed over the coordinate axis, minima over discs, walls and
        braking steps as reductions) beside today's, checks that both give the same trajectories bit for bit, and
        times the two alternately (LEGIBOT_BENCH_ROUNDS rounds of two batches each, default 3); "skip" does the
        same for the safety filter before its traced fast path (2026-12-24, seventeenth session: every candidate's
        stopping rollout at every control tick); "active" does the same for the rollout before its ended runs
        stopped planning (2026-12-24, eighteenth session: every lane of a chunk ran the optimiser's iterations
        until the chunk's last run ended, and a batch's empty slots were copies of its last run), and also
        times the 32 × 32 sweep under both, alternated (LEGIBOT_BENCH_ROUNDS // 2 rounds, at least 1, compile
        included, outputs compared); "prune" times the
        default beside successive pruning in every replan (``prune_keep = 2, prune_warm = true``), alternated
        (LEGIBOT_BENCH_ROUNDS rounds, default 2, best of each), and the sweep row projects the pruned rate; "form"
        does the same for the previous default objective (``sim_form = "default"``) beside today's (the belief
        form with its detour budget), and ``cap`` for the belief form's cap and budget before the twentieth session
        (an absolute cap of 0.6, the budget read from the detour driven) beside today's.
    LEGIBOT_BENCH_HOST_DEVICES: split the CPU into this many XLA host devices
        (``--xla_force_host_platform_device_count``, set before jax is imported) and shard every batch across
        them (the sweep's ``shard_map``); default 1.
"""

from __future__ import annotations

import contextlib
import math
import os
import platform
import sys
import time

SCENARIO = "restaurant-s1-target0"
#: The planner fields of LEGIBOT_BENCH_PAIR=prune: successive pruning of the legible starts in every replan.
PRUNED = {"prune_keep": 2, "prune_warm": True}
#: LEGIBOT_BENCH_PAIR values that alternate two planner configs: ``{pair: ((label, fields), (label, fields))}``; the
#: projected sweep row uses the second one's rate.
ALTERNATED = {
    "prune": (("the default (every lane to the end)", {}), ("prune_keep = 2, prune_warm = true", PRUNED)),
    "form": (('sim_form = "default" (the default until 2026-12-24)', {"sim_form": "default"}),
             ('the default: sim_form = "belief", belief_budget = 0.18', {})),
    "cap": (('absolute cap 0.6, driven budget (the default until the twentieth session)',
             {"belief_cap_from": "absolute", "belief_cap": 0.6, "belief_budget_from": "driven"}),
            ("the default: cap 0.5 from the prior, budget read from the plan", {})),
}
TUNE_SCENARIO = "restaurant-s2-target0"
TUNE_TARGET = 0.9
HOST_DEVICES = int(os.environ.get("LEGIBOT_BENCH_HOST_DEVICES", "1"))
if HOST_DEVICES > 1 and "jax" not in sys.modules:
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") +
                               f" --xla_force_host_platform_device_count={HOST_DEVICES}").strip()


def _machine() -> str:
    import jax

    d = jax.devices()[0]
    return f"{platform.machine()} {os.cpu_count()} cores, {len(jax.devices())} × {d.device_kind} ({d.platform})"


def _rollout_rate(batch: int, planner_kw: dict | None = None, **rollout_kw) -> dict:
    """Two batches of ``batch`` closed-loop runs over a λ grid; the second is timed (wall and process CPU time).
    ``planner_kw`` overrides fields of the scenario's planner config."""
    import numpy as np

    import legibot_jax as lj
    from legibot_jax.rollout import RolloutConfig, default_steps, rollout_fn, rollout_scene
    from legibot_jax.sweep import run_batches

    scn = lj.load_scenario(SCENARIO)
    rcfg = RolloutConfig(scn.config.replace(**(planner_kw or {})), **rollout_kw)
    steps = default_steps(scn, rcfg)
    n = 2 * batch
    ls, lf = np.linspace(0.0, 80.0, n), np.linspace(0.0, 4.0, n)[::-1]
    ws = [scn.weights._replace(lambda_sim=np.float32(a), lambda_fov=np.float32(b)) for a, b in zip(ls, lf)]
    rs = rollout_scene(scn, rcfg)
    c0 = time.process_time()
    out, timing = run_batches(rcfg.planner, [rs] * n, ws, batch_size=batch, devices=HOST_DEVICES,
                              make_fn=lambda shard: rollout_fn(rcfg, steps, True, shard))
    timing["cpu_s"] = time.process_time() - c0
    timing["arrived"] = int(np.sum(out.arrived))
    timing["mean_replans"] = float(np.mean(out.replans))
    timing["collisions"] = int(np.sum(out.collisions))
    return timing


@contextlib.contextmanager
def _reduction_clearance():
    """While active, traces see the clearance kernels of before 2026-12-22: XLA reductions over small axes."""
    import numpy as np

    import legibot_jax.control.safety as safety
    import legibot_jax.obstacles as obstacles

    def circle_distance(p, circles, velocities, times, *, xp):
        r = p[:, None] - (circles[None, :, :2] + times[:, None, None] * velocities[None])
        return xp.sqrt(xp.sum(r * r, axis=-1)) - circles[None, :, 2]

    def reduce_min(a, xp=np):
        return xp.min(a, axis=-1)

    saved = obstacles.circle_distance, obstacles.min_last, safety.min_last
    obstacles.circle_distance, obstacles.min_last, safety.min_last = circle_distance, reduce_min, reduce_min
    try:
        yield
    finally:
        obstacles.circle_distance, obstacles.min_last, safety.min_last = saved


def _keep_fastest(best: dict, key: str, timing: dict) -> None:
    """``best[key] = timing`` if it is the first or the fastest (rollouts per second) so far."""
    if key not in best or timing["plans_per_s"] > best[key]["plans_per_s"]:
        best[key] = timing


@contextlib.contextmanager
def _no_skip():
    """While active, traces see the safety filter of before 2026-12-24: every candidate rolled out at every tick."""
    import numpy as np

    import legibot_jax.control.safety as safety

    saved = safety.FAST_SLACK
    safety.FAST_SLACK = np.inf  # no bound clears an infinite slack: the cond always takes the full check
    try:
        yield
    finally:
        safety.FAST_SLACK = saved


@contextlib.contextmanager
def _plan_everything():
    """While active, traces see the rollout of before 2026-12-24 (eighteenth session): an ended run still plans
    (``plan_step`` without ``active``) and the sweep pads its last batch with copies of its last run."""
    import legibot_jax.rollout as rollout
    import legibot_jax.sweep.grid as grid

    saved = rollout.plan_step, grid.ended_item

    def plan_step(*args, active=None, **kw):
        return saved[0](*args, **kw)

    rollout.plan_step, grid.ended_item = plan_step, None
    try:
        yield
    finally:
        rollout.plan_step, grid.ended_item = saved


def _bitwise_pair(batch: int, rounds: int, before) -> tuple[dict, dict]:
    """Rollouts/s of the program traced under ``before`` (a context manager) and of today's, compiled in one
    process and timed alternately.

    Returns the best round of each (rate over ``2 * batch`` rollouts, compile excluded) and checks that both
    programs drive the same trajectories bit for bit."""
    import numpy as np

    import legibot_jax as lj
    from legibot_jax.rollout import RolloutConfig, default_steps, rollout_fn, rollout_scene
    from legibot_jax.sweep import run_batches

    scn = lj.load_scenario(SCENARIO)
    rcfg = RolloutConfig(scn.config)
    steps = default_steps(scn, rcfg)
    n = 2 * batch
    ls, lf = np.linspace(0.0, 80.0, n), np.linspace(0.0, 4.0, n)[::-1]
    ws = [scn.weights._replace(lambda_sim=np.float32(a), lambda_fov=np.float32(b)) for a, b in zip(ls, lf)]
    rs = rollout_scene(scn, rcfg)
    fns = {}

    def run(which):
        make = lambda shard: fns.setdefault((which, shard), rollout_fn.__wrapped__(rcfg, steps, True, shard))  # noqa: E731
        c0 = time.process_time()
        out, timing = run_batches(rcfg.planner, [rs] * n, ws, batch_size=batch, devices=HOST_DEVICES, make_fn=make)
        timing["cpu_s"] = time.process_time() - c0
        timing["arrived"], timing["mean_replans"] = int(np.sum(out.arrived)), float(np.mean(out.replans))
        return out, timing

    with before():
        ref, t_before = run("before")  # traces and compiles the "before" program
    out, t_after = run("after")
    same = bool(np.array_equal(np.asarray(ref.trajectory), np.asarray(out.trajectory)))
    best = {}
    for _ in range(rounds):
        for which in ("before", "after"):
            _keep_fastest(best, which, run(which)[1])
    for t, first in ((best["before"], t_before), (best["after"], t_after)):
        t["same_trajectories"], t["first_batch_s"] = same, first["first_batch_s"]  # the compile's batch
    return best["before"], best["after"]


def _sweep_time(grid: int, batch: int) -> dict:
    import numpy as np

    import legibot_jax as lj
    from legibot_jax.sweep import sweep

    t0 = time.perf_counter()
    res = sweep([lj.load_scenario(SCENARIO)], np.linspace(0, 80, grid), np.linspace(0, 4, grid), batch_size=batch)
    return {"total_s": time.perf_counter() - t0, "timing": res.timing, "arrived": int(res.arrived.sum()),
            "n": res.arrived.size, "legibility": res.legibility, "time": res.time}


def _sweep_pair(grid: int, batch: int, rounds: int, before) -> tuple[dict, dict]:
    """The sweep traced under ``before`` and today's, alternated ``rounds`` times, each compiling afresh (the
    rollout's lru cache is cleared; the persistent cache is off); the fastest of each, and whether their
    L and times agree exactly."""
    import numpy as np

    from legibot_jax.rollout import rollout_fn

    best, outs = {}, {}
    for _ in range(rounds):
        for which in ("before", "after"):
            rollout_fn.cache_clear()
            with before() if which == "before" else contextlib.nullcontext():
                s = _sweep_time(grid, batch)
            outs[which] = s
            if which not in best or s["total_s"] < best[which]["total_s"]:
                best[which] = s
    same = all(np.array_equal(outs["before"][k], outs["after"][k]) for k in ("legibility", "time"))
    rollout_fn.cache_clear()
    return best["before"], best["after"], same


def _tune(grid: tuple[int, int], batch: int) -> dict:
    import jax.numpy as jnp
    import numpy as np

    import legibot_jax as lj
    from legibot_jax.evaluation import evaluate_run
    from legibot_jax.sim import simulate
    from legibot_jax.sweep import tune

    scn = lj.load_scenario(TUNE_SCENARIO)
    t0 = time.perf_counter()
    choice = tune([scn], TUNE_TARGET, np.linspace(0, 80, grid[0]), np.linspace(0, 4, grid[1]), batch_size=batch)
    t_tune = time.perf_counter() - t0
    w = scn.weights._replace(lambda_sim=jnp.float32(choice.lambda_sim), lambda_fov=jnp.float32(choice.lambda_fov))
    run = simulate(scn, "legible", weights=w)  # what `legibot simulate` does with the λ in the scenario
    ev = evaluate_run(scn, run.trajectory)
    return {"choice": choice, "tune_s": t_tune, "sim_L": ev["L_hard"], "sim_reached": run.reached,
            "sim_collisions": run.collisions}


def _rate_row(r: dict, what: str, machine: str) -> dict:
    return {"benchmark": f"{what}, batched over {r['batch_size']} weight sets",
            "value": round(r["plans_per_s"], 2), "unit": "rollouts/s",
            "note": f"{machine}; {SCENARIO}, mean {r['mean_replans']:.0f} replans per run, "
                    f"{r['arrived']}/{r['plans']} arrived; first batch (compile + run) {r['first_batch_s']:.0f} s; "
                    f"load average {os.getloadavg()[0]:.1f}; goal ≥ 20 over 64"}


def run() -> list[dict]:
    batch = int(os.environ.get("LEGIBOT_BENCH_BATCH", "64"))
    batches = sorted({min(int(b), batch) for b in os.environ.get("LEGIBOT_BENCH_BATCHES", "1,8,64").split(",")})
    pair = os.environ.get("LEGIBOT_BENCH_PAIR", "0")
    grid = int(os.environ.get("LEGIBOT_BENCH_SWEEP_GRID", "32"))
    tg = tuple(int(v) for v in os.environ.get("LEGIBOT_BENCH_TUNE_GRID", "9,5").split(","))
    machine = _machine()
    rows = []
    for b in batches:  # before and after interleaved, so that both see the same machine load
        if pair in ("1", "slots") and b <= 8:
            r0 = _rollout_rate(b, circle_slots=None)
            rows.append(_rate_row(r0, "before: closed-loop rollouts with the loop's 16 circle slots", machine))
        if pair == "safety":
            r0 = _rollout_rate(b, safety=False)
            rows.append(_rate_row(r0, "before: closed-loop rollouts without the safety filter", machine))
        if pair == "goals":
            r0 = _rollout_rate(b, {"max_goals": 4})
            rows.append(_rate_row(r0, "before: closed-loop rollouts with 4 goal slots", machine))
        if pair in ALTERNATED:  # the default beside another planner config, alternated round by round
            (label0, kw0), (label1, kw1) = ALTERNATED[pair]
            best = {}
            for _ in range(int(os.environ.get("LEGIBOT_BENCH_ROUNDS", "2"))):
                for k, kw in ((label0, kw0), (label1, kw1)):
                    _keep_fastest(best, k, _rollout_rate(b, kw))
            rows.append(_rate_row(best[label0], f"closed-loop rollouts, {label0}", machine))
            r = best[label1]
            rows.append(_rate_row(r, f"closed-loop rollouts, {label1}", machine))
            continue
        if pair in ("clearance", "skip", "active"):
            r0, r = _bitwise_pair(b, int(os.environ.get("LEGIBOT_BENCH_ROUNDS", "3")),
                                  {"clearance": _reduction_clearance, "skip": _no_skip, "active": _plan_everything}[pair])
            same = "same trajectories bit for bit" if r["same_trajectories"] else "trajectories DIFFER"
            before, after = {"clearance": ("clearance kernels as reductions", "clearance kernels component-wise"),
                             "skip": ("the safety filter rolls out every candidate at every tick",
                                      "the filter's fast path as a batch-wide branch"),
                             "active": ("ended runs plan until their chunk's last run ends",
                                        "ended runs plan no iterations")}[pair]
            rows.append(_rate_row(r0, f"before: {before} ({same})", machine))
            rows.append(_rate_row(r, f"after: {after} ({same})", machine))
            continue
        r = _rollout_rate(b)
        rows.append(_rate_row(r, "closed-loop rollouts (circle_slots = 4)", machine))
    if grid >= 32 and pair == "active":
        rounds = max(1, int(os.environ.get("LEGIBOT_BENCH_ROUNDS", "3")) // 2)
        s0, s, same = _sweep_pair(grid, batch, rounds, _plan_everything)
        agree = "the same L and times at every point" if same else "L or times DIFFER"
        for lab, t in (("before: ended runs plan, the last batch padded with copies", s0),
                       ("after: ended runs plan no iterations, the last batch padded with ended runs", s)):
            rows.append({"benchmark": f"{grid} × {grid} closed-loop sweep, one scene, {lab}",
                         "value": round(t["total_s"], 1), "unit": "s",
                         "note": f"{SCENARIO}, {t['arrived']}/{t['n']} arrived, compile included "
                                 f"(best of {rounds}, alternated); {agree}; goal ≤ 60"})
    elif grid >= 32:
        s = _sweep_time(grid, batch)
        rows.append({"benchmark": f"{grid} × {grid} closed-loop sweep, one scene", "value": round(s["total_s"], 1),
                     "unit": "s", "note": f"{SCENARIO}, {s['arrived']}/{s['n']} arrived, compile included; goal ≤ 60"})
    else:
        n = 32 * 32 + 1
        projected = r["first_batch_s"] + (n - r["batch_size"]) / r["plans_per_s"]  # the padding is ended runs
        rows.append({"benchmark": "32 × 32 closed-loop sweep, one scene (projected)", "value": round(projected, 0),
                     "unit": "s", "note": f"from the measured rate: {math.ceil(n / r['batch_size'])} batches of "
                                          f"{r['batch_size']}, the first with the compile; goal ≤ 60"})
    if os.environ.get("LEGIBOT_BENCH_TUNE", "1") != "0":
        t = _tune(tg, batch)
        c = t["choice"]
        rows.append({"benchmark": f"tune {TUNE_SCENARIO}, target L_hard {TUNE_TARGET}, {tg[0]} × {tg[1]} grid",
                     "value": round(t["tune_s"], 1), "unit": "s",
                     "note": (f"{'found' if c.feasible else 'no'} λ: λ_sim = {c.lambda_sim:g}, λ_fov = {c.lambda_fov:g} "
                              f"(closed-loop L_hard {c.min_legibility:.3f}); `legibot simulate` with it: "
                              f"L_hard {t['sim_L']:.3f}, {'arrived' if t['sim_reached'] else 'did not arrive'}, "
                              f"{t['sim_collisions']} collisions → target "
                              f"{'met' if t['sim_L'] >= TUNE_TARGET else 'NOT met'}")})
    return rows


if __name__ == "__main__":
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _table import markdown

    print(markdown(run()))
