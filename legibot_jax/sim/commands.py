"""``legibot simulate`` and ``legibot demo``."""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
import threading
import time
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from legibot_jax.argtypes import (add_objective_args, add_weight_args, load_with_overrides, positive_float,
                                  with_objective_args)
from legibot_jax.errors import InputError
from legibot_jax.evaluation import evaluate_run
from legibot_jax.outputs import check_output_file, write_json
from legibot_jax.ros2.record import BagRecorder
from legibot_jax.scenario import load_scenario, restaurant_scenarios
from legibot_jax.sim.animate import animate_run, plot_runs
from legibot_jax.sim.jax_engine import simulate_jax
from legibot_jax.sim.loop import shared_planner, simulate
from legibot_jax.stack.bus import Bus
from legibot_jax.tables import format_table


def run_row(run) -> dict:
    """Summary row of a RunResult, with the simulated observer's legibility L."""
    lat = run.latencies
    row = {
        "scenario": run.scenario.name,
        "planner": run.planner,
        "arrived": bool(run.reached),
        "success": bool(run.success),
        "time_s": run.sim_time,
        "path_m": run.path_length,
        "min_clear_m": float(run.min_clearance),
        "collisions": int(run.collisions),
        "replan_med_ms": float(np.median(lat) * 1e3) if len(lat) else float("nan"),
        "replan_p95_ms": float(np.percentile(lat, 95) * 1e3) if len(lat) else float("nan"),
    }
    ev = evaluate_run(run.scenario.with_target(run.target_index), run.trajectory)
    row["L_hard"] = float(ev["L_hard"])
    row["L_soft"] = float(ev["L_soft"])
    return row


def _cmd_simulate(args) -> int:
    if args.engine == "jax" and (args.record or args.perception != "ground-truth"):
        flag = "--record" if args.record else "--perception"
        raise InputError(flag, "no --record and --perception ground-truth with --engine jax (the compiled loop "
                         "runs on the scenario's ground truth and has no message bus; use --engine python)",
                         args.record or args.perception)
    scn = load_with_overrides(args)
    if args.engine == "jax":
        run = simulate_jax(scn, args.planner, max_time=args.max_time)
        _write_run(scn, run, args)
        return _report_simulate(run, args)
    bus = None
    recorder = None
    if args.record:
        bus = Bus()
        recorder = BagRecorder(args.record)
        recorder.attach(bus)
    # Everything is written inside the recorder's block: if a plot, the GIF or run.json fails, the bag
    # is discarded too, so a failed command leaves no output behind.
    with recorder if recorder is not None else contextlib.nullcontext():
        run = simulate(scn, args.planner, perception=None if args.perception == "ground-truth" else args.perception,
                       bus=bus, max_time=args.max_time, check_deadline=True)
        _write_run(scn, run, args)
    return _report_simulate(run, args)


def _write_run(scn, run, args) -> None:
    """``--plot``, ``--gif`` and ``--out`` of one run (each file written whole, :mod:`legibot_jax.outputs`)."""
    if args.plot:
        plot_runs(scn, {args.planner: run}, args.plot)
    if args.gif:
        animate_run(run, args.gif)
    write_json(args.out, run.to_json())


def _report_simulate(run, args) -> int:
    print(format_table([run_row(run)]))
    print(f"wrote {args.out}" + "".join(f", {p}" for p in (args.plot, args.gif, args.record) if p))
    if run.collisions:
        print(f"collision: the robot's disc overlapped an obstacle or a person in {run.collisions} control steps "
              f"(min clearance {run.min_clearance:.3f} m); not a success", file=sys.stderr)
    return 0 if run.success else 1


def _spare_cores() -> int:
    """CPU cores this process may use beyond the one that runs the closed loop."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        n = os.cpu_count() or 1
    return max(0, n - 1)


class _Renderer:
    """Writes the demo's plots, GIFs and run files in one worker process while the main process runs the next scenario.

    The closed loop keeps one core busy (the planner's small XLA kernels and the Python loop around them), so on a
    machine with a second core the drawing (≈ 1–2 s per scenario, README Benchmarks) costs no wall time but the
    last scenario's. The worker is spawned, not forked (the main process has JAX's threads running), at the first
    :meth:`submit`: it imports the package while the second scenario runs. With ``workers=0`` (one core) every
    call runs inline. An error in the worker is raised again by :meth:`wait`, as the inline call would have
    raised it.

    Args:
        workers: 0 (inline) or more (one worker process).
    """

    def __init__(self, workers: int):
        self._pool = None
        self._futures: list[Future] = []
        if workers > 0:
            self._pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"))

    def submit(self, fn, *args, done=None) -> None:
        """Run ``fn(*args)`` (a module-level function: it is pickled by name); ``done()`` after it returns."""
        if self._pool is None:
            fn(*args)
            if done is not None:
                done()
            return
        if not self._futures and threading.current_thread() is threading.main_thread():
            # The first submit starts the worker. It inherits an ignored SIGINT across exec, from its first line
            # on: Ctrl-C is the main process's to handle (the demo stops; the worker finishes its file and exits).
            old = signal.signal(signal.SIGINT, signal.SIG_IGN)
            try:
                fut = self._pool.submit(fn, *args)
            finally:
                signal.signal(signal.SIGINT, old)
        else:
            fut = self._pool.submit(fn, *args)
        if done is not None:
            fut.add_done_callback(lambda f: not f.cancelled() and f.exception() is None and done())
        self._futures.append(fut)

    def wait(self) -> None:
        """Block until every submitted call has finished; raise the first one's error, if any."""
        for fut in self._futures:
            fut.result()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=exc_type is not None)


