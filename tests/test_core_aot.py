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
    aot.enable(aot_dir)  # a fresh process: nothing loaded, the file is read back
    again = jax.block_until_ready(lj.LegibilityPlanner(cfg).plan(scene, scn.weights))
    np.testing.assert_allclose(np.asarray(again.path), np.asarray(first.path), atol=1e-6)
    assert int(again.status) == int(first.status)


def test_counts_and_weights_change_without_a_new_program(aot_dir):
    scn, cfg = _small()
    planner = lj.LegibilityPlanner(cfg)
    jax.block_until_ready(planner.plan(scn.build_scene(cfg), scn.weights))  # loaded (or exported) once
    sizes = lambda: {k: fn._cache_size() for k, (fn, _) in aot._LOADED.items()}  # noqa: E731
    loaded, files = sizes(), sorted(aot_dir.glob("plan_step-*.bin"))
    rng = np.random.default_rng(0)
    with compiles() as n:
        for k in range(3):
            scene = lj.make_scene(cfg, goals=rng.uniform(-3, 3, (1 + k % cfg.max_goals, 2)), target=0,
                                  robot_xy=(0.0, 0.0), circles=np.c_[rng.uniform(-3, 3, (k, 2)), np.full(k, 0.3)])
            plan = jax.block_until_ready(planner.plan(scene, lj.make_weights(lambda_sim=float(k))))
            assert np.all(np.isfinite(np.asarray(plan.path)))
    assert n == [], n  # no XLA compile: counts and weights within capacity run the loaded program
    assert sizes() == loaded and set(loaded.values()) == {1}  # no new program, each compiled once
    assert sorted(aot_dir.glob("plan_step-*.bin")) == files


def test_another_config_is_another_program_and_a_corrupt_file_is_exported_again(aot_dir):
    scn, cfg = _small()
    scene = scn.build_scene(cfg)
    jax.block_until_ready(lj.LegibilityPlanner(cfg).plan(scene, scn.weights))
    other = cfg.replace(legible_iters=12)
    jax.block_until_ready(lj.LegibilityPlanner(other).plan(scn.build_scene(other), scn.weights))
    files = sorted(aot_dir.glob("plan_step-*.bin"))
    assert len(files) == 2  # this module's configs: cfg's program and other's
    for f in files:
        f.write_bytes(b"not a program")
    aot.enable(aot_dir)
    plan = jax.block_until_ready(lj.LegibilityPlanner(cfg).plan(scene, scn.weights))
    assert np.all(np.isfinite(np.asarray(plan.path)))
    assert any(f.read_bytes() != b"not a program" for f in files)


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
