"""Closed-loop benchmarks: a full restaurant run's wall time against simulated time, and in-loop replan latency.

Both engines of ``legibot simulate`` run in the same process: the Python loop (``--engine python``, the default)
and the compiled JAX rollout (``--engine jax``, timed on its second run, after the compile). Run
``python benchmarks/bench_loop.py``; it prints a markdown table. ``run()`` returns the rows.
"""

from __future__ import annotations

import time

import numpy as np

import legibot_jax as lj
from legibot_jax.sim import simulate
from legibot_jax.sim.jax_engine import simulate_jax
from legibot_jax.sim.loop import shared_planner


def _scene_build_ms(scn, n: int = 300) -> tuple[float, float]:
    """Median and p90 of building the scene of a replan (``Scenario.build_scene``, i.e. ``make_scene``), ms."""
    ts = []
    for k in range(n):
        t0 = time.perf_counter()
        scn.build_scene(robot_xy=scn.robot.xy + 0.001 * (k % 7))
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts) * 1e3), float(np.percentile(ts, 90) * 1e3)


def _safety_filter_time(scn, planner: str, n: int = 5) -> tuple[float, int, float]:
    """Median over ``n`` Python-loop runs of the time spent in the safety filter (``SafetyFilter.filter``), s;
    the commands for which it rolled out every candidate (its fast path did not apply); the run's median wall time."""
    from legibot_jax.control import safety

    spent, full = [0.0], [0]
    filt, roll = safety.SafetyFilter.filter, safety.stopping_rollout

    def timed(self, *a, **k):
        t0 = time.perf_counter()
        try:
            return filt(self, *a, **k)
        finally:
            spent[0] += time.perf_counter() - t0

    def counted(*a, **k):
        full[0] += 1
        return roll(*a, **k)

    safety.SafetyFilter.filter, safety.stopping_rollout = timed, counted
    try:
        per_run, walls = [], []
        for _ in range(n):
            spent[0], full[0] = 0.0, 0
            walls.append(simulate(scn, planner).wall_time)
            per_run.append((spent[0], full[0]))
    finally:
        safety.SafetyFilter.filter, safety.stopping_rollout = filt, roll
    return float(np.median([s for s, _ in per_run])), int(np.median([f for _, f in per_run])), float(np.median(walls))


def run() -> list[dict]:
    rows = []
    for name in ("restaurant-s1-target0", "restaurant-s2-target1"):
        scn = lj.load_scenario(name)
        shared_planner(scn.config).warmup(scn.scene, scn.weights)
        med, p90 = _scene_build_ms(scn)
        rows.append({"benchmark": f"scene build per replan (make_scene) {name}", "value": med, "unit": "ms",
                     "note": f"p90 {p90:.2f} ms, median of 300"})
        spent, full, wall = _safety_filter_time(scn, "legible")
        rows.append({"benchmark": f"safety filter per run {name} legible (Python loop)", "value": spent * 1e3,
                     "unit": "ms", "note": f"{full} commands fully checked (every candidate rolled out); run "
                                           f"{wall:.2f} s; medians of 5 runs"})
        for planner in ("legible", "baseline"):
            r = simulate(scn, planner)
            lat = r.latencies * 1e3
            rows.append({"benchmark": f"closed loop {name} {planner}: sim time / wall time",
                         "value": r.sim_time / r.wall_time, "unit": "× real time",
                         "note": f"{r.sim_time:.1f} s simulated in {r.wall_time:.2f} s"})
            rows.append({"benchmark": f"in-loop replan latency {name} {planner}", "value": float(np.median(lat)),
                         "unit": "ms", "note": f"p95 {np.percentile(lat, 95):.1f} ms, max {lat.max():.1f} ms, "
                                               f"{len(lat)} replans"})
            t0 = time.perf_counter()
            simulate_jax(scn, planner)
            first = time.perf_counter() - t0
            js = sorted((simulate_jax(scn, planner) for _ in range(3)), key=lambda r: r.wall_time)
            j = js[1]  # the median of 3
            rows.append({"benchmark": f"closed loop {name} {planner}, JAX engine: sim time / wall time",
                         "value": j.sim_time / j.wall_time, "unit": "× real time",
                         "note": f"{j.sim_time:.1f} s simulated in {j.wall_time:.3f} s (median of 3; first run with "
                                 f"the compile {first:.1f} s); Python loop in the same process "
                                 f"{r.sim_time / r.wall_time:.1f}×"})
    return rows


if __name__ == "__main__":
    from _table import markdown

    print(markdown(run()))
