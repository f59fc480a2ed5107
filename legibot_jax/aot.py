r"""Ahead-of-time plan steps: :func:`~legibot_jax.optimize.plan_step` serialised with :mod:`jax.export`.

With the persistent compilation cache alone, a second process still traces and lowers ``plan_step``
(about 0.8 s of the 1.8 s it paid) before the cache can even be asked for the executable. Here the
first process exports the traced program (StableHLO) to ``<directory>/plan_step-<key>.bin``; a later
process deserialises it (milliseconds), and its one compile is a persistent-cache hit.

The file name's key digests everything the traced program depends on:

.. math:: key = \mathrm{sha256}(\text{jax and jaxlib versions, backend, the package's source, the term registry,
          the config, every input's shape, dtype and weak type, the input tree})

so an edited planner, a term registered at run time, another capacity or another JAX never loads a
stale program. A file that does not deserialise is exported again and overwritten.

Beside it, the compiled executable itself is stored (``plan_step-<key>-<machine>.xla``,
:mod:`jax.experimental.serialize_executable`): a later process on the same machine loads it and plans
at once, with no lowering and no compile-cache lookup (together ≈ 0.7 s of a second process's first plan).
Executables are compiled for the host CPU, so ``<machine>`` digests what one depends on beyond the program:
the CPU's model and feature flags, ``XLA_FLAGS``, the package's compile options (:mod:`legibot_jax.xla`), the
device kind and count. A missing or unreadable one is compiled (a persistent-cache hit when the cache is on) and
written again. Like JAX's own cache, these files are loaded with :mod:`pickle`: keep the folder as private as the
cache.

The exported programs live in ``aot/`` inside JAX's persistent compilation cache folder
(``jax_compilation_cache_dir``, set by :func:`legibot_jax.cli.enable_compilation_cache`) whenever that cache
is on, or in the folder given to :func:`enable`; :func:`disable` turns them off whatever the cache.
:class:`~legibot_jax.planner.LegibilityPlanner` then plans through :func:`plan_step`. Only the planner
object uses it: ``optimize.plan_step`` itself stays differentiable and vmappable.

:func:`call` does the same for any other program: ``legibot simulate --engine jax`` stores the closed-loop
rollout with it (``rollout-<key>.bin`` and ``rollout-<key>-<machine>.xla``; the key adds the rollout's config and
``steps``).
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import pickle
import types
from pathlib import Path

import jax
import numpy as np

from legibot_jax import registry, xla
from legibot_jax.optimize import plan_step as traced_step
from legibot_jax.types import Plan, PlannerConfig

_DIR: Path | None = None
#: "cache": follow ``jax_compilation_cache_dir``; "on": ``_DIR``; "off": disabled.
_MODE = "cache"
#: (config, input tree, input avals) → (jitted exported call, output tree); one entry per program this process uses.
_LOADED: dict = {}


def enable(directory: str | os.PathLike | None = None) -> None:
    """Plan through exported programs stored in ``directory`` (created when first written); None: in ``aot/``
    of the persistent compilation cache while that is on (the default)."""
    global _DIR, _MODE
    _DIR, _MODE = (None, "cache") if directory is None else (Path(directory), "on")
    _LOADED.clear()


def disable() -> None:
    """Trace ``plan_step`` in every process, whatever the compilation cache."""
    global _DIR, _MODE
    _DIR, _MODE = None, "off"
    _LOADED.clear()


def directory() -> Path | None:
    """The folder of exported programs, or None when they are off."""
    if _MODE == "cache":
        where = _cache_dir()
        return Path(where) / "aot" if where else None
    return _DIR


def _cache_dir() -> str | None:
    """JAX's persistent compilation cache folder, or None when the cache is off."""
    return jax.config.jax_compilation_cache_dir


