"""Issue 12's generalisation benchmark: both planners, closed loop, on seeded random restaurants and the paper's four.

For every scene it runs the legible and the baseline planner (ground truth, simulated base), scores both
under two observer models that differ in kind (``dragan``: FOV-gated, straight-line cost-to-go;
``geodesic``: FOV-gated, shortest path around the obstacles) and searches the ceiling within +15 % of the
baseline's path (:func:`legibot_jax.evaluation.ceiling.gated_ceilings`, a stated budget of ``--samples``
candidates). Per scene: L_soft / L_hard of both planners, the ceiling, efficiency
``(L_legible − L_baseline) / (L_ceiling − L_baseline)`` (scenes with headroom > 0.02), path overhead,
collisions, arrival, the target diner's visibility, and the ``observers = "all"`` measure (mean over the
non-target diners, each gated by its own view, of the Eq. 11-weighted probability they give the target).

    python benchmarks/bench_generalisation.py --n 50 --seed 1000          # the report range
    python benchmarks/bench_generalisation.py --n 50 --seed 0 --sim-form belief --reuse out.json

``--starts K`` runs every scene K times per planner, from its own start and K − 1 starts moved by N(0, σ²) per
axis (``--sigma``, m; seeded, the same offsets everywhere), and averages each scene's figures; the ceiling is
searched from the scene's own start. The closed loop is chaotic, so one run per scene moves the mean efficiency
by about ±0.06 with rounding alone; the average over nearby starts is the steadier figure.

``--sim-form``, ``--observers``, ``--scale``, ``--enough``, ``--unseen-h``, ``--warm-iters`` and ``--warm-lr`` set the
planner's ``sim_form``, ``observers``, ``belief_scale``, ``belief_cap``, ``unseen_h``, ``warm_iters`` and
``warm_learning_rate`` on every scene (``PlannerConfig``, as a scenario's ``[planner]`` table would), and
``--planner FIELD=VALUE`` any other field; ``--reuse``
takes the baseline runs and ceilings (which do not depend on the legibility objective; ``--warm-iters`` and
``--warm-lr`` change the baseline too) from an earlier ``--out`` file.
Prints the per-scene table and a summary against the issue's goals; ``--out`` writes everything as JSON.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from functools import lru_cache
from pathlib import Path

import numpy as np

MODELS = ("dragan", "geodesic")
HEADROOM = 0.02
SLACK = 0.02


def _scene(key):
    from legibot_jax.scenario import load_scenario
    from legibot_jax.scenario_random import random_restaurant

    return load_scenario(key) if isinstance(key, str) else random_restaurant(*key)


def _scores(scn, traj) -> dict:
    from legibot_jax.evaluation.legibility import legibility_score

    out = {}
    target_obs = scn.target_observer_index
    for m in MODELS:
        others = [legibility_score(scn, traj, mode="soft", model=m, observer=i)
                  for i in range(len(scn.observers)) if i != target_obs]
        out[m] = {"soft": legibility_score(scn, traj, mode="soft", model=m),
                  "hard": legibility_score(scn, traj, mode="hard", model=m),
                  "others_p_target": float(np.mean(others)) if others else None}
    return out


def _shifts(starts: int, sigma: float) -> np.ndarray:
    """The start offsets of ``--starts``: the scene's own start, then ``starts − 1`` moved by N(0, σ²) per
    axis (seeded: the same offsets for every scene, both planners and every run of the benchmark)."""
    jit = np.random.default_rng(0).normal(0.0, sigma, size=(max(starts - 1, 0), 2))
    return np.concatenate([np.zeros((1, 2)), jit])


def _runs(scn, planner, weights, shifts) -> dict:
    """:func:`_run` from each start of ``shifts``; one start is that run, several are averaged: L, path
    length and visibility are means, ``reached`` the share of starts that arrived, ``collisions`` and the
    plan counts sums. ``starts`` keeps each run's own record."""
    import dataclasses

    runs = [_run(scn if not d.any() else dataclasses.replace(
        scn, robot=dataclasses.replace(scn.robot, xy=np.asarray(scn.robot.xy) + d)), planner, weights) for d in shifts]
    if len(runs) == 1:
        return runs[0]
    out = {"reached": float(np.mean([r["reached"] for r in runs])),
           "collisions": int(sum(r["collisions"] for r in runs)),
           "path_length": float(np.mean([r["path_length"] for r in runs])),
           "stop_reason": runs[0]["stop_reason"],
           "late_plans": int(sum(r["late_plans"] for r in runs)), "replans": int(sum(r["replans"] for r in runs)),
           "visibility_pct": float(np.mean([r["visibility_pct"] or 0.0 for r in runs])),
           "wall_s": float(sum(r["wall_s"] for r in runs)), "L": {}, "starts": runs}
    for m in MODELS:
        others = [r["L"][m]["others_p_target"] for r in runs]
        out["L"][m] = {"soft": float(np.mean([r["L"][m]["soft"] for r in runs])),
                       "hard": float(np.mean([r["L"][m]["hard"] for r in runs])),
                       "others_p_target": None if others[0] is None else float(np.mean(others))}
    return out


