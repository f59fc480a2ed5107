"""CLI subcommands of the evaluator: ``evaluate``, ``compare`` and ``study {render, build, analyze, power}``.

:func:`register` adds them to the main CLI's subparsers; every parser sets ``func=handler`` with
``handler(args) -> int``. Bad input raises :class:`~legibot_jax.errors.InputError` (exit status 2 in
the main CLI).
"""

from __future__ import annotations

import argparse
import json
import math

from legibot_jax.evaluation.evaluate import compare_planners, evaluate_run_file, load_run, summary_row
from legibot_jax.evaluation.render import render_study_stimuli
from legibot_jax.evaluation.study import analyze_responses, power_wmw_details
from legibot_jax.evaluation.study_site import build_study
from legibot_jax.scenario import load_scenario
from legibot_jax.sim import simulate, simulate_jax
from legibot_jax.tables import format_cell, format_table


# ---- handlers ------------------------------------------------------------------------------------------

def _observer_kw(args) -> dict:
    return {"beta": args.beta, "margin": args.margin, "fov_gating": not args.no_fov_gating}


def cmd_evaluate(args) -> int:
    """``legibot evaluate SCENARIO RUN.json [RUN.json …] [--json]``."""
    scn = load_scenario(args.scenario)
    evs = [evaluate_run_file(scn, p, **_observer_kw(args)) for p in args.runs]
    if args.json:
        print(json.dumps(evs, indent=1, allow_nan=False))
    else:
        print(format_table([{"run": e["run"], **summary_row(e)} for e in evs]))
    return 0


def cmd_compare(args) -> int:
    """``legibot compare [SCENARIO …] --out DIR``."""
    res = compare_planners(args.scenarios or None, args.out, seed=args.seed,
                           simulate=simulate_jax if args.engine == "jax" else None, **_observer_kw(args))
    print(res["table"])
    print()
    rows = []
    for p, s in res["per_planner"].items():
        rows.append({"planner": p, "runs": s["n_runs"], "L_hard": s["L_hard_mean"],
                     "L_hard_95%CI": _ci(s["L_hard_ci95"]), "L_soft": s["L_soft_mean"],
                     "L_soft_95%CI": _ci(s["L_soft_ci95"]),
                     "correct 25/50/75": "/".join(f"{c:.2f}" for c in s["correct_rate"]),
                     "path_m": s["path_length_mean"], "success": s["success_rate"]})
    print(format_table(rows))
    if res["path_length_ratio"]:
        print("path length legible/baseline: " + ", ".join(
            f"{k} {format_cell(v)}" for k, v in res["path_length_ratio"].items()))
    print(f"wrote {args.out}/compare.json, compare.txt, legibility.png, legibility_soft.png, partials.png, runs/")
    return 0


def _p(p) -> str:
    return "-" if p is None else f"{p:.3g}"


def _ci(ci) -> str:
    lo, hi = ci
    return "-" if lo is None else f"[{lo:.2f}, {hi:.2f}]"


def cmd_study_render(args) -> int:
    """``legibot study render SCENARIO --planner P --viewpoint OBSERVER --out DIR [--run RUN.json]``."""
    scn = load_scenario(args.scenario)
    if args.run:
        traj = load_run(args.run, scn)["trajectory"]
    else:
        traj = simulate(scn, planner=args.planner).trajectory
    hfov = None if args.hfov_deg is None else math.radians(args.hfov_deg)
    man = render_study_stimuli(scn, traj, args.viewpoint, args.out, fps=args.fps, width=args.width, height=args.height,
                               hfov=hfov, cumulative=args.cumulative)
    print(format_table([{"file": v["file"], "from_%": v["from_pct"], "to_%": v["to_pct"], "frames": v["frames"]}
                        for v in man["videos"]]))
    print(f"viewpoint {man['viewpoint']}; wrote {args.out}/stimuli.json")
    return 0


def cmd_study_analyze(args) -> int:
    """``legibot study analyze responses.csv --out DIR [--treatment LABEL]``."""
    s = analyze_responses(args.responses, args.out, treatment=args.treatment, alternative=args.alternative,
                          alpha=args.alpha, seed=args.seed, n_resamples=args.resamples)
    if args.json:
        print(json.dumps(s, indent=1, allow_nan=False))
        return 0
    print(f"tested {s['treatment']} (treatment) against {s['control']} (control), {s['hypothesis']}\n")
    rows = []
    for p, v in s["per_planner"].items():
        rows.append({"planner": p, "n": v["n_participants"], "L_mean": v["L_mean"], "L_95%CI": _ci(v["L_ci95"]),
                     **{f"correct_{c['partial']}": c["mean"] for c in v["partials"]}})
    print(format_table(rows))
    mw = s["mann_whitney_L"]
    print(f"\nMann-Whitney U of L ({s['comparison']}, {mw['alternative']}): U = {mw['U']:g}, "
          f"p = {_p(mw['p'])}, rank-biserial r = {mw['rank_biserial']:.3f}")
    print(format_table([{"partial": t["partial"], "U": f"{t['U']:g}", "p": _p(t["p"]), "p_BH": _p(t["p_bh"]),
                         "significant": t["significant"]} for t in s["per_partial_tests"]]))
    if s["participants_in_both"]:
        print(f"note: {len(s['participants_in_both'])} participant(s) answered for both planners; "
              "the Mann-Whitney U test assumes independent groups")
    print(f"wrote {args.out}/" + ", ".join(s["files"]))
    return 0


