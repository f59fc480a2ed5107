r"""Batched sweeps over any two registered weights, their scores, and choosing weights from them.

The grid is ``{name: values}`` of two weights of :mod:`legibot_jax.registry` (by default λ_sim × λ_fov).
Every (scenario, grid point) is planned at once (vmapped, in fixed-size batches, sharded over devices:
:mod:`legibot_jax.batching`), by default closed-loop to the goal (:mod:`legibot_jax.rollout`). Each run (or
plan) is scored as if it were executed: with the simulated, FOV-gated observer's legibility score L (the
paper's Eq. 11) and its path overhead over the baseline (every legibility λ at 0) on the same scene: the
detour overhead (length per metre of progress toward G*, relative to the baseline's), which :func:`tune`
minimises, and the raw length ratio ``length_overhead`` (see :class:`SweepResult`).

One concern per module:

* :mod:`~legibot_jax.sweep.ranges`: grids and axes (parsing, checking against the registry, labels);
* :mod:`~legibot_jax.sweep.scoring`: legibility, length, progress, reversals, overheads, the Pareto front;
* :mod:`~legibot_jax.sweep.result`: :class:`SweepResult` and its JSON;
* :mod:`~legibot_jax.sweep.grid`: :func:`sweep` (build the items, run the batches, score them);
* :mod:`~legibot_jax.sweep.tuning`: :func:`tune`, :class:`TuneResult` and its TOML;
* :mod:`~legibot_jax.sweep.plot`: :func:`plot_sweep`;
* :mod:`~legibot_jax.sweep.commands`: ``legibot sweep`` and ``legibot tune``.

Example:
    >>> from legibot_jax.sweep import sweep, tune
    >>> res = sweep(["restaurant-s1-target0"], lambda_sim="0:80:33", lambda_fov="0:4:17")
    >>> res.legibility.shape            # (scenarios, λ_sim, λ_fov)
    (1, 33, 17)
    >>> res = sweep(["head-turn"], axes={"lambda_sim": "0:80:9", "clearance": "0.2:0.6:5"})
    >>> choice = tune(["restaurant-s1-target0", "restaurant-s2-target1"], target_legibility=0.9)
    >>> print(choice.to_toml())
"""

from legibot_jax.batching import (DEFAULT_BATCH, batched_planner, kept_costs, resolve_devices, run_batches,
                                  shard_batch)
from legibot_jax.sweep.grid import common_config, sweep
from legibot_jax.sweep.plot import plot_sweep
from legibot_jax.sweep.ranges import (DEFAULT_AXES, DEFAULT_GRIDS, DEFAULT_LAMBDA_FOV, DEFAULT_LAMBDA_SIM,
                                      axis_label, parse_axes, parse_range, short_name)
from legibot_jax.sweep.result import SCHEMA, STATUS_NAMES, SweepResult
from legibot_jax.sweep.scoring import (overheads, pareto_front, path_length, path_to_trajectory, score_path,
                                       score_trajectory)
from legibot_jax.sweep.tuning import Choice, TuneResult, choose, tune

__all__ = [
    "DEFAULT_AXES", "DEFAULT_BATCH", "DEFAULT_GRIDS", "DEFAULT_LAMBDA_FOV", "DEFAULT_LAMBDA_SIM", "SCHEMA",
    "STATUS_NAMES", "Choice", "SweepResult", "TuneResult", "axis_label", "batched_planner", "choose",
    "common_config", "kept_costs", "overheads", "parse_axes", "parse_range", "pareto_front", "path_length",
    "path_to_trajectory", "plot_sweep", "resolve_devices", "run_batches", "score_path", "score_trajectory",
    "shard_batch", "short_name", "sweep", "tune",
]