@functools.lru_cache(maxsize=1)
def _source_digest() -> str:
    """sha256 of every ``.py`` file of the package (its path and bytes), computed once per process."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def _code_digest(code: types.CodeType, h) -> None:
    """Feed ``code``'s bytecode, names and constants to ``h``, nested functions' code objects recursively.

    Only what is the same in every process goes in: a nested code object's ``repr`` holds its memory address,
    and a frozenset's holds its members in hash order, which string hashing randomises per process.
    """
    h.update(code.co_code)
    h.update("|".join(code.co_names).encode())
    _consts_digest(code.co_consts, h)


def _consts_digest(consts, h) -> None:
    for c in consts:
        if isinstance(c, types.CodeType):
            _code_digest(c, h)
        elif isinstance(c, (tuple, frozenset)):
            h.update(b"(")
            _consts_digest(c if isinstance(c, tuple) else sorted(c, key=repr), h)
            h.update(b")")
        else:
            h.update(repr(c).encode())


def _registry_digest() -> str:
    """The registered terms (name, role, function and its bytecode) and weight names: a term added at run time
    from outside the package changes the program. The same in every process (:func:`_code_digest`)."""
    h = hashlib.sha256()
    for name, t in registry.TERMS.items():
        code = getattr(t.fn, "__code__", None)
        h.update(f"{name}|{t.task}|{t.weight}|{getattr(t.fn, '__module__', '')}.{getattr(t.fn, '__qualname__', '')}"
                 .encode())
        if code is not None:
            _code_digest(code, h)
    h.update("|".join(registry.weight_names()).encode())
    return h.hexdigest()


def program_key(config: PlannerConfig, in_tree, avals) -> str:
    """Hex digest naming the exported program of ``plan_step`` (or of another program, ``config`` being the
    ``key`` of :func:`call`) for these inputs (see the module docstring)."""
    import jaxlib

    parts = [jax.__version__, getattr(jaxlib, "__version__", ""), jax.default_backend(), _source_digest(),
             _registry_digest(), repr(config), str(in_tree), repr(tuple(avals))]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


def _plan_tree(cost_names) -> jax.tree_util.PyTreeDef:
    """The output tree of ``plan_step``: a Plan whose ``costs`` dict has ``cost_names``."""
    return jax.tree_util.tree_structure(Plan(0, 0, {k: 0 for k in cost_names}, 0, 0, 0, 0))


def _export(config: PlannerConfig, in_tree, leaves, path: Path):
    """Trace and export ``plan_step`` for ``leaves``, write it to ``path`` (atomically); return (exported, names)."""
    names: list[str] = []

    def flat(*lv):
        plan = traced_step(*jax.tree_util.tree_unflatten(in_tree, lv), config=config)
        names.extend(plan.costs)
        out, tree = jax.tree_util.tree_flatten(plan)
        assert tree == _plan_tree(plan.costs), "plan_step's output is not a full Plan"
        return tuple(out)

    exported = jax.export.export(jax.jit(flat))(*leaves)
    _write(path, bytes(exported.serialize()))
    _write(path.with_suffix(".json"), json.dumps({"costs": sorted(names)}).encode())
    return exported, sorted(names)


@functools.lru_cache(maxsize=1)
def _machine_digest() -> str:
    """sha256 of what a compiled executable depends on beyond its program: CPU model and flags, XLA flags,
    the backend's device kind and count (computed once per process)."""
    cpu = ""
    try:
        with open("/proc/cpuinfo") as f:
            cpu = "".join(sorted({line for line in f if line.startswith(("model name", "flags", "Features"))}))
    except OSError:  # not Linux: the platform's own description
        import platform

        cpu = f"{platform.machine()}|{platform.processor()}"
    dev = jax.devices()
    parts = [cpu, os.environ.get("XLA_FLAGS", ""), json.dumps(xla.compiler_options(), sort_keys=True),
             dev[0].device_kind, str(len(dev)), jax.default_backend()]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


def _load_executable(path: Path):
    """The compiled executable stored at ``path``, or None when it is missing or does not load."""
    from jax.experimental import serialize_executable

    try:
        blob, in_tree, out_tree = pickle.loads(path.read_bytes())
        return serialize_executable.deserialize_and_load(blob, in_tree, out_tree)
    except Exception:  # missing, truncated, from another JAX: compile again
        return None


def _save_executable(compiled, path: Path, leaves) -> None:
    """Store ``compiled`` at ``path`` (atomically), once a copy loaded back from the bytes has run on ``leaves`` and
    returned exactly ``compiled``'s outputs; a backend that cannot serialise it, or bytes that do not run, leave no
    file.

    The check is not paranoia: on XLA:CPU an executable that ``compile()`` fetched from the persistent compilation
    cache serialises to bytes that load but fail on their first call (``NOT_FOUND: Function … not found``), and
    every later process then failed its first plan. Such a program is compiled (a cache hit, ≈ 2.7 s for the
    restaurant planner) by every process instead of loaded (≈ 0.5 s), until a fresh compile stores a file that runs.
    """
    from jax.experimental import serialize_executable

    try:
        blob = serialize_executable.serialize(compiled)
        want = jax.device_get(compiled(*leaves))
        got = jax.device_get(serialize_executable.deserialize_and_load(*blob)(*leaves))
        same = all(np.array_equal(a, b) for a, b in zip(jax.tree_util.tree_leaves(want),
                                                        jax.tree_util.tree_leaves(got)))
    except Exception:  # cannot serialise, or the copy does not run: no file (the next process compiles)
        same = False
    if not same:
        path.unlink(missing_ok=True)  # nor a stale or corrupt one left from before
        return
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(pickle.dumps(blob))
    os.replace(tmp, path)


def _read_exported(path: Path):
    """The exported program stored at ``path``, or None when it is missing or does not deserialise."""
    try:
        return jax.export.deserialize(bytearray(path.read_bytes()))
    except Exception:  # missing, truncated, from another writer mid-way: export again
        return None


