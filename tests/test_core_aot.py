"""legibot_jax.aot: the exported plan step gives plan_step's plans, is keyed by what the program depends on,
survives a corrupt file, and does not recompile when counts change within capacity."""

from __future__ import annotations

import contextlib

import jax
import numpy as np
import pytest

import legibot_jax as lj
from legibot_jax import aot
from legibot_jax.optimize import plan_step

#: The event jax.monitoring records for every XLA compile (jax._src.dispatch.BACKEND_COMPILE_EVENT).
BACKEND_COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"


@pytest.fixture(scope="module")
def aot_dir(tmp_path_factory):
    """One folder for the module's exported programs: a program a test loaded serves the next test as it serves
    the next replan (each compile costs ~10-20 s); each test still plans whatever it asserts on."""
    where = tmp_path_factory.mktemp("aot")
    aot.enable(where)
    try:
        yield where
    finally:
        aot.disable()  # back to the test session's setting (conftest.pytest_configure)


@contextlib.contextmanager
def compiles():
    """Collect the durations of the XLA compiles run inside the block (``jax.monitoring``)."""
    seen: list[float] = []

    def listener(event, duration, **_):
        if event == BACKEND_COMPILE_EVENT:
            seen.append(duration)

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield seen
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)


def _small():
    scn = lj.load_scenario("toy-two-goals")
    cfg = scn.config.replace(task_iters=10, legible_iters=10, warm_iters=5)
    return scn, cfg


def test_exported_plans_equal_traced_ones_and_a_second_load_reads_the_file(aot_dir):
    scn, cfg = _small()
    scene = scn.build_scene(cfg)
    planner = lj.LegibilityPlanner(cfg)
    first = jax.block_until_ready(planner.plan(scene, scn.weights))
    files = sorted(aot_dir.glob("plan_step-*.bin"))
    assert len(files) == 1 and files[0].with_suffix(".json").exists()
    with compiles() as n:  # the warm start's leaves are the cold plan's committed outputs
        warm = jax.block_until_ready(planner.plan(scene, scn.weights, warm_start=first, elapsed=0.2))
        warm = jax.block_until_ready(planner.plan(scene, scn.weights, warm_start=jax.device_get(warm), elapsed=0.2))
    assert len(list(aot_dir.glob("plan_step-*.bin"))) == 1  # the warm replan runs the same program,
    assert n == [], n  # and that program is not compiled again for other input shardings
    t1 = cfg.horizon + 1
    import jax.numpy as jnp

    ref = plan_step(scene, scn.weights, jnp.zeros((t1, 2)), jnp.zeros((cfg.max_goals, t1, 2)), jnp.asarray(False),
                    jnp.asarray(0.0, jnp.float32), jnp.zeros((cfg.n_starts, t1, 2)), jnp.asarray(0, jnp.int32),
                    config=cfg)
    np.testing.assert_allclose(np.asarray(first.path), np.asarray(ref.path), atol=1e-5)
    assert set(first.costs) == set(ref.costs)
    assert np.all(np.isfinite(np.asarray(warm.path)))
    assert len(list(aot_dir.glob("plan_step-*.xla"))) == 1  # and its compiled executable, for this machine
    aot.enable(aot_dir)  # a fresh process: nothing loaded, the files are read back
    with compiles() as n:
        again = jax.block_until_ready(lj.LegibilityPlanner(cfg).plan(scene, scn.weights))
    assert n == [], n  # the executable is loaded, not compiled
    np.testing.assert_array_equal(np.asarray(again.path), np.asarray(first.path))  # the same executable
    assert int(again.status) == int(first.status)


LOAD_SCRIPT = """
import sys, jax, numpy as np
import legibot_jax as lj
from legibot_jax import aot
aot.enable(sys.argv[1])
scn = lj.load_scenario("toy-two-goals")
cfg = scn.config.replace(task_iters=10, legible_iters=10, warm_iters=5)
planner, scene, weights = lj.LegibilityPlanner(cfg), scn.build_scene(cfg), scn.weights
seen = []  # the plan's compiles (building the scene compiles small helpers of its own)
jax.monitoring.register_event_duration_secs_listener(
    lambda event, duration, **_: seen.append(event) if event == "/jax/core/compile/backend_compile_duration" else None)
plan = jax.block_until_ready(planner.plan(scene, weights))
np.save(sys.argv[2], np.asarray(plan.path))
print("compiles", len(seen))
"""


