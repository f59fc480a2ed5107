"""``legibot sweep`` and ``legibot tune``: batched sweeps over two weights and choosing them from the command line.

The axes are ``--lambda-sim`` × ``--lambda-fov`` by default, or any two registered weights given with
``--axis NAME=GRID`` twice; the help's defaults come from :data:`legibot_jax.sweep.ranges.DEFAULT_GRIDS`
and :data:`legibot_jax.batching.DEFAULT_BATCH`.

Both validate every argument before planning; bad input raises :class:`~legibot_jax.errors.InputError`
(exit status 2) and writes nothing. Output files are written atomically.
"""

from __future__ import annotations

import argparse
import math
import os
import sys

import jax

from legibot_jax.argtypes import add_objective_args, assignment, non_negative_int, positive_int, with_objective_args
from legibot_jax.batching import DEFAULT_BATCH, resolve_devices
from legibot_jax.errors import InputError
from legibot_jax.outputs import atomic_path, write_json
from legibot_jax.rollout import RolloutConfig, rollout_scene
from legibot_jax.scenario import load_scenario
from legibot_jax.sweep.grid import common_config, sweep
from legibot_jax.sweep.plot import plot_sweep
from legibot_jax.sweep.ranges import DEFAULT_AXES, DEFAULT_GRIDS, parse_axes, parse_range, short_name
from legibot_jax.sweep.tuning import (DEFAULT_GRADIENT_STEPS, DEFAULT_MU, DEFAULT_NEIGHBOURHOOD, DEFAULT_REFINE_POINTS,
                                      tune)


