"""One run's full evaluation, run.json loading, and the planner comparison behind ``legibot compare``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from legibot_jax.errors import InputError
from legibot_jax.evaluation._inputs import as_trajectory, prior_vector
from legibot_jax.evaluation.legibility import (PARTIAL_ENDS, correctness,
                                               dragan_legibility, eq11_score, partial_end_indices)
from legibot_jax.evaluation.metrics import navigation_metrics
from legibot_jax.evaluation.observer import goal_posterior, observer_index
from legibot_jax.evaluation.plots import bar_with_ci, grouped_bars_with_ci
from legibot_jax.evaluation.study import bootstrap_ci, planner_order
from legibot_jax.outputs import atomic_path, write_json
from legibot_jax.scenario import load_scenario, restaurant_scenarios
from legibot_jax.sim import simulate as simulate_closed_loop
from legibot_jax.tables import format_table

#: Default simulated-observer parameters (README table).
DEFAULT_OBSERVER = {"beta": 1.0, "prior": None, "fov_gating": True, "margin": 0.1}


def evaluate_run(scenario, trajectory, *, beta: float = 1.0, prior=None, fov_gating: bool = True,
                 margin: float = 0.1, observer_model: str = "dragan") -> dict:
    """Evaluate one run: L (Eq. 11, hard and soft), Dragan's legibility, per-partial answers, metrics.

    Args:
        scenario: The scenario the run was made in.
        trajectory: ``(T, 4)`` rows ``[t s, x m, y m, yaw rad]``, a run dict or a ``RunResult``.
        beta: Observer rationality β, 1/m.
        prior: ``(G,)`` goal prior; ``None`` is uniform.
        fov_gating: Gate the observer by O*'s field of view.
        margin: Hard-correctness margin over the runner-up.
        observer_model: ``"dragan"`` (straight-line cost-to-go) or ``"geodesic"`` (around obstacles);
            see :func:`~legibot_jax.evaluation.observer.goal_posterior`.

    Returns:
        A JSON-safe dict::

            {"scenario", "target", "observer", "observer_model": {beta, prior, fov_gating, margin},
             "observer_kind": "dragan"|"geodesic",
             "L_hard", "L_soft", "dragan_legibility",
             "partials": [{"partial": k, "end_fraction", "t", "belief": {goal: P}, "p_target",
                           "answer": "target"|"other"|"unsure", "correct": bool}, ...×3],
             "metrics": navigation_metrics(...)}

        The observer's ``answer`` is ``target`` / ``other`` when the arg-max leads the runner-up by
        ``margin`` or more, ``unsure`` otherwise.
    """
    traj = as_trajectory(trajectory, min_samples=2)
    post = goal_posterior(  # validates beta, prior, the observer model
        scenario, traj, beta=beta, prior=prior, fov_gating=fov_gating, model=observer_model)
    idx = partial_end_indices(traj)
    beliefs = post[idx]
    target = scenario.target_index
    hard = correctness(beliefs, target, "hard", margin)
    soft = correctness(beliefs, target, "soft")
    names = [g.name for g in scenario.goals]
    partials = []
    for k, (i, b) in enumerate(zip(idx, beliefs)):
        order = np.argsort(b)[::-1]
        lead = b[order[0]] - (b[order[1]] if len(b) > 1 else 0.0)
        answer = "unsure" if lead < margin - 1e-12 else ("target" if order[0] == target else "other")
        partials.append({"partial": k + 1, "end_fraction": PARTIAL_ENDS[k], "t": float(traj[i, 0] - traj[0, 0]),
                         "belief": {n: float(p) for n, p in zip(names, b)}, "p_target": float(b[target]),
                         "answer": answer, "correct": bool(hard[k])})
    o = observer_index(scenario) if scenario.observers else None
    return {
        "scenario": scenario.name,
        "target": scenario.target_goal.name,
        "observer": scenario.observers[o].name if o is not None else None,
        "observer_model": _observer_json({"beta": beta, "prior": prior, "fov_gating": fov_gating,
                                          "margin": margin}, scenario),
        "observer_kind": observer_model,
        "L_hard": eq11_score(hard),
        "L_soft": eq11_score(soft),
        "dragan_legibility": dragan_legibility(scenario, traj, beta=beta, prior=prior, fov_gating=fov_gating,
                                               model=observer_model),
        "partials": partials,
        "metrics": navigation_metrics(scenario, traj),
    }


def _observer_json(model: dict, scenario) -> dict:
    """The observer parameters as JSON (the prior normalised, or "uniform")."""
    prior = model.get("prior")
    return {"beta": float(model["beta"]), "margin": float(model["margin"]), "fov_gating": bool(model["fov_gating"]),
            "prior": "uniform" if prior is None else prior_vector(prior, len(scenario.goals)).tolist()}


def load_run(path, scenario=None) -> dict:
    """Read and validate a run.json (``legibot simulate``'s output).

    Required: ``trajectory`` (rows ``[t, x, y, yaw]``, at least 2). Used when present: ``scenario``
    (name; with ``scenario`` given it must be that scenario's), ``planner``, ``reached``, ``collisions``.

    Returns:
        The parsed dict with ``trajectory`` replaced by an ``(N, 4)`` float array.

    Raises:
        InputError: a missing or unreadable file, invalid JSON, a bad field (named, with the file), or
            a run of another scenario.
    """
    p = Path(path)
    src = str(p)
    if not p.is_file():
        raise InputError("run", "an existing run.json file", src)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as e:
        raise InputError("run", "a readable UTF-8 file", str(e), source=src) from None
    except json.JSONDecodeError as e:
        raise InputError("run", "valid JSON", str(e), source=src) from None
    if not isinstance(data, dict):
        raise InputError("run", "a JSON object", type(data).__name__, source=src)
    if "trajectory" not in data:
        raise InputError("trajectory", "a list of [t, x, y, yaw] rows (required)", "missing", source=src)
    try:
        traj = as_trajectory(data["trajectory"], min_samples=2)
    except InputError as e:
        raise InputError(e.field, e.expected, e.got, source=src) from None
    for key, kind in (("scenario", str), ("planner", str)):
        if key in data and not isinstance(data[key], kind):
            raise InputError(key, "a string", data[key], source=src)
    if scenario is not None and "scenario" in data and data["scenario"] != scenario.name:
        raise InputError("scenario", f"a run of scenario {scenario.name!r}", data["scenario"], source=src)
    return {**data, "trajectory": traj}


def evaluate_run_file(scenario, path, **observer) -> dict:
    """:func:`evaluate_run` on a run.json, checked to belong to ``scenario``; adds ``run`` and ``planner``."""
    run = load_run(path, scenario)
    ev = evaluate_run(scenario, run["trajectory"], **observer)
    ev = {"run": str(path), "planner": run.get("planner"), **ev}
    ev["simulator"] = {k: run[k] for k in ("reached", "collisions") if k in run}
    sim_hits = run.get("collisions")
    if isinstance(sim_hits, (int, float)) and not isinstance(sim_hits, bool) and sim_hits > 0:
        # the simulator saw contact (its check uses the ground truth at every control step): never a success
        ev["metrics"] = {**ev["metrics"], "collision": True, "success": False}
    return ev


def summary_row(ev: dict) -> dict:
    """The table row of one evaluation (for :func:`~legibot_jax.tables.format_table`)."""
    m = ev["metrics"]
    row = {"scenario": ev["scenario"]}
    if ev.get("planner") is not None:
        row["planner"] = ev["planner"]
    row.update({
        "L_hard": ev["L_hard"], "L_soft": ev["L_soft"], "dragan": ev["dragan_legibility"],
        "answers": " ".join({"target": "T", "other": "O", "unsure": "?"}[p["answer"]] for p in ev["partials"]),
        "P*25/50/75": "/".join(f"{p['p_target']:.2f}" for p in ev["partials"]),
        "success": m["success"], "time_s": m["time_to_goal"], "path_m": m["path_length"],
        "clear_m": m["min_clearance"], "reversals": m["heading_reversals"], "vis_%": m["target_visibility_pct"],
    })
    return row


def default_compare_scenarios() -> list[str]:
    """The built-in restaurant scenarios (S1 and S2, both targets)."""
    return list(restaurant_scenarios())


def compare_planners(scenarios: Sequence | None = None, out_dir=None, *, simulate: Callable | None = None,
                     planners: Sequence[str] = ("legible", "baseline"), seed: int = 0, n_resamples: int = 1000,
                     plots: bool = True, **observer) -> dict:
    """Simulate every planner on every scenario, evaluate, and summarise (``legibot compare``).

    Args:
        scenarios: Names, paths or :class:`Scenario` objects; ``None`` for the built-in restaurant ones.
        out_dir: Folder for ``compare.json``, ``compare.txt``, ``legibility.png``, ``partials.png`` and
            ``runs/<scenario>-<planner>.json``; ``None`` writes nothing.
        simulate: ``simulate(scenario, planner=...) -> RunResult``; defaults to :func:`legibot_jax.sim.simulate`.
        planners: Planner names.
        seed, n_resamples: Bootstrap settings (95 % CIs of the means over scenarios).
        plots: Write the figures.
        **observer: ``beta``, ``prior``, ``fov_gating``, ``margin`` for :func:`evaluate_run`.

    Returns:
        ``{"evaluations": [...], "per_planner": {planner: {L_hard_mean, L_hard_ci95, L_soft_mean,
        L_soft_ci95, correct_rate: [3], correct_ci95: [[lo, hi]×3], path_length_mean, success_rate}},
        "path_length_ratio": {scenario: legible / baseline}, "table": str}``.
    """
    simulate = simulate_closed_loop if simulate is None else simulate
    names = default_compare_scenarios() if not scenarios else list(scenarios)
    scns = [s if hasattr(s, "goals") else load_scenario(s) for s in names]
    evaluations, runs = [], {}
    for scn in scns:
        for planner in planners:
            res = simulate(scn, planner=planner)
            ev = {"planner": planner, **evaluate_run(scn, as_trajectory(res), **observer)}
            ev["simulator"] = {k: getattr(res, k) for k in ("reached", "collisions") if hasattr(res, k)}
            evaluations.append(ev)
            if hasattr(res, "to_json"):
                runs[f"{scn.name}-{planner}"] = res.to_json()
    order = planner_order(planners)
    boot = dict(seed=seed, n_resamples=n_resamples)
    per = {}
    for p in order:
        evs = [e for e in evaluations if e["planner"] == p]
        lh = [e["L_hard"] for e in evs]
        ls = [e["L_soft"] for e in evs]
        rates = [[float(e["partials"][k]["correct"]) for e in evs] for k in range(3)]
        per[p] = {"n_runs": len(evs), "L_hard_mean": float(np.mean(lh)), "L_hard_ci95": list(bootstrap_ci(lh, **boot)),
                  "L_soft_mean": float(np.mean(ls)), "L_soft_ci95": list(bootstrap_ci(ls, **boot)),
                  "correct_rate": [float(np.mean(r)) for r in rates],
                  "correct_ci95": [list(bootstrap_ci(r, **boot)) for r in rates],
                  "path_length_mean": float(np.mean([e["metrics"]["path_length"] for e in evs])),
                  "success_rate": float(np.mean([e["metrics"]["success"] for e in evs]))}
    ratio = {}
    if "legible" in planners and "baseline" in planners:
        for scn in scns:
            lg = next(e for e in evaluations if e["scenario"] == scn.name and e["planner"] == "legible")
            bl = next(e for e in evaluations if e["scenario"] == scn.name and e["planner"] == "baseline")
            b = bl["metrics"]["path_length"]
            ratio[scn.name] = lg["metrics"]["path_length"] / b if b > 0 else None
    table = format_table([summary_row(e) for e in evaluations])
    result = {"scenarios": [s.name for s in scns], "planners": order, "observer_model": _observer_json({**DEFAULT_OBSERVER, **observer}, scns[0]),
              "bootstrap": {"n_resamples": n_resamples, "seed": seed, "over": "scenarios"},
              "per_planner": per, "path_length_ratio": ratio, "evaluations": evaluations, "table": table}
    if out_dir is not None:
        out = Path(out_dir)
        for name, run in runs.items():
            write_json(out / "runs" / f"{name}.json", run)
        with atomic_path(out / "compare.txt") as tmp:
            tmp.write_text(table + "\n", encoding="utf-8")
        if plots:
            bar_with_ci(out / "legibility.png", order, [per[p]["L_hard_mean"] for p in order],
                        [per[p]["L_hard_ci95"][0] for p in order], [per[p]["L_hard_ci95"][1] for p in order],
                        ylabel="simulated-observer L (hard)", title="L per planner (mean over scenarios, 95 % CI)",
                        points=[[e["L_hard"] for e in evaluations if e["planner"] == p] for p in order])
            bar_with_ci(out / "legibility_soft.png", order, [per[p]["L_soft_mean"] for p in order],
                        [per[p]["L_soft_ci95"][0] for p in order], [per[p]["L_soft_ci95"][1] for p in order],
                        ylabel="simulated-observer L (soft)", title="L (soft) per planner, 95 % CI",
                        points=[[e["L_soft"] for e in evaluations if e["planner"] == p] for p in order])
            grouped_bars_with_ci(out / "partials.png", ["0–25 %", "25–50 %", "50–75 %"], order,
                                 [per[p]["correct_rate"] for p in order],
                                 [[c[0] for c in per[p]["correct_ci95"]] for p in order],
                                 [[c[1] for c in per[p]["correct_ci95"]] for p in order],
                                 ylabel="correct (simulated observer)", title="Correctness per partial, 95 % CI")
        write_json(out / "compare.json", {k: v for k, v in result.items() if k != "table"})
    return result