def test_a_second_process_loads_the_executable_and_compiles_nothing(aot_dir, tmp_path):
    """What a second CLI run does: a fresh process finds the program's files, plans at once (no XLA compile, no
    lowering) and gets the first process's plan, bit for bit."""
    import os
    import subprocess
    import sys

    scn, cfg = _small()
    scene = scn.build_scene(cfg)
    here = jax.block_until_ready(lj.LegibilityPlanner(cfg).plan(scene, scn.weights))
    assert list(aot_dir.glob("plan_step-*.xla"))
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "LEGIBOT_JAX_CACHE": "off"}
    out = subprocess.run([sys.executable, "-c", LOAD_SCRIPT, str(aot_dir), str(tmp_path / "path.npy")],
                         capture_output=True, text=True, env=env, timeout=600)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[-2:] == ["compiles", "0"], out.stdout
    np.testing.assert_array_equal(np.load(tmp_path / "path.npy"), np.asarray(here.path))


def test_an_executable_fetched_from_the_compilation_cache_never_breaks_a_later_process(aot_dir, tmp_path):
    """A program whose executable file is missing while JAX's persistent cache (the test run's, conftest) holds it:
    ``compile()`` is then a cache hit, and on XLA:CPU such an executable serialised to bytes that loaded but failed
    on their first call, so every later process crashed its first plan (``NOT_FOUND: Function … not found``).
    Only bytes that ran and gave the same plan are stored; a fresh process then plans, whether the file is there
    (no compile) or not (compiled again)."""
    import os
    import subprocess
    import sys

    where = tmp_path / "aot"
    aot.enable(where)
    try:
        scn, cfg = _small()
        scene = scn.build_scene(cfg)
        first = jax.block_until_ready(lj.LegibilityPlanner(cfg).plan(scene, scn.weights))
        for f in where.glob("plan_step-*.xla"):
            f.unlink()
        aot.enable(where)  # a new process's state: nothing loaded, the program file there, no executable file
        again = jax.block_until_ready(lj.LegibilityPlanner(cfg).plan(scene, scn.weights))  # a persistent-cache hit
        np.testing.assert_array_equal(np.asarray(again.path), np.asarray(first.path))
    finally:
        aot.enable(aot_dir)  # back to the module's folder
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "LEGIBOT_JAX_CACHE": "off"}
    out = subprocess.run([sys.executable, "-c", LOAD_SCRIPT, str(where), str(tmp_path / "path.npy")],
                         capture_output=True, text=True, env=env, timeout=600)
    assert out.returncode == 0, out.stderr
    np.testing.assert_array_equal(np.load(tmp_path / "path.npy"), np.asarray(first.path))


def test_counts_and_weights_change_without_a_new_program(aot_dir):
    scn, cfg = _small()
    planner = lj.LegibilityPlanner(cfg)
    jax.block_until_ready(planner.plan(scn.build_scene(cfg), scn.weights))  # loaded (or exported) once
    loaded, files = dict(aot._LOADED), sorted(aot_dir.glob("plan_step-*.bin"))
    rng = np.random.default_rng(0)
    with compiles() as n:
        for k in range(3):
            scene = lj.make_scene(cfg, goals=rng.uniform(-3, 3, (1 + k % cfg.max_goals, 2)), target=0,
                                  robot_xy=(0.0, 0.0), circles=np.c_[rng.uniform(-3, 3, (k, 2)), np.full(k, 0.3)])
            plan = jax.block_until_ready(planner.plan(scene, lj.make_weights(lambda_sim=float(k))))
            assert np.all(np.isfinite(np.asarray(plan.path)))
    assert n == [], n  # no XLA compile: counts and weights within capacity run the loaded program
    assert aot._LOADED.keys() == loaded.keys()  # no new program
    assert all(aot._LOADED[k][0] is fn for k, (fn, _) in loaded.items())
    assert sorted(aot_dir.glob("plan_step-*.bin")) == files


def test_another_config_is_another_program_and_a_corrupt_file_is_exported_again(aot_dir):
    scn, cfg = _small()
    scene = scn.build_scene(cfg)
    jax.block_until_ready(lj.LegibilityPlanner(cfg).plan(scene, scn.weights))
    other = cfg.replace(legible_iters=12)
    jax.block_until_ready(lj.LegibilityPlanner(other).plan(scn.build_scene(other), scn.weights))
    files = sorted(aot_dir.glob("plan_step-*.bin"))
    assert len(files) == 2  # this module's configs: cfg's program and other's
    executables = sorted(aot_dir.glob("plan_step-*.xla"))
    assert len(executables) == 2
    for f in files + executables:
        f.write_bytes(b"not a program")
    aot.enable(aot_dir)
    plan = jax.block_until_ready(lj.LegibilityPlanner(cfg).plan(scene, scn.weights))
    assert np.all(np.isfinite(np.asarray(plan.path)))
    assert any(f.read_bytes() != b"not a program" for f in files)  # exported again,
    # and compiled again: stored when the executable's bytes run (a fresh compile), else removed (a persistent-cache
    # hit, whose bytes do not run on XLA:CPU: test_an_executable_fetched_from_the_compilation_cache_...); cfg's is not
    # left corrupt
    assert any(not f.exists() or f.read_bytes() != b"not a program" for f in executables)


