"""The scored grid of a sweep (:class:`SweepResult`) and its JSON (schema ``legibot-sweep/1``)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from legibot_jax.errors import InputError
from legibot_jax.sweep.scoring import nanmean0, pareto_front
from legibot_jax.types import PlannerConfig, Status

#: The JSON schema tag written by :meth:`SweepResult.to_dict`.
SCHEMA = "legibot-sweep/1"
#: The planner options that choose the legibility objective, recorded in the JSON's ``objective``.
OBJECTIVE_FIELDS = ("sim_form", "observers", "route")
#: Status names by code, for the JSON.
STATUS_NAMES = [s.label for s in Status]


def num(v) -> float | None:
    """``float(v)``, or None where it is not finite (JSON has no inf or NaN)."""
    v = float(v)
    return v if math.isfinite(v) else None


def grid_list(a) -> list:
    """A 2-D array as nested lists of floats rounded to 6 digits (None where not finite)."""
    a = np.asarray(a, dtype=np.float64)
    return [[num(round(float(x), 6)) for x in row] for row in a]


@dataclasses.dataclass
class SweepResult:
    """A scored grid over two registered weights (by default λ_sim × λ_fov) and one or more scenarios.

    Arrays are indexed ``[scenario, i, j]``: ``i`` over the first axis (``N0`` values), ``j`` over the
    second (``N1``).

    Attributes:
        scenarios: The scenarios, in order.
        axes: The two swept weights' names, in axis order (default ``("lambda_sim", "lambda_fov")``); any
            registered weights (:mod:`legibot_jax.registry`).
        values: ``((N0,), (N1,))`` the two axes' values.
        config: The planner config used for every plan.
        beta: Observer rationality used for L, 1/m.
        paths: ``(S, N0, N1, w+1, 2)`` legible plan paths.
        status, iterations: ``(S, N0, N1)`` int planner status (:class:`~legibot_jax.types.Status`) and iterations.
        costs: name → ``(S, N0, N1)``: ``total`` (C_LA), ``task``, each legibility term (unweighted),
            ``min_clearance``.
        legibility, legibility_soft: ``(S, N0, N1)`` L (Eq. 11) with hard and soft correctness.
        path_length: ``(S, N0, N1)`` m.
        progress: ``(S, N0, N1)`` how much closer to G* the plan ends than it starts, m.
        length_overhead: ``(S, N0, N1)`` ``length / baseline_length - 1`` (NaN where the baseline has length 0).
        overhead: ``(S, N0, N1)`` the detour overhead, length per metre of progress over the baseline's:
            ``(length / progress) / (baseline_length / baseline_progress) - 1``. It equals
            ``length_overhead`` when both plans arrive; unlike it, it does not reward a plan for being
            slow within the fixed horizon. ``inf`` for a plan that makes no progress; NaN when the baseline makes none.
        reversals: ``(S, N0, N1)`` heading reversals (zig-zags) of each plan.
        baseline: per scenario, the baseline plan's ``path``, ``legibility``, ``legibility_soft``,
            ``length``, ``progress``, ``reversals``, ``status`` (closed loop: of the baseline run, plus
            ``arrived``, ``collisions``, ``time``).
        timing: what :func:`~legibot_jax.batching.run_batches` measured (closed loop: ``rollouts_per_s`` for
            ``plans_per_s``).
        closed_loop: Whether every grid point is a closed-loop run (then ``paths`` are the executed
            ``(S, N0, N1, steps+1, 2)`` positions, valid up to ``n_rows``; ``iterations`` counts replans;
            ``status`` is NONFINITE_FALLBACK where a plan was not followed; ``costs`` is empty).
        arrived, collisions, time, min_clearance, n_rows: Closed loop: ``(S, N0, N1)`` per run: arrival,
            control ticks in collision, duration s, smallest clearance m, trajectory rows. None open-loop.
    """

    scenarios: list
    axes: tuple[str, str]
    values: tuple[np.ndarray, np.ndarray]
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

    @property
    def names(self) -> list[str]:
        """The scenarios' names, in order."""
        return [s.name for s in self.scenarios]

    @property
    def axis_values(self) -> dict[str, np.ndarray]:
        """Swept weight name → its ``(N,)`` values, in axis order."""
        return dict(zip(self.axes, self.values))

    @property
    def lambda_sim(self) -> np.ndarray:
        """``(N0,)`` the first axis' values (λ_sim with the default axes); kept from the λ-only API."""
        return self.values[0]

    @property
    def lambda_fov(self) -> np.ndarray:
        """``(N1,)`` the second axis' values (λ_fov with the default axes); kept from the λ-only API."""
        return self.values[1]

    def at(self, i: int, j: int) -> dict[str, float]:
        """The weights of grid point ``(i, j)``: ``{axes[0]: values[0][i], axes[1]: values[1][j]}``."""
        return {self.axes[0]: float(self.values[0][i]), self.axes[1]: float(self.values[1][j])}

    def score(self, mode: str = "hard") -> np.ndarray:
        """``(S, N0, N1)`` legibility in ``mode`` ("hard" or "soft")."""
        if mode not in ("hard", "soft"):
            raise InputError("mode", '"hard" or "soft"', mode)
        return self.legibility if mode == "hard" else self.legibility_soft

    def point(self, s: int, i: int, j: int) -> dict:
        """Everything about one grid point as plain data."""
        return {
            "scenario": self.scenarios[s].name, **self.at(i, j), "legibility": float(self.legibility[s, i, j]),
            "legibility_soft": float(self.legibility_soft[s, i, j]), "path_length": float(self.path_length[s, i, j]),
            "progress": float(self.progress[s, i, j]), "overhead": num(self.overhead[s, i, j]),
            "length_overhead": num(self.length_overhead[s, i, j]), "reversals": int(self.reversals[s, i, j]),
            "status": STATUS_NAMES[int(self.status[s, i, j])], "iterations": int(self.iterations[s, i, j]),
            "costs": {k: float(v[s, i, j]) for k, v in self.costs.items()},
        }

    def to_dict(self, *, include_paths: bool = False) -> dict:
        """The ``legibot sweep`` JSON (schema ``legibot-sweep/1``; see the README's "λ sweeps" section)."""
        n0, n1 = (len(v) for v in self.values)
        per = []
        for s, scn in enumerate(self.scenarios):
            b = self.baseline[s]
            entry = {
                "name": scn.name,
                "source": scn.source,
                "baseline": {"length": b["length"], "progress": b["progress"], "legibility": b["legibility"],
                             "legibility_soft": b["legibility_soft"], "reversals": b["reversals"],
                             "status": STATUS_NAMES[b["status"]]},
                "legibility": grid_list(self.legibility[s]),
                "legibility_soft": grid_list(self.legibility_soft[s]),
                "path_length": grid_list(self.path_length[s]),
                "progress": grid_list(self.progress[s]),
                "overhead": grid_list(self.overhead[s]),
                "length_overhead": grid_list(self.length_overhead[s]),
                "reversals": self.reversals[s].astype(int).tolist(),
                "status": self.status[s].astype(int).tolist(),
                "iterations": self.iterations[s].astype(int).tolist(),
                "costs": {k: grid_list(v[s]) for k, v in self.costs.items()},
                "pareto": [list(map(int, np.unravel_index(k, self.legibility[s].shape)))
                           for k in pareto_front(self.legibility_soft[s], self.overhead[s])],
            }
            if self.closed_loop:
                entry["arrived"] = self.arrived[s].tolist()
                entry["collisions"] = self.collisions[s].astype(int).tolist()
                entry["time"] = grid_list(self.time[s])
                entry["min_clearance"] = grid_list(self.min_clearance[s])
                entry["baseline"].update({k: b[k] for k in ("arrived", "collisions", "time")})
            if include_paths and self.closed_loop:  # each run up to its end
                entry["paths"] = [[np.round(self.paths[s, i, j, : self.n_rows[s, i, j]], 4).tolist()
                                   for j in range(n1)] for i in range(n0)]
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
            "objective": {k: getattr(self.config, k) for k in OBJECTIVE_FIELDS},
            "status_names": STATUS_NAMES,
            "scenarios": per,
            "summary": {
                "min_legibility": grid_list(self.legibility.min(axis=0)),
                "min_legibility_soft": grid_list(self.legibility_soft.min(axis=0)),
                "mean_overhead": grid_list(nanmean0(self.overhead)),
            },
            "timing": dict(self.timing),
        }