def cmd_study_build(args) -> int:
    """``legibot study build SCENARIO… --planners legible,baseline --out DIR [--trials 2] …``."""
    m = build_study(args.scenarios, args.out, planners=args.planners, trials=args.trials,
                    completion_url=args.completion_url, seed=args.seed, stimuli=args.stimuli, force=args.force,
                    jspsych=args.jspsych, viewpoint=args.viewpoint, fps=args.fps, width=args.width,
                    height=args.height, jatos=args.jatos, title=args.title, log=print)
    print(f"{len(m['scenarios'])} scenario(s) x {len(m['planners'])} planner(s), {m['trials']} trial(s) per "
          f"participant, {m['n_conditions']} counterbalanced conditions (seed {m['seed']}); jsPsych "
          f"{m['packages']['jspsych']}")
    print(f"run it: python -m http.server -d {args.out} 8000 --bind 127.0.0.1, then open "
          "http://127.0.0.1:8000/?n=0 (n = the participant's slot)")
    return 0


def cmd_study_power(args) -> int:
    """``legibot study power --effect-size D --alpha A --power P [--tails 1|2]``."""
    r = power_wmw_details(args.effect_size, args.alpha, args.power, args.tails)
    if args.json:
        print(json.dumps(r, indent=1))
        return 0
    print(f"{r['test']}, {r['tails']}-tailed: d = {r['effect_size']:g}, alpha = {r['alpha']:g}, "
          f"power = {r['power']:g}")
    print(f"n per group = {r['n_per_group']}, total N = {r['total']} (actual power {r['actual_power']:.4f}; "
          f"the t test would need {r['t_test_n_per_group']} per group; ARE = 3/pi = {r['are']:.4f})")
    return 0


# ---- parsers -----------------------------------------------------------------------------------------------

def _observer_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("simulated observer")
    g.add_argument("--beta", type=float, default=1.0, help="rationality beta, 1/m (default 1)")
    g.add_argument("--margin", type=float, default=0.1,
                   help="hard correctness: arg-max must lead the runner-up by this much (default 0.1)")
    g.add_argument("--no-fov-gating", action="store_true", help="update the belief even when O* cannot see the robot")


