"""Issue 4's quality goal, measured: the four restaurant runs, closed loop, FOV-gated Bayesian observer.

Goals (β = 1 /m, uniform prior): legible L_hard ≥ 0.9, L_soft ≥ 0.65, path ≤ 1.15 × baseline,
no collision, target observer sees the robot ≥ 90 % of the time. Prints one row per scenario with
each figure and whether it meets its goal, beside the ceilings of
:mod:`legibot_jax.evaluation.ceiling`: the exact bound on the belief in G* (so on L_soft) for any
trajectory, and the best L_soft / smallest per-partial P(G*) a seeded search found among
constant-speed paths within the same 15 % budget. Not a test: the figures go in the README.
"""

from __future__ import annotations

import legibot_jax as lj
from legibot_jax.evaluation import evaluate_run
from legibot_jax.evaluation.ceiling import belief_ceiling, legibility_ceiling
from legibot_jax.sim import simulate

RESTAURANT = lj.scenario.restaurant_scenarios()


def run() -> list[dict]:
    rows = []
    for name in RESTAURANT:
        scn = lj.load_scenario(name)
        leg, base = simulate(scn, "legible"), simulate(scn, "baseline")
        el, eb = evaluate_run(scn, leg.trajectory), evaluate_run(scn, base.trajectory)
        ratio = leg.path_length / base.path_length
        ceil = legibility_ceiling(scn, base.path_length, path_budget=1.15, samples=400_000)
        p_min = min(p["p_target"] for p in el["partials"])
        rows.append({
            "scenario": name,
            "L_hard legible / baseline": f"{el['L_hard']:.2f} / {eb['L_hard']:.2f}",
            "L_soft legible / baseline": f"{el['L_soft']:.2f} / {eb['L_soft']:.2f}",
            "min P(G*) legible / search": f"{p_min:.3f} / {ceil['min_p_target']:.3f}",
            "L_soft search / bound": f"{ceil['L_soft']:.2f} / {belief_ceiling(scn):.2f}",
            "path ratio": f"{ratio:.3f}",
            "collisions": leg.collisions,
            "visible %": f"{el['metrics']['target_visibility_pct']:.0f}",
            "goals met": ", ".join(k for k, ok in (("L_hard", el["L_hard"] >= 0.9), ("L_soft", el["L_soft"] >= 0.65),
                                                  ("path", ratio <= 1.15), ("collision", leg.collisions == 0),
                                                  ("visible", el["metrics"]["target_visibility_pct"] >= 90)) if ok),
        })
    return rows


if __name__ == "__main__":
    rows = run()
    keys = list(rows[0])
    print("| " + " | ".join(keys) + " |")
    print("|" + "---|" * len(keys))
    for r in rows:
        print("| " + " | ".join(str(r[k]) for k in keys) + " |")
