"""Shared fixtures: compiled planners and closed-loop runs are made once per test session."""

from __future__ import annotations

import os

os.environ.setdefault("MPLBACKEND", "Agg")
# The persistent compilation cache (and the exported plan steps that follow it) stays off for the whole
# session unless a test turns it on in its own folder: a CLI call made in-process would otherwise switch it
# on in ~/.cache for every later test, so what a test exercised depended on the order the tests ran in.
os.environ.setdefault("LEGIBOT_JAX_CACHE", "off")

import shutil
import subprocess
import sys
import tempfile


def _compile_as_the_package_does() -> None:
    """The test processes compile everything as the package compiles its programs (:mod:`legibot_jax.xla`): with
    ``XLA_FLAGS`` set to its options, the tests' own programs and eager operations take them too (clean runs on
    2026-12-25: 889 s with this against 1064 s with the package's per-program options alone; 770 s against 1101 s
    before the package set them, one session earlier). Not with
    ``LEGIBOT_JAX_XLA=default``, and not where this jaxlib does not know the flag (an unknown flag in
    ``XLA_FLAGS`` aborts the process): a fresh interpreter tries it once, and xdist's workers inherit the result.
    """
    from legibot_jax import xla

    if os.environ.get("LEGIBOT_TEST_XLA_FLAGS_TRIED") or xla.mode() == "default":
        return
    os.environ["LEGIBOT_TEST_XLA_FLAGS_TRIED"] = "1"
    flags = " ".join(f"--{k}={str(v).lower()}" for k, v in xla.FAST_COMPILE.items())
    env = {**os.environ, "XLA_FLAGS": f"{os.environ.get('XLA_FLAGS', '')} {flags}".strip(), "JAX_PLATFORMS": "cpu"}
    probe = subprocess.run([sys.executable, "-c", "import jax.numpy as jnp; jnp.zeros(1).block_until_ready()"],
                           env=env, capture_output=True, timeout=120)
    if probe.returncode == 0:
        os.environ["XLA_FLAGS"] = env["XLA_FLAGS"]


_compile_as_the_package_does()

import jax
import pytest

import legibot_jax as lj
from legibot_jax import aot

#: Environment variable naming the test run's shared XLA compilation cache (see :func:`pytest_configure`).
RUN_CACHE = "LEGIBOT_TEST_XLA_CACHE"


def pytest_configure(config):
    """One XLA compilation cache for the whole test run, in a fresh temporary folder.

    The controller makes the folder before xdist starts its workers, which inherit it through the environment,
    so a program compiled by one worker (or by an earlier test that traced the same computation again) is
    fetched by the next instead of compiled again. The cache holds XLA executables only: a hit runs the same
    program, so no result depends on which test compiled first. It starts empty on every run (the
    controller deletes it at the end), so nothing carries over from one run to the next. The exported plan
    steps of ``legibot_jax.aot``, which follow the cache by default, stay off unless a test turns them on.
    """
    if not os.environ.get(RUN_CACHE):
        os.environ[RUN_CACHE] = tempfile.mkdtemp(prefix="legibot-test-xla-")
        config._legibot_owns_cache = True
    jax.config.update("jax_compilation_cache_dir", os.environ[RUN_CACHE])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    aot.disable()


def pytest_unconfigure(config):
    if getattr(config, "_legibot_owns_cache", False):
        shutil.rmtree(os.environ.pop(RUN_CACHE), ignore_errors=True)

RESTAURANT = lj.scenario.restaurant_scenarios()


@pytest.fixture(scope="session")
def restaurant():
    return lj.load_scenario("restaurant-s1-target0")


@pytest.fixture(scope="session")
def planner(restaurant):
    """The planner for the built-in scenes' default config, compiled once (shared with the closed loop)."""
    from legibot_jax.sim.loop import shared_planner

    p = shared_planner(restaurant.config)
    p.warmup(restaurant.scene, restaurant.weights)
    return p


@pytest.fixture(scope="session")
def restaurant_runs(planner):
    """Closed-loop runs of both planners on the four restaurant scenarios: {(name, planner): RunResult}."""
    from legibot_jax.sim import simulate

    runs = {}
    for name in RESTAURANT:
        scn = lj.load_scenario(name)
        for kind in ("legible", "baseline"):
            runs[name, kind] = simulate(scn, kind)
    return runs


#: The files that take longest (minutes of compiles), run first (``--no-loadscope-reorder`` keeps this order).
#: xdist gives each worker two files to start with, alternately (the first to one worker, the second to the
#: other, ...), then the next file whenever one is done (``--dist loadfile``): the notebook (3-8 min) and
#: test_rollout.py (~11 min) start at once on the two workers, and no long file is left to start last while
#: the other worker idles.
LONG_FIRST = ("test_notebook.py", "test_rollout.py", "test_sweep.py", "test_core_aot.py", "test_loop.py",
              "test_sweep_cli.py", "test_core_planner.py", "test_core_static.py", "test_core_gradients.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: k for k, name in enumerate(LONG_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(LONG_FIRST)))  # stable: the rest keep their order
