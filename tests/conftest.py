"""Shared fixtures: compiled planners and closed-loop runs are made once per test session."""

from __future__ import annotations

import os

os.environ.setdefault("MPLBACKEND", "Agg")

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
