"""Issue 12: the random-restaurant generator, the geodesic observer, the gated ceiling search, the paper's
literal C_Sim / C_FOV (Eq. 2, 6, 7) against hand computations, the selectable objective
(``planner.sim_form``, ``planner.observers``) and the default against the baseline in closed loop."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import legibot_jax as lj
from legibot_jax.cli import main
from legibot_jax.errors import InputError
from legibot_jax.evaluation.ceiling import gated_ceilings
from legibot_jax.evaluation.metrics import point_clearance
from legibot_jax.evaluation.observer import GeodesicField, cost_to_go, goal_posterior
from legibot_jax import costs
from legibot_jax.evaluation.legibility import legibility_score
from legibot_jax.legibility_objectives import (belief_sim, diner_goals, paper_fov, paper_sim, paper_sim_term,
                                               plan_detour)
from legibot_jax.scenario import Goal, Observer, RobotSpec, Scenario
from legibot_jax.scenario_random import (random_restaurant, random_restaurant_spec, random_restaurants,
                                         scenario_toml, target_sees_start, write_random_restaurants)


# ---- the generator ------------------------------------------------------------------------------

def test_generated_files_validate_and_keep_the_stated_distribution(tmp_path):
    paths = write_random_restaurants(tmp_path, 40, seed=3)
    assert len(paths) == 40
    sees = []
    for p in paths:
        scn = lj.load_scenario(p)  # the file validates through the schema
        tables = len(scn.circles) - len(scn.observers)
        assert 2 <= len(scn.goals) <= 6 and len(scn.goals) == len(scn.observers)
        assert sum(g.target for g in scn.goals) == 1
        assert point_clearance(scn, scn.robot.xy[None])[0] > 0.0  # the start is free
        assert scn.config.max_goals == 6 and scn.config.max_observers == 6
        for g, o in zip(scn.goals, scn.observers):  # one diner per occupied table, 0.8 m from it
            assert np.linalg.norm(g.xy - o.xy) == pytest.approx(0.8, abs=2e-3)
        # every table is reachable around the obstacles: the geodesic is finite and not absurd
        v = GeodesicField(scn)(scn.robot.xy[None])[0]
        straight = np.linalg.norm(np.array([g.xy for g in scn.goals]) - scn.robot.xy, axis=1)
        assert np.all(v < 2.0 * straight + 2.0)
        assert tables >= len(scn.goals)
        sees.append(target_sees_start(scn))
    assert 0 < sum(sees) < len(sees)  # both: the target diner sees the start, and cannot


def test_same_seed_gives_identical_files_and_scenes_do_not_depend_on_n(tmp_path):
    a = write_random_restaurants(tmp_path / "a", 6, seed=11)
    b = write_random_restaurants(tmp_path / "b", 6, seed=11)
    assert [p.read_bytes() for p in a] == [p.read_bytes() for p in b]
    c = write_random_restaurants(tmp_path / "c", 3, seed=11, start=3)
    assert [p.read_bytes() for p in a[3:]] == [p.read_bytes() for p in c]
    other = scenario_toml(random_restaurant_spec(12, 0))
    assert other != a[0].read_text()
    assert [s.name for s in random_restaurants(2, 11)] == ["random-s11-000", "random-s11-001"]
    with pytest.raises(InputError, match="seed"):
        random_restaurant_spec(-1, 0)


def test_cli_writes_random_scenarios_and_still_lists_without_a_subcommand(tmp_path, capsys):
    out = tmp_path / "rr"
    assert main(["scenarios", "random", "--n", "3", "--seed", "5", "--out", str(out)]) == 0
    files = sorted(out.glob("*.toml"))
    assert [f.name for f in files] == ["random-s5-000.toml", "random-s5-001.toml", "random-s5-002.toml"]
    assert files[1].read_text() == scenario_toml(random_restaurant_spec(5, 1))
    capsys.readouterr()
    assert main(["scenarios"]) == 0
    assert "restaurant-s1-target0" in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:
        main(["scenarios", "random", "--n", "0", "--out", str(out)])
    assert e.value.code == 2


# ---- the geodesic observer ------------------------------------------------------------------------

def _walled_scene() -> Scenario:
    """Goal A behind a wall (y = 1.5, x ≤ 1.5), goal B in the open, mirrored through the robot's line."""
    return Scenario(
        name="walled", robot=RobotSpec(xy=np.array([0.0, 0.0]), yaw=0.0),
        goals=(Goal("A", np.array([0.0, 3.5]), True), Goal("B", np.array([0.0, -3.5]))),
        observers=(Observer("watcher", np.array([-5.0, 0.0]), 0.0, fov=2 * math.pi),),
        segments=np.array([[-6.0, 1.5, 1.5, 1.5]]))