def _run(scn, planner, weights) -> dict:
    from legibot_jax.evaluation.metrics import navigation_metrics
    from legibot_jax.sim import simulate

    t0 = time.perf_counter()
    # simulated time: no plan is dropped for its wall-clock latency, so the figures do not depend on
    # how busy the machine is (with the default 0.2 s deadline a loaded CPU drops plans and the robot stalls)
    kw = {}
    cfg = scn.config
    if "grid_resolution" in type(cfg).__dataclass_fields__ and scn.name.startswith("random-"):
        # one compiled planner for every random scene: the baked obstacle grid at the largest room's size
        # (20 m × 20 m holds every room of ≤ 11 × 13 m with its margins), the obstacles centred in it
        res = float(cfg.grid_resolution)
        big = (int(np.ceil(20.0 / res)) + 1, int(np.ceil(20.0 / res)) + 1)
        from legibot_jax.sim.loop import shared_planner

        kw["planner_obj"] = shared_planner(cfg.replace(grid_shape=big))
    r = simulate(scn, planner, weights=weights, deadline=float("inf"), **kw)
    m = navigation_metrics(scn, r.trajectory)
    late = sum(1 for x in r.replans if x.get("latency", 0.0) > 0.2)
    return {"reached": bool(r.reached), "collisions": int(r.collisions), "path_length": r.path_length,
            "stop_reason": r.stop_reason, "late_plans": late, "replans": len(r.replans),
            "visibility_pct": m["target_visibility_pct"], "wall_s": time.perf_counter() - t0,
            "L": _scores(scn, r.trajectory)}


_STATE: dict = {}


def _init(planner_over, weight_over, shifts):
    import legibot_jax.cli as cli
    from legibot_jax.types import PlannerConfig

    cli.enable_compilation_cache()
    PlannerConfig(**planner_over)  # InputError naming planner.<field> before any work
    _STATE["planner"] = planner_over
    _STATE["over"] = weight_over
    _STATE["shifts"] = np.asarray(shifts, float)


def _work(job):
    key, reuse, samples = job
    from legibot_jax.evaluation.ceiling import gated_ceilings
    from legibot_jax.scenario_random import target_sees_start
    from legibot_jax.types import make_weights

    scn = _scene(key)
    if _STATE.get("planner"):
        import dataclasses

        scn = dataclasses.replace(scn, planner={**scn.planner, **_STATE["planner"]})
    w = {k: float(v) for k, v in scn.weights._asdict().items()}
    w.update(_STATE.get("over", {}))
    weights = make_weights(**w)
    rec = {"scene": scn.name, "group": "paper" if isinstance(key, str) else "random",
           "n_goals": len(scn.goals), "target_sees_start": bool(target_sees_start(scn))}
    shifts = _STATE["shifts"]
    rec["legible"] = _runs(scn, "legible", weights, shifts)
    if reuse is not None:
        rec["baseline"], rec["ceiling"] = reuse["baseline"], reuse["ceiling"]
    else:
        rec["baseline"] = _runs(scn, "baseline", weights, shifts)
        t0 = time.perf_counter()
        # the search runs from the scene's own start, in the budget of the baseline run from it
        base0 = rec["baseline"]["starts"][0] if "starts" in rec["baseline"] else rec["baseline"]
        c = gated_ceilings(scn, base0["path_length"], models=MODELS, samples=samples, seed=0)
        rec["ceiling"] = {m: {"soft": c[m]["L_soft"], "hard": c[m]["L_hard"]} for m in MODELS}
        rec["ceiling_s"] = time.perf_counter() - t0
    return rec


