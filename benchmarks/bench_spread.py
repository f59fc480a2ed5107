"""How far single closed-loop runs move: the spread that ``tests/test_rollout.py``'s bounds must cover.

``python benchmarks/bench_spread.py [--scenarios A,B] [--offsets 0,1e-6,-1e-6] [--codegens default,legacy]``

For every scenario it runs the JAX rollout and the Python loop (``simulate(scn, "legible", deadline=inf)``, as
``legibot simulate``) from the robot's start moved by each offset along x, once per XLA:CPU code generator: the
defaults (``LEGIBOT_JAX_XLA=default``), and the legacy emitters (the package's default, which changes only how
float32 kernels round), each in a fresh process. So every scenario has ``2 × offsets × codegens`` runs (12 by default),
which differ by nothing a user would call a change. The table gives their ranges (rows, path length, L_soft,
L_hard, the safety filter's interventions) and the worst pair among them: the largest distance of a sample of
one run from the other's path, the largest distance between same-time samples, and the relative difference in
rows. A test that compares two of these runs can only hold if its bound covers the worst pair
(``tests/test_rollout.py``'s ``SPREAD``).

head-turn and crossing-pedestrian are planned on restaurant-s1-target0's grid shape, as in the test (which shares
that compiled planner). Not a test, and no timing: the figures go in the README ("Equivalence with the Python
loop").
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import os
import subprocess
import sys
import tempfile

import numpy as np

from legibot_jax import xla
from legibot_jax.evaluation.metrics import path_distance

#: The environment of each code generator's worker. The package compiles with the legacy emitters unless
#: ``LEGIBOT_JAX_XLA=default`` (:mod:`legibot_jax.xla`), so "default" must say so; "legacy" also sets the flag
#: process-wide, as the test processes do (``tests/conftest.py``).
CODEGENS = {"default": {"LEGIBOT_JAX_XLA": "default"},
            "legacy": {"LEGIBOT_JAX_XLA": "fast-compile",
                       "XLA_FLAGS": " ".join(f"--{k}={str(v).lower()}" for k, v in xla.FAST_COMPILE.items())}}
SHARED_GRID = {"head-turn": "restaurant-s1-target0", "crossing-pedestrian": "restaurant-s1-target0"}
DEFAULT_SCENARIOS = "restaurant-s1-target0,restaurant-s2-target1,head-turn"


def _worker(names: list[str], offsets: list[float], out: str) -> None:
    """This process's runs: ``{scenario: [{"engine", "offset", "xy", "L_soft", "L_hard", "interventions"}, …]}``
    as JSON (``interventions``: the safety filter's, :attr:`~legibot_jax.stack.loop.RunResult.safety_interventions`).
    """
    import jax

    import legibot_jax as lj
    from legibot_jax.evaluation import evaluate_run
    from legibot_jax.rollout import RolloutConfig, default_max_time, rollout, rollout_scene, trajectory
    from legibot_jax.sim import simulate
    from legibot_jax.sim.jax_engine import rollout_steps

    every = {n: lj.load_scenario(n) for n in lj.builtin_scenarios()}
    for name, host in SHARED_GRID.items():
        every[name] = dataclasses.replace(every[name], planner={**every[name].planner,
                                                                "grid_shape": every[host].config.grid_shape})
    # the test's one ``steps`` bound (the longest timeout of every built-in scenario)
    steps = rollout_steps(max(default_max_time(s) for s in every.values()),
                          RolloutConfig(every[lj.builtin_scenarios()[0]].config))
    runs: dict[str, list] = {}
    for name in names:
        for dx in offsets:
            scn = every[name]
            scn = dataclasses.replace(scn, robot=dataclasses.replace(
                scn.robot, xy=np.asarray(scn.robot.xy, float) + [dx, 0.0]))
            cfg = RolloutConfig(scn.config, record_plans=True)
            res = jax.device_get(rollout(rollout_scene(scn, cfg), scn.weights, cfg, steps))
            run = simulate(scn, "legible", deadline=math.inf)
            for engine, t, acts in (("jax", trajectory(res), int(res.safety_interventions)),
                                    ("python", run.trajectory, run.safety_interventions)):
                ev = evaluate_run(scn, t)
                runs.setdefault(name, []).append({"engine": engine, "offset": dx, "xy": t[:, 1:3].tolist(),
                                                  "L_soft": ev["L_soft"], "L_hard": ev["L_hard"],
                                                  "interventions": acts})
    with open(out, "w") as f:
        json.dump(runs, f)


def spread_rows(runs: dict[str, list]) -> list[dict]:
    """One row per scenario: the runs' ranges and their worst pair."""
    rows = []
    for name, rs in runs.items():
        xy = [np.asarray(r["xy"]) for r in rs]
        n_rows = [len(p) for p in xy]
        length = [float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) for p in xy]
        path = same_time = rel_rows = 0.0
        for p, q in itertools.combinations(xy, 2):
            n = min(len(p), len(q))
            path = max(path, path_distance(p, q).max(), path_distance(q, p).max())
            same_time = max(same_time, np.hypot(*(p[:n] - q[:n]).T).max())
            rel_rows = max(rel_rows, abs(len(p) - len(q)) / min(len(p), len(q)))
        soft, hard = [r["L_soft"] for r in rs], [r["L_hard"] for r in rs]
        acts = [r["interventions"] for r in rs]
        rows.append({"scenario": name, "runs": len(rs), "rows": f"{min(n_rows)}–{max(n_rows)}",
                     "path length, m": f"{min(length):.2f}–{max(length):.2f}",
                     "L_soft": f"{min(soft):.4f}–{max(soft):.4f}", "L_hard": f"{min(hard):.2f}–{max(hard):.2f}",
                     "worst pair: path, m": f"{path:.2f}", "same time, m": f"{same_time:.2f}",
                     "rows, %": f"{100 * rel_rows:.1f}", "length, %": f"{100 * (max(length) / min(length) - 1):.1f}",
                     "L_soft Δ": f"{max(soft) - min(soft):.4f}", "safety interventions": f"{min(acts)}–{max(acts)}"})
    return rows


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default=DEFAULT_SCENARIOS, help=f"comma-separated (default {DEFAULT_SCENARIOS})")
    ap.add_argument("--offsets", default="0,1e-6,-1e-6", help="start offsets along x, m (default 0,1e-6,-1e-6)")
    ap.add_argument("--codegens", default="default,legacy", help="XLA:CPU code generators: default, legacy")
    ap.add_argument("--worker", metavar="OUT", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    names = [s for s in a.scenarios.split(",") if s]
    try:
        offsets = [float(x) for x in a.offsets.split(",") if x]
    except ValueError:
        ap.error(f"--offsets: expected comma-separated numbers, got {a.offsets!r}")
    if a.worker:
        _worker(names, offsets, a.worker)
        return
    codegens = [c for c in a.codegens.split(",") if c]
    bad = [c for c in codegens if c not in CODEGENS]
    if bad or not codegens:
        ap.error(f"--codegens: expected some of {', '.join(CODEGENS)}, got {a.codegens!r}")
    import legibot_jax as lj

    unknown = [n for n in names if n not in lj.builtin_scenarios()]
    if unknown or not names:
        ap.error(f"--scenarios: expected built-in scenario names, got {', '.join(unknown) or 'none'}")
    runs: dict[str, list] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for cg in codegens:
            out = os.path.join(tmp, f"{cg}.json")
            over = CODEGENS[cg]
            env = {**os.environ, "LEGIBOT_JAX_CACHE": "off", "LEGIBOT_JAX_XLA": over["LEGIBOT_JAX_XLA"],
                   "XLA_FLAGS": " ".join(f for f in (os.environ.get("XLA_FLAGS", ""), over.get("XLA_FLAGS", "")) if f)}
            subprocess.run([sys.executable, __file__, "--worker", out, "--scenarios", ",".join(names),
                            "--offsets", ",".join(map(repr, offsets))], env=env, check=True)
            with open(out) as f:
                for name, rs in json.load(f).items():
                    runs.setdefault(name, []).extend(rs)
    rows = spread_rows(runs)
    print(f"{len(offsets)} starts × {len(codegens)} code generators ({', '.join(codegens)}) × 2 loops per scenario\n")
    keys = list(rows[0])
    print("| " + " | ".join(keys) + " |\n|" + "---|" * len(keys))
    for r in rows:
        print("| " + " | ".join(str(r[k]) for k in keys) + " |")


if __name__ == "__main__":
    main()
