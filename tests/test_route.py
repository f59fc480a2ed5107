"""The delivery's legible route (``planner.route = "legible"``): the search, the lane, C_route and the closed loop."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import legibot_jax as lj
from legibot_jax import costs
from legibot_jax.errors import InputError
from legibot_jax.evaluation.legibility import legibility_score
from legibot_jax.geodesic import geodesic_field
from legibot_jax.geometry import polyline_lane
from legibot_jax.route import ROUTE_BUDGET, legible_route
from legibot_jax.scenario_random import random_restaurant


def test_the_lane_starts_at_the_robot_and_walks_the_polyline_at_the_speed():
    poly = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [1.0, 1.0]])  # the end repeated: a padded route
    want = [[0.5, 0.2], [0.7, 0.0], [0.9, 0.0], [1.0, 0.1], [1.0, 0.3], [1.0, 0.5]]  # nearest point (0.5, 0)
    np.testing.assert_allclose(polyline_lane(poly, (0.5, 0.2), 0.5, 0.4, 6, xp=np), want, atol=1e-12)
    lane = jax.jit(polyline_lane, static_argnums=(3, 4))(jnp.asarray(poly, jnp.float32), jnp.array([0.5, 0.2]),
                                                         jnp.float32(0.5), 0.4, 6)
    np.testing.assert_allclose(np.asarray(lane), want, atol=1e-6)
    end = polyline_lane(poly, (1.2, 0.95), 0.5, 0.4, 4, xp=np)  # near the end: the rest is the end itself
    np.testing.assert_allclose(end, [[1.2, 0.95]] + [[1.0, 1.0]] * 3, atol=1e-12)
    speed = jax.grad(lambda v: polyline_lane(jnp.asarray(poly), jnp.array([0.5, 0.2]), v, 0.4, 6)[2, 0])(0.5)
    assert float(speed) == pytest.approx(2 * 0.4)  # r₂ = ρ(0.5 + 2·v·Δt), on the first segment: ∂x/∂v = 2Δt


def test_the_route_starts_at_the_start_ends_at_the_arrival_disc_and_keeps_its_budget():
    scn = random_restaurant(1000, 7)
    route = legible_route(scn)
    k = scn.target_index
    start = np.asarray(scn.robot.xy, float)
    assert route.shape == (4, 2) and np.allclose(route[0], start)
    assert np.linalg.norm(route[-1] - scn.goals[k].xy) <= scn.robot.arrive_distance + 1e-9
    geodesic = geodesic_field(scn)(start[None])[0, k] - scn.robot.arrive_distance
    assert np.sum(np.linalg.norm(np.diff(route, axis=0), axis=1)) <= ROUTE_BUDGET * geodesic + 1e-6
    np.testing.assert_array_equal(route, legible_route(scn))  # the same seed, the same route
    j = (k + 1) % len(scn.goals)
    other = legible_route(scn, start=start + [0.3, 0.5], target=j)
    assert np.allclose(other[0], start + [0.3, 0.5])
    assert np.linalg.norm(other[-1] - scn.goals[j].xy) <= scn.robot.arrive_distance + 1e-9
    # the route reads better than the straight start–target line to the gated observer it is searched for
    straight = np.array([start, scn.goals[k].xy - scn.robot.arrive_distance * (scn.goals[k].xy - start)
                         / np.linalg.norm(scn.goals[k].xy - start)])

    def soft(poly):
        seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
        s = np.linspace(0.0, seg.sum(), 400)
        xy = np.stack([np.interp(s, np.r_[0.0, np.cumsum(seg)], poly[:, c]) for c in (0, 1)], -1)
        return legibility_score(scn, np.c_[s / scn.robot.max_speed, xy, np.zeros(len(s))], mode="soft")

    assert soft(route) > soft(straight) + 0.05
    for kw, field in (({"target": 9}, "target"), ({"start": (0.0, math.nan)}, "start"), ({"samples": 0}, "samples"),
                      ({"t0": math.inf}, "t0")):
        with pytest.raises(InputError) as e:
            legible_route(scn, **kw)
        assert e.value.field == field


def test_the_gating_reads_the_head_schedule_from_the_delivery_start():
    """head-turn's O* turns from 110° (t ≤ 4 s) to 70° (t ≥ 10 s), 120° of view: a point 150° off its axis is seen
    at first, not later, so a delivery that begins at t0 = 10 s must not count it as seen."""
    from legibot_jax.route import last_seen

    scn = lj.load_scenario("head-turn")
    o = scn.observers[scn.target_observer_index]
    assert len(o.heading_schedule) and o.fov == pytest.approx(np.radians(120))
    seen_early = np.asarray(o.xy) + 2.0 * np.array([np.cos(np.radians(150)), np.sin(np.radians(150))])
    xy = np.broadcast_to(seen_early, (1, 9, 2))
    times = np.linspace(0.0, 2.0, 9)[None]
    assert np.all(last_seen(scn, xy, times) >= 0)
    assert np.all(last_seen(scn, xy, times + 10.0) == -1)


def _route_scene():
    cfg = lj.PlannerConfig(horizon=6, max_goals=2, max_observers=1, max_circles=1, route="legible")
    route = np.array([[0.0, 0.0], [1.0, 0.5], [3.0, 0.5]])
    scene = lj.make_scene(cfg, goals=np.array([[4.0, 0.0]]), target=0, robot_xy=(0.0, 0.0), route=route)
    return cfg, scene, route


def test_c_route_is_the_tracking_error_where_the_scene_has_a_route_and_0_without():
    cfg, scene, route = _route_scene()
    assert scene.route.shape == (4, 2) and bool(scene.route_on)
    np.testing.assert_array_equal(np.asarray(scene.route), np.r_[route, route[-1:]].astype(np.float32))
    path = jnp.c_[jnp.linspace(0.0, 1.5, 7), jnp.zeros(7)]
    ctx = costs.CostContext(scene.goals[0], jnp.stack([path] * 2))
    w = lj.make_weights()
    lane = polyline_lane(route, (0.0, 0.0), float(w.preferred_speed), cfg.dt, 7, xp=np)
    want = cfg.dt * np.sum((np.asarray(path, float)[1:] - lane[1:]) ** 2)  # no step has arrived
    assert float(costs.route_cost(path, scene, w, ctx, cfg, exact=True)) == pytest.approx(want, rel=1e-5)
    assert float(costs.route_cost(path, scene, w, ctx, cfg)) == pytest.approx(want, rel=1e-3)
    br = costs.breakdown(path, scene, w, ctx, cfg)
    assert float(br["route"]) == pytest.approx(want, rel=1e-5)
    assert float(costs.breakdown(path, scene, lj.baseline_weights(w), ctx, cfg)["total"]) == pytest.approx(
        float(br["total"]) - float(w.lambda_route) * float(br["route"]), rel=1e-5)  # the baseline's λ_route is 0
    assert float(costs.route_cost(path, scene._replace(route_on=jnp.asarray(False)), w, ctx, cfg)) == 0.0
    none = dataclasses.replace(cfg, route="none")  # no route option: the term is not in the program at all
    assert float(costs.route_cost(path, scene, w, ctx, none)) == 0.0
    check_grads(lambda p: costs.route_cost(p, scene, w, ctx, cfg), (path + 0.01,), order=1, modes=("fwd", "rev"),
                atol=1e-2, rtol=1e-2)


def test_a_bad_route_or_route_option_names_the_field():
    cfg, _, route = _route_scene()
    for bad in (route[:1], np.r_[route, route, route][:5], route * math.nan, route[:, :1]):
        with pytest.raises(InputError) as e:
            lj.make_scene(cfg, goals=np.array([[4.0, 0.0]]), target=0, robot_xy=(0.0, 0.0), route=bad)
        assert e.value.field == "route"
    with pytest.raises(InputError) as e:
        lj.PlannerConfig(route="global")
    assert e.value.field == "planner.route"


def test_the_jax_rollout_carries_the_route_the_planner_node_searches_and_plans_as_it_does():
    import math

    from legibot_jax.rollout import RolloutConfig, rollout, rollout_scene
    from legibot_jax.sim import simulate
    from legibot_jax.sim.jax_engine import rollout_steps

    base = random_restaurant(1000, 7)
    scn = dataclasses.replace(base, planner={**base.planner, "route": "legible"})
    cfg = RolloutConfig(scn.config, record_plans=True)
    rs = rollout_scene(scn, cfg)
    assert bool(rs.scene.route_on) and not bool(rollout_scene(base, RolloutConfig(base.config)).scene.route_on)
    np.testing.assert_allclose(np.asarray(rs.scene.route), legible_route(scn), atol=1e-6)
    res = jax.device_get(rollout(rs, scn.weights, cfg, rollout_steps(1.0, cfg)))  # the first second's replans
    run = simulate(scn, "legible", deadline=math.inf, max_time=1.0)
    plans = [r["path"] for r in run.replans if "path" in r]
    assert int(res.replans) >= 2 and len(plans) >= 2
    for i in range(2):  # the cold plan, then the first warm one: the same plans, C_route included
        assert float(np.abs(res.plans[i] - plans[i]).max()) <= 1e-3, i
    assert run.replans[0]["costs"]["route"] > 0.0


def test_a_tracked_legible_route_reads_better_where_the_horizon_alone_misses_it():
    """random-s1000-007 (report range): the plans alone turn toward G* too late for the diners' reading; the
    route searched over the whole delivery reads better under both observer models, on a path about as long.

    The runs are chaotic (README, "Single closed-loop runs are chaotic"): from starts moved 0 / ±1 µm, under XLA's
    default and legacy CPU emitters (2026-12-25), the route gained 0.039–0.113 (Dragan observer) and 0.071–0.145
    (geodesic) on paths 0.99–1.16 × as long; five of the six within 1.032 × and gaining ≥ 0.086 / 0.130, the
    sixth (the legacy emitters' run from the scenario's own start) the outlier. The bounds cover all six."""
    from legibot_jax.sim import simulate

    scn = random_restaurant(1000, 7)
    tracked = dataclasses.replace(scn, planner={**scn.planner, "route": "legible"})
    assert tracked.config.route == "legible" and scn.config.route == "none"
    runs = {name: simulate(s, "legible") for name, s in (("none", scn), ("legible", tracked))}
    for r in runs.values():
        assert r.reached and r.collisions == 0
    seen = [rp["costs"]["route"] for rp in runs["legible"].replans if "costs" in rp]
    assert max(seen) > 0.0 and all(rp["costs"]["route"] == 0.0 for rp in runs["none"].replans if "costs" in rp)
    for model in ("dragan", "geodesic"):
        got = {k: legibility_score(scn, r.trajectory, mode="soft", model=model) for k, r in runs.items()}
        assert got["legible"] > got["none"] + 0.02, (model, got)
    assert runs["legible"].path_length < 1.2 * runs["none"].path_length


def test_the_route_flag_sets_planner_route_and_a_bad_value_is_exit_2(tmp_path, capsys):
    from legibot_jax.cli import build_parser, load_with_overrides, main

    args = build_parser().parse_args(["simulate", "toy-two-goals", "--route", "legible", "--out", str(tmp_path / "r.json")])
    scn = load_with_overrides(args)
    assert scn.config.route == "legible" and bool(scn.scene.route_on)
    for argv in (["simulate", "toy-two-goals", "--route", "global", "--out", str(tmp_path / "r.json")],
                 ["plan", "toy-two-goals", "--route", "", "--out", str(tmp_path / "r.json")]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert "--route (planner.route)" in err and '"none" or "legible"' in err, err
        assert not any(tmp_path.glob("r.*"))