def _ceiling(r, m, mode="soft"):
    """The search's ceiling; or the legible run's score where that is higher and the run kept to the
    +15 % budget (the search is a lower bound), or where no candidate met the constraints (nan)."""
    c, leg = r["ceiling"][m][mode], r["legible"]["L"][m][mode]
    if c is None or not np.isfinite(c):
        return leg
    within = r["legible"]["path_length"] <= 1.15 * r["baseline"]["path_length"]
    return max(c, leg) if within else c


def _efficiency(r, m, mode="soft"):
    leg, base, ceil = r["legible"]["L"][m][mode], r["baseline"]["L"][m][mode], _ceiling(r, m, mode)
    return (leg - base) / (ceil - base) if ceil - base > HEADROOM else None


def one_start(records: list[dict], k: int) -> list[dict]:
    """``records`` of a ``--starts`` run as if only start ``k`` had been run (the ceilings stay)."""
    return [{**r, "legible": r["legible"]["starts"][k], "baseline": r["baseline"]["starts"][k]} for r in records]


def summarise(records: list[dict]) -> dict:
    """The issue's goal figures over ``records`` (one group), per observer model; with several starts per
    scene also ``efficiency_each_start``: the mean efficiency of each start alone, per model."""
    out = {"scenes": len(records)}
    if records and "starts" in records[0]["legible"] and "starts" in records[0]["baseline"]:
        alone = [summarise(one_start(records, k)) for k in range(len(records[0]["legible"]["starts"]))]
        out["efficiency_each_start"] = {m: [a[m]["efficiency_mean"] for a in alone] for m in MODELS}
    ratio = [r["legible"]["path_length"] / r["baseline"]["path_length"] for r in records]
    out["overhead_mean"] = float(np.mean(ratio))
    out["overhead_max"] = float(np.max(ratio))
    out["overhead_over_1.15"] = int(sum(x > 1.15 for x in ratio))
    for p in ("legible", "baseline"):
        out[f"{p}_collision_runs"] = int(sum(r[p]["collisions"] > 0 for r in records))
        out[f"{p}_arrival"] = float(np.mean([r[p]["reached"] for r in records]))
        out[f"{p}_visibility_mean"] = float(np.mean([r[p]["visibility_pct"] or 0.0 for r in records]))
    for m in MODELS:
        eff = [e for e in (_efficiency(r, m) for r in records) if e is not None]
        eff_in = [e for e in (_efficiency(r, m) for r in records
                              if r["legible"]["path_length"] <= 1.15 * r["baseline"]["path_length"]) if e is not None]
        full = [r for r in records if _ceiling(r, m, "hard") >= 1.0 - 1e-9]
        out[m] = {
            "L_soft_legible": float(np.mean([r["legible"]["L"][m]["soft"] for r in records])),
            "L_soft_baseline": float(np.mean([r["baseline"]["L"][m]["soft"] for r in records])),
            "L_soft_ceiling": float(np.mean([_ceiling(r, m) for r in records])),
            "L_hard_legible": float(np.mean([r["legible"]["L"][m]["hard"] for r in records])),
            "L_hard_baseline": float(np.mean([r["baseline"]["L"][m]["hard"] for r in records])),
            "efficiency_mean": float(np.mean(eff)) if eff else None,
            "efficiency_median": float(np.median(eff)) if eff else None,
            "headroom_scenes": len(eff),
            "efficiency_within_budget": float(np.mean(eff_in)) if eff_in else None,
            "headroom_scenes_within_budget": len(eff_in),
            "L_hard_where_ceiling_1": float(np.mean([r["legible"]["L"][m]["hard"] for r in full])) if full else None,
            "ceiling_1_scenes": len(full),
            "worse_than_baseline": int(sum(r["legible"]["L"][m]["soft"] < r["baseline"]["L"][m]["soft"] - SLACK
                                           for r in records)),
            "others_p_target_legible": _mean_opt([r["legible"]["L"][m]["others_p_target"] for r in records]),
            "others_p_target_baseline": _mean_opt([r["baseline"]["L"][m]["others_p_target"] for r in records]),
        }
    return out