def test_geodesic_observer_reads_progress_around_a_wall_that_the_straight_line_observer_misses():
    scn = _walled_scene()
    # along the wall toward its end: the same straight-line distance to A and B all the way
    x = np.linspace(0.0, 1.5, 16)
    traj = np.c_[x / 0.5, x, np.zeros_like(x), np.zeros_like(x)]
    straight = goal_posterior(scn, traj, model="dragan")
    geo = goal_posterior(scn, traj, model="geodesic")
    assert np.allclose(straight[:, 0], 0.5, atol=1e-12)
    assert geo[0, 0] == pytest.approx(0.5, abs=1e-12)  # at the start: the prior
    assert geo[-1, 0] > 0.75 and np.all(np.diff(geo[:, 0]) > 0)  # every step toward the gap is progress to A
    v = cost_to_go(scn, np.array([[0.0, 0.0]]), "geodesic")[0]
    assert v[1] == pytest.approx(3.5, rel=0.03)  # B in the open: the straight line (grid within 2.7 %)
    # A: around the wall's end, the disc 0.3 m clear of it: |(0,0)→(1.8,1.5)| + |(1.8,1.5)→(0,3.5)|
    # (the grid: ≤ 2.7 % for the 16-neighbourhood, plus cell centres that must themselves be clear)
    hand = math.hypot(1.8, 1.5) + math.hypot(1.8, 2.0)
    assert hand * 0.97 < v[0] < hand * 1.05
    assert v[0] > 3.5 + 1.0
    with pytest.raises(InputError, match="observer_model"):
        goal_posterior(scn, traj, model="heading")


def test_geodesic_observer_is_gated_by_the_observer_it_is_asked_about():
    scn = _walled_scene()
    blind = Observer("blind", np.array([5.0, 0.0]), 0.0, fov=math.radians(60))  # looks away (+x), robot at x < 5
    scn = Scenario(name="walled2", robot=scn.robot, goals=scn.goals, observers=scn.observers + (blind,),
                   segments=scn.segments)
    x = np.linspace(0.0, 1.5, 16)
    traj = np.c_[x / 0.5, x, np.zeros_like(x), np.zeros_like(x)]
    seen = goal_posterior(scn, traj, model="geodesic", observer=0)
    unseen = goal_posterior(scn, traj, model="geodesic", observer="blind")
    assert seen[-1, 0] > 0.75
    assert np.allclose(unseen, 0.5)  # never in view: the prior throughout


def test_gated_ceiling_search_respects_its_constraints_for_both_models():
    scn = random_restaurant(0, 2)
    ref = 1.1 * np.linalg.norm(scn.target_goal.xy - scn.robot.xy) + 0.5
    c = gated_ceilings(scn, ref, models=("dragan", "geodesic"), samples=3000, seed=2)
    for m in ("dragan", "geodesic"):
        assert c[m]["candidates"] > 0
        for key in ("path_soft", "path_hard"):
            p = c[m][key]
            assert np.allclose(p[0], scn.robot.xy)
            assert np.linalg.norm(p[-1] - scn.target_goal.xy) <= scn.robot.arrive_distance + 1e-9
            assert np.linalg.norm(np.diff(p, axis=0), axis=1).sum() <= 1.15 * ref + 1e-9
        assert 0.0 < c[m]["L_soft"] <= 1.0 and 0.0 <= c[m]["L_hard"] <= 1.0
    with pytest.raises(InputError, match="points"):
        gated_ceilings(scn, ref, points=10)


# ---- the paper's form, by hand --------------------------------------------------------------------

def test_paper_sim_and_fov_match_a_hand_computation():
    """Two goals (and a masked third), two steps, Δt = 1 s, O* sees only the second waypoint.

    ξ = (0,0) → (1,0) → (2,1); ξ̃^{G*} = (0,0) → (1,0) → (2,0); ξ̃^{G1} = (0,0) → (0,1) → (0,2);
    G* = (4, 0), G1 = (0, 4); O* at (2, −2) looking along 45°, FOV 120°.
    q0 = (1,0): bearing 116.57°, θ_dev = 71.57° > 60° → v = 0.  q1 = (2,1): bearing 90°, θ_dev = 45° → v = 1.
    ξ̇1 = (1,1): cos with (1,0) and with (0,1) both 1/√2.  h(q1) = d(q1,G*)/d(q1,G1) = √5/√13.
    Sim* = 0 + 1·1·(1/√2);  Sim1 = 0 + 1·(√5/√13)·(1/√2);  C_Sim = Sim1 − Sim*.
    C_FOV = tanh(71.565°/60°) + tanh(45°/60°).
    """
    path = jnp.array([[0.0, 0.0], [1.0, 0.0], [2.0, 1.0]])
    expected = jnp.array([[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]],
                          [[0.0, 0.0], [0.0, 1.0], [0.0, 2.0]],
                          [[9.0, 9.0], [3.0, -7.0], [5.0, 5.0]]])  # a padded slot: must not count
    goals = jnp.array([[4.0, 0.0], [0.0, 4.0], [1.0, 1.0]])
    mask = jnp.array([True, True, False])
    obs = jnp.array([2.0, -2.0, math.radians(45.0), math.radians(120.0)])
    c = float(paper_sim(path, expected, goals, mask, 0, obs, True, 1.0, exact=True))
    hand = math.sqrt(5 / 13) / math.sqrt(2) - 1 / math.sqrt(2)
    assert c == pytest.approx(hand, abs=1e-5)  # −0.26858
    dev0 = math.degrees(math.atan2(2.0, -1.0)) - 45.0  # 71.565°
    f = float(paper_fov(path, obs, True))
    assert f == pytest.approx(math.tanh(dev0 / 60.0) + math.tanh(45.0 / 60.0), abs=1e-5)
    # without an observer every step counts: Sim* = 1 + 1/√2, Sim1 = h(q0)·0 + h(q1)/√2
    c_all = float(paper_sim(path, expected, goals, mask, 0, obs, False, 1.0))
    assert c_all == pytest.approx(math.sqrt(5 / 13) / math.sqrt(2) - 1 - 1 / math.sqrt(2), abs=1e-5)
    assert float(paper_fov(path, obs, False)) == 0.0



