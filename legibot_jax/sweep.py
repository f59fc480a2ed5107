r"""Batched λ sweeps: plan every (scenario, λ_sim, λ_fov) at once, score each plan, and choose λ.

The sweep vmaps the jitted :func:`~legibot_jax.optimize.plan_step` over a flat batch of
(scene, weights) items, in fixed-size batches so that one compilation serves any grid.
With several devices (``len(jax.devices()) > 1``) each batch is split across them with
:func:`jax.shard_map` over a 1-D ``Mesh`` (axis ``"batch"``); every device then runs
its own optimiser loops on its share.

Each plan (a path of ``w + 1`` waypoints, ``Δt`` apart, from a cold start at the
scenario's start) is scored as if it were executed: with the simulated, FOV-gated
observer's legibility score L (the paper's Eq. 11, :func:`legibot_jax.evaluation.legibility_score`)
and its path overhead over the baseline plan (λ_sim = λ_fov = 0) on the same scene: the detour
overhead (length per metre of progress toward G*, relative to the baseline's), which :func:`tune`
minimises, and the raw length ratio ``length_overhead`` (see :class:`SweepResult`).

Example:
    >>> from legibot_jax.sweep import sweep, tune
    >>> res = sweep(["restaurant-s1-target0"], lambda_sim="0:80:33", lambda_fov="0:4:17")
    >>> res.legibility.shape            # (scenarios, λ_sim, λ_fov)
    (1, 33, 17)
    >>> choice = tune(["restaurant-s1-target0", "restaurant-s2-target1"], target_legibility=0.9)
    >>> print(choice.to_toml())
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from functools import lru_cache
from typing import Callable, Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from legibot_jax.errors import InputError
from legibot_jax.optimize import baseline_weights, plan_step
from legibot_jax.registry import TERMS, WEIGHTS, spec
from legibot_jax.scenario import Scenario, load_scenario
from legibot_jax.types import PlannerConfig, Status, Weights, check_weight

#: The JSON schema tag written by :meth:`SweepResult.to_dict`.
SCHEMA = "legibot-sweep/1"
#: Default λ ranges of ``legibot sweep`` / ``legibot tune`` (``"start:stop:count"``).
DEFAULT_LAMBDA_SIM = "0:80:33"
DEFAULT_LAMBDA_FOV = "0:4:17"
#: The weights a sweep varies when it is not told (``axes``).
DEFAULT_AXES = ("lambda_sim", "lambda_fov")
#: Default number of plans per compiled batch (rounded up to a multiple of the device count).
DEFAULT_BATCH = 64
#: Status names by code, for the JSON.
STATUS_NAMES = [s.name.lower() for s in Status]
#: Config fields that may differ between scenarios swept together (they are maxed).
_CAPACITIES = ("max_goals", "max_observers", "max_circles", "max_segments")


def kept_costs() -> tuple[str, ...]:
    """``Plan.costs`` keys kept per grid point: the totals, every registered legibility term, the clearance."""
    return ("total", "task", *(n for n, t in TERMS.items() if not t.task), "min_clearance")


# ---- input parsing -----------------------------------------------------------------------------

def parse_range(text, field: str = "lambda", weight: str | None = None) -> np.ndarray:
    """A λ grid from ``"start:stop:count"`` (inclusive linspace), ``"a,b,c"``, one number, or an array.

    Args:
        text: The grid, as text or numbers.
        field: Name to give in an error (``"--lambda-sim"``).
        weight: The weight the grid is for; every value must then lie in its ``types.WEIGHT_RANGES`` range.

    Raises:
        InputError: malformed text, a count < 1 or > 100000, a non-finite or negative value,
            ``stop < start``, or a value outside ``weight``'s range.
    """
    expected = '"start:stop:count" (e.g. 0:2:33), a comma list, or one number, with values ≥ 0'
    if isinstance(text, str):
        s = text.strip()
        try:
            if ":" in s:
                parts = s.split(":")
                if len(parts) != 3:
                    raise ValueError
                a, b = float(parts[0]), float(parts[1])
                n = int(parts[2])
                if not (math.isfinite(a) and math.isfinite(b)) or n < 1 or n > 100_000 or b < a:
                    raise ValueError
                if n == 1 and a != b:
                    raise ValueError
                vals = np.linspace(a, b, n)
            else:
                vals = np.array([float(p) for p in s.split(",")])
        except ValueError:
            raise InputError(field, expected, text) from None
    else:
        try:
            vals = np.asarray(text, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise InputError(field, expected, text) from None
    if vals.size == 0 or not np.all(np.isfinite(vals)) or np.any(vals < 0):
        raise InputError(field, expected, text if isinstance(text, str) else vals.tolist())
    if weight is not None:
        for v in (vals.min(), vals.max()):
            check_weight(weight, float(v), field)
    return vals.astype(np.float64)


def parse_axes(axes, field: str | None = None) -> tuple[tuple[str, str], tuple[np.ndarray, np.ndarray]]:
    """The names and grids of a sweep's two axes, from ``{name: grid}``.

    Args:
        axes: A mapping of exactly two registered weight names (:mod:`legibot_jax.registry`) to grids
            (anything :func:`parse_range` takes).
        field: Prefix of the field named in an error (``"--axis"`` gives ``"--axis clearance"``); default:
            the weight's name alone.

    Returns:
        ``((name0, name1), (values0, values1))``.

    Raises:
        InputError: not two distinct registered weights, or a grid that :func:`parse_range` refuses
            (naming the axis).
    """
    if not isinstance(axes, Mapping) or len(axes) != 2:
        raise InputError(field or "axes", "{name: grid} of exactly two registered weights",
                         list(axes) if isinstance(axes, Mapping) else axes)
    names = tuple(axes)
    for n in names:
        spec(n, f"{field} {n}" if field else f"axes.{n}")
    grids = tuple(parse_range(axes[n], f"{field} {n}" if field else n, weight=n) for n in names)
    return names, grids


def _as_scenarios(scenarios) -> list[Scenario]:
    if isinstance(scenarios, (str, Scenario)):
        scenarios = [scenarios]
    out = [s if isinstance(s, Scenario) else load_scenario(s) for s in scenarios]
    if not out:
        raise InputError("scenarios", "at least one scenario", 0)
    return out


def common_config(scenarios: Sequence[Scenario]) -> PlannerConfig:
    """One :class:`PlannerConfig` for all scenarios: their capacities maxed, every other field equal.

    Raises:
        InputError: two scenarios differ in a non-capacity setting (horizon, dt, iterations, ...).
    """
    cfgs = [s.config for s in scenarios]
    caps = {k: max(getattr(c, k) for c in cfgs) for k in _CAPACITIES}
    base = cfgs[0].replace(**caps)
    for s, c in zip(scenarios[1:], cfgs[1:]):
        if c.replace(**caps) != base:
            diff = [f.name for f in dataclasses.fields(c)
                    if f.name not in _CAPACITIES and getattr(c, f.name) != getattr(base, f.name)]
            raise InputError("scenarios", f"the same [planner] settings as {scenarios[0].name} "
                             f"(sweep them separately, or pass config=)", f"{s.name} differs in {diff}")
    return base


# ---- the batched planner -----------------------------------------------------------------------

def _plan_one(scene, weights, *, config: PlannerConfig):
    t1 = config.horizon + 1
    plan = plan_step(scene, weights, jnp.zeros((t1, 2), jnp.float32),
                     jnp.zeros((config.max_goals, t1, 2), jnp.float32), jnp.asarray(False),
                     jnp.asarray(0.0, jnp.float32), config=config)
    costs = {k: plan.costs[k] for k in kept_costs() if k in plan.costs}
    return {"path": plan.path, "status": plan.status, "iterations": plan.iterations, "costs": costs}


def resolve_devices(devices=None) -> list:
    """The devices a sweep runs on: ``None`` → all of ``jax.devices()``, an int n → the first n, or a list.

    Raises:
        InputError: an int outside ``[1, len(jax.devices())]`` or an empty list.
    """
    avail = jax.devices()
    if devices is None:
        return list(avail)
    if isinstance(devices, (int, np.integer)) and not isinstance(devices, bool):
        if not 1 <= int(devices) <= len(avail):
            raise InputError("devices", f"a device count in [1, {len(avail)}]", devices)
        return list(avail[: int(devices)])
    devs = list(devices)
    if not devs:
        raise InputError("devices", "at least one device", devs)
    return devs


@lru_cache(maxsize=16)
def batched_planner(config: PlannerConfig, devices: tuple = ()) -> Callable:
    """The compiled batch function ``(scenes, weights) -> dict`` for ``config`` (cached per config and devices).

    Every leaf of ``scenes`` and ``weights`` carries a leading batch axis. With more than one
    device the batch axis is split with :func:`jax.shard_map` over ``Mesh(devices, ("batch",))``
    (its length must then be a multiple of the device count).
    """
    return shard_batch(jax.vmap(lambda s, w: _plan_one(s, w, config=config)), devices)


def shard_batch(f: Callable, devices: tuple = ()) -> Callable:
    """``jit(f)`` for a batched ``f(a, b)``; with several devices, its batch axis split by ``shard_map``.

    The mesh is ``Mesh(devices, ("batch",))`` and every argument and output is split along its leading
    axis, whose length must then be a multiple of the device count. The sweep's planner and the
    closed-loop rollouts (:mod:`legibot_jax.rollout`) share this.
    """
    if len(devices) <= 1:
        return jax.jit(f)
    from jax.sharding import Mesh, PartitionSpec as P

    mesh = Mesh(np.array(devices), ("batch",))
    return jax.jit(jax.shard_map(f, mesh=mesh, in_specs=(P("batch"), P("batch")), out_specs=P("batch"),
                                 check_vma=False))


def _stack(trees):
    return jax.tree_util.tree_map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *trees)


class _Progress:
    """A one-line progress bar over batches on stderr."""

    def __init__(self, total: int, enabled: bool, stream=None, label: str = "sweep"):
        self.total, self.enabled, self.label = total, enabled, label
        self.stream = stream or sys.stderr
        self.t0 = time.perf_counter()

    def update(self, done: int, plans: int) -> None:
        if not self.enabled:
            return
        width = 24
        fill = int(round(width * done / max(self.total, 1)))
        dt = time.perf_counter() - self.t0
        rate = "compiling…" if done == 0 else (f"{plans / dt:,.0f} plans/s" if dt > 0 and plans else "")
        self.stream.write(f"\r{self.label} [{'#' * fill}{'.' * (width - fill)}] {done}/{self.total} batches  {rate}   ")
        if done >= self.total:
            self.stream.write("\n")
        self.stream.flush()


def run_batches(config: PlannerConfig, scenes: list, weights: list, *, batch_size: int = DEFAULT_BATCH,
                devices=None, progress: bool = False, label: str = "sweep", make_fn: Callable | None = None
                ) -> tuple[dict, dict]:
    """Plan every ``(scenes[i], weights[i])`` in compiled batches of ``batch_size`` (the last one padded).

    ``make_fn(devices)`` replaces the batched planner (the closed-loop sweep passes its batched rollout;
    ``devices`` is the tuple to shard over, empty for one device); its outputs are returned as they are.

    Returns:
        Host numpy outputs (``path (N, w+1, 2)``, ``status``, ``iterations``, ``costs`` name → ``(N,)``)
        and timing: ``first_batch_s`` (with the compile, unless cached), ``run_s`` of the other batches,
        ``plans_per_s`` over those (every slot counts, so the padding of the last batch too; None with
        only one batch), ``devices``, ``batch_size``.
    """
    n = len(scenes)
    if n != len(weights) or n == 0:
        raise InputError("batch", "as many scenes as weights, at least one", (len(scenes), len(weights)))
    devs = resolve_devices(devices)
    nd = len(devs)
    if not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
        raise InputError("batch_size", "a positive integer", batch_size)
    bs = int(math.ceil(int(batch_size) / nd) * nd)  # fixed, so that one compile serves every grid size
    shard = tuple(devs) if nd > 1 else ()
    fn = batched_planner(config, shard) if make_fn is None else make_fn(shard)
    nb = int(math.ceil(n / bs))
    bar = _Progress(nb, progress, label=label)
    bar.update(0, 0)
    outs = []
    t_first = t_rest = 0.0
    for b in range(nb):
        idx = np.arange(b * bs, (b + 1) * bs)
        idx = np.minimum(idx, n - 1)  # pad the last batch by repeating the last item
        s = _stack([scenes[i] for i in idx])
        w = _stack([weights[i] for i in idx])
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(s, w))
        dt = time.perf_counter() - t0
        if b == 0:
            t_first = dt
        else:
            t_rest += dt
        outs.append(jax.tree_util.tree_map(np.asarray, jax.device_get(out)))
        if b == 0:
            bar.t0 = time.perf_counter()  # the rate excludes the (compiling) first batch
        bar.update(b + 1, b * bs)
    res = jax.tree_util.tree_map(lambda *xs: np.concatenate(xs)[:n], *outs)
    timed = (nb - 1) * bs  # every slot of the batches after the first, padding included
    timing = {
        "plans": n, "batches": nb, "batch_size": bs, "devices": nd,
        "platform": devs[0].platform, "device_kind": devs[0].device_kind,
        "first_batch_s": t_first, "run_s": t_rest,
        # Warm throughput over the batches after the first (which may include the compile); None with one batch.
        "plans_per_s": (timed / t_rest) if t_rest > 0 else None,
    }
    return res, timing


# ---- scoring ---------------------------------------------------------------------------------

def path_to_trajectory(path, dt: float, yaw0: float = 0.0) -> np.ndarray:
    """A plan path ``(w+1, 2)`` as a trajectory ``(w+1, 4)`` of rows ``[t, x, y, yaw]``.

    ``t = k·dt``; the yaw is the direction of travel of the step leaving each waypoint (the last
    waypoint keeps the last step's; steps shorter than 1 mm keep the previous yaw, starting at ``yaw0``).
    """
    p = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    t = np.arange(len(p)) * float(dt)
    d = np.diff(p, axis=0)
    yaw = np.empty(len(p))
    prev = float(yaw0)
    for k in range(len(p)):
        step = d[min(k, len(d) - 1)] if len(d) else np.zeros(2)
        if np.hypot(*step) > 1e-3:
            prev = math.atan2(step[1], step[0])
        yaw[k] = prev
    return np.c_[t, p, yaw]


def path_length(path) -> float:
    """Length of a polyline ``(N, 2)``, m."""
    p = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    return float(np.sum(np.hypot(*np.diff(p, axis=0).T)))


def score_path(scenario: Scenario, path, dt: float, *, beta: float = 1.0, margin: float = 0.1) -> dict:
    """Legibility (hard and soft Eq. 11), length, progress toward G* and heading reversals of one plan path."""
    from legibot_jax.evaluation import heading_reversals, legibility_score

    traj = path_to_trajectory(path, dt, scenario.robot.yaw)
    p = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    g = np.asarray(scenario.target_goal.xy, dtype=np.float64)
    return {
        "legibility": legibility_score(scenario, traj, beta=beta, mode="hard", margin=margin),
        "legibility_soft": legibility_score(scenario, traj, beta=beta, mode="soft"),
        "length": path_length(p),
        "progress": float(np.linalg.norm(p[0] - g) - np.linalg.norm(p[-1] - g)),
        "reversals": int(heading_reversals(traj)),
    }


def pareto_front(legibility, overhead) -> np.ndarray:
    """Indices (into the flattened inputs) of the points not dominated in (max legibility, min overhead).

    A point is dominated when another has legibility ≥ and overhead ≤, one of them strictly. NaNs are
    ignored. The indices come sorted by increasing overhead.
    """
    L = np.asarray(legibility, dtype=np.float64).reshape(-1)
    o = np.asarray(overhead, dtype=np.float64).reshape(-1)
    ok = np.flatnonzero(np.isfinite(L) & np.isfinite(o))
    order = ok[np.lexsort((-L[ok], o[ok]))]  # by overhead, then legibility descending
    front, best = [], -np.inf
    for i in order:
        if L[i] > best:
            front.append(int(i))
            best = L[i]
    return np.asarray(front, dtype=np.int64)


# ---- the sweep ---------------------------------------------------------------------------------

@dataclasses.dataclass
class SweepResult:
    """A scored grid over two weights (by default λ_sim × λ_fov) and one or more scenarios.

    Arrays are indexed ``[scenario, i, j]``: ``i`` over the first axis, ``j`` over the second.

    Attributes:
        scenarios: The scenarios, in order.
        lambda_sim: ``(Ns,)`` the first axis' values (λ_sim unless ``axes`` names other weights).
        lambda_fov: ``(Nf,)`` the second axis' values (λ_fov unless ``axes`` names other weights).
        config: The planner config used for every plan.
        beta: Observer rationality used for L, 1/m.
        paths: ``(S, Ns, Nf, w+1, 2)`` legible plan paths.
        status, iterations: ``(S, Ns, Nf)`` int planner status (:class:`~legibot_jax.types.Status`) and iterations.
        costs: name → ``(S, Ns, Nf)``: ``total`` (C_LA), ``task``, ``sim``, ``fov`` (unweighted), ``min_clearance``.
        legibility, legibility_soft: ``(S, Ns, Nf)`` L (Eq. 11) with hard and soft correctness.
        path_length: ``(S, Ns, Nf)`` m.
        progress: ``(S, Ns, Nf)`` how much closer to G* the plan ends than it starts, m.
        length_overhead: ``(S, Ns, Nf)`` ``length / baseline_length - 1`` (NaN where the baseline has length 0).
        overhead: ``(S, Ns, Nf)`` the detour overhead, length per metre of progress over the baseline's:
            ``(length / progress) / (baseline_length / baseline_progress) - 1``. It equals
            ``length_overhead`` when both plans arrive; unlike it, it does not reward a plan for being
            slow within the fixed horizon. ``inf`` for a plan that makes no progress; NaN when the baseline makes none.
        reversals: ``(S, Ns, Nf)`` heading reversals (zig-zags) of each plan.
        baseline: per scenario, the baseline plan's ``path``, ``legibility``, ``legibility_soft``,
            ``length``, ``progress``, ``reversals``, ``status`` (closed loop: of the baseline run, plus
            ``arrived``, ``collisions``, ``time``).
        timing: what :func:`run_batches` measured (closed loop: ``rollouts_per_s`` for ``plans_per_s``).
        closed_loop: Whether every grid point is a closed-loop run (then ``paths`` are the executed
            ``(S, Ns, Nf, steps+1, 2)`` positions, valid up to ``n_rows``; ``iterations`` counts replans;
            ``status`` is NONFINITE_FALLBACK where a plan was not followed; ``costs`` is empty).
        arrived, collisions, time, min_clearance, n_rows: Closed loop: ``(S, Ns, Nf)`` per run: arrival,
            control ticks in collision, duration s, smallest clearance m, trajectory rows. None open-loop.
        axes: The two swept weights' names, in axis order (default ``("lambda_sim", "lambda_fov")``); any
            registered weights (:mod:`legibot_jax.registry`).
    """

    scenarios: list
    lambda_sim: np.ndarray
    lambda_fov: np.ndarray
    config: PlannerConfig
    beta: float
    paths: np.ndarray
    status: np.ndarray
    iterations: np.ndarray
    costs: dict
    legibility: np.ndarray
    legibility_soft: np.ndarray
    path_length: np.ndarray
    progress: np.ndarray
    length_overhead: np.ndarray
    overhead: np.ndarray
    reversals: np.ndarray
    baseline: list
    timing: dict
    closed_loop: bool = False
    arrived: np.ndarray | None = None
    collisions: np.ndarray | None = None
    time: np.ndarray | None = None
    min_clearance: np.ndarray | None = None
    n_rows: np.ndarray | None = None
    axes: tuple[str, str] = DEFAULT_AXES

    @property
    def names(self) -> list[str]:
        return [s.name for s in self.scenarios]

    @property
    def axis_values(self) -> dict[str, np.ndarray]:
        """Swept weight name → its ``(N,)`` values, in axis order."""
        return dict(zip(self.axes, (self.lambda_sim, self.lambda_fov)))

    def score(self, mode: str = "hard") -> np.ndarray:
        """``(S, Ns, Nf)`` legibility in ``mode`` ("hard" or "soft")."""
        if mode not in ("hard", "soft"):
            raise InputError("mode", '"hard" or "soft"', mode)
        return self.legibility if mode == "hard" else self.legibility_soft

    def point(self, s: int, i: int, j: int) -> dict:
        """Everything about one grid point as plain data."""
        return {
            "scenario": self.scenarios[s].name, self.axes[0]: float(self.lambda_sim[i]),
            self.axes[1]: float(self.lambda_fov[j]), "legibility": float(self.legibility[s, i, j]),
            "legibility_soft": float(self.legibility_soft[s, i, j]), "path_length": float(self.path_length[s, i, j]),
            "progress": float(self.progress[s, i, j]), "overhead": _num(self.overhead[s, i, j]),
            "length_overhead": _num(self.length_overhead[s, i, j]), "reversals": int(self.reversals[s, i, j]),
            "status": STATUS_NAMES[int(self.status[s, i, j])], "iterations": int(self.iterations[s, i, j]),
            "costs": {k: float(v[s, i, j]) for k, v in self.costs.items()},
        }

    def to_dict(self, *, include_paths: bool = False) -> dict:
        """The ``legibot sweep`` JSON (schema ``legibot-sweep/1``; see the README's "λ sweeps" section)."""
        per = []
        for s, scn in enumerate(self.scenarios):
            b = self.baseline[s]
            entry = {
                "name": scn.name,
                "source": scn.source,
                "baseline": {"length": b["length"], "progress": b["progress"], "legibility": b["legibility"],
                             "legibility_soft": b["legibility_soft"], "reversals": b["reversals"],
                             "status": STATUS_NAMES[b["status"]]},
                "legibility": _grid(self.legibility[s]),
                "legibility_soft": _grid(self.legibility_soft[s]),
                "path_length": _grid(self.path_length[s]),
                "progress": _grid(self.progress[s]),
                "overhead": _grid(self.overhead[s]),
                "length_overhead": _grid(self.length_overhead[s]),
                "reversals": self.reversals[s].astype(int).tolist(),
                "status": self.status[s].astype(int).tolist(),
                "iterations": self.iterations[s].astype(int).tolist(),
                "costs": {k: _grid(v[s]) for k, v in self.costs.items()},
                "pareto": [list(map(int, np.unravel_index(k, self.legibility[s].shape)))
                           for k in pareto_front(self.legibility_soft[s], self.overhead[s])],
            }
            if self.closed_loop:
                entry["arrived"] = self.arrived[s].tolist()
                entry["collisions"] = self.collisions[s].astype(int).tolist()
                entry["time"] = _grid(self.time[s])
                entry["min_clearance"] = _grid(self.min_clearance[s])
                entry["baseline"].update({k: b[k] for k in ("arrived", "collisions", "time")})
            if include_paths and self.closed_loop:  # each run up to its end
                entry["paths"] = [[np.round(self.paths[s, i, j, : self.n_rows[s, i, j]], 4).tolist()
                                   for j in range(len(self.lambda_fov))] for i in range(len(self.lambda_sim))]
                entry["baseline"]["path"] = np.round(b["path"], 4).tolist()
            elif include_paths:
                entry["paths"] = np.round(self.paths[s], 4).tolist()
                entry["baseline"]["path"] = np.round(b["path"], 4).tolist()
            per.append(entry)
        return {
            "schema": SCHEMA,
            "loop": "closed" if self.closed_loop else "open",
            "axes": list(self.axes),
            **{name: values.tolist() for name, values in self.axis_values.items()},
            "beta": self.beta,
            "horizon": self.config.horizon,
            "dt": self.config.dt,
            "status_names": STATUS_NAMES,
            "scenarios": per,
            "summary": {
                "min_legibility": _grid(self.legibility.min(axis=0)),
                "min_legibility_soft": _grid(self.legibility_soft.min(axis=0)),
                "mean_overhead": _grid(_nanmean0(self.overhead)),
            },
            "timing": dict(self.timing),
        }


def overheads(length, progress, base_length, base_progress, min_progress: float = 1e-3):
    """``(length_overhead, detour_overhead)`` of plans ``(S, ...)`` over per-scenario baselines ``(S,)``.

    See :class:`SweepResult` for the definitions.
    """
    length, progress = np.asarray(length, np.float64), np.asarray(progress, np.float64)
    shape = (-1,) + (1,) * (length.ndim - 1)
    bl = np.asarray(base_length, np.float64).reshape(shape)
    bp = np.asarray(base_progress, np.float64).reshape(shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        length_oh = np.where(bl > 1e-6, length / bl - 1.0, np.nan)
        detour = np.where(progress > min_progress, length / np.maximum(progress, min_progress), np.inf)
        base_detour = np.where(bp > min_progress, bl / np.maximum(bp, min_progress), np.nan)
        oh = np.where(np.isfinite(base_detour), detour / base_detour - 1.0, np.nan)
    return length_oh, oh


def _num(v):
    v = float(v)
    return v if math.isfinite(v) else None


def _grid(a) -> list:
    a = np.asarray(a, dtype=np.float64)
    return [[_num(round(float(x), 6)) for x in row] for row in a]


def _nanmean0(a):
    """Mean over axis 0 ignoring NaN (an undefined baseline) but keeping inf (a plan with no progress)."""
    a = np.asarray(a, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        ok = ~np.isnan(a)
        cnt = ok.sum(axis=0)
        tot = np.where(ok, a, 0.0).sum(axis=0)
        return np.where(cnt > 0, tot / np.maximum(cnt, 1), np.nan)


def sweep(scenarios, lambda_sim=DEFAULT_LAMBDA_SIM, lambda_fov=DEFAULT_LAMBDA_FOV, *,
          config: PlannerConfig | None = None, weights: Weights | Sequence[Weights] | None = None,
          beta: float = 1.0, batch_size: int = DEFAULT_BATCH, devices=None, progress: bool = False,
          open_loop: bool = False, rollout_config=None, steps: int | None = None,
          axes: dict | None = None) -> SweepResult:
    """Run and score every ``(scenario, λ_sim, λ_fov)`` of a grid, vmapped (and sharded) in batches.

    ``axes`` sweeps any two registered weights instead, e.g. ``axes={"lambda_sim": "0:80:33",
    "clearance": "0.2:0.6:5"}``; every other weight is the scenario's (or ``weights``').

    By default each grid point is a **closed-loop run** (:func:`legibot_jax.rollout.rollout`: the
    receding-horizon loop of ``legibot simulate`` with deadlines off, replanning at 5 Hz until arrival or
    timeout), scored on the executed trajectory, and one closed-loop baseline run (λ = 0) per scenario
    gives the overheads. With ``open_loop`` each grid point is instead one cold
    :func:`~legibot_jax.optimize.plan_step` from the scenario's start (identical to
    ``LegibilityPlanner(config).plan(scene, w)``), scored as if its ``w`` waypoints were executed: fast,
    but the score of an 8 s fragment rather than of the run.

    Args:
        scenarios: Scenario objects or names/paths (one or a list).
        lambda_sim, lambda_fov: Grids (``"start:stop:count"``, a comma list, a number, or an array).
        config: Planner config for every scene; default: the scenarios' common config (:func:`common_config`).
        weights: Base weights (one for all, or one per scenario); default each scenario's own. λ is replaced.
        beta: Observer rationality β for the legibility score, 1/m.
        batch_size: Plans per compiled batch (one compile per config and batch size).
        devices: ``None`` (all devices; sharded when there are several), a count, or a device list.
        progress: Draw a progress bar over batches on stderr.
        open_loop: Score one open-loop plan per grid point instead of a closed-loop run.
        rollout_config: Closed loop: the :class:`~legibot_jax.rollout.RolloutConfig` (default: the Python
            loop's settings with ``config``); its ``planner`` replaces ``config``.
        steps: Closed loop: control-tick bound (default: every scenario's timeout,
            :func:`legibot_jax.rollout.default_steps`).
        axes: ``{name: grid}`` of exactly two registered weights (grids as for ``lambda_sim``); replaces
            ``lambda_sim`` and ``lambda_fov``. The result's ``lambda_sim``/``lambda_fov`` then hold the
            first/second axis' values, and ``result.axes`` their names.

    Raises:
        InputError: bad ranges or axes, scenarios that cannot share a config, a scene over capacity,
            or a scenario without observers (the legibility score needs O*).
    """
    from legibot_jax.evaluation._inputs import positive

    scns = _as_scenarios(scenarios)
    names, (ls, lf) = parse_axes(axes if axes is not None else {"lambda_sim": lambda_sim, "lambda_fov": lambda_fov})
    beta = positive(beta, "beta", allow_zero=True)
    cfg = config or common_config(scns)
    if weights is None:
        base_w = [s.weights for s in scns]
    elif isinstance(weights, Weights):
        base_w = [weights] * len(scns)
    else:
        base_w = list(weights)
        if len(base_w) != len(scns):
            raise InputError("weights", f"one Weights or {len(scns)} (one per scenario)", len(base_w))
    if not open_loop:
        from legibot_jax.rollout import RolloutConfig, default_steps, rollout_fn, rollout_scene

        rcfg = rollout_config or RolloutConfig(cfg)
        cfg = rcfg.planner
        steps = default_steps(scns, rcfg) if steps is None else steps
        scenes = [rollout_scene(s, rcfg) for s in scns]
    else:
        scenes = [s.build_scene(cfg) for s in scns]
    for s in scns:
        if not s.observers:
            raise InputError("scenarios", "scenarios with at least one observer (the legibility score needs O*)",
                             s.name)

    f32 = lambda v: jnp.asarray(v, jnp.float32)  # noqa: E731
    items_s, items_w = [], []
    for k in range(len(scns)):
        for a in ls:
            for b in lf:
                items_s.append(scenes[k])
                items_w.append(base_w[k]._replace(**{names[0]: f32(a), names[1]: f32(b)}))
    for k in range(len(scns)):  # baselines
        items_s.append(scenes[k])
        items_w.append(baseline_weights(base_w[k]))
    S, Ns, Nf = len(scns), len(ls), len(lf)
    ng = S * Ns * Nf
    grid = lambda a: a[:ng].reshape((S, Ns, Nf) + a.shape[1:])  # noqa: E731
    if not open_loop:
        out, timing = run_batches(cfg, items_s, items_w, batch_size=batch_size, devices=devices, progress=progress,
                                  label="closed-loop sweep", make_fn=lambda shard: rollout_fn(rcfg, steps, True, shard))
        timing = {**timing, "rollouts_per_s": timing.pop("plans_per_s"), "steps": steps}
        return dataclasses.replace(_closed_loop_result(scns, ls, lf, cfg, beta, out, timing, grid, ng), axes=names)
    out, timing = run_batches(cfg, items_s, items_w, batch_size=batch_size, devices=devices, progress=progress)
    paths = grid(out["path"])
    base_paths = out["path"][ng:]
    baseline = []
    for k, scn in enumerate(scns):
        sc = score_path(scn, base_paths[k], cfg.dt, beta=beta)
        baseline.append({"path": base_paths[k], "legibility": sc["legibility"],
                         "legibility_soft": sc["legibility_soft"], "length": sc["length"], "progress": sc["progress"],
                         "reversals": sc["reversals"], "status": int(out["status"][ng + k])})
    L = np.zeros((S, Ns, Nf))
    Ls = np.zeros((S, Ns, Nf))
    length = np.zeros((S, Ns, Nf))
    prog = np.zeros((S, Ns, Nf))
    rev = np.zeros((S, Ns, Nf), np.int64)
    for k, scn in enumerate(scns):
        for i in range(Ns):
            for j in range(Nf):
                sc = score_path(scn, paths[k, i, j], cfg.dt, beta=beta)
                L[k, i, j], Ls[k, i, j] = sc["legibility"], sc["legibility_soft"]
                length[k, i, j], rev[k, i, j] = sc["length"], sc["reversals"]
                prog[k, i, j] = sc["progress"]
    length_oh, overhead = overheads(length, prog, np.array([b["length"] for b in baseline]),
                                    np.array([b["progress"] for b in baseline]))
    return SweepResult(
        scenarios=scns, lambda_sim=ls, lambda_fov=lf, config=cfg, beta=beta, paths=paths,
        status=grid(out["status"]).astype(np.int64), iterations=grid(out["iterations"]).astype(np.int64),
        costs={k: grid(v).astype(np.float64) for k, v in out["costs"].items()},
        legibility=L, legibility_soft=Ls, path_length=length, progress=prog, length_overhead=length_oh,
        overhead=overhead, reversals=rev,
        baseline=baseline, timing=timing, axes=names)


def score_trajectory(scenario: Scenario, traj, *, beta: float = 1.0, margin: float = 0.1) -> dict:
    """Legibility (hard and soft Eq. 11), length, progress toward G* and heading reversals of an executed run."""
    from legibot_jax.evaluation import heading_reversals, legibility_score

    traj = np.asarray(traj, dtype=np.float64)
    g = np.asarray(scenario.target_goal.xy, dtype=np.float64)
    return {
        "legibility": legibility_score(scenario, traj, beta=beta, mode="hard", margin=margin),
        "legibility_soft": legibility_score(scenario, traj, beta=beta, mode="soft"),
        "length": path_length(traj[:, 1:3]),
        "progress": float(np.linalg.norm(traj[0, 1:3] - g) - np.linalg.norm(traj[-1, 1:3] - g)),
        "reversals": int(heading_reversals(traj)),
    }


def _closed_loop_result(scns, ls, lf, cfg, beta, out, timing, grid, ng) -> SweepResult:
    """Score a batch of rollouts (grid points, then one baseline per scenario) into a SweepResult."""
    S, Ns, Nf = len(scns), len(ls), len(lf)
    n_rows = np.asarray(out.n_rows)
    trajs = np.asarray(out.trajectory, np.float64)
    scores = []
    for idx in range(len(n_rows)):
        k = idx // (Ns * Nf) if idx < ng else idx - ng
        scores.append(score_trajectory(scns[k], trajs[idx, : int(n_rows[idx])], beta=beta))
    status = np.where(np.asarray(out.failed_plans) > 0, int(Status.NONFINITE_FALLBACK), int(Status.CONVERGED))
    baseline = []
    for k in range(S):
        sc, i = scores[ng + k], ng + k
        baseline.append({"path": trajs[i, : int(n_rows[i]), 1:3], "legibility": sc["legibility"],
                         "legibility_soft": sc["legibility_soft"], "length": sc["length"], "progress": sc["progress"],
                         "reversals": sc["reversals"], "status": int(status[i]), "arrived": bool(out.arrived[i]),
                         "collisions": int(out.collisions[i]), "time": float(out.time[i])})
    field = lambda key, dtype=np.float64: grid(np.array([sc[key] for sc in scores], dtype))  # noqa: E731
    length, prog = field("length"), field("progress")
    length_oh, overhead = overheads(length, prog, np.array([b["length"] for b in baseline]),
                                    np.array([b["progress"] for b in baseline]))
    return SweepResult(
        scenarios=scns, lambda_sim=ls, lambda_fov=lf, config=cfg, beta=beta, paths=grid(trajs[..., 1:3]),
        status=grid(status).astype(np.int64), iterations=grid(np.asarray(out.replans)).astype(np.int64), costs={},
        legibility=field("legibility"), legibility_soft=field("legibility_soft"), path_length=length, progress=prog,
        length_overhead=length_oh, overhead=overhead, reversals=field("reversals", np.int64), baseline=baseline,
        timing=timing, closed_loop=True, arrived=grid(np.asarray(out.arrived)).astype(bool),
        collisions=grid(np.asarray(out.collisions)).astype(np.int64), time=grid(np.asarray(out.time, np.float64)),
        min_clearance=grid(np.asarray(out.min_clearance, np.float64)), n_rows=grid(n_rows).astype(np.int64))


# ---- choosing λ ---------------------------------------------------------------------------------

@dataclasses.dataclass
class TuneResult:
    """The outcome of :func:`tune`.

    Attributes:
        feasible: Whether some grid point meets the target on every scenario.
        lambda_sim, lambda_fov: The choice (the best-scoring point when infeasible).
        target: The legibility target.
        mode: "hard" or "soft" correctness.
        per_scenario: At the choice: name → {"legibility", "overhead", "reversals", "status"}.
        mean_overhead: Mean detour overhead over the scenarios at the choice (:attr:`SweepResult.overhead`).
        min_legibility: Lowest legibility over the scenarios at the choice.
        n_feasible: How many grid points (of the coarse grid) meet the target.
        sweeps: The coarse sweep, then the refinement sweep if one ran (for ``refine="gradient"``: the
            closed-loop sweep of the single point the ascent ended at).
        refinement: ``refine="gradient"``: ``{"mu", "steps": [{"lambda_sim", "lambda_fov", "J", "grad"}],
            "kept"}``; else None.
    """

    feasible: bool
    lambda_sim: float
    lambda_fov: float
    target: float
    mode: str
    per_scenario: dict
    mean_overhead: float | None
    min_legibility: float
    n_feasible: int
    sweeps: list
    refinement: dict | None = None

    def message(self) -> str:
        """One human sentence: the choice, or why there is none."""
        names = ", ".join(self.per_scenario)
        g = self.sweeps[0]
        rng = (f"λ_sim ∈ [{g.lambda_sim.min():g}, {g.lambda_sim.max():g}] × "
               f"λ_fov ∈ [{g.lambda_fov.min():g}, {g.lambda_fov.max():g}]")
        if self.feasible:
            oh = "n/a" if self.mean_overhead is None else f"{100 * self.mean_overhead:+.1f} %"
            edge = [name for name, v, vals in (("λ_sim", self.lambda_sim, g.lambda_sim),
                                               ("λ_fov", self.lambda_fov, g.lambda_fov))
                    if len(vals) > 1 and (v >= vals.max() or (v <= vals.min() and vals.min() > 0))]
            note = f"; at the edge of the {' and '.join(edge)} range, a wider one may do better" if edge else ""
            return (f"λ_sim = {self.lambda_sim:g}, λ_fov = {self.lambda_fov:g}: legibility ≥ {self.target:g} "
                    f"({self.mode}) on {names} with mean detour overhead {oh} "
                    f"({self.n_feasible} of {g.legibility[0].size} grid points meet the target{note})")
        return (f"no (λ_sim, λ_fov) in {rng} reaches legibility ≥ {self.target:g} ({self.mode}) on every "
                f"scenario ({names}); the most legible is min L = {self.min_legibility:.3f} at "
                f"λ_sim = {self.lambda_sim:g}, λ_fov = {self.lambda_fov:g}")

    def to_toml(self) -> str:
        """The choice as a scenario ``[planner]`` table (with the evidence as comments)."""
        lines = [f"# legibot tune: smallest mean detour overhead with legibility L >= {self.target:g} "
                 f"({self.mode}, beta = {self.sweeps[0].beta:g}) on every scenario"]
        for name, p in self.per_scenario.items():
            oh = "n/a" if p["overhead"] is None else f"{100 * p['overhead']:+.1f} %"
            lines.append(f"#   {name}: L = {p['legibility']:.3f}, detour overhead {oh}, {p['reversals']} reversals")
        g = self.sweeps[0]
        lines.append(f"# grid: lambda_sim {g.lambda_sim.min():g}..{g.lambda_sim.max():g} ({len(g.lambda_sim)}), "
                     f"lambda_fov {g.lambda_fov.min():g}..{g.lambda_fov.max():g} ({len(g.lambda_fov)})"
                     + (f"; refined by gradient ascent on L_soft - {self.refinement['mu']:g} * overhead "
                        f"({len(self.refinement['steps']) - 1} steps, "
                        f"{'kept' if self.refinement['kept'] else 'not kept'})" if self.refinement else
                        f"; refined over {len(self.sweeps[1].lambda_sim)} x {len(self.sweeps[1].lambda_fov)} "
                        f"points around the best" if len(self.sweeps) > 1 else ""))
        if not self.feasible:
            lines.append("# NO grid point met the target; these are the most legible weights found")
        lines += ["[planner]", f"lambda_sim = {_toml_float(self.lambda_sim)}",
                  f"lambda_fov = {_toml_float(self.lambda_fov)}", ""]
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {"feasible": self.feasible, "lambda_sim": self.lambda_sim, "lambda_fov": self.lambda_fov,
                "target": self.target, "mode": self.mode, "per_scenario": self.per_scenario,
                "mean_overhead": self.mean_overhead, "min_legibility": self.min_legibility,
                "n_feasible": self.n_feasible, "message": self.message(), "refinement": self.refinement}


def _toml_float(v: float) -> str:
    s = repr(float(round(v, 6)))
    return s if ("." in s or "e" in s) else s + ".0"


def _choose(res: SweepResult, target: float, mode: str):
    """Best grid point of one sweep: (feasible, i, j, min_L, mean_overhead, n_feasible)."""
    L = res.score(mode)
    minL = L.min(axis=0)
    oh = _nanmean0(res.overhead)
    lam_sum = res.lambda_sim[:, None] + res.lambda_fov[None, :]
    feas = minL >= target - 1e-9
    if res.closed_loop:  # a run that does not arrive, or touches anything, never qualifies
        feas &= res.arrived.all(axis=0) & (res.collisions.sum(axis=0) == 0)
    n_feas = int(feas.sum())
    if n_feas:
        key = np.where(feas, np.nan_to_num(oh, nan=np.inf), np.inf)
        cand = np.argwhere(key == key.min())
        i, j = min(map(tuple, cand), key=lambda ij: (lam_sum[ij], ij))
    else:  # the most legible point (ties: the higher soft L, then the cheaper)
        soft = res.legibility_soft.min(axis=0)
        cand = np.argwhere(minL == minL.max())
        i, j = min(map(tuple, cand), key=lambda ij: (-soft[ij], np.nan_to_num(oh[ij], nan=np.inf), lam_sum[ij]))
    return bool(n_feas), int(i), int(j), float(minL[i, j]), _num(oh[i, j]), n_feas


def tune(scenarios, target_legibility: float, lambda_sim=DEFAULT_LAMBDA_SIM, lambda_fov=DEFAULT_LAMBDA_FOV, *,
         mode: str = "hard", refine="grid", refine_points: int = 5, coarse: SweepResult | None = None,
         mu: float = 0.5, gradient_steps: int = 6, **sweep_kw) -> TuneResult:
    """The (λ_sim, λ_fov) with the smallest mean detour overhead whose legibility meets the target on every scenario.

    A coarse :func:`sweep` over the grid picks the best grid point (ties: the smaller λ_sim + λ_fov).
    With ``refine``, a second sweep of ``refine_points``² points over the neighbouring grid cells
    (same config and batch size, so nothing recompiles) may improve it; the refined choice is kept
    only if it too meets the target and costs no more overhead.

    Args:
        scenarios: Scenario objects or names.
        target_legibility: Target L in [0, 1].
        lambda_sim, lambda_fov: The search grid.
        mode: "hard" (the paper's arg-max correctness) or "soft" (P(G*)).
        refine: ``"grid"`` (or True): the local refinement sweep; ``"gradient"``: gradient ascent on
            :math:`J = \\overline{L_{soft}} - \\mu\\,\\overline{\\text{overhead}}` through the closed-loop
            rollout (:func:`legibot_jax.rollout.objective_grad_fn`, forward mode) from the best grid point,
            kept if its closed-loop sweep meets the target (and improves J, or reaches a target the grid
            missed); ``"none"`` (or False): the grid point.
        refine_points: Points per axis of the grid refinement.
        mu: Weight of the detour overhead in the gradient objective.
        gradient_steps: Ascent steps (each one closed-loop rollout per scenario with two tangents).
        coarse: A ready coarse sweep to reuse (its grid and scenarios are used).
        **sweep_kw: Passed to :func:`sweep` (config, weights, beta, batch_size, devices, progress).

    Returns:
        TuneResult; ``feasible`` is False (and :meth:`TuneResult.message` says so) when no grid point meets the target.
    """
    if (isinstance(target_legibility, bool) or not isinstance(target_legibility, (int, float, np.floating))
            or not 0.0 <= float(target_legibility) <= 1.0):
        raise InputError("target_legibility", "a number in [0, 1]", target_legibility)
    if mode not in ("hard", "soft"):
        raise InputError("mode", '"hard" or "soft"', mode)
    if "axes" in sweep_kw or (coarse is not None and tuple(coarse.axes) != DEFAULT_AXES):
        raise InputError("axes", "λ_sim × λ_fov (tune chooses λ; sweep other weights with sweep(axes=...))",
                         list(sweep_kw.get("axes") or coarse.axes))
    target = float(target_legibility)
    res = coarse if coarse is not None else sweep(scenarios, lambda_sim, lambda_fov, **sweep_kw)
    sweeps = [res]
    feas, i, j, minL, oh, n_feas = _choose(res, target, mode)
    best = (res, i, j)
    refine = {True: "grid", False: "none"}.get(refine, refine)
    if refine not in ("grid", "gradient", "none"):
        raise InputError("refine", '"grid", "gradient" or "none"', refine)
    refinement = None
    if refine == "grid" and feas and (len(res.lambda_sim) > 1 or len(res.lambda_fov) > 1):
        def around(vals, k):
            if len(vals) == 1:
                return np.array([vals[0]])
            lo, hi = vals[max(k - 1, 0)], vals[min(k + 1, len(vals) - 1)]
            return np.linspace(lo, hi, max(int(refine_points), 2))
        kw = dict(sweep_kw)
        kw.setdefault("config", res.config)
        kw["beta"] = res.beta
        fine = sweep(res.scenarios, around(res.lambda_sim, i), around(res.lambda_fov, j), **kw)
        sweeps.append(fine)
        f_feas, fi, fj, f_minL, f_oh, _ = _choose(fine, target, mode)
        if f_feas and (oh is None or (f_oh is not None and f_oh < oh - 1e-12)):
            best, minL, oh = (fine, fi, fj), f_minL, f_oh
    elif refine == "gradient":
        if not res.closed_loop:
            raise InputError("refine", '"grid" or "none" for an open-loop sweep (the gradient is taken through '
                             'the closed loop)', refine)
        kw = dict(sweep_kw)
        kw.setdefault("config", res.config)
        kw["beta"] = res.beta
        trail, theta = _gradient_ascent(res, i, j, mu, gradient_steps, kw)
        fine = sweep(res.scenarios, [theta[0]], [theta[1]], **kw)
        sweeps.append(fine)
        f_feas, fi, fj, f_minL, f_oh, _ = _choose(fine, target, mode)
        J_grid = trail[0]["J"]
        kept = f_feas and (not feas or max(t["J"] for t in trail) > J_grid + 1e-9)
        if kept:
            best, minL, oh, feas = (fine, fi, fj), f_minL, f_oh, True
        refinement = {"mu": float(mu), "steps": trail, "kept": bool(kept)}
    r, i, j = best
    L = r.score(mode)
    per = {s.name: {"legibility": float(L[k, i, j]), "overhead": _num(r.overhead[k, i, j]),
                    "reversals": int(r.reversals[k, i, j]), "status": STATUS_NAMES[int(r.status[k, i, j])]}
           for k, s in enumerate(r.scenarios)}
    if r.closed_loop:
        for k, s in enumerate(r.scenarios):
            per[s.name].update(arrived=bool(r.arrived[k, i, j]), collisions=int(r.collisions[k, i, j]),
                               legibility_soft=float(r.legibility_soft[k, i, j]))
    return TuneResult(feasible=feas, lambda_sim=float(r.lambda_sim[i]), lambda_fov=float(r.lambda_fov[j]),
                      target=target, mode=mode, per_scenario=per, mean_overhead=oh, min_legibility=minL,
                      n_feasible=n_feas, sweeps=sweeps, refinement=refinement)


def _gradient_ascent(res: SweepResult, i: int, j: int, mu: float, n_steps: int, sweep_kw: dict):
    """Ascend J(λ) (:func:`legibot_jax.rollout.objective`) from grid point (i, j); returns (trail, best θ).

    Each step moves by ``step`` grid cells along the range-scaled gradient direction
    (:math:`u = g \\odot r`, θ += step · r ⊙ u / ‖u‖ with r the grid's ranges, λ ≥ 0); a step that lowers J is
    undone and ``step`` halved. Starts at one grid cell.
    """
    from legibot_jax.rollout import RolloutConfig, default_steps, objective_grad_fn, rollout_scene, stack

    if isinstance(mu, bool) or not isinstance(mu, (int, float)) or not (0 <= mu < math.inf):
        raise InputError("mu", "a number ≥ 0", mu)
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise InputError("gradient_steps", "a positive integer", n_steps)
    scns = res.scenarios
    rcfg = sweep_kw.get("rollout_config") or RolloutConfig(res.config)
    steps = sweep_kw.get("steps") or default_steps(scns, rcfg)
    w = sweep_kw.get("weights")
    base_w = [s.weights for s in scns] if w is None else ([w] * len(scns) if isinstance(w, Weights) else list(w))
    scenes = stack([rollout_scene(s, rcfg) for s in scns])
    weights = stack(base_w)
    base_detour = np.array([b["length"] / max(b["progress"], 1e-3) for b in res.baseline], np.float32)
    fn = objective_grad_fn(rcfg, int(steps), float(mu), float(res.beta))
    span = lambda v: float(v.max() - v.min()) if len(v) > 1 else max(float(v[0]), 1.0)  # noqa: E731
    r = np.array([span(res.lambda_sim), span(res.lambda_fov)])
    cells = np.array([max(len(res.lambda_sim) - 1, 1), max(len(res.lambda_fov) - 1, 1)], float)
    step = 1.0
    theta = np.array([res.lambda_sim[i], res.lambda_fov[j]], np.float64)
    trail = []
    J, g, aux = fn(jnp.asarray(theta, jnp.float32), scenes, weights, base_detour)
    best_J, best_theta = float(J), theta.copy()
    for _ in range(int(n_steps)):
        g = np.asarray(g, np.float64)
        trail.append({"lambda_sim": float(theta[0]), "lambda_fov": float(theta[1]), "J": float(J),
                      "grad": [float(x) for x in g]})
        u = g * r
        norm = float(np.linalg.norm(u))
        if not np.isfinite(norm) or norm == 0.0:
            break
        cand = np.maximum(theta + step * (r / cells) * u / norm * np.sqrt(2.0), 0.0)
        J2, g2, _ = fn(jnp.asarray(cand, jnp.float32), scenes, weights, base_detour)
        if float(J2) >= float(J):
            theta, J, g = cand, J2, g2
            if float(J) > best_J:
                best_J, best_theta = float(J), theta.copy()
        else:
            step *= 0.5
    trail.append({"lambda_sim": float(theta[0]), "lambda_fov": float(theta[1]), "J": float(J),
                  "grad": [float(x) for x in np.asarray(g, np.float64)]})
    return trail, best_theta


# ---- figure ------------------------------------------------------------------------------------

def _axis_label(name: str) -> str:
    """``lambda_sim`` → ``λ_sim``; another weight → its name and unit (``clearance [m]``)."""
    unit = WEIGHTS[name].unit if name in WEIGHTS else "–"
    return name.replace("lambda_", "λ_") + ("" if unit == "–" else f" [{unit}]")


def plot_sweep(result: SweepResult, path_out, *, mode: str = "hard") -> None:
    """Heatmaps of L and of the detour overhead per scenario, and the Pareto front (written atomically)."""
    from matplotlib.figure import Figure  # no pyplot: the caller's backend is left alone

    from legibot_jax.outputs import atomic_path

    S = len(result.scenarios)
    fig = Figure(figsize=(13, 3.6 * S))
    axes = fig.subplots(S, 3, squeeze=False)
    ext = [result.lambda_fov.min(), result.lambda_fov.max(), result.lambda_sim.min(), result.lambda_sim.max()]
    L = result.score(mode)
    for k, scn in enumerate(result.scenarios):
        for ax, data, title, cmap, lim in ((axes[k, 0], L[k], f"legibility L ({mode})", "viridis", (0, 1)),
                                           (axes[k, 1], 100 * result.overhead[k], "detour overhead [%]", "magma",
                                            (None, None))):
            im = ax.imshow(data, origin="lower", aspect="auto", extent=ext, cmap=cmap, interpolation="nearest",
                           vmin=lim[0], vmax=lim[1])
            ax.set_xlabel(_axis_label(result.axes[1]))
            ax.set_ylabel(_axis_label(result.axes[0]))
            ax.set_title(f"{scn.name}: {title}", fontsize=9)
            fig.colorbar(im, ax=ax)
        ax = axes[k, 2]
        ax.scatter(100 * result.overhead[k].ravel(), result.legibility_soft[k].ravel(), s=6, alpha=0.4,
                   label="grid points")
        front = pareto_front(result.legibility_soft[k], result.overhead[k])
        ax.plot(100 * result.overhead[k].ravel()[front], result.legibility_soft[k].ravel()[front], "r-o", ms=3,
                label="Pareto front")
        ax.set_xlabel("detour overhead [%]")
        ax.set_ylabel("legibility L (soft)")
        ax.set_title(f"{scn.name}: Pareto front", fontsize=9)
        ax.legend(loc="lower right", fontsize=7)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_path(path_out) as tmp:
        fig.savefig(tmp, dpi=100)
