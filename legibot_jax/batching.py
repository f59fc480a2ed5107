r"""Fixed-size compiled batches, optionally sharded over devices: the planner's and the rollout's shared runner.

A batched function ``f(a, b)`` (every leaf of ``a`` and ``b`` with a leading batch axis ``B``) is
jitted once per static config and batch size; with several devices the batch axis is split by
:func:`jax.shard_map` over a 1-D ``Mesh(devices, ("batch",))`` so that each device runs its own share.
:func:`run_batches` feeds a flat list of ``N`` items through it in ``⌈N / B⌉`` batches (the last one
padded, by default by repeating the last item), so one compilation serves any grid size.

This module sits below both :mod:`legibot_jax.rollout` (the closed-loop rollouts use
:func:`shard_batch` and :func:`resolve_devices`) and :mod:`legibot_jax.sweep` (which runs its grids
through :func:`run_batches`); it imports neither.

Example:
    >>> from legibot_jax.batching import run_batches
    >>> out, timing = run_batches(config, scenes, weights, batch_size=64, progress=True)
    >>> out["path"].shape               # (N, w + 1, 2)
"""

from __future__ import annotations

import math
import time
from functools import lru_cache
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from legibot_jax import xla
from legibot_jax.errors import InputError
from legibot_jax.optimize import plan_step
from legibot_jax.registry import TERMS
from legibot_jax.types import PlannerConfig

#: Default number of plans per compiled batch (rounded up to a multiple of the device count).
DEFAULT_BATCH = 64


def kept_costs() -> tuple[str, ...]:
    """``Plan.costs`` keys kept per batch item: the totals, every registered legibility term, the clearance."""
    return ("total", "task", *(n for n, t in TERMS.items() if not t.task), "min_clearance")