# ---- the objective as a planner option -------------------------------------------------------------

def _two_tables(observers="target", sim_form="default"):
    """G* = (4, 0) and G1 = (0, 4); O* at G*'s table looking at the robot, the diner of G1 beside it, both
    seeing the whole room (FOV 360°)."""
    cfg = lj.PlannerConfig(horizon=6, max_goals=3, max_observers=3, max_circles=2, sim_form=sim_form,
                           observers=observers)
    scene = lj.make_scene(cfg, goals=np.array([[4.0, 0.0], [0.0, 4.0]]), target=0, robot_xy=(0.0, 0.0),
                          observers=np.array([[4.8, 0.0, math.pi, 2 * math.pi], [0.0, 4.8, -math.pi / 2, 2 * math.pi]]))
    return cfg, scene


def _ctx(scene, cfg):
    exp = jnp.stack([jnp.linspace(scene.robot_xy, g, cfg.horizon + 1) for g in scene.goals])
    return costs.CostContext(scene.goals[scene.target], exp)


def _toward(scene, cfg, goal, speed=0.4):
    d = scene.goals[goal] - scene.robot_xy
    d = d / jnp.linalg.norm(d)
    return scene.robot_xy + jnp.arange(cfg.horizon + 1)[:, None] * cfg.dt * speed * d


_SIM = jax.jit(costs.sim_cost, static_argnums=(4, 5))


@pytest.mark.parametrize("form", ["default", "belief"])
def test_observers_all_charges_motion_toward_a_watching_diners_own_table(form):
    w = lj.make_weights()
    vals = {}
    for who in ("target", "all"):
        cfg, scene = _two_tables(who, form)
        ctx = _ctx(scene, cfg)
        for g in (0, 1):
            vals[who, g] = float(_SIM(_toward(scene, cfg, g), scene, w, ctx, cfg, True))
    assert list(np.asarray(diner_goals(_two_tables()[1]))[:2]) == [0, 1]
    # heading to G1 misleads G1's diner too: "all" costs more than "target" there ...
    assert vals["all", 1] > vals["target", 1] + 1e-3
    # ... and heading to G* adds far less for the other diners, and stays the cheaper choice (the belief form with
    # its default cap of 0.75 for two tables: 2.54 against 9.46; 0.6, absolute: under a quarter)
    assert vals["all", 0] - vals["target", 0] < 0.3 * (vals["all", 1] - vals["target", 1])
    assert vals["all", 0] < vals["all", 1]


def test_sim_cost_dispatches_on_the_config_and_every_form_has_finite_gradients():
    w = lj.make_weights()
    for form, who in (("paper", "target"), ("belief", "target"), ("belief", "all"), ("default", "all")):
        cfg, scene = _two_tables(who, form)
        ctx = _ctx(scene, cfg)
        path = _toward(scene, cfg, 0) + jnp.array([0.0, 0.1])
        ref = {"paper": paper_sim_term, "belief": belief_sim}.get(form)
        if ref is not None:
            assert float(costs.sim_cost(path, scene, w, ctx, cfg)) == pytest.approx(float(ref(path, scene, w, ctx, cfg)))
        with jax.enable_x64(True):
            f64 = lambda t: jax.tree_util.tree_map(  # noqa: E731
                lambda a: a.astype(jnp.float64) if jnp.issubdtype(a.dtype, jnp.floating) else a, t)
            sc, ww, cx = f64(scene), f64(w), f64(ctx)
            fn = jax.jit(lambda x: costs.sim_cost(x, sc, ww, cx, cfg))
            # a path, and every step of zero length (the robot at rest: the cosines' singular point)
            for p in (jnp.asarray(path, jnp.float64), jnp.repeat(sc.robot_xy[None], cfg.horizon + 1, axis=0)):
                assert np.isfinite(float(fn(p)))
                check_grads(fn, (p,), order=1, modes=("rev",), atol=1e-4, rtol=1e-3)
            on_goal = jnp.linspace(sc.robot_xy, sc.goals[1], cfg.horizon + 1)  # ends on an unintended goal
            assert np.isfinite(float(fn(on_goal))) and np.all(np.isfinite(np.asarray(jax.grad(fn)(on_goal))))
    # the form changes the plan's cost, not only a label
    cfg_d, scene = _two_tables()
    cfg_b = cfg_d.replace(sim_form="belief")
    path = _toward(scene, cfg_d, 1)
    assert float(costs.sim_cost(path, scene, w, _ctx(scene, cfg_d), cfg_d)) != pytest.approx(
        float(costs.sim_cost(path, scene, w, _ctx(scene, cfg_b), cfg_b)))


