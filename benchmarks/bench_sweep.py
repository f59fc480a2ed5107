"""Sweep throughput: plans per second of the batched λ sweep at w = 20 (the default planner config).

``run()`` returns rows ``{benchmark, value, unit, note}``; run as a script it prints them as a markdown
table. The measured figures exclude the compile (the first batch) unless the row says otherwise.

Environment:
    LEGIBOT_BENCH_BATCHES: timed batches per measurement (default 4).
    LEGIBOT_BENCH_BATCH: plans per batch (default 64).
    LEGIBOT_BENCH_SHARDED: "0" skips the 2-host-device row (a subprocess with a second compile).
    LEGIBOT_BENCH_ROUNDS: alternated rounds of the before / after pair on one device (default 2; the best
        of each is reported).
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import textwrap
import time

SCENARIO = "restaurant-s1-target0"


def _machine() -> str:
    import jax

    d = jax.devices()[0]
    return f"{platform.machine()} {os.cpu_count()} cores, {len(jax.devices())} × {d.device_kind} ({d.platform})"


def _throughput(batches: int, batch: int, devices=None, share: bool = True) -> dict:
    """Plan ``batches + 1`` batches of a λ grid; time the batches after the first. ``share=False``: every
    leaf stacked (the batches before :func:`legibot_jax.batching.shared_leaves`)."""
    import numpy as np

    import legibot_jax as lj
    from legibot_jax.batching import run_batches

    scn = lj.load_scenario(SCENARIO)
    cfg = scn.config
    n = (batches + 1) * batch
    ls = np.linspace(0.0, 2.0, n)
    lf = np.linspace(0.0, 1.0, n)[::-1]
    scene = scn.build_scene(cfg)
    ws = [scn.weights._replace(lambda_sim=np.float32(a), lambda_fov=np.float32(b)) for a, b in zip(ls, lf)]
    out, timing = run_batches(cfg, [scene] * n, ws, batch_size=batch, devices=devices, share=share)
    timing["horizon"] = cfg.horizon
    timing["mean_iterations"] = float(np.mean(out["iterations"]))
    return timing


def _sharded_row(batches: int, batch: int, share: bool = True) -> dict | None:
    script = textwrap.dedent(f"""
        import json, sys
        sys.path.insert(0, {os.path.dirname(os.path.abspath(__file__))!r})
        from bench_sweep import _throughput
        print(json.dumps(_throughput({batches}, {batch}, share={share})))
    """)
    env = dict(os.environ, JAX_PLATFORMS="cpu", LEGIBOT_JAX_CACHE="off")
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2").strip()
    p = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=900)
    if p.returncode != 0:
        return None
    return json.loads(p.stdout.strip().splitlines()[-1])


def _scoring_rate(n: int = 200) -> float:
    """Host-side scoring (L hard + soft, length, reversals) in plans/s."""
    import numpy as np

    import legibot_jax as lj
    from legibot_jax.sweep import score_path

    scn = lj.load_scenario(SCENARIO)
    rng = np.random.default_rng(0)
    t = np.linspace(0, 1, 21)[:, None]
    paths = [scn.robot.xy + t * (scn.target_goal.xy - scn.robot.xy) * 0.4 + rng.normal(0, 0.05, (21, 2))
             for _ in range(n)]
    t0 = time.perf_counter()
    for p in paths:
        score_path(scn, p, 0.4)
    return n / (time.perf_counter() - t0)


def run() -> list[dict]:
    batches = int(os.environ.get("LEGIBOT_BENCH_BATCHES", "4"))
    batch = int(os.environ.get("LEGIBOT_BENCH_BATCH", "64"))
    machine = _machine()
    rounds = int(os.environ.get("LEGIBOT_BENCH_ROUNDS", "2"))
    rows = []
    runs = {False: [], True: []}
    for _ in range(rounds):  # before and after alternated, so that both see the same machine load
        for share in (False, True):
            runs[share].append(_throughput(batches, batch, devices=1, share=share))
    for share, what in ((False, "before: every leaf stacked"), (True, "after: shared leaves passed once")):
        t = max(runs[share], key=lambda r: r["plans_per_s"])
        rows.append({"benchmark": f"sweep throughput, w = {t['horizon']}, 1 device, {what}",
                     "value": round(t["plans_per_s"], 1), "unit": "plans/s",
                     "note": f"{machine}; best of {rounds}: " + ", ".join(f"{r['plans_per_s']:.0f}" for r in runs[share])
                             + f"; {batches} batches of {t['batch_size']} ({SCENARIO}, mean "
                             f"{t['mean_iterations']:.0f} legible iterations); goal ≥ 5,000"})
    rows.append({"benchmark": "first batch (compile + run)", "value": round(t["first_batch_s"], 1), "unit": "s",
                 "note": "once per config and batch size; the persistent cache makes a rerun skip it"})
    if os.environ.get("LEGIBOT_BENCH_SHARDED", "1") != "0":
        for share, what in ((False, "before: every leaf stacked"), (True, "after: shared leaves")):
            s = _sharded_row(batches, batch, share)
            if s is not None:
                rows.append({"benchmark": f"sweep throughput, w = {s['horizon']}, 2 host devices (shard_map), {what}",
                             "value": round(s["plans_per_s"], 1), "unit": "plans/s",
                             "note": "XLA_FLAGS=--xla_force_host_platform_device_count=2 on the same CPU"})
    rows.append({"benchmark": "host scoring (L hard + soft, length, reversals)", "value": round(_scoring_rate(), 0),
                 "unit": "plans/s", "note": "numpy, one core; runs after the planning"})
    return rows


if __name__ == "__main__":
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _table import markdown

    print(markdown(run()))
