"""Issue 4's quality goal, measured: the four restaurant runs, closed loop, FOV-gated Bayesian observer.

Goals (β = 1 /m, uniform prior): legible L_hard ≥ 0.9, L_soft ≥ 0.65, path ≤ 1.15 × baseline,
no collision, target observer sees the robot ≥ 90 % of the time. Prints one row per scenario with
each figure and whether it meets its goal, beside the ceilings of
:mod:`legibot_jax.evaluation.ceiling`: the exact bound on the belief in G* (so on L_soft) for any
trajectory, and the best L_soft / smallest per-partial P(G*) a seeded search found among
constant-speed paths within the same 15 % budget. Not a test: the figures go in the README.

``--jitter N`` also runs each scenario N more times from starts moved by N(0, σ²) per axis (``--sigma``, m;
seeded, the same N starts for both planners, no plan deadline) and prints each cell's mean and range. The closed
loop is chaotic: a change in rounding alone moves single runs (restaurant-s2-target0's L_hard flips between 1.00
and 0.45), so a cell is better judged by its spread over nearby starts than by one run.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

import legibot_jax as lj
from legibot_jax.evaluation import evaluate_run
from legibot_jax.evaluation.ceiling import belief_ceiling, legibility_ceiling
from legibot_jax.sim import simulate

RESTAURANT = lj.scenario.restaurant_scenarios()


def _cells(scn, leg, base) -> tuple[dict, float, float]:
    """The legible run's evaluation, its path ratio to the baseline run and its smallest partial P(G*)."""
    ev = evaluate_run(scn, leg.trajectory)
    return ev, leg.path_length / base.path_length, min(p["p_target"] for p in ev["partials"])


def run() -> list[dict]:
    rows = []
    for name in RESTAURANT:
        scn = lj.load_scenario(name)
        leg, base = simulate(scn, "legible"), simulate(scn, "baseline")
        (el, ratio, p_min), eb = _cells(scn, leg, base), evaluate_run(scn, base.trajectory)
        ceil = legibility_ceiling(scn, base.path_length, path_budget=1.15, samples=400_000)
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


def jitter_rows(n: int, sigma: float = 0.02, seed: int = 0, planner: dict | None = None) -> list[dict]:
    """Each restaurant run from ``n`` starts moved by N(0, σ²) per axis: every cell's mean [min–max].
    ``planner`` overrides ``[planner]`` keys of every scenario (``--planner FIELD=VALUE``)."""
    rng = np.random.default_rng(seed)
    shifts = rng.normal(0.0, sigma, size=(n, 2))
    rows = []
    for name in RESTAURANT:
        scn = lj.load_scenario(name)
        if planner:
            scn = dataclasses.replace(scn, planner={**scn.planner, **planner})
        cells = {"L_hard": [], "L_soft": [], "min P(G*)": [], "path ratio": [], "collisions": []}
        for d in shifts:
            s = dataclasses.replace(scn, robot=dataclasses.replace(scn.robot, xy=np.asarray(scn.robot.xy) + d))
            leg = simulate(s, "legible", deadline=float("inf"))
            base = simulate(s, "baseline", deadline=float("inf"))
            ev, ratio, p_min = _cells(s, leg, base)
            cells["L_hard"].append(ev["L_hard"])
            cells["L_soft"].append(ev["L_soft"])
            cells["min P(G*)"].append(p_min)
            cells["path ratio"].append(ratio)
            cells["collisions"].append(leg.collisions)
        row = {"scenario": name, "starts": f"{n} (σ = {100 * sigma:.0f} cm)"}
        for k, v in cells.items():
            v = np.asarray(v, float)
            row[k] = f"{v.mean():.3f} [{v.min():.3f}–{v.max():.3f}]" if k != "collisions" else int(v.sum())
        row["runs with L_hard ≥ 0.9"] = f"{int(np.sum(np.asarray(cells['L_hard']) >= 0.9))} / {n}"
        rows.append(row)
    return rows


def _print(rows: list[dict]) -> None:
    keys = list(rows[0])
    print("| " + " | ".join(keys) + " |")
    print("|" + "---|" * len(keys))
    for r in rows:
        print("| " + " | ".join(str(r[k]) for k in keys) + " |")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jitter", type=int, default=0, help="also run N jittered starts per scenario (default 0)")
    ap.add_argument("--sigma", type=float, default=0.02, help="start jitter σ per axis, m (default 0.02)")
    ap.add_argument("--planner", action="append", default=[], metavar="FIELD=VALUE",
                    help="with --jitter: a [planner] key for every scenario (a number or a word)")
    a = ap.parse_args()
    if a.jitter < 0 or not (a.sigma > 0):
        ap.error("--jitter must be ≥ 0 and --sigma > 0")
    if a.planner and not a.jitter:
        ap.error("--planner needs --jitter (the first table is the scenarios' own configs)")
    from _table import planner_overrides

    over = planner_overrides(a.planner)
    try:
        lj.PlannerConfig(**over)  # an InputError naming planner.<field> before any run
    except (lj.InputError, TypeError) as e:
        ap.error(str(e))
    if not over:
        _print(run())
    if a.jitter:
        print()
        _print(jitter_rows(a.jitter, a.sigma, planner=over))