def test_the_belief_form_moves_where_early_weights_made_it_wait():
    """random-s1000-017, where the belief form stood still in front of an empty table for 60 s: weighting its
    early steps more made the plan wait one step (first step 0) to defer its shortfall, and the receding horizon
    never took that step. The form now counts every step the same, so ``sim_early`` no longer changes it."""
    scn = random_restaurant(1000, 17)
    scn = dataclasses.replace(scn, planner={**scn.planner, "sim_form": "belief"})
    cfg = scn.config
    scene = scn.build_scene(cfg, t=20.0, robot_xy=np.array([4.4037, 4.2741]), robot_yaw=1.0059,
                            robot_vel=np.zeros(2))
    w = scn.weights
    ctx = costs.CostContext(scene.goals[scene.target], jnp.zeros((cfg.max_goals, cfg.horizon + 1, 2)))
    path = jnp.linspace(scene.robot_xy, scene.goals[scene.target], cfg.horizon + 1)
    for early in (0.0, 1.0):
        assert float(belief_sim(path, scene, w._replace(sim_early=jnp.float32(early)), ctx, cfg)) == pytest.approx(
            float(belief_sim(path, scene, w._replace(sim_early=jnp.float32(0.5)), ctx, cfg)))
    plan = jax.device_get(lj.LegibilityPlanner(cfg).plan(scene, w))
    assert int(plan.status) != lj.Status.NONFINITE_FALLBACK
    assert float(np.linalg.norm(plan.path[1] - plan.path[0])) > 0.03  # it moves now (it was 0.000 m)


def _toml_with(tmp_path, **planner):
    text = scenario_toml(random_restaurant_spec(2000, 1))
    extra = "".join(f'{k} = {str(v).lower() if isinstance(v, bool) else repr(v)}\n'.replace("'", '"')
                    for k, v in planner.items())
    p = tmp_path / "scene.toml"
    p.write_text(text.replace("[planner]\n", "[planner]\n" + extra))
    return p


def test_sim_form_and_observers_are_read_from_toml_and_bad_values_name_the_key(tmp_path):
    scn = lj.load_scenario(_toml_with(tmp_path, sim_form="belief", observers="all", belief_cap=0.7))
    assert (scn.config.sim_form, scn.config.observers, scn.config.belief_cap) == ("belief", "all", 0.7)
    d = lj.load_scenario(_toml_with(tmp_path)).config
    assert (d.sim_form, d.observers, d.budget) == ("belief", "target", 0.18)
    assert lj.load_scenario(_toml_with(tmp_path, sim_form="default")).config.budget is None  # the default's ε: ignored
    assert lj.load_scenario(_toml_with(tmp_path, belief_budget=False)).config.budget is None  # TOML has no null
    for kw, field in ((dict(sim_form="literal"), "planner.sim_form"), (dict(observers="everyone"), "planner.observers"),
                      (dict(sim_form="paper", observers="all"), "planner.observers"),
                      (dict(belief_cap=1.5), "planner.belief_cap"),
                      (dict(belief_cap_from="relative"), "planner.belief_cap_from"),
                      (dict(belief_budget_from="predicted"), "planner.belief_budget_from")):
        with pytest.raises(InputError, match=field.replace(".", r"\.")) as e:
            lj.load_scenario(_toml_with(tmp_path, **kw))
        assert e.value.field == field and str(e.value.source).endswith("scene.toml")


def test_sim_form_and_observers_cli_flags(tmp_path, capsys):
    from legibot_jax.cli import build_parser, load_with_overrides

    scene = _toml_with(tmp_path)
    args = build_parser().parse_args(["simulate", str(scene), "--sim-form", "paper", "--out", str(tmp_path / "r.json")])
    cfg = load_with_overrides(args).config
    assert (cfg.sim_form, cfg.observers) == ("paper", "target")
    args = build_parser().parse_args(["plan", str(scene), "--observers", "all", "--out", str(tmp_path / "p.json")])
    assert load_with_overrides(args).config.observers == "all"
    for argv, field in (
            (["simulate", str(scene), "--sim-form", "literal", "--out", str(tmp_path / "r.json")], "planner.sim_form"),
            (["simulate", str(scene), "--observers", "everyone", "--out", str(tmp_path / "r.json")], "planner.observers"),
            (["plan", str(scene), "--sim-form", "paper", "--observers", "all", "--out", str(tmp_path / "r.json")],
             "planner.observers"),
            (["sweep", str(scene), "--sim-form", "x", "--open-loop", "--out", str(tmp_path / "r.json")], "planner.sim_form"),
            (["tune", str(scene), "--target-legibility", "0.5", "--observers", "x", "--open-loop", "--out", str(tmp_path / "r.toml")], "planner.observers"),
            (["demo", "--sim-form", "x", "--out", str(tmp_path / "demo")], "planner.sim_form")):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert field in err and ("--sim-form" in err or "--observers" in err), err
        assert not any(tmp_path.glob("r.*")) and not (tmp_path / "demo").exists()


# ---- the default against the baseline, closed loop, both observer models ----------------------------

#: The first four scenes of seed 2000 (the tuning range) with two tables whose target diner sees the start.
BEATS_SET = (1, 14, 15, 23)


def test_default_beats_the_baseline_closed_loop_on_a_fixed_random_set_under_both_observers():
    from legibot_jax.sim import simulate

    scenes = []
    for i in BEATS_SET:
        scn = random_restaurant(2000, i)
        assert len(scn.goals) == 2 and target_sees_start(scn)  # the set's rule
        scenes.append(dataclasses.replace(scn, planner={**scn.planner, "grid_shape": (401, 401)}))  # one compile
    score = {}
    for scn in scenes:
        for planner in ("legible", "baseline"):
            run = simulate(scn, planner, deadline=float("inf"))
            assert run.reached and run.collisions == 0, (scn.name, planner)
            for m in ("dragan", "geodesic"):
                score[scn.name, planner, m] = legibility_score(scn, run.trajectory, mode="soft", model=m)
    for m in ("dragan", "geodesic"):
        leg = np.array([score[s.name, "legible", m] for s in scenes])
        base = np.array([score[s.name, "baseline", m] for s in scenes])
        assert np.all(leg >= base - 0.02), (m, leg, base)  # never less legible than the baseline
        assert leg.mean() > base.mean() + 0.03, (m, leg, base)  # and more legible on the set