def register(subparsers) -> None:
    """Add ``evaluate``, ``compare`` and ``study`` to the main CLI's ``subparsers``."""
    p = subparsers.add_parser("evaluate", help="legibility score L and navigation metrics of simulated runs",
                              description="Evaluate run.json files (from `legibot simulate`) with the FOV-gated "
                                          "Bayesian observer: L (Eq. 11, hard and soft), Dragan's legibility, "
                                          "and navigation/social metrics.")
    p.add_argument("scenario", help="scenario name or .toml file the runs were made in")
    p.add_argument("runs", nargs="+", metavar="RUN.json", help="run files")
    p.add_argument("--json", action="store_true", help="print a JSON list of evaluations instead of a table")
    _observer_args(p)
    p.set_defaults(func=cmd_evaluate)

    p = subparsers.add_parser("compare", help="simulate both planners and compare their legibility",
                              description="Simulate the legible and baseline planners on the scenarios (default: "
                                          "the built-in restaurant ones), evaluate, and write a table and bar plots "
                                          "of L and per-partial correctness with bootstrap 95%% CIs.")
    p.add_argument("scenarios", nargs="*", metavar="SCENARIO", help="scenario names or .toml files")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--seed", type=int, default=0, help="bootstrap seed (default 0)")
    p.add_argument("--engine", choices=("python", "jax"), default="python",
                   help="the closed loop of `legibot simulate --engine` (default: python)")
    _observer_args(p)
    p.set_defaults(func=cmd_compare)

    sp = subparsers.add_parser("study", help="user-study toolkit: stimuli, analysis, power",
                               description="The user-study toolkit of the paper's Section IV.")
    ss = sp.add_subparsers(dest="study_command", metavar="{render,build,analyze,power}", required=True)

    p = ss.add_parser("render", help="render the study stimuli (observer-eye video, its cuts, bird's-eye video)")
    p.add_argument("scenario", help="scenario name or .toml file")
    p.add_argument("--planner", choices=("legible", "baseline"), default="legible", help="planner (default legible)")
    p.add_argument("--viewpoint", metavar="OBSERVER", default=None,
                   help="observer name or index whose eyes are the camera (default: the target observer O*)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--run", metavar="RUN.json", default=None, help="render this run instead of simulating")
    p.add_argument("--fps", type=float, default=10.0, help="frames per second (default 10)")
    p.add_argument("--width", type=int, default=400, help="observer-view width, px (default 400)")
    p.add_argument("--height", type=int, default=240, help="observer-view height, px (default 240)")
    p.add_argument("--hfov-deg", type=float, default=None,
                   help="rendered field of view, degrees (default: the observer's, at most 120)")
    p.add_argument("--cumulative", action="store_true", help="cuts 0-25, 0-50, 0-75 %% instead of consecutive quarters")
    p.set_defaults(func=cmd_study_render)

    p = ss.add_parser("analyze", help="analyse responses.csv (L, Mann-Whitney U, BH, bootstrap CIs, plots)")
    p.add_argument("responses", metavar="responses.csv")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--treatment", default=None, metavar="LABEL",
                   help="planner label tested against the other one (required unless the labels are legible and "
                        "baseline; then legible)")
    p.add_argument("--alternative", choices=("greater", "two-sided", "less"), default="greater",
                   help="H1 of the tests, treatment vs control (default greater: one-tailed)")
    p.add_argument("--alpha", type=float, default=0.05, help="significance level (default 0.05)")
    p.add_argument("--seed", type=int, default=0, help="bootstrap seed (default 0)")
    p.add_argument("--resamples", type=int, default=1000, help="bootstrap resamples (default 1000)")
    p.add_argument("--json", action="store_true", help="print summary.json instead of tables")
    p.set_defaults(func=cmd_study_analyze)

    p = ss.add_parser("build", help="build the browser experiment (jsPsych 8) from the stimuli",
                      description="Render (or take with --stimuli) the stimuli of each scenario and planner and "
                                  "write a static, self-contained jsPsych 8 experiment: planner between subjects, "
                                  "the three partials within, counterbalanced by --seed. Each participant's "
                                  "answers come out as the responses.csv that `study analyze` reads.")
    p.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="scenario names or .toml files (the trials)")
    p.add_argument("--planners", default="legible,baseline",
                   help="comma-separated planners, between subjects (default legible,baseline)")
    p.add_argument("--out", required=True, metavar="DIR", help="the site folder (new or empty; see --force)")
    p.add_argument("--trials", type=int, default=None,
                   help="trials (distinct scenarios) per participant (default: 2, or 1 with one scenario)")
    p.add_argument("--completion-url", default=None, metavar="URL",
                   help="where Finish sends the participant (e.g. Prolific's completion link)")
    p.add_argument("--seed", type=int, default=0, help="seed of the counterbalancing (default 0)")
    p.add_argument("--stimuli", metavar="DIR", default=None,
                   help="take DIR/<scenario>/<planner>/ (`study render` outputs) instead of rendering")
    p.add_argument("--force", action="store_true", help="replace a non-empty --out folder")
    p.add_argument("--jspsych", metavar="DIR", default=None,
                   help="a node_modules folder with jspsych 8 and its plugins (default: npm install into "
                        "~/.cache/legibot_jax/jspsych)")
    p.add_argument("--viewpoint", metavar="OBSERVER", default=None,
                   help="when rendering: the seat the clips are seen from (default: each scenario's first observer)")
    p.add_argument("--fps", type=float, default=10.0, help="when rendering: frames per second (default 10)")
    p.add_argument("--width", type=int, default=400, help="when rendering: width, px (default 400)")
    p.add_argument("--height", type=int, default=240, help="when rendering: height, px (default 240)")
    p.add_argument("--jatos", action="store_true", help="load jatos.js and submit each CSV to JATOS")
    p.add_argument("--title", default="Robot study", help="the page title")
    p.set_defaults(func=cmd_study_build)

    p = ss.add_parser("power", help="a-priori sample size of the Wilcoxon-Mann-Whitney test (G*Power A.R.E.)")
    p.add_argument("--effect-size", type=float, default=0.5, help="Cohen's d (default 0.5)")
    p.add_argument("--alpha", type=float, default=0.05, help="type-I error rate (default 0.05)")
    p.add_argument("--power", type=float, default=0.8, help="wanted power (default 0.8)")
    p.add_argument("--tails", type=int, choices=(1, 2), default=1, help="1 or 2 tails (default 1)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_study_power)