def _mean_opt(xs):
    xs = [x for x in xs if x is not None]
    return float(np.mean(xs)) if xs else None


def scene_table(records: list[dict]) -> str:
    head = ["scene", "goals", "sees start", *[f"{m[:3]} L_soft leg/base/ceil" for m in MODELS],
            *[f"{m[:3]} eff" for m in MODELS], *[f"{m[:3]} L_hard leg/base/ceil" for m in MODELS],
            "path ratio", "coll", "arrived", "vis %", "others P(G*) leg/base (dra)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in records:
        lg, bl = r["legible"], r["baseline"]
        e = [_efficiency(r, m) for m in MODELS]
        op = lg["L"]["dragan"]["others_p_target"], bl["L"]["dragan"]["others_p_target"]
        row = [r["scene"], str(r["n_goals"]), "yes" if r["target_sees_start"] else "no",
               *[f"{lg['L'][m]['soft']:.2f}/{bl['L'][m]['soft']:.2f}/{_ceiling(r, m):.2f}" for m in MODELS],
               *["–" if x is None else f"{x:.2f}" for x in e],
               *[f"{lg['L'][m]['hard']:.2f}/{bl['L'][m]['hard']:.2f}/{_ceiling(r, m, 'hard'):.2f}" for m in MODELS],
               f"{lg['path_length'] / bl['path_length']:.3f}", str(lg["collisions"]),
               "yes" if lg["reached"] == 1 else ("NO" if not lg["reached"] else f"{lg['reached']:.2f}"),
               f"{lg['visibility_pct'] or 0:.0f}",
               "–" if op[0] is None else f"{op[0]:.2f}/{op[1]:.2f}"]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def summary_table(summaries: dict) -> str:
    """Goal rows × groups (random / paper) × observer models."""
    groups = list(summaries)
    head = ["figure", "goal", *[f"{g} {m}" for g in groups for m in MODELS]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def fmt(x, f="{:.2f}"):
        return "–" if x is None else f.format(x)

    rows = [
        ("mean efficiency (soft), scenes with headroom [n]", "≥ 0.9",
         lambda s, m: f"{fmt(s[m]['efficiency_mean'])} [{s[m]['headroom_scenes']}]"),
        ("median efficiency (soft)", "–", lambda s, m: fmt(s[m]["efficiency_median"])),
        ("mean efficiency of each start alone, min–max", "–",
         lambda s, m: "–" if "efficiency_each_start" not in s else
         f"{min(e for e in s['efficiency_each_start'][m] if e is not None):.2f}–"
         f"{max(e for e in s['efficiency_each_start'][m] if e is not None):.2f}"),
        ("mean efficiency, legible runs within +15 % [n]", "–",
         lambda s, m: f"{fmt(s[m].get('efficiency_within_budget'))} [{s[m].get('headroom_scenes_within_budget', '–')}]"),
        ("L_hard legible where the ceiling reaches 1 [n]", "≥ 0.9",
         lambda s, m: f"{fmt(s[m]['L_hard_where_ceiling_1'])} [{s[m]['ceiling_1_scenes']}]"),
        ("scenes legible < baseline − 0.02 (soft)", "0", lambda s, m: str(s[m]["worse_than_baseline"])),
        ("mean L_soft legible / baseline / ceiling", "–",
         lambda s, m: f"{s[m]['L_soft_legible']:.3f} / {s[m]['L_soft_baseline']:.3f} / {s[m]['L_soft_ceiling']:.3f}"),
        ("mean L_hard legible / baseline", "–",
         lambda s, m: f"{s[m]['L_hard_legible']:.2f} / {s[m]['L_hard_baseline']:.2f}"),
        ('observers = "all": non-target diners\' P(G*) legible / baseline', "–",
         lambda s, m: f"{fmt(s[m]['others_p_target_legible'])} / {fmt(s[m]['others_p_target_baseline'])}"),
        ("path overhead vs baseline, mean / max [runs > 1.15]", "≤ 1.15",
         lambda s, m: f"{s['overhead_mean']:.3f} / {s['overhead_max']:.3f} [{s['overhead_over_1.15']}]"),
        ("collision runs / arrival (legible)", "0 / ≥ 99 %",
         lambda s, m: f"{s['legible_collision_runs']} / {100 * s['legible_arrival']:.0f} %"),
        ("target diner sees the robot, legible / baseline", "–",
         lambda s, m: f"{s['legible_visibility_mean']:.0f} / {s['baseline_visibility_mean']:.0f} %"),
    ]
    for name, goal, f in rows:
        lines.append("| " + " | ".join([name, goal, *[f(summaries[g], m) for g in groups for m in MODELS]]) + " |")
    return "\n".join(lines)


def print_report(records: list[dict], meta: dict) -> dict:
    """Print the summary and the per-scene table; return the summaries per group."""
    groups = {"random": [r for r in records if r["group"] == "random"],
              "paper": [r for r in records if r["group"] == "paper"]}
    summaries = {g: summarise(rs) for g, rs in groups.items() if rs}
    starts = meta.get("starts", 1)
    runs = "" if starts == 1 else f", {starts} starts per scene (σ = {100 * meta.get('sigma', 0.02):.0f} cm) averaged"
    print(f"# generalisation: sim_form={meta['sim_form']} {meta['form_kw']} {meta['weights_override']} seed "
          f"{meta['seed']} scenes {meta['start']}–{meta['start'] + meta['n'] - 1}{runs}, commit {meta['commit']}, "
          f"{meta['wall_s']:.0f} s")
    print(summary_table(summaries))
    print()
    print(scene_table(records))
    return summaries


@lru_cache(maxsize=None)
def _read_out(path: str) -> dict:
    """An earlier ``--out`` file, read once per process; ValueError if it is not one of this benchmark's."""
    try:
        data = json.loads(Path(path).read_text())
    except OSError as e:
        raise ValueError(str(e)) from None
    if not isinstance(data, dict) or not {"meta", "records"} <= set(data):
        raise ValueError("no 'meta' and 'records'")
    return data


def forms_table(files: list[str], group: str) -> str:
    """One row per ``--out`` file (a C_Sim form / observers setting), the goal figures of ``group`` under
    both observer models, and each file's L_soft against the first file's, scene by scene."""
    datas = [_read_out(f) for f in files]
    head = ["sim_form, observers", "mean efficiency d / g [n]", "within +15 %: d / g", "L_hard where ceiling 1, d / g",
            "legible < baseline − 0.02, d / g", "L_soft d / g", "others' P(G*) d / g", "overhead mean / max [> 1.15]",
            "collision runs / arrival", "ΔL_soft vs first d / g (better / worse by 0.01)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    first = {r["scene"]: r for r in datas[0]["records"]}

    def fmt(x):
        return "–" if x is None else f"{x:.2f}"

    for d in datas:
        recs = [r for r in d["records"] if r["group"] == group]
        s = summarise(recs)
        kw = d["meta"].get("form_kw", {})
        name = f"{kw.get('sim_form', d['meta'].get('sim_form', 'default'))}, {kw.get('observers', 'target')}"
        shown = lambda v: f"{v:g}" if isinstance(v, (int, float)) else str(v)  # noqa: E731
        extra = [f"{k.replace('belief_', '')} = {shown(v)}" for k, v in kw.items() if k not in ("sim_form", "observers")]
        extra += [f"{k} = {shown(v)}" for k, v in d["meta"].get("weights_override", {}).items()]
        name += "".join(f", {e}" for e in extra)
        delta = []
        for m in MODELS:
            x = [r["legible"]["L"][m]["soft"] - first[r["scene"]]["legible"]["L"][m]["soft"]
                 for r in recs if r["scene"] in first]
            delta.append(f"{np.mean(x):+.3f} ({sum(v > 0.01 for v in x)}/{sum(v < -0.01 for v in x)})")
        d_, g_ = s["dragan"], s["geodesic"]
        lines.append("| " + " | ".join([
            name, f"{fmt(d_['efficiency_mean'])} / {fmt(g_['efficiency_mean'])} [{d_['headroom_scenes']} / {g_['headroom_scenes']}]",
            f"{fmt(d_['efficiency_within_budget'])} / {fmt(g_['efficiency_within_budget'])}",
            f"{fmt(d_['L_hard_where_ceiling_1'])} / {fmt(g_['L_hard_where_ceiling_1'])}",
            f"{d_['worse_than_baseline']} / {g_['worse_than_baseline']}",
            f"{d_['L_soft_legible']:.3f} / {g_['L_soft_legible']:.3f}",
            f"{fmt(d_['others_p_target_legible'])} / {fmt(g_['others_p_target_legible'])}",
            f"{s['overhead_mean']:.3f} / {s['overhead_max']:.2f} [{s['overhead_over_1.15']}]",
            f"{s['legible_collision_runs']} / {100 * s['legible_arrival']:.0f} %", " / ".join(delta)]) + " |")
    return "\n".join(lines)


def _commit() -> str:
    try:
        root = Path(__file__).resolve().parents[1]
        sha = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True,
                             text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True).stdout.strip()
        return sha + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=50, help="random scenes (default 50)")
    ap.add_argument("--seed", type=int, default=1000, help="seed of the random set (default 1000: the report range)")
    ap.add_argument("--start", type=int, default=0, help="index of the first random scene")
    ap.add_argument("--no-paper", action="store_true", help="leave out the paper's four restaurant runs")
    ap.add_argument("--samples", type=int, default=20_000, help="ceiling-search candidates per scene (default 20,000)")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    ap.add_argument("--sim-form", default=None, help="planner.sim_form: default, paper or belief (default: the scenes')")
    ap.add_argument("--observers", default=None, help="planner.observers: target or all (default: the scenes')")
    ap.add_argument("--scale", type=float, default=None, help="planner.belief_scale κ")
    ap.add_argument("--enough", type=float, default=None, help="planner.belief_cap c on P(G*)")
    ap.add_argument("--unseen-h", default=None, help="planner.unseen_h: path or start (default: the scenes')")
    ap.add_argument("--warm-iters", type=int, default=None,
                    help="planner.warm_iters: iterations of a warm replan (default: the scenes')")
    ap.add_argument("--warm-lr", type=float, default=None,
                    help="planner.warm_learning_rate: Adam's initial step of a warm replan, m (default: the scenes')")
    ap.add_argument("--set", action="append", default=[], metavar="WEIGHT=VALUE", help="override a weight")
    ap.add_argument("--planner", action="append", default=[], metavar="FIELD=VALUE",
                    help="set any PlannerConfig field on every scene (a number or a word; the baseline uses it too)")
    ap.add_argument("--starts", type=int, default=1,
                    help="runs per scene and planner: its own start and STARTS − 1 moved by N(0, σ²) per axis, "
                         "averaged (default 1)")
    ap.add_argument("--sigma", type=float, default=0.02, help="with --starts: the start jitter σ per axis, m (default 0.02)")
    ap.add_argument("--reuse", help="take baseline runs and ceilings from this earlier --out JSON")
    ap.add_argument("--out", help="write all records and summaries as JSON")
    ap.add_argument("--from-json", help="print the tables of an earlier --out file (runs nothing)")
    ap.add_argument("--compare", help="with --from-json: per-scene L_soft differences against this --out file")
    ap.add_argument("--forms", nargs="+", metavar="OUT.json",
                    help="print one row per earlier --out file (forms side by side, random and paper groups; runs nothing)")
    args = ap.parse_args(argv)
    if args.starts < 1 or not (args.sigma > 0):
        ap.error("--starts must be ≥ 1 and --sigma > 0")
    for f in (args.forms or []) + [f for f in (args.from_json, args.compare, args.reuse) if f]:
        try:
            _read_out(f)
        except ValueError as e:
            print(f"bench_generalisation: {f}: expected an --out JSON file of this benchmark ({e})", file=sys.stderr)
            return 2
    if args.forms:
        groups = [g for g in ("random", "paper") if any(r["group"] == g for r in
                                                        _read_out(args.forms[0])["records"])]
        for g in groups:
            print(f"# {g} scenes")
            print(forms_table(args.forms, g))
            print()
        return 0
    if args.from_json:
        data = _read_out(args.from_json)
        records = data["records"]
        print_report(records, data["meta"])
        if args.compare:
            other = {r["scene"]: r for r in _read_out(args.compare)["records"]}
            for m in MODELS:
                d = [r["legible"]["L"][m]["soft"] - other[r["scene"]]["legible"]["L"][m]["soft"]
                     for r in records if r["scene"] in other]
                print(f"{m}: L_soft({args.from_json}) − L_soft({args.compare}) over {len(d)} scenes: mean "
                      f"{np.mean(d):+.4f}, better > 0.01: {sum(x > 0.01 for x in d)}, worse < −0.01: "
                      f"{sum(x < -0.01 for x in d)}")
        return 0
    over = {}
    for kv in args.set:
        k, _, v = kv.partition("=")
        over[k] = float(v)
    form_kw = {k: v for k, v in (("sim_form", args.sim_form), ("observers", args.observers),
                                 ("belief_scale", args.scale), ("belief_cap", args.enough),
                                 ("unseen_h", args.unseen_h), ("warm_iters", args.warm_iters),
                                 ("warm_learning_rate", args.warm_lr)) if v is not None}
    from _table import planner_overrides

    form_kw.update(planner_overrides(args.planner))
    from legibot_jax.scenario import restaurant_scenarios  # the paper's four (imported here, like the others)

    keys = [] if args.no_paper else list(restaurant_scenarios())
    keys += [(args.seed, i) for i in range(args.start, args.start + args.n)]
    reuse = {}
    if args.reuse:
        old = _read_out(args.reuse)["meta"]
        if (old.get("starts", 1), old.get("sigma", 0.02)) != (args.starts, args.sigma):
            print(f"bench_generalisation: --reuse {args.reuse}: its baseline runs are from {old.get('starts', 1)} "
                  f"start(s), σ = {old.get('sigma', 0.02)} m; expected --starts {args.starts} --sigma {args.sigma}",
                  file=sys.stderr)
            return 2
        for r in _read_out(args.reuse)["records"]:
            reuse[r["scene"]] = r
    names = [k if isinstance(k, str) else f"random-s{k[0]}-{k[1]:03d}" for k in keys]
    jobs = [(k, reuse.get(nm), args.samples) for k, nm in zip(keys, names)]
    shifts = _shifts(args.starts, args.sigma)
    t0 = time.perf_counter()
    if args.jobs > 1:
        import multiprocessing as mp

        with ProcessPoolExecutor(args.jobs, mp.get_context("spawn"), initializer=_init,
                                 initargs=(form_kw, over, shifts)) as ex:
            records = list(ex.map(_work, jobs))
    else:
        _init(form_kw, over, shifts)
        records = []
        for j in jobs:
            records.append(_work(j))
            r = records[-1]
            print(f"{r['scene']}: legible {r['legible']['L']['dragan']['soft']:.3f} baseline "
                  f"{r['baseline']['L']['dragan']['soft']:.3f} ceiling {r['ceiling']['dragan']['soft']:.3f} "
                  f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    meta = {"commit": _commit(), "n": args.n, "seed": args.seed, "start": args.start, "samples": args.samples,
            "starts": args.starts, "sigma": args.sigma,
            "sim_form": form_kw.get("sim_form", "default"), "form_kw": form_kw, "weights_override": over,
            "wall_s": time.perf_counter() - t0}
    summaries = print_report(records, meta)
    if args.out:
        Path(args.out).write_text(json.dumps({"meta": meta, "summaries": summaries, "records": records}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