def test_a_robot_that_comes_to_rest_beside_a_table_gets_out_and_arrives():
    """random-s1000-008 from its own start: the robot comes to rest in the gap beside its third table, where
    C_LA's optimum, cold or warm, stands still (C_Sim's pull on the first waypoint balanced by the limit and
    obstacle terms'). Before optimize.stall_exit it stood there until its timeout (from 2 of 14 starts 1 µm–2 mm
    apart, this one among them); now it follows the expected path to G* until it moves, and arrives."""
    from legibot_jax.sim import simulate

    scn = random_restaurant(1000, 8)
    scn = dataclasses.replace(scn, planner={**scn.planner, "grid_shape": (401, 401)})  # the compile above
    run = simulate(scn, "legible", deadline=float("inf"))
    assert run.reached and run.stop_reason == "arrived" and run.collisions == 0
    assert run.path_length < 1.3 * simulate(scn, "baseline", deadline=float("inf")).path_length


def test_closed_loop_planner_sees_every_seated_diner_only_with_observers_all():
    """The stack's /observer carries O* only; with observers = "all" the planner node also takes every other
    seated person on /humans (their head heading, O*'s FOV) as an observer, and never drops one."""
    from legibot_jax.planner import LegibilityPlanner
    from legibot_jax.stack.nodes import PlannerNode, WorldNode
    from legibot_jax.stack import Bus
    from legibot_jax.stack.messages import Odom

    base = random_restaurant(2000, 5)  # 4 occupied tables, one diner each
    for who, n in (("target", 1), ("all", len(base.observers))):
        scn = dataclasses.replace(base, planner={**base.planner, "observers": who})
        bus = Bus()
        node = PlannerNode(scn, bus, LegibilityPlanner(scn.config), scn.weights)
        WorldNode(scn, bus).tick(0.0)
        bus.publish("/odom", Odom(0.0, scn.robot.xy.copy(), scn.robot.yaw, np.zeros(2), 0.0))
        scene = node.scene_at(0.0)
        obs = np.asarray(scene.observers)[np.asarray(scene.observer_mask)]
        assert len(obs) == n
        assert np.allclose(obs[0, :2], scn.observers[scn.target_observer_index].xy)  # O* first
        if who == "all":
            got = sorted(map(tuple, np.round(obs[:, :3], 6)))
            want = sorted((round(o.xy[0], 6), round(o.xy[1], 6), round(math.remainder(o.heading, 2 * math.pi), 6))
                          for o in scn.observers)
            assert np.allclose(got, want, atol=1e-5)
    small = dataclasses.replace(base, planner={**base.planner, "observers": "all", "max_observers": 2})
    bus = Bus()
    node = PlannerNode(small, bus, LegibilityPlanner(small.config), small.weights)
    WorldNode(small, bus).tick(0.0)
    bus.publish("/odom", Odom(0.0, small.robot.xy.copy(), small.robot.yaw, np.zeros(2), 0.0))
    with pytest.raises(lj.CapacityError, match="observers"):
        node.scene_at(0.0)


def test_unseen_h_start_prices_unseen_motion_without_steering_it():
    """``unseen_h = "start"``: motion O* cannot see costs 3 h(q_0), a constant of the plan, so where O* sees
    nothing the sim term no longer pushes the waypoints away from the unintended tables; in view nothing changes."""
    import jax
    import jax.numpy as jnp

    import legibot_jax as lj
    from legibot_jax import costs
    from legibot_jax.errors import InputError

    base = lj.PlannerConfig(horizon=6, max_goals=3, max_observers=2, max_circles=3, max_segments=2,
                            grid_shape=(240, 240), sim_form="default")
    goals = [(0.0, 4.0), (1.5, 4.0), (-1.5, 4.0)]
    weights = lj.make_weights()
    path = jnp.stack([jnp.linspace(0.0, 0.3, 7), jnp.linspace(0.0, 2.4, 7)], axis=1)
    ctx = costs.CostContext(jnp.asarray(goals[0]), jnp.stack([path] * 3))

    def grad_and_value(unseen_h, heading):
        cfg = base.replace(unseen_h=unseen_h)
        scene = lj.make_scene(cfg, goals=goals, target=0, robot_xy=(0.0, 0.0),
                              observers=[(0.0, 4.6, heading, np.deg2rad(120.0))])
        f = lambda p: costs.sim_cost(p, scene, weights, ctx, cfg)  # noqa: E731
        return jax.grad(f)(path), f(path)

    away = np.pi / 2  # O* at the target's table looks away from the whole approach
    g_path, v_path = grad_and_value("path", away)
    g_start, v_start = grad_and_value("start", away)
    assert float(jnp.abs(g_start[1:]).max()) < 0.1 * float(jnp.abs(g_path[1:]).max())  # what is left: the view's edge
    assert float(v_start) > 0.0 and np.isfinite(float(v_path))
    facing = -np.pi / 2  # O* faces the robot: every step is in view and both forms agree
    for a, b in zip(grad_and_value("path", facing), grad_and_value("start", facing)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-3, atol=1e-4)
    with pytest.raises(InputError, match="planner.unseen_h"):
        base.replace(unseen_h="goal")