def test_the_default_follows_the_compilation_cache(tmp_path, monkeypatch):
    aot.enable()
    monkeypatch.setattr(aot, "_cache_dir", lambda: None)
    assert aot.directory() is None
    monkeypatch.setattr(aot, "_cache_dir", lambda: str(tmp_path))
    assert aot.directory() == tmp_path / "aot"
    aot.disable()
    try:
        assert aot.directory() is None
    finally:
        aot.disable()  # the test session's setting (conftest.pytest_configure)


KEY_SCRIPT = """
import types
import jax, jax.numpy as jnp, numpy as np
import legibot_jax as lj
from legibot_jax import aot, registry

def probe(path, scene, weights, ctx, config, exact=False):  # a term with a nested function (a code constant)
    def inner(p):
        return jnp.sum(p * 0.0)
    return inner(path)

registry.register_term("probe", probe, task=False, default=0.0, high=1.0)
print("nested", any(isinstance(c, types.CodeType) for t in registry.TERMS.values() for c in t.fn.__code__.co_consts))
scn = lj.load_scenario("toy-two-goals")
cfg = scn.config
p = lj.LegibilityPlanner(cfg)
args = (scn.scene, scn.weights, p._cold_path, p._cold_expected, p._false, np.float32(0.0), p._cold_lanes, p._zero)
leaves, tree = jax.tree_util.tree_flatten(args)
print(aot.program_key(cfg, tree, tuple(jax.typeof(x) for x in leaves)))
"""


def test_the_program_key_is_the_same_in_every_process():
    """A second process finds the first one's file: the key digests nothing process-specific. (Terms with nested
    functions, such as C_obs and C_app until 2026-12-25, once put their code objects' memory addresses into it, so
    every process exported and compiled again; the script registers such a term.)"""
    import os
    import subprocess
    import sys

    keys = set()
    for seed in ("1", "2"):  # string hashing (frozenset order) differs between the two
        env = {**os.environ, "PYTHONHASHSEED": seed, "JAX_PLATFORMS": "cpu", "LEGIBOT_JAX_CACHE": "off"}
        out = subprocess.run([sys.executable, "-c", KEY_SCRIPT], capture_output=True, text=True, env=env, timeout=120)
        assert out.returncode == 0, out.stderr
        assert "nested True" in out.stdout  # the case the key must survive is really there
        keys.add(out.stdout.split()[-1])
    assert len(keys) == 1 and len(next(iter(keys))) == 64


def test_the_jax_engines_rollout_is_stored_and_loaded_like_the_plan_step(aot_dir):
    """``simulate --engine jax`` with the cache on runs the closed loop through ``aot.call``: the stored program
    gives ``rollout.rollout``'s run bit for bit, and a fresh start loads its executable and compiles nothing."""
    import dataclasses

    from legibot_jax.rollout import RolloutConfig, rollout, rollout_scene
    from legibot_jax.sim.jax_engine import rollout_steps, simulate_jax

    aot.enable(aot_dir)  # the module's folder (an earlier test may have pointed aot elsewhere)
    scn, cfg = _small()
    scn = dataclasses.replace(scn, planner={**scn.planner, "task_iters": cfg.task_iters,
                                            "legible_iters": cfg.legible_iters, "warm_iters": cfg.warm_iters})
    assert scn.config == cfg
    first = simulate_jax(scn, max_time=8.0)
    assert len(list(aot_dir.glob("rollout-*.bin"))) == 1 and len(list(aot_dir.glob("rollout-*.xla"))) == 1
    rcfg = RolloutConfig(cfg, record_plans=True)
    ref = jax.device_get(rollout(rollout_scene(scn, rcfg, max_time=8.0), scn.weights, rcfg, rollout_steps(8.0, rcfg)))
    np.testing.assert_array_equal(first.trajectory, np.asarray(ref.trajectory[: int(ref.n_rows)], np.float64))
    assert len(first.replans) == int(ref.replans) > 10
    aot.enable(aot_dir)  # a fresh process: nothing loaded, the files are read back
    with compiles() as n:
        again = simulate_jax(scn, max_time=8.0)
    assert n == [], n  # the executable is loaded, not compiled
    np.testing.assert_array_equal(again.trajectory, first.trajectory)
    np.testing.assert_array_equal(again.commands, first.commands)