def _load(path: Path):
    """(exported, cost names) from ``path``, or None when either file is missing or does not read."""
    exported = _read_exported(path)
    try:
        names = json.loads(path.with_suffix(".json").read_text())["costs"]
    except Exception:  # missing or truncated: export again
        return None
    return None if exported is None else (exported, list(names))


def _write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (a temporary file beside it, then a rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _compile(exported, leaves, xpath: Path):
    """Compile ``exported`` for ``leaves`` and store the executable at ``xpath`` (:func:`_save_executable`).

    One input sharding for every call: a warm start's leaves are the previous call's (committed) outputs, the
    first call's are not, and without it the second call compiled the same program again (≈ 10 s inside the
    control loop, whose first plans were then all late).
    """
    one = jax.sharding.SingleDeviceSharding(jax.devices()[0])
    fn = xla.compile_lowered(jax.jit(exported.call, in_shardings=one).lower(*leaves))
    _save_executable(fn, xpath, leaves)
    return fn


def _flat(args) -> tuple:
    """``(leaves, tree, avals)`` of a program's arguments: what its key and its lookup depend on."""
    leaves, in_tree = jax.tree_util.tree_flatten(args)
    return leaves, in_tree, tuple(jax.typeof(x) for x in leaves)


def _paths(kind: str, config, in_tree, avals) -> tuple[Path, Path]:
    """The exported program's file (``<kind>-<key>.bin``) and its executable's file on this machine (``.xla``)."""
    where = directory()
    if where is None:
        raise RuntimeError("legibot_jax.aot is off: enable the compilation cache or call aot.enable(directory)")
    path = where / f"{kind}-{program_key(config, in_tree, avals)[:40]}.bin"
    return path, path.with_name(f"{path.stem}-{_machine_digest()[:16]}.xla")


def plan_step(args: tuple, config: PlannerConfig) -> Plan:
    """``optimize.plan_step(*args, config=config)`` through the exported program for these inputs.

    Args:
        args: ``plan_step``'s positional arguments (scene, weights, warm_path, warm_expected, has_warm,
            elapsed, warm_candidates, warm_start).
        config: Static config.

    Returns:
        The same Plan as ``plan_step`` (the same program: loaded as a compiled executable, or compiled once
        per process, a persistent-cache hit when the cache is on).
    """
    leaves, in_tree, avals = _flat(args)
    k = (config, in_tree, avals)
    entry = _LOADED.get(k)
    if entry is None:
        path, xpath = _paths("plan_step", config, in_tree, avals)
        fn = _load_executable(xpath)
        got = _load(path)
        if fn is None or got is None:
            exported, names = got if got is not None else _export(config, in_tree, leaves, path)
            fn = _compile(exported, leaves, xpath)
        else:
            names = got[1]
        entry = _LOADED[k] = (fn, _plan_tree(names))
    fn, out_tree = entry
    return jax.tree_util.tree_unflatten(out_tree, fn(*leaves))



def call(kind: str, fn, args: tuple, key, out_tree):
    """``fn(*args)`` through a stored program, as :func:`plan_step` does for the planner.

    The first process exports ``fn`` for these inputs to ``<kind>-<key>.bin``, compiles it and stores the
    executable (``<kind>-<key>-<machine>.xla``); a later one loads the executable and neither traces nor compiles.
    ``legibot simulate --engine jax`` runs the closed-loop rollout through it
    (:func:`legibot_jax.sim.jax_engine.simulate_jax`).

    Args:
        kind: The program's name in its files (``"rollout"``).
        fn: A jittable function of ``args`` whose output is a pytree of arrays with structure ``out_tree``.
        args: Its positional arguments (pytrees of arrays).
        key: Everything static that ``fn``'s program depends on beyond the package's source, the term registry and
            the inputs' avals (which :func:`program_key` digests anyway), as a value with a stable ``repr``: for the
            rollout, its ``(RolloutConfig, steps)``.
        out_tree: The output's tree structure.

    Returns:
        ``fn(*args)``, computed by the same program (device arrays).
    """
    leaves, in_tree, avals = _flat(args)
    k = (kind, key, in_tree, avals)
    compiled = _LOADED.get(k)
    if compiled is None:
        path, xpath = _paths(kind, key, in_tree, avals)
        compiled = _load_executable(xpath)
        if compiled is None:
            exported = _read_exported(path)
            if exported is None:  # missing or unreadable: export (trace and lower) again
                flat = lambda *lv: tuple(jax.tree_util.tree_leaves(fn(*jax.tree_util.tree_unflatten(in_tree, lv))))  # noqa: E731
                exported = jax.export.export(jax.jit(flat))(*leaves)
                _write(path, bytes(exported.serialize()))
            compiled = _compile(exported, leaves, xpath)
        _LOADED[k] = compiled
    return jax.tree_util.tree_unflatten(out_tree, compiled(*leaves))