def test_belief_budget_is_checked():
    assert lj.PlannerConfig().budget == lj.PlannerConfig().belief_budget == 0.18  # the default: belief form, ε = 0.18
    for form in ("default", "paper"):  # the other forms have no budget: they ignore the default, refuse another
        assert lj.PlannerConfig(sim_form=form).budget is None
        with pytest.raises(InputError, match="planner.belief_budget"):
            lj.PlannerConfig(sim_form=form, belief_budget=0.3)
    assert lj.PlannerConfig(belief_budget=None).budget is None and lj.PlannerConfig(belief_budget=False).budget is None
    for bad in (0.0, -0.1, 11.0, True, "0.2"):
        with pytest.raises(InputError, match="planner.belief_budget"):
            lj.PlannerConfig(sim_form="belief", belief_budget=bad)


def test_the_belief_budget_fades_the_form_as_the_delivery_spends_it():
    w = lj.make_weights()
    cfg, scene = _two_tables(sim_form="belief")
    path = _toward(scene, cfg, 1)  # toward the wrong table: a shortfall at every step
    ctx = _ctx(scene, cfg)
    free = float(belief_sim(path, scene, w, ctx, cfg))
    assert free > 0.1
    cfg_b = cfg.replace(belief_budget=0.18, belief_budget_from="driven")  # the fade of the detour driven
    at = lambda d: float(belief_sim(path, scene._replace(detour=jnp.float32(d)), w, ctx, cfg_b))  # noqa: E731
    assert at(0.0) == pytest.approx(free) and at(0.13) == pytest.approx(free)  # full weight up to ε − 0.05
    assert free > at(0.15) > at(0.17) > 0.0  # then a smooth fade
    assert at(0.18) == 0.0 and at(0.5) == 0.0  # and nothing once the budget is spent


def test_a_budget_read_from_the_plan_prices_the_detour_the_plan_commits_to():
    w = lj.make_weights()
    cfg, scene = _two_tables(sim_form="belief")
    ctx = _ctx(scene, cfg)  # the expected paths are straight lines
    ref = ctx.expected[scene.target]
    g = np.asarray(scene.goals[scene.target])
    route = np.linalg.norm(np.asarray(scene.origin_xy) - g) - float(scene.arrive_distance)
    for d in (0.0, 0.1):  # the expected path commits nothing beyond itself: the detour already driven
        got = float(plan_detour(ref, scene._replace(detour=jnp.float32(d)), ctx, exact=True))
        assert got == pytest.approx(d, abs=1e-3)  # safe_norm's ε
    # a path 0.3 m to the side of the expected one from its first waypoint on, by hand
    side = ref.at[1:, 1].add(0.3)
    r, sd = np.asarray(ref), np.asarray(side)
    length = lambda p: np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1))  # noqa: E731
    want = 0.05 + (length(sd) + 0.3 - length(r)) / route  # and 0.3 m back to the expected path's end
    sc = scene._replace(detour=jnp.float32(0.05))
    assert want > 0.1 and float(plan_detour(side, sc, ctx, exact=True)) == pytest.approx(want, abs=1e-3)
    soft = float(plan_detour(side, sc, ctx))
    assert want - 1e-3 <= soft <= want + 0.01 * math.log(2) / route + 1e-3
    # "driven" reads the scene's detour only; "plan" fades the form for a path that commits past the budget
    driven = cfg.replace(belief_budget=0.18, belief_budget_from="driven")
    planned = driven.replace(belief_budget_from="plan")
    assert planned == cfg.replace(belief_budget=0.18)  # the default since the twentieth session
    wrong = _toward(scene, cfg, 1)  # toward the wrong table: 0.96 m, ending 4.1 m from the expected path's end
    for exact in (False, True):
        at_ref = float(belief_sim(ref, scene, w, ctx, driven, exact))
        own = float(belief_sim(wrong, scene, w, ctx, driven, exact))
        assert own > at_ref + 0.1
        # past its budget a plan pays the larger of its own cost and the expected path's: a longer path is never
        # cheaper (here its own, since it reads worse)
        assert float(belief_sim(wrong, scene, w, ctx, planned, exact)) == pytest.approx(max(own, at_ref), rel=1e-5)
        assert float(belief_sim(ref, scene, w, ctx, planned, exact)) == pytest.approx(at_ref, rel=1e-5)
    # inside the fade the form depends on the path: finite, correct gradients
    fade = scene._replace(detour=jnp.float32(0.03))
    assert 0.13 < float(plan_detour(side, fade, ctx)) < 0.18
    f = lambda x: belief_sim(ref.at[1:].set(x), fade, w, ctx, planned)  # noqa: E731
    check_grads(f, (side[1:],), order=1, modes=("rev",), atol=2e-2, rtol=2e-2)
    assert np.all(np.isfinite(np.asarray(jax.grad(f)(side[1:]))))
    with pytest.raises(InputError, match="planner.belief_budget_from"):
        lj.PlannerConfig(belief_budget_from="predicted")