def _cmd_demo(args) -> int:
    out = Path(args.out)
    scenarios = [with_objective_args(load_scenario(s), args) for s in (args.scenarios or restaurant_scenarios())]
    for scn in scenarios:  # every file the demo writes, checked before any work (a folder in the way, ...)
        kinds = ("png", "legible.json", "baseline.json") + (() if args.no_gif else ("legible.gif",))
        for kind in kinds:
            check_output_file(out / f"{scn.name}{'.' if kind == 'png' else '-'}{kind}", "--out", make_parents=True)
    check_output_file(out / "summary.json", "--out", make_parents=True)
    t0 = time.perf_counter()
    rows = []
    steps = len(scenarios) * (2 + (0 if args.no_gif else 1))
    with tqdm(total=steps, desc="legibot demo", dynamic_ncols=True) as bar, _Renderer(_spare_cores()) as draw:
        bar.set_postfix_str("compiling the planner (once; cached for later runs)")
        for scn in scenarios:
            shared_planner(scn.config).warmup(scn.scene, scn.weights)
            runs = {}
            for planner in ("legible", "baseline"):
                runs[planner] = simulate(scn, planner)
                rows.append(run_row(runs[planner]))
                bar.set_postfix_str(f"{scn.name} {planner}", refresh=False)
                bar.update(1)
            draw.submit(plot_runs, scn, runs, out / f"{scn.name}.png")
            if not args.no_gif:
                draw.submit(animate_run, runs["legible"], out / f"{scn.name}-legible.gif", done=lambda: bar.update(1))
            for planner, run in runs.items():
                draw.submit(write_json, out / f"{scn.name}-{planner}.json", run.to_json())
        bar.set_postfix_str("drawing", refresh=True)
        draw.wait()
    write_json(out / "summary.json", {"rows": rows, "wall_time_s": time.perf_counter() - t0})
    print(format_table(rows))
    print(f"\nwrote {out}/ (plots, GIFs, runs, summary.json) in {time.perf_counter() - t0:.1f} s")
    return 0 if all(r["arrived"] and r["collisions"] == 0 for r in rows) else 1


def register(sub) -> None:
    """Add ``simulate`` and ``demo`` to the main CLI's ``subparsers``."""
    p = sub.add_parser("simulate", help="run the closed loop on the simulated base and write run.json")
    p.add_argument("scenario", help="a scenario .toml file or a built-in name")
    p.add_argument("--planner", choices=("legible", "baseline"), default="legible")
    add_weight_args(p)
    p.add_argument("--perception", choices=("ground-truth", "synthetic"), default="ground-truth",
                   help="people/observer/map from the scenario, or from the synthetic camera + LIDAR pipeline")
    p.add_argument("--max-time", type=positive_float, default=None, metavar="S",
                   help="give up after S simulated seconds (a positive number; default 3x the straight-line time + 20 s)")
    p.add_argument("--out", required=True, help="run.json to write")
    p.add_argument("--gif", help="run.gif to write")
    p.add_argument("--plot", help="run.png to write")
    p.add_argument("--record", help="run.mcap: record the stack's topics as a ROS 2 bag")
    p.add_argument("--engine", choices=("python", "jax"), default="python",
                   help="python: the production loop (perception, bag recording, plan deadlines); jax: the same "
                        "loop compiled as one JAX program (legibot_jax.rollout; ground truth, no deadline), "
                        "several times faster once compiled (default: python)")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("demo", help="both planners on the built-in restaurant scenes: table, plots, GIFs")
    p.add_argument("--out", default="legibot-demo", metavar="DIR", help="output folder (default: legibot-demo/)")
    p.add_argument("--scenarios", nargs="*", help="scenarios to run (default: the four restaurant runs)")
    p.add_argument("--no-gif", action="store_true", help="skip the GIFs (faster)")
    add_objective_args(p)
    p.set_defaults(func=_cmd_demo)