def resolve_devices(devices=None) -> list:
    """The devices a batch runs on: ``None`` → all of ``jax.devices()``, an int n → the first n, or a list.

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


#: Which leaves of each argument of a batched function carry the batch axis: one ``(treedef, flags)`` per
#: argument, ``flags`` a tuple of one bool per flattened leaf (:func:`shared_leaves`). None: every leaf does.
Sharing = tuple


def _axes(sharing: Sharing, batched, shared) -> tuple:
    """Per argument, its pytree with ``batched`` at every batched leaf and ``shared`` at every shared one."""
    return tuple(jax.tree_util.tree_unflatten(td, [batched if b else shared for b in flags]) for td, flags in sharing)


def shard_batch(f: Callable, devices: tuple = (), sharing: Sharing | None = None) -> Callable:
    """``jit(f)`` for a batched ``f(a, b)``; with several devices, its batch axis split by ``shard_map``.

    The mesh is ``Mesh(devices, ("batch",))`` and every argument and output is split along its leading
    axis, whose length ``B`` must then be a multiple of the device count (each device gets ``B / D`` items).
    The sweep's planner and the closed-loop rollouts (:mod:`legibot_jax.rollout`) share this.

    Args:
        f: The batched function.
        devices: The devices to split over; one or none: no split.
        sharing: Which leaves carry the batch axis (:data:`Sharing`); the others are replicated on
            every device. None: all of them.
    """
    if len(devices) <= 1:
        return xla.jit(f)
    from jax.sharding import Mesh, PartitionSpec as P

    mesh = Mesh(np.array(devices), ("batch",))
    in_specs = (P("batch"), P("batch")) if sharing is None else _axes(sharing, P("batch"), P())
    return xla.jit(jax.shard_map(f, mesh=mesh, in_specs=in_specs, out_specs=P("batch"), check_vma=False))


def shared_leaves(items: list) -> tuple:
    r"""Which leaves of a list of equally shaped pytrees differ between the items.

    A leaf that is the same array in every item (the same object, or equal shape, dtype and values) is
    *shared*: a batch passes it once, without a batch axis, and ``vmap`` leaves everything computed from
    shared leaves alone unbatched. In a λ sweep of one scene that is the scene (its distance grid is
    ≈ 0.7 MB) and the task weights, so the expected paths ξ̃^G (which depend on neither λ) are solved once
    per batch instead of once per grid point.

    Args:
        items: N pytrees with the same structure.

    Returns:
        ``(treedef, flags)``: ``flags[i]`` is True where leaf i differs between some two items.
    """
    flat = [jax.tree_util.tree_flatten(t) for t in items]
    td = flat[0][1]
    first = flat[0][0]
    flags = []
    for i, x0 in enumerate(first):
        a0 = np.asarray(x0)
        same = all(leaves[i] is x0 or _equal(a0, np.asarray(leaves[i])) for leaves, _ in flat[1:])
        flags.append(not same)
    return td, tuple(flags)


def _equal(a: np.ndarray, b: np.ndarray) -> bool:
    """The same shape, dtype and bits (so -0.0 is not 0.0, and a NaN equals itself), without copies."""
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    return bool(np.array_equal(np.ascontiguousarray(a).view(np.uint8), np.ascontiguousarray(b).view(np.uint8)))


def _every_leaf(tree) -> tuple:
    """``(treedef, flags)`` with every leaf batched."""
    leaves, td = jax.tree_util.tree_flatten(tree)
    return td, (True,) * len(leaves)


def stack_items(items: list, sharing_one: tuple):
    """One batch of ``items`` as host arrays: batched leaves stacked on a leading axis, shared leaves once."""
    td, flags = sharing_one
    flat = [jax.tree_util.tree_leaves(t) for t in items]
    leaves = [np.stack([np.asarray(f[i]) for f in flat]) if b else np.asarray(flat[0][i])
              for i, b in enumerate(flags)]
    return jax.tree_util.tree_unflatten(td, leaves)


def _plan_one(scene, weights, *, config: PlannerConfig):
    t1 = config.horizon + 1
    plan = plan_step(scene, weights, jnp.zeros((t1, 2), jnp.float32),
                     jnp.zeros((config.max_goals, t1, 2), jnp.float32), jnp.asarray(False),
                     jnp.asarray(0.0, jnp.float32), config=config)
    costs = {k: plan.costs[k] for k in kept_costs() if k in plan.costs}
    return {"path": plan.path, "status": plan.status, "iterations": plan.iterations, "costs": costs}


@lru_cache(maxsize=16)
def batched_planner(config: PlannerConfig, devices: tuple = (), sharing: Sharing | None = None) -> Callable:
    """The compiled batch function ``(scenes, weights) -> dict`` for ``config`` (cached per config, devices, sharing).

    Each item is one cold :func:`~legibot_jax.optimize.plan_step` from the scene's start. Every leaf of
    ``scenes`` and ``weights`` carries a leading batch axis ``B``, except those ``sharing`` marks shared
    (:func:`shared_leaves`), which are passed once for the whole batch. The outputs are ``path (B, w+1, 2)``,
    ``status (B,)``, ``iterations (B,)`` and ``costs`` name → ``(B,)`` (:func:`kept_costs`). With more than one
    device the batch axis is split as in :func:`shard_batch`.
    """
    one = lambda s, w: _plan_one(s, w, config=config)  # noqa: E731
    vf = jax.vmap(one) if sharing is None else jax.vmap(one, in_axes=_axes(sharing, 0, None))
    return shard_batch(vf, devices, sharing)


def run_batches(config: PlannerConfig, scenes: list, weights: list, *, batch_size: int = DEFAULT_BATCH,
                devices=None, progress: bool = False, label: str = "sweep", make_fn: Callable | None = None,
                share: bool = True, pad: Callable | None = None) -> tuple[dict, dict]:
    """Plan every ``(scenes[i], weights[i])`` in compiled batches of ``batch_size`` (the last one padded).

    The batched planner gets the leaves that are the same in every item (:func:`shared_leaves`: in a λ sweep
    of one scene, the scene and the task weights) once per batch, without a batch axis, so what depends on
    them alone is computed once per batch. ``make_fn(devices)`` replaces the batched planner (the closed-loop
    sweep passes its batched rollout; ``devices`` is the tuple to shard over, empty for one device); it gets
    every leaf stacked, and its outputs are returned as they are. ``share=False`` stacks every leaf for the
    planner too (the batches before shared leaves; ``benchmarks/bench_sweep.py`` times both).
    ``pad(scene, weights) -> (scene, weights)`` makes the item that fills the last batch's empty slots from the
    last item (default: the last item itself; the closed-loop sweep passes
    :func:`~legibot_jax.rollout.ended_item`, a run that has ended before its first replan, so that the slots
    cost no periods); their outputs are dropped.
    ``progress`` draws a :mod:`tqdm` bar over the batches on stderr (a widget in Jupyter) whose rate
    excludes the first (compiling) batch.

    Returns:
        Host numpy outputs (``path (N, w+1, 2)``, ``status``, ``iterations``, ``costs`` name → ``(N,)``)
        and timing: ``first_batch_s`` (with the compile, unless cached), ``run_s`` of the other batches,
        ``plans_per_s``: the items of those batches (not their padding) per second of ``run_s`` (None with
        only one batch), ``devices``, ``batch_size``.

    Raises:
        InputError: different numbers of scenes and weights, none, a bad ``batch_size`` or ``devices``.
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
    if make_fn is None and share:
        sharing = (shared_leaves(scenes), shared_leaves(weights))
        if not any(sharing[0][1] + sharing[1][1]):  # N copies of one item: vmap needs one batched leaf
            sharing = (sharing[0], _every_leaf(weights[0]))
        fn = batched_planner(config, shard, sharing)
    else:
        sharing = (_every_leaf(scenes[0]), _every_leaf(weights[0]))
        fn = batched_planner(config, shard) if make_fn is None else make_fn(shard)
    nb = int(math.ceil(n / bs))
    filler = (scenes[-1], weights[-1]) if pad is None or n % bs == 0 else pad(scenes[-1], weights[-1])
    outs = []
    t_first = t_rest = 0.0
    with tqdm(total=nb, desc=label, disable=not progress, dynamic_ncols=True, postfix="compiling…",
              bar_format="{desc} |{bar:24}| {n_fmt}/{total_fmt} batches{postfix}") as bar:
        for b in range(nb):
            idx = range(b * bs, (b + 1) * bs)  # the last batch's empty slots get the filler
            s = stack_items([scenes[i] if i < n else filler[0] for i in idx], sharing[0])
            w = stack_items([weights[i] if i < n else filler[1] for i in idx], sharing[1])
            t0 = time.perf_counter()
            out = jax.block_until_ready(fn(s, w))
            dt = time.perf_counter() - t0
            if b == 0:
                t_first = dt
            else:
                t_rest += dt
            outs.append(jax.tree_util.tree_map(np.asarray, jax.device_get(out)))
            bar.set_postfix_str(f"{(min((b + 1) * bs, n) - bs) / t_rest:,.0f} plans/s" if t_rest > 0 else "",
                                refresh=False)
            bar.update(1)
    res = jax.tree_util.tree_map(lambda *xs: np.concatenate(xs)[:n], *outs)
    timed = n - bs  # the items of the batches after the first (their padding aside)
    timing = {
        "plans": n, "batches": nb, "batch_size": bs, "devices": nd,
        "platform": devs[0].platform, "device_kind": devs[0].device_kind,
        "first_batch_s": t_first, "run_s": t_rest,
        # Warm throughput over the batches after the first (which may include the compile); None with one batch.
        "plans_per_s": (timed / t_rest) if t_rest > 0 else None,
    }
    return res, timing