def test_a_cap_from_the_prior_is_the_same_share_of_the_way_to_certainty_for_any_number_of_goals():
    w = lj.make_weights()
    for who in ("target", "all"):
        cfg, scene = _two_tables(who, sim_form="belief")
        three = lj.make_scene(cfg, goals=np.array([[4.0, 0.0], [0.0, 4.0], [-3.0, 2.0]]), target=0, robot_xy=(0.0, 0.0),
                              observers=np.asarray(scene.observers)[:2])
        for sc, p0 in ((scene, 1 / 2), (three, 1 / 3)):
            path, ctx = _toward(sc, cfg, 1), _ctx(sc, cfg)
            rel = cfg.replace(belief_cap_from="prior", belief_cap=0.5)
            assert rel == cfg  # the default since the twentieth session
            cap = p0 + 0.5 * (1 - p0)  # 0.75 with two goals, 2/3 with three
            absolute = lambda c: cfg.replace(belief_cap_from="absolute", belief_cap=c)  # noqa: E731
            for exact in (False, True):
                got = float(belief_sim(path, sc, w, ctx, rel, exact))
                assert got == pytest.approx(float(belief_sim(path, sc, w, ctx, absolute(cap), exact)), rel=1e-6)
                assert got > float(belief_sim(path, sc, w, ctx, absolute(0.5), exact)) > 0.0
    with pytest.raises(InputError, match="planner.belief_cap_from"):
        lj.PlannerConfig(belief_cap_from="certainty")


def test_the_planner_node_tracks_the_deliverys_detour():
    from legibot_jax.stack.bus import Bus
    from legibot_jax.stack.nodes import PlannerNode

    scn = _walled_scene()  # G* = A behind the wall: the shortest route goes round its end at x = 1.5
    scn = dataclasses.replace(scn, planner={"sim_form": "belief", "belief_budget": 0.18})
    node = PlannerNode(scn, Bus(), lj.LegibilityPlanner(scn.config), scn.weights)
    node.origin, node.driven = np.zeros(2), 0.0
    assert node.detour(np.zeros(2)) == pytest.approx(0.0, abs=1e-9)
    route = GeodesicField(scn)(np.zeros((1, 2)))[0, 0] - scn.robot.arrive_distance
    # on the way round the wall's end: as much driven as the route still left gives no detour ...
    corner = np.array([1.8, 1.5])
    node.driven = float(np.linalg.norm(corner))
    assert node.detour(corner) == pytest.approx(0.0, abs=0.04)
    # ... while 2 m driven to the far side, away from the wall's end, is mostly detour
    away = np.array([-2.0, 0.0])
    node.driven = 2.0
    expect = (2.0 + GeodesicField(scn)(away[None])[0, 0] - scn.robot.arrive_distance) / route - 1.0
    assert node.detour(away) == pytest.approx(expect, rel=1e-6) and expect > 0.5


def test_the_rollout_reads_the_detour_as_the_planner_node_does():
    """The JAX rollout's detour (its route grid, :func:`legibot_jax.geodesic.field_at` in ``jax.numpy``) is the
    planner node's, also from a grid padded for stacking."""
    from legibot_jax.geodesic import delivery_detour, field_at
    from legibot_jax.rollout import RolloutConfig, pad_scenes, rollout_scene
    from legibot_jax.stack.bus import Bus
    from legibot_jax.stack.nodes import PlannerNode

    scn = _walled_scene()
    scn = dataclasses.replace(scn, planner={"sim_form": "belief", "belief_budget": 0.18})
    node = PlannerNode(scn, Bus(), lj.LegibilityPlanner(scn.config), scn.weights)
    node.origin = np.asarray(scn.robot.xy, float)
    rs = rollout_scene(scn, RolloutConfig(scn.config, route_cells=None))  # the field's own size
    wider = dataclasses.replace(scn, goals=scn.goals + (Goal("C", np.array([9.0, -7.0])),))  # a larger field: rs gets padded
    padded = pad_scenes([rs, rollout_scene(wider, RolloutConfig(wider.config, route_cells=None))])[0]
    assert padded.route_field.shape[0] > rs.route_field.shape[0] and padded.route_field.shape[1] > rs.route_field.shape[1]
    cap = rollout_scene(scn, RolloutConfig(scn.config))  # the default: padded to route_cells, one shape for every scene
    assert cap.route_field.shape == RolloutConfig(scn.config).route_cells and np.array_equal(cap.route_size, rs.route_size)
    with pytest.raises(lj.CapacityError, match="rollout.route_cells"):
        rollout_scene(scn, RolloutConfig(scn.config, route_cells=(8, 8)))
    for xy, driven in (((1.8, 1.5), 2.3), ((-2.0, 0.0), 2.0), ((-8.0, 6.0), 12.0)):  # the last one off the grid
        node.driven = driven
        for r in (rs, padded, cap):
            left = field_at(jnp.asarray(r.route_field)[None], r.route_origin, r.route_resolution,
                            jnp.asarray(xy, jnp.float32)[None], r.route_size, xp=jnp)[0, 0] - scn.robot.arrive_distance
            got = float(delivery_detour(jnp.float32(driven), left, r.route_length, xp=jnp))
            assert got == pytest.approx(node.detour(np.array(xy)), abs=1e-4), xy
    none = rollout_scene(scn, RolloutConfig(scn.config.replace(belief_budget=None)))
    assert none.route_field.shape == (2, 2)  # no budget: no grid to carry


