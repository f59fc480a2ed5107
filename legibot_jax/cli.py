"""The ``legibot`` command line.

Every command validates its input before doing any work; bad input prints
``error: <field>: expected ...`` and exits with status 2, writing no output file. The checks are the
library's (where the input enters it: the scenario loader, ``PlannerConfig``, ``RobotLimits``, the
weight registry, the evaluator); :func:`main` maps their :class:`~legibot_jax.errors.InputError` to
exit status 2 and adds none of its own (argparse's ``type=`` converters in :mod:`legibot_jax.argtypes`
check only the form of a value).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings
from pathlib import Path
from typing import NoReturn

from legibot_jax import xla
from legibot_jax.argtypes import (OBJECTIVE_FLAGS, WEIGHT_FLAGS, add_objective_args, add_weight_args,  # noqa: F401
                                  load_with_overrides, non_negative_int, objective_overrides, positive_int,
                                  weight_overrides, with_objective_args)
from legibot_jax.errors import InputError
from legibot_jax.fuzz import fuzz_planner
from legibot_jax.outputs import check_output_dir, check_output_file, write_json
from legibot_jax.plan_once import plan_scenario
from legibot_jax.plotting import plot_plan
from legibot_jax.scenario import builtin_scenarios, load_scenario
from legibot_jax.scenario_random import write_random_restaurants

#: Modules that add subcommands through ``register(subparsers)``.
COMMAND_MODULES = (
    "legibot_jax.sim.commands",
    "legibot_jax.evaluation.commands",
    "legibot_jax.robot.commands",
    "legibot_jax.ros2.commands",
    "legibot_jax.sweep.commands",
    "legibot_jax.perception.commands",
)


def enable_compilation_cache() -> None:
    """Use JAX's persistent compilation cache so a second CLI run skips the compile.

    The directory is ``$LEGIBOT_JAX_CACHE``, else ``~/.cache/legibot_jax/jax``; set
    ``LEGIBOT_JAX_CACHE=off`` to disable.
    """
    import jax

    where = os.environ.get("LEGIBOT_JAX_CACHE", str(Path.home() / ".cache" / "legibot_jax" / "jax"))
    if where.lower() in ("off", "0", "none", ""):
        return
    jax.config.update("jax_compilation_cache_dir", where)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


#: Options that name a file a command writes; checked before any work (an option with metavar "DIR"
#: names an output folder instead). See :func:`check_output_options`.
OUTPUT_OPTIONS = ("--out", "--plot", "--gif", "--record", "--evidence")


def _chosen_parser(parser: argparse.ArgumentParser, func) -> argparse.ArgumentParser | None:
    """The (sub)parser whose ``func`` default is ``func``, searched through nested subcommands."""
    if parser._defaults.get("func") is func:
        return parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sp in action.choices.values():
                found = _chosen_parser(sp, func)
                if found is not None:
                    return found
    return None


def check_output_options(parser: argparse.ArgumentParser, args) -> None:
    """Refuse a bad output option before any computation.

    A file option (``--out``, ``--plot``, ``--gif``, ``--record``, ``--evidence``) must not be an
    existing directory, device or other non-regular node, and its parent folder must exist; a folder
    option (metavar ``DIR``) must not be an existing file.

    Raises:
        InputError: naming the option.
    """
    sp = _chosen_parser(parser, getattr(args, "func", None))
    if sp is None:
        return
    for action in sp._actions:
        flag = next((o for o in action.option_strings if o in OUTPUT_OPTIONS), None)
        value = getattr(args, action.dest, None) if flag else None
        if not isinstance(value, str):
            continue
        if action.metavar == "DIR":
            check_output_dir(value, flag)
        else:
            check_output_file(value, flag)


def _cmd_plan(args) -> int:
    scn = load_with_overrides(args)
    report, plans = plan_scenario(scn)
    if args.plot:
        plot_plan(scn, args.plot, legible=plans["legible"].path, baseline=plans["baseline"].path,
                  expected=plans["legible"].expected_paths)
    write_json(args.out, report)
    leg, base = report["plans"]["legible"], report["plans"]["baseline"]
    print(f"{scn.name}: legible C_LA={leg['costs']['total']:.2f} ({leg['status']}), "
          f"baseline C_Task={base['costs']['task']:.2f} ({base['status']}); "
          f"first call {report['timing']['first_call_s']:.2f} s, warm {report['timing']['warm_s'] * 1e3:.1f} ms")
    print(f"wrote {args.out}" + (f" and {args.plot}" if args.plot else ""))
    return 0


def _cmd_scenarios(args) -> int:
    if getattr(args, "scenarios_command", None) == "random":
        paths = write_random_restaurants(args.out, args.n, args.seed, start=args.start)
        print(f"wrote {len(paths)} random restaurants (seed {args.seed}, scenes {args.start}–"
              f"{args.start + len(paths) - 1}) to {args.out}")
        return 0
    for name in builtin_scenarios():
        scn = load_scenario(name)
        desc = scn.description or ""
        print(f"{name:32s} {len(scn.goals)} goals, {len(scn.observers)} observers, "
              f"{len(scn.people)} moving people  {desc}")
    return 0


def _cmd_fuzz(args) -> int:
    res = fuzz_planner(args.n, seed=args.seed, batch=args.batch, progress=True)
    print(f"{res['n']} random scenes: {res['nonfinite']} non-finite plans, "
          f"{res['fallback']} non-finite fallbacks, {res['rate']:.0f} plans/s")
    return 0 if res["nonfinite"] == 0 else 1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="legibot", description="Legibility-aware local planner (JAX).")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("plan", help="plan once (legible and baseline) and write the plans as JSON")
    p.add_argument("scenario", help="a scenario .toml file or a built-in name (see `legibot scenarios`)")
    add_weight_args(p)
    p.add_argument("--horizon", type=positive_int, help="waypoints w (default 20)")
    p.add_argument("--out", required=True, help="plan.json to write")
    p.add_argument("--plot", help="plan.png to write (the paper's Fig. 1 style)")
    p.set_defaults(func=_cmd_plan)

    p = sub.add_parser("scenarios", help="list the built-in scenarios (`scenarios random`: generate restaurants)")
    p.set_defaults(func=_cmd_scenarios)
    ssub = p.add_subparsers(dest="scenarios_command", metavar="SUBCOMMAND")
    r = ssub.add_parser("random", help="write N seeded random restaurant scenarios (see the README's distribution)")
    r.add_argument("--n", type=positive_int, required=True, help="number of scenes")
    r.add_argument("--seed", type=non_negative_int, default=0, help="seed of the set (default 0)")
    r.add_argument("--start", type=non_negative_int, default=0, help="index of the first scene (default 0)")
    r.add_argument("--out", required=True, metavar="DIR", help="folder for <name>.toml files")
    r.set_defaults(func=_cmd_scenarios)

    p = sub.add_parser("fuzz", help="run N random (also degenerate) scenes through the vmapped planner")
    p.add_argument("n", type=positive_int)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--batch", type=positive_int, default=256)
    p.set_defaults(func=_cmd_fuzz)

    for mod in COMMAND_MODULES:  # every one is part of the package: a failed import is an error, not a missing command
        importlib.import_module(mod).register(sub)
    return parser




def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)  # argparse exits with status 2 on bad arguments
    fmt = warnings.formatwarning
    warnings.formatwarning = lambda message, category, *a, **k: f"warning ({category.__name__}): {message}\n"
    try:
        check_output_options(parser, args)  # before any computation
        xla.mode()  # LEGIBOT_JAX_XLA, checked before any program is compiled
        enable_compilation_cache()
        return int(args.func(args) or 0)
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    finally:
        warnings.formatwarning = fmt


def entry(argv: list[str] | None = None) -> NoReturn:
    """The ``legibot`` console script and ``python -m legibot_jax.cli``: :func:`main`, then exit with its status.

    A process that has loaded ``qi`` (``run --robot``, ``pepper-sim``) leaves libqi's event-loop threads
    running. If one of them asks for the GIL while the interpreter is finalising, CPython ends that
    thread with a forced unwind, libqi's ``catch (...)`` swallows it, and the C++ runtime aborts the
    process ("FATAL: exception not rethrown", status -6), after the command has already printed its
    result or its error. So, once ``qi`` is loaded, this flushes the standard streams and the logging
    handlers and leaves with :func:`os._exit`, which skips finalisation, so the exit status is the
    command's, whatever libqi's threads are doing. Every output file is closed by then (the commands
    write to a temporary name and rename it into place). Without ``qi`` it is a plain ``sys.exit``.

    Args:
        argv: The arguments without the program name; None reads ``sys.argv``.
    """
    code = main(argv)
    if "qi" in sys.modules:
        import logging

        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):  # a closed or broken pipe: nothing more can be written to it
                pass
        logging.shutdown()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    entry()