def _float_arg(text: str, field: str) -> float:
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise InputError(field, "a number", text) from None
    if not math.isfinite(v):
        raise InputError(field, "a finite number", text)
    return v


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenarios", nargs="+", metavar="SCENARIO",
                   help="scenario names or .toml files (swept together; they must share [planner] settings)")
    for name, grid in DEFAULT_GRIDS.items():
        p.add_argument(f"--{name.replace('_', '-')}", default=None, metavar="START:STOP:N",
                       help=f"{short_name(name)} grid, inclusive (default {grid}); also a comma list or one number")
    p.add_argument("--axis", action="append", type=assignment, metavar="NAME=START:STOP:N",
                   help=f"sweep (or tune) any two registered weights instead of "
                        f"{' × '.join(map(short_name, DEFAULT_GRIDS))}: give --axis twice (e.g. "
                        "--axis lambda_sim=0:80:33 --axis clearance=0.2:0.6:5)")
    p.add_argument("--horizon", default=None, metavar="W", help="waypoints w of every plan (default: the scenarios')")
    p.add_argument("--iters", default=None, metavar="N",
                   help="optimiser iterations, expected and legible paths alike (default: the scenarios')")
    p.add_argument("--beta", default="1.0", help="observer rationality β for the legibility score, 1/m (default 1)")
    p.add_argument("--batch-size", default=None, metavar="N",
                   help=f"plans per compiled batch (default {DEFAULT_BATCH}; rounded up to a multiple of the "
                        "device count)")
    p.add_argument("--devices", default=None, metavar="N",
                   help="shard each batch over the first N devices (default: all of them)")
    p.add_argument("--cpu-devices", default="auto", metavar="N",
                   help="split the CPU into N XLA devices and shard each batch over them (default auto: one per "
                        "core; 1 turns it off). XLA runs one CPU device's batch on one core, so this is what "
                        "uses the others. No effect on a GPU, or once JAX has already started in the process.")
    p.add_argument("--open-loop", action="store_true",
                   help="score one open-loop plan (the first w-step horizon) per grid point instead of a closed-loop "
                        "run to the goal (faster; the old score)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_objective_args(p)


def _positive_int(text, field: str) -> int | None:
    """:func:`legibot_jax.argtypes.positive_int` (the one converter) as an :class:`InputError` naming ``field``."""
    if text is None:
        return None
    try:
        return positive_int(str(text))
    except argparse.ArgumentTypeError:
        raise InputError(field, "a positive integer", text) from None


def split_cpu(n: int) -> bool:
    """Ask JAX for ``n`` CPU devices; False (and nothing changes) once its backends have started."""
    try:
        jax.config.update("jax_num_cpu_devices", int(n))
    except RuntimeError:
        return False
    return True


def _sweep_inputs(args) -> dict:
    """Validate the shared arguments (before any planning) into :func:`legibot_jax.sweep.sweep` keywords."""
    if args.cpu_devices == "auto":
        cpu = os.cpu_count() or 1
    else:
        cpu = _positive_int(args.cpu_devices, "--cpu-devices")
    if cpu > 1 or args.cpu_devices != "auto":
        split_cpu(cpu)
    axes = _axes(args)
    if axes is None:
        axes = {name: parse_range(getattr(args, name) or grid, f"--{name.replace('_', '-')}", weight=name)
                for name, grid in DEFAULT_GRIDS.items()}
    beta = _float_arg(args.beta, "--beta")  # its range is checked once, by sweep()
    horizon = _positive_int(args.horizon, "--horizon")
    iters = _positive_int(args.iters, "--iters")
    batch = _positive_int(args.batch_size, "--batch-size") or DEFAULT_BATCH
    devices = _positive_int(args.devices, "--devices")
    scns = [with_objective_args(load_scenario(s), args) for s in args.scenarios]
    cfg = common_config(scns)
    if horizon is not None:
        try:
            cfg = cfg.replace(horizon=horizon)  # PlannerConfig checks horizon ≥ 3
        except InputError as e:
            raise InputError("--horizon", e.expected, e.got) from None
    if iters is not None:
        cfg = cfg.replace(task_iters=iters, legible_iters=iters)
    for s in scns:
        s.build_scene(cfg)  # capacity errors now, not after compiling (sweep() checks the observers)
    if devices is not None:
        resolve_devices(devices)
    if not args.open_loop:
        rcfg = RolloutConfig(cfg)
        for s in scns:
            rollout_scene(s, rcfg)  # people, schedules and limits checked before compiling
    return dict(scenarios=scns, axes=axes, config=cfg, beta=beta, batch_size=batch, devices=devices,
                progress=not args.quiet, open_loop=args.open_loop)


def _axes(args) -> dict | None:
    """``--axis NAME=GRID`` given twice as ``{name: values}`` (None without ``--axis``), checked.

    Raises:
        InputError: naming ``--axis`` (or ``--axis NAME``): not exactly two different registered weights,
            a bad grid, or ``--axis`` with ``--lambda-sim``/``--lambda-fov``.
    """
    given = getattr(args, "axis", None)
    if not given:
        return None
    if any(getattr(args, name) is not None for name in DEFAULT_GRIDS):
        flags = "/".join(f"--{name.replace('_', '-')}" for name in DEFAULT_GRIDS)
        raise InputError("--axis", f"either two --axis or {flags}, not both", [f"{n}={t}" for n, t in given])
    names = [n for n, _ in given]
    if len(names) != 2 or len(set(names)) != 2:
        raise InputError("--axis", "exactly two --axis NAME=GRID with different weights", names)
    names, grids = parse_axes(dict(given), "--axis")
    return dict(zip(names, grids))


def _check_out(path: str, field: str, suffixes: tuple[str, ...]) -> None:
    if not path or not path.lower().endswith(suffixes):
        raise InputError(field, f"a file name ending in {' or '.join(suffixes)}", path)


def _cmd_sweep(args) -> int:
    _check_out(args.out, "--out", (".json",))
    if args.plot:
        _check_out(args.plot, "--plot", (".png", ".pdf", ".svg"))
    kw = _sweep_inputs(args)
    res = sweep(**kw)
    if args.plot:
        plot_sweep(res, args.plot, mode=args.mode)
    write_json(args.out, res.to_dict(include_paths=args.paths))
    t = res.timing
    S, N0, N1 = res.legibility.shape
    what = "closed-loop runs" if res.closed_loop else "plans"
    r = t["rollouts_per_s"] if res.closed_loop else t["plans_per_s"]
    rate = "one batch, no warm rate" if r is None else f"{r:,.1f} {what}/s"
    a0, a1 = (short_name(n) for n in res.axes)
    print(f"{S} scenario(s) × {N0} {a0} × {N1} {a1} = {S * N0 * N1} {what} (+{S} baseline) in {t['batches']} "
          f"batches of {t['batch_size']} on {t['devices']} {t['platform']} device(s): "
          f"{rate} after a first batch of {t['first_batch_s']:.1f} s")
    L = res.score(args.mode)
    for k, name in enumerate(res.names):
        i, j = divmod(int(L[k].argmax()), N1)
        extra = ""
        if res.closed_loop:
            extra = (f"; {int((~res.arrived[k]).sum())} run(s) did not arrive, "
                     f"{int((res.collisions[k] > 0).sum())} collided")
        print(f"  {name}: L ({args.mode}) {L[k].min():.2f}..{L[k].max():.2f} (baseline "
              f"{res.baseline[k]['legibility' if args.mode == 'hard' else 'legibility_soft']:.2f}); "
              f"best at {', '.join(f'{short_name(n)}={v:g}' for n, v in res.at(i, j).items())}{extra}")
    print(f"wrote {args.out}" + (f" and {args.plot}" if args.plot else ""))
    return 0


def _cmd_tune(args) -> int:
    target = _float_arg(args.target_legibility, "--target-legibility")  # its range is checked once, by tune()
    if args.out:
        _check_out(args.out, "--out", (".toml",))
    if args.evidence:
        _check_out(args.evidence, "--evidence", (".json",))
    refine_points = _positive_int(args.refine_points, "--refine-points")
    refine = "none" if args.no_refine else args.refine
    mu = _float_arg(args.mu, "--mu")  # its range is checked once, by tune()
    grad_steps = _positive_int(args.gradient_steps, "--gradient-steps")
    kw = _sweep_inputs(args)
    if refine == "gradient" and kw["open_loop"]:
        raise InputError("--refine", '"grid" or "none" with --open-loop (the gradient is taken through the closed loop)',
                         "gradient")
    if refine == "gradient" and tuple(kw["axes"]) != DEFAULT_AXES:
        raise InputError("--refine", f'"grid" or "none" with --axis (the closed-loop gradient is over '
                         f'{" and ".join(map(short_name, DEFAULT_AXES))})', "gradient")
    res = tune(kw.pop("scenarios"), target, mode=args.mode, refine=refine, refine_points=refine_points or DEFAULT_REFINE_POINTS,
               mu=mu, gradient_steps=grad_steps or DEFAULT_GRADIENT_STEPS, neighbourhood=args.neighbourhood, **kw)
    if args.evidence:
        write_json(args.evidence, {"choice": res.to_dict(), "sweeps": [s.to_dict() for s in res.sweeps]})
    for name, p in res.per_scenario.items():
        oh = "n/a" if p["overhead"] is None else f"{100 * p['overhead']:+.1f} %"
        print(f"  {name:28s} L = {p['legibility']:.3f}  overhead {oh:>8s}  reversals {p['reversals']}  "
              f"({p['status']})")
    if not res.feasible:
        print(f"legibot tune: {res.message()}", file=sys.stderr)
        if args.evidence:
            print(f"wrote {args.evidence} (no choice file)")
        return 1
    print(res.message())
    toml = res.to_toml()
    if args.out:
        with atomic_path(args.out) as tmp:
            tmp.write_text(toml, encoding="utf-8")
        print(f"wrote {args.out}" + (f" and {args.evidence}" if args.evidence else ""))
    else:
        print(toml, end="")
        if args.evidence:
            print(f"wrote {args.evidence}")
    return 0


def _default_axes() -> str:
    return " × ".join(map(short_name, DEFAULT_AXES))


def register(subparsers) -> None:
    """Add ``sweep`` and ``tune`` to the main CLI's ``subparsers``."""
    p = subparsers.add_parser(
        "sweep", help=f"plan and score a grid over two weights (default {_default_axes()}; vmapped, sharded "
                      "over devices)",
        description=f"Run every (scenario, grid point) of a grid over two weights (default {_default_axes()}, or "
                    "any two registered weights with --axis) closed-loop from the scenario's start to the "
                    "goal (the JAX rollout of `legibot simulate`), score each run with the simulated observer's "
                    "legibility L (Eq. 11, hard and soft), its detour overhead over the closed-loop baseline, its "
                    "heading reversals and collisions, and write the grid as JSON (and heatmaps). --open-loop "
                    "scores one plan per grid point instead.")
    _common(p)
    p.add_argument("--out", required=True, help="sweep.json to write")
    p.add_argument("--plot", help="sweep.png to write: heatmaps of L and of the overhead, and the Pareto front")
    p.add_argument("--mode", choices=("hard", "soft"), default="hard",
                   help="correctness for the summary and the L heatmap (both are in the JSON)")
    p.add_argument("--paths", action="store_true", help="include every plan's path in the JSON")
    p.set_defaults(func=_cmd_sweep)

    p = subparsers.add_parser(
        "tune", help=f"choose two weights (default {_default_axes()}): the least detour overhead with legibility ≥ a "
                     "target on every scenario",
        description=f"Sweep the grid (default {_default_axes()}, or any two registered weights with --axis) on every "
                    "given scenario and return the point with the smallest mean detour overhead whose legibility L "
                    "meets the target on all of them, as a [planner] table. "
                    "Exits 1, writing no choice file, when no grid point meets it.")
    _common(p)
    p.add_argument("--target-legibility", required=True, metavar="L", help="target L in [0, 1]")
    p.add_argument("--mode", choices=("hard", "soft"), default="hard",
                   help="hard: arg-max correctness (the paper's); soft: P(G*) (default hard)")
    p.add_argument("--out", help="choice.toml to write (default: print it)")
    p.add_argument("--evidence", help="tune.json to write: the choice and every sweep behind it")
    p.add_argument("--refine", choices=("grid", "gradient", "none"), default="grid",
                   help="after the grid: grid (a finer sweep around the best point, default), gradient (ascent on "
                        "L_soft − μ·overhead through the closed-loop rollout, from the best point) or none")
    p.add_argument("--mu", default=str(DEFAULT_MU),
                   help=f"--refine gradient: weight μ of the detour overhead (default {DEFAULT_MU:g})")
    p.add_argument("--gradient-steps", default=None, metavar="N",
                   help=f"--refine gradient: ascent steps (default {DEFAULT_GRADIENT_STEPS})")
    p.add_argument("--no-refine", action="store_true", help="same as --refine none")
    p.add_argument("--neighbourhood", type=non_negative_int, default=DEFAULT_NEIGHBOURHOOD, metavar="N",
                   help="the target must also hold on the grid points within N cells of the choice, where any "
                        f"such point exists (0: the point alone; default {DEFAULT_NEIGHBOURHOOD})")
    p.add_argument("--refine-points", default=None, metavar="N",
                   help=f"points per axis of the refinement (default {DEFAULT_REFINE_POINTS})")
    p.set_defaults(func=_cmd_tune)