@pytest.fixture(scope="module")
def budget_runs():
    """random-s1000-042 in the Python loop, the belief form with the absolute cap 0.6 (the default until the
    twentieth session) without and with ε = 0.18 driven, with ε = 0.25 read from the plan (key "plan"), and its
    shortest route."""
    from legibot_jax.sim import simulate

    scn = random_restaurant(1000, 42)
    runs = {}
    for key, budget in ((None, {"belief_budget": None}),
                        (0.18, {"belief_budget": 0.18, "belief_budget_from": "driven"}),
                        ("plan", {"belief_budget": 0.25, "belief_budget_from": "plan"})):
        planner = {**scn.planner, "sim_form": "belief", "grid_shape": (401, 401), "belief_cap_from": "absolute",
                   "belief_cap": 0.6, **budget}
        s = dataclasses.replace(scn, planner=planner)
        runs[key] = (s, simulate(s, "legible", deadline=float("inf")))
    route = GeodesicField(scn)(scn.robot.xy[None])[0, scn.target_index] - scn.robot.arrive_distance
    return runs, route


#: random-s1000-042's budget runs are chaotic, so the tests below hold to what the runs from starts moved 0 / ±1 µm
#: share, under XLA's default and legacy CPU emitters (six runs per budget, 2026-12-25; route 2.59 m):
#:
#: | budget | path, × route | L_soft |
#: |---|---|---|
#: | none | 1.42–1.83 | 0.448–0.463 |
#: | ε = 0.18 driven (Python loop) | 1.28–1.52 | 0.4705–0.4750 |
#: | ε = 0.18 driven (JAX rollout) | 1.28–1.32 | 0.4719–0.4755 |
#: | ε = 0.25 read from the plan | 1.01–1.05 | 0.4998–0.5008 |
#:
#: One run of the unbudgeted form drove 1.83 × the route and another 1.42 ×, and one driven-budget run 1.52 ×, more
#: than an unbudgeted run from the next start: the driven budget makes the run read better, not reliably shorter.
#: Path bounds, × route: the unbudgeted run drives more than its bound, the budgeted runs less than theirs.
BUDGET_ROUTE = {None: 1.3, 0.18: 1.6, "plan": 1.1}


def test_the_belief_budget_bounds_the_path_where_no_route_within_it_is_more_legible(budget_runs):
    """random-s1000-042: no path within +15 % reads better than the baseline's, and the belief form alone drives
    far beyond that chasing a shortfall it cannot remove (README, "Generalisation"); with a budget the run reads
    better, and read from the plan it keeps to its route."""
    runs, route = budget_runs
    for budget, (_, run) in runs.items():
        assert run.reached and run.collisions == 0, budget
    length = {b: run.path_length for b, (_, run) in runs.items()}
    assert length[None] > BUDGET_ROUTE[None] * route  # the form alone spends far beyond any budget ...
    assert length[0.18] < BUDGET_ROUTE[0.18] * route and length["plan"] < BUDGET_ROUTE["plan"] * route
    soft = {b: legibility_score(s, r.trajectory, mode="soft") for b, (s, r) in runs.items()}
    assert soft[None] < soft[0.18] < soft["plan"], soft  # ... and reads worse for it


def test_a_budget_read_from_the_plan_closes_before_the_detour_is_driven(budget_runs):
    """The driven budget closes only once the detour has been driven, and the plans' momentum carries the run
    past its route (1.28–1.52 ×); priced inside each plan (``belief_budget_from = "plan"``, ε = 0.25) the run stays
    near its route and reads better (measured: 2.62–2.73 m against 3.32–3.94 m, route 2.59 m; L_soft ≥ 0.4998
    against ≤ 0.4750, the baseline's 0.504)."""
    runs, route = budget_runs
    (s_driven, driven), (s_plan, planned) = runs[0.18], runs["plan"]
    assert s_plan.config.belief_budget_from == "plan" and s_driven.config.belief_budget_from == "driven"
    assert planned.reached and planned.collisions == 0
    assert planned.path_length < 0.9 * driven.path_length and planned.path_length < 1.15 * route
    soft = {k: legibility_score(s, r.trajectory, mode="soft") for k, (s, r) in (("driven", runs[0.18]),
                                                                                  ("plan", runs["plan"]))}
    assert soft["plan"] > soft["driven"] + 0.01, soft


def test_the_jax_rollout_spends_the_budget_as_the_python_loop_does(budget_runs):
    """The budget in the compiled closed loop (so ``sweep``, ``tune`` and ``simulate --engine jax`` take it): the
    Python loop's run, within what the runs share over nearby starts (above), and L_soft within 0.01 of it."""
    from legibot_jax.rollout import RolloutConfig, rollout, trajectory

    runs, route = budget_runs
    scn, run = runs[0.18]
    res = jax.device_get(rollout(scn, scn.weights, RolloutConfig(scn.config)))
    tj, py = trajectory(res), run.trajectory
    assert bool(res.arrived) and int(res.collisions) == 0 and int(res.failed_plans) == 0
    assert float(res.path_length) < BUDGET_ROUTE[0.18] * route  # the rollout tracks the detour: it stops too
    assert float(res.path_length) < runs[None][1].path_length
    assert abs(legibility_score(scn, tj, mode="soft") - legibility_score(scn, py, mode="soft")) <= 0.01
