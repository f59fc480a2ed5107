"""Shared fixtures: compiled planners and closed-loop runs are made once per test session."""

from __future__ import annotations

import os

os.environ.setdefault("MPLBACKEND", "Agg")
# The persistent compilation cache (and the exported plan steps that follow it) stays off for the whole
# session unless a test turns it on in its own folder: a CLI call made in-process would otherwise switch it
# on in ~/.cache for every later test, so what a test exercised depended on the order the tests ran in.
os.environ.setdefault("LEGIBOT_JAX_CACHE", "off")

import pytest

import legibot_jax as lj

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
