"""The JAX closed-loop rollout against the Python loop (`legibot simulate`, deadlines off), on the built-in scenarios.

Both loops run the safety filter (``control.safety.safe_command``, numpy in the loop, ``jax.numpy`` in the rollout).
One compiled rollout per planner config (and one ``steps`` bound for all) serves every case; the Python runs
share the loop's planner per config. CI runs two restaurant scenes and the head-turn schedule (one compiled
config: head-turn plans on the restaurant's grid shape); ``LEGIBOT_ROLLOUT_SCENARIOS=all`` runs every built-in
scenario (the README gives that run's deviations).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import legibot_jax as lj
from legibot_jax.errors import CapacityError, InputError
from legibot_jax.evaluation import evaluate_run
from legibot_jax.evaluation.metrics import path_distance
from legibot_jax.control.kinematics import integrate_twist
from legibot_jax.control.controller import clamp_twist, follow
from legibot_jax.control.limits import RobotLimits
from legibot_jax.control.safety import Obstacles, safe_command
from legibot_jax import cli
from legibot_jax.rollout import (RolloutConfig, default_max_time, default_steps, legibility, rollout, rollout_fn,
                                 rollout_scene, trajectory)
from legibot_jax.scenario import Observer
from legibot_jax.sim import simulate
from legibot_jax.sim.jax_engine import rollout_steps
from legibot_jax.sim.loop import clearance_at

ALL = lj.builtin_scenarios()
CI_SET = ["restaurant-s1-target0", "restaurant-s2-target1", "head-turn"]  # one compiled config (SHARED)
#: The issue asks for 5 cm at every sample; two float32 compilations of this planner cannot promise it (README,
#: "Equivalence with the Python loop"). The optimiser stops at a convergence test (largest update ≤ tol = 1 mm):
#: differences of 1e-6 m between the compiled programs change an iteration count, hence the plan by ~1 mm, and the
#: closed loop accumulates that into centimetres. `legibot simulate` itself, started 1 µm away, drifts from its
#: own run by up to 14 cm (toy-two-goals). What the test holds to, with the measured values in two processes:
#: the first two replans are the same plans (the cold plan from the same scene, then the warm one after four
#: control ticks: measured ≤ 0.02 mm; the third or fourth may already differ by centimetres at the horizon's end) ...
SAME_PLANS, PLAN_TOL = 2, 1e-3
#: ... and beyond those, bounds that cover how far the loop moves on its own. ``benchmarks/bench_spread.py`` runs
#: both loops from the start moved 0 / ±1 µm, under XLA's default and legacy CPU code generators (12 runs per
#: scenario that differ by nothing a user would call a change; README, "Equivalence with the Python loop"). SPREAD
#: is its worst pair per scenario, the larger of two runs of it (2026-12-25: the twenty-fourth session's, and the
#: twenty-fifth's on every scenario with the interventions): path (every sample of one run from the other's path,
#: m), same time (same-time samples, m), rows (arrival ticks, relative), length (relative), L_soft, and the safety
#: filter's interventions (ticks). A case's bound is max(DEFAULTS, MARGIN × SPREAD). Where they cannot agree: toy-
#: two-goals' `simulate` against itself started ±1 µm away once drove 70 cm off its own run and arrived at tick 1006
#: instead of 689 (planner b0ba29a); fig6-head-110's L_hard reads 0.00 or 0.18 (one partial's reading flips).
DEFAULTS = {"path": 0.25, "time": 0.50, "rows": 0.12, "length": 0.05, "L_soft": 0.02, "L_hard": 0.01,
            "interventions": 3}
MARGIN = 1.3
_COLS = ("path", "time", "rows", "length", "L_soft", "interventions")
SPREAD = {name: dict(zip(_COLS, row)) for name, row in {
    "crossing-pedestrian": (0.68, 0.61, 0.115, 0.096, 0.0093, 0),
    "fig1-two-goals": (0.20, 0.29, 0.153, 0.010, 0.0218, 0),
    "fig5-obstacle": (0.34, 0.35, 0.067, 0.032, 0.0088, 7),
    "fig6-head-110": (0.32, 0.32, 0.286, 0.059, 0.0222, 1),
    "fig6-head-70": (0.24, 0.24, 0.116, 0.029, 0.0100, 0),
    "fig6-head-90": (0.31, 0.38, 0.096, 0.022, 0.0093, 1),
    "head-turn": (0.55, 0.57, 0.130, 0.079, 0.0160, 0),
    "restaurant-s1-target0": (0.74, 1.13, 0.099, 0.033, 0.0126, 0),
    "restaurant-s1-target1": (0.54, 0.59, 0.031, 0.050, 0.0062, 0),
    "restaurant-s2-target0": (0.36, 0.74, 0.051, 0.009, 0.0022, 4),
    "restaurant-s2-target1": (0.36, 0.50, 0.086, 0.015, 0.0139, 0),
    "toy-two-goals": (0.51, 0.51, 0.203, 0.034, 0.0426, 0)}.items()}
#: L_hard is a threshold count over partials: where a reading flips, the bound is the flip.
L_HARD_FLIP = {"fig6-head-110": 0.2}


def bounds(name: str) -> dict:
    """The bounds of ``name``'s case: max(DEFAULTS, MARGIN × SPREAD), L_hard from :data:`L_HARD_FLIP`."""
    out = {k: max(v, MARGIN * SPREAD.get(name, {}).get(k, 0.0)) for k, v in DEFAULTS.items()}
    out["L_hard"] = L_HARD_FLIP.get(name, DEFAULTS["L_hard"])
    return out


NAMES = ALL if os.environ.get("LEGIBOT_ROLLOUT_SCENARIOS") == "all" else CI_SET


#: head-turn's and crossing-pedestrian's configs differ from the restaurants' only in their grid's shape: planned on
#: the restaurant's grid shape (``planner.grid_shape``, the programmatic key that shares a compiled planner), both
#: loops of their cases run the restaurant's compiled programs instead of compiling their own (≈ 1 min of CI).
SHARED = {"head-turn": "restaurant-s1-target0", "crossing-pedestrian": "restaurant-s1-target0"}


@pytest.fixture(scope="module")
def setup():
    scns = {n: lj.load_scenario(n) for n in ALL}
    for name, host in SHARED.items():
        scn = scns[name]
        scns[name] = dataclasses.replace(scn, planner={**scn.planner, "grid_shape": scns[host].config.grid_shape})
        assert scns[name].config == scns[host].config, f"{name} no longer shares {host}'s config"
    cfgs = {n: RolloutConfig(s.config, record_plans=True) for n, s in scns.items()}
    # the bound `legibot simulate --engine jax` compiles for the longest timeout: its test reuses the program
    steps = rollout_steps(max(default_max_time(s) for s in scns.values()), cfgs[ALL[0]])
    assert steps >= default_steps(list(scns.values()), cfgs[ALL[0]])
    return scns, cfgs, steps


def _python_run(scn, **kw):
    """``legibot simulate``'s loop with deadlines off (the Python loop never drops a plan then); safety filter on."""
    return simulate(scn, "legible", deadline=math.inf, **kw)


@pytest.mark.parametrize("name", NAMES)
def test_rollout_matches_the_python_loop(setup, name):
    scns, cfgs, steps = setup
    scn, cfg = scns[name], cfgs[name]
    rs = rollout_scene(scn, cfg)
    res = jax.device_get(rollout(rs, scn.weights, cfg, steps))
    tj = trajectory(res)
    run = _python_run(scn)
    py = run.trajectory
    # same arrival at about the same time, the same path at every sample, L within 0.01
    assert bool(res.arrived) == run.reached
    n = min(len(tj), len(py))
    np.testing.assert_allclose(tj[:n, 0], py[:n, 0], atol=1e-4)
    bound = bounds(name)
    assert abs(len(tj) - len(py)) <= bound["rows"] * len(py), (len(tj), len(py))
    path_dev = max(path_distance(tj[:, 1:3], py[:, 1:3]).max(), path_distance(py[:, 1:3], tj[:, 1:3]).max())
    assert path_dev <= bound["path"], (name, float(path_dev))
    dev = np.hypot(*(tj[:n, 1:3] - py[:n, 1:3]).T)
    assert dev.max() <= bound["time"], (name, float(dev.max()), int(dev.argmax()))
    # the same plans until the first convergence split (the loops agree to float32 precision until then)
    py_plans = [r["path"] for r in run.replans if "path" in r]
    assert len(py_plans) == len(run.replans) and int(res.replans) >= SAME_PLANS
    plan_dev = [float(np.abs(res.plans[i] - py_plans[i]).max()) for i in range(SAME_PLANS)]
    assert max(plan_dev) <= PLAN_TOL, (name, plan_dev)
    # the safety filter acts at the same moments (its choice is a threshold: allow a few ticks either way)
    acts = (int(res.safety_interventions), run.safety_interventions)
    assert abs(acts[0] - acts[1]) <= bound["interventions"], (name, acts)
    assert float(res.path_length) == pytest.approx(run.path_length, rel=bound["length"])
    ev_j, ev_p = evaluate_run(scn, tj), evaluate_run(scn, py)
    assert abs(ev_j["L_hard"] - ev_p["L_hard"]) <= bound["L_hard"], (ev_j["L_hard"], ev_p["L_hard"])
    assert abs(ev_j["L_soft"] - ev_p["L_soft"]) <= bound["L_soft"], (ev_j["L_soft"], ev_p["L_soft"])
    # the in-JAX observer is the evaluator's
    L_hard, L_soft = legibility(rs, res)
    assert float(L_hard) == pytest.approx(ev_j["L_hard"], abs=1e-6)
    assert float(L_soft) == pytest.approx(ev_j["L_soft"], abs=1e-3)  # float32; partial ends on the sample grid
    # min_clearance is run.json's (obstacles, observers aside) and collisions the loop's collision check
    # (observers' bodies included), on the rollout's own trajectory
    clear = np.array([clearance_at(scn, row[1:3], row[0]) for row in tj])
    if np.isfinite(clear.min()):
        assert float(res.min_clearance) == pytest.approx(clear.min(), abs=1e-3)
    else:
        assert not np.isfinite(float(res.min_clearance))
    bodies = np.array([clearance_at(scn, row[1:3], row[0], observers=True) for row in tj])
    assert int(res.collisions) == int(np.sum(bodies < 0)) == run.collisions
    assert int(res.failed_plans) == 0


def test_simulate_with_the_jax_engine_writes_the_rollouts_run(setup, tmp_path):
    """``legibot simulate --engine jax`` writes run.json (and a plot and a GIF) from the compiled rollout:
    the same trajectory, arrival and clearance, a command per control tick and every replan's plan."""
    scns, cfgs, steps = setup
    name = "restaurant-s2-target1"
    scn, cfg = scns[name], cfgs[name]
    out, gif, plot = tmp_path / "run.json", tmp_path / "run.gif", tmp_path / "run.png"
    assert cli.main(["simulate", name, "--engine", "jax", "--out", str(out), "--gif", str(gif),
                     "--plot", str(plot)]) == 0
    assert gif.stat().st_size > 0 and plot.stat().st_size > 0
    run = json.loads(out.read_text())
    res = jax.device_get(rollout(rollout_scene(scn, cfg), scn.weights, cfg, steps))
    tj = trajectory(res)
    assert run["engine"] == "jax" and run["reached"] == bool(res.arrived) is True and run["stop_reason"] == "arrived"
    np.testing.assert_array_equal(np.array(run["trajectory"]), np.round(tj, 4))
    assert run["min_clearance"] == pytest.approx(float(res.min_clearance))
    assert run["collisions"] == int(res.collisions) == 0
    assert run["safety_interventions"] == int(res.safety_interventions)
    # a command per control tick before arrival, stamped with its row's time and within the base's limits
    cmds = np.array(run["commands"])
    assert cmds.shape == (len(tj) - 1, 4)
    np.testing.assert_allclose(cmds[:, 0], tj[:-1, 0], atol=1e-4)
    assert np.all(np.hypot(cmds[:, 1], cmds[:, 2]) <= scn.robot.max_speed + 1e-3)
    assert np.any(np.abs(cmds[:, 1]) > 0.1)
    # one plan per replan period, starting where the robot stood when it was made, with every goal's expected path
    plans = run["plans"]
    assert len(plans) * run["plan_stride"] >= int(res.replans) > len(plans) * run["plan_stride"] - run["plan_stride"]
    for p in plans:
        row = tj[int(round(p["t"] * cfg.control_rate))]
        assert row[0] == pytest.approx(p["t"], abs=1e-4)
        assert np.allclose(p["path"][0], row[1:3], atol=2e-3)
        assert set(p["expected_paths"]) == {g.name for g in scn.goals} and p["latency"] is None
        assert p["status"] in {"converged", "max_iterations", "nonfinite_fallback", "stall_exit"}  # run.json's names
    assert run["replan_latency_s"]["median"] is None
    # `legibot compare --engine jax` runs both planners through the same compiled loop
    cmp = tmp_path / "cmp"
    assert cli.main(["compare", name, "--engine", "jax", "--out", str(cmp)]) == 0
    leg = json.loads((cmp / "runs" / f"{name}-legible.json").read_text())
    base = json.loads((cmp / "runs" / f"{name}-baseline.json").read_text())
    assert leg["engine"] == base["engine"] == "jax" and leg["trajectory"] == run["trajectory"]
    assert base["weights"]["lambda_sim"] == base["weights"]["lambda_fov"] == 0.0 < leg["weights"]["lambda_sim"]
    assert base["reached"] and base["trajectory"] != leg["trajectory"]
    # what the compiled loop cannot do is refused before any work, naming the flag
    bag = tmp_path / "run.mcap"
    assert cli.main(["simulate", name, "--engine", "jax", "--record", str(bag), "--out", str(tmp_path / "b.json")]) == 2
    assert not bag.exists() and not (tmp_path / "b.json").exists()


def test_new_weights_and_scenes_do_not_recompile(setup):
    scns, cfgs, steps = setup
    cfg = cfgs["head-turn"]
    fn = rollout_fn(cfg, steps)
    a = scns["head-turn"]
    rollout(rollout_scene(a, cfg), a.weights, cfg, steps)
    before = fn._cache_size()
    w = a.weights._replace(lambda_sim=jnp.float32(3.0))
    b = scns["crossing-pedestrian"]
    assert cfgs["crossing-pedestrian"] == cfg
    res = rollout(rollout_scene(b, cfg), w, cfg, steps)
    assert fn._cache_size() == before
    assert bool(res.arrived)


def test_timeout_freezes_the_state(setup):
    scns, cfgs, steps = setup
    scn, cfg = scns["head-turn"], cfgs["head-turn"]
    rs = rollout_scene(scn, cfg, max_time=1.0)
    res = jax.device_get(rollout(rs, scn.weights, cfg, steps))
    assert not bool(res.arrived)
    assert int(res.n_rows) == 21 and float(res.time) == pytest.approx(1.0, abs=1e-5)
    tail = res.trajectory[int(res.n_rows) - 1:]
    assert np.all(tail == tail[0])  # the rows after the end repeat the last one


def test_bad_input_names_the_field(setup):
    scns, cfgs, steps = setup
    scn, cfg = scns["crossing-pedestrian"], cfgs["crossing-pedestrian"]
    with pytest.raises(CapacityError) as e:
        rollout_scene(scn, cfg.replace(max_waypoints=2)) if len(scn.people[0].waypoints) > 2 else \
            rollout_scene(dataclasses.replace(scn, people=scn.people * 3), cfg)
    assert e.value.field.startswith("people")
    with pytest.raises(InputError) as e:
        rollout_scene(scn, cfg, max_time=-1.0)
    assert e.value.field == "max_time"
    unicycle = dataclasses.replace(scn, robot=dataclasses.replace(scn.robot, kinematics="unicycle"))
    with pytest.raises(InputError) as e:
        rollout_scene(unicycle, cfg)
    assert e.value.field == "robot.kinematics"
    with pytest.raises(InputError) as e:
        rollout(rollout_scene(scn, cfg), scn.weights, cfg, steps=0)
    assert e.value.field == "steps"
    with pytest.raises(InputError) as e:
        RolloutConfig(cfg.planner, replan_rate=50.0)
    assert e.value.field == "rollout.replan_rate"


@pytest.mark.parametrize("kinematics", ["holonomic", "unicycle"])
def test_control_law_is_one_implementation_for_numpy_and_jax(kinematics):
    """follow → clamp_twist → integrate_twist give the same numbers under numpy (the loop) and jax.numpy."""
    rng = np.random.default_rng(5)
    lim = RobotLimits(max_speed=0.5, max_accel=0.5, kinematics=kinematics)
    def step(path, tau, xy, yaw, prev):
        cmd = follow(path, 0.4, tau, xy, yaw, prev, 0.05, lim, xp=jnp)
        return integrate_twist(xy, yaw, clamp_twist(cmd, prev, 0.05, lim, xp=jnp), 0.05, xp=jnp)

    law = jax.jit(step)
    for _ in range(20):
        path = np.cumsum(rng.normal(0.1, 0.1, (21, 2)), axis=0)
        tau, yaw = rng.uniform(-0.1, 9.0), rng.uniform(-3, 3)
        xy = path[0] + rng.normal(0, 0.2, 2)
        prev = rng.normal(0, 0.2, 3)
        if kinematics == "unicycle":
            prev[:2] = abs(prev[0]), 0.0  # a unicycle never had a sideways or backward command
        cmd = follow(path, 0.4, tau, xy, yaw, prev, 0.05, lim)
        base = clamp_twist(cmd, prev, 0.05, lim)
        want_xy, want_yaw = integrate_twist(xy, yaw, base, 0.05)
        got_xy, got_yaw = law(*(jnp.asarray(v, jnp.float32) for v in (path, tau, xy, yaw, prev)))
        np.testing.assert_allclose(np.asarray(got_xy), want_xy, atol=1e-5)
        assert float(got_yaw) == pytest.approx(float(want_yaw), abs=1e-5)
        if kinematics == "unicycle":
            assert cmd[1] == 0.0 and cmd[0] >= 0.0
        assert np.hypot(base[0], base[1]) <= 0.5 + 1e-9


def test_gradients_through_a_short_rollout_match_finite_differences():
    """d(end position, path length, L_soft)/d(λ_sim, λ_fov) by forward mode through 6 replans of a small planner."""
    from jax.test_util import check_grads

    from legibot_jax.rollout import _run

    scn = lj.load_scenario("toy-two-goals")  # O* faces the robot all along: L_soft is smooth in the path
    # "unrolled": the derivative of the 6-iteration plans themselves, which central differences measure (the
    # default "implicit" one is the minimiser's, tests/test_core_gradients.py)
    pc = scn.config.replace(horizon=4, task_iters=6, legible_iters=6, warm_iters=6, n_starts=1, tol=1e-9,
                            derivative="unrolled")
    cfg = RolloutConfig(pc)
    rs = rollout_scene(scn, cfg)
    scale = jnp.array([10.0, 1.0])  # θ in units of (10, 1) so that both partials are O(1)

    @jax.jit
    def f(theta):
        lam = theta * scale
        r = _run(rs, scn.weights._replace(lambda_sim=lam[0], lambda_fov=lam[1]), cfg, 24)
        _, soft = legibility(rs, r)
        return jnp.concatenate([100.0 * r.trajectory[r.n_rows - 1, 1:3], 100.0 * r.path_length[None],
                                100.0 * soft[None]])

    theta = jnp.array([0.5, 1.0], jnp.float32)
    g = np.stack([np.asarray(jax.jvp(f, (theta,), (e,))[1]) for e in jnp.eye(2, dtype=jnp.float32)], axis=1)
    assert np.all(np.isfinite(g)) and np.abs(g).max() > 1e-3  # λ really moves the executed run
    eps = 1e-2
    fd = np.stack([(np.asarray(f(theta + eps * e)) - np.asarray(f(theta - eps * e))) / (2 * eps)
                   for e in np.eye(2, dtype=np.float32)], axis=1)
    np.testing.assert_allclose(g, fd, rtol=0.1, atol=0.05 * np.abs(g).max())
    check_grads(f, (theta,), order=1, modes=("fwd",), eps=eps, atol=0.05 * np.abs(g).max(), rtol=0.1)


def _random_obstacles(rng, n_circles, n_walls, capacity):
    """The same obstacles as exact numpy lists and as a padded, masked jax.numpy :class:`Obstacles`."""
    circles = np.c_[rng.uniform(-1.0, 1.0, (n_circles, 2)), rng.uniform(0.1, 0.4, n_circles)]
    walls = np.c_[rng.uniform(-1.2, 1.2, (n_walls, 2)), rng.uniform(-1.2, 1.2, (n_walls, 2))]
    exact = Obstacles(circles, np.zeros((n_circles, 2)), walls)
    pad = lambda a, w: np.concatenate([a, np.full((capacity - len(a), w), 9.0)])  # noqa: E731 (far, and masked)
    masked = Obstacles(jnp.asarray(pad(circles, 3), jnp.float32), jnp.zeros((capacity, 2), jnp.float32),
                       jnp.asarray(pad(walls, 4), jnp.float32), None, jnp.arange(capacity) < n_circles,
                       jnp.arange(capacity) < n_walls)
    return exact, masked


@pytest.mark.parametrize("kinematics", ["holonomic", "unicycle"])
def test_safety_filter_is_one_implementation_for_numpy_and_jax(kinematics):
    """safe_command under jax.numpy on padded, masked obstacles is the loop's numpy filter (same choice, same command)."""
    rng = np.random.default_rng(16)
    lim = RobotLimits(max_speed=0.5, max_accel=0.5, kinematics=kinematics)
    law = jax.jit(lambda xy, yaw, cmd, prev, obs: safe_command(xy, yaw, cmd, prev, obs, 0.3, lim, 0.05, xp=jnp))
    scaled = 0
    for _ in range(60):
        exact, masked = _random_obstacles(rng, int(rng.integers(0, 4)), int(rng.integers(0, 3)), 4)
        xy, yaw = rng.uniform(-1.5, 1.5, 2), rng.uniform(-3, 3)
        cmd, prev = rng.normal(0, 0.4, 3), rng.normal(0, 0.2, 3)
        if kinematics == "unicycle":
            prev[:2] = abs(prev[0]), 0.0
        want, scale, worst = safe_command(xy, yaw, cmd, prev, exact, 0.3, lim, 0.05)
        got, g_scale, g_worst = law(*(jnp.asarray(v, jnp.float32) for v in (xy, yaw, cmd, prev)), masked)
        np.testing.assert_allclose(np.asarray(got), want, atol=1e-5)
        assert float(g_scale) == scale
        if np.isfinite(worst) and scale != 1.0:
            assert float(g_worst) == pytest.approx(worst, abs=1e-4)
        scaled += scale != 1.0
    assert scaled >= 5  # the cases reach the filter's slow path, not only its fast one


def test_the_rollout_filters_every_command_as_the_loop_does(setup):
    """A planner told to ignore obstacles drives at a standing person: the loop without its filter collides; the
    rollout (with the filter, as `legibot simulate`) stops short of contact exactly where the loop's filter does."""
    scns, cfgs, steps = setup
    base = scns["head-turn"]
    scn = dataclasses.replace(base, observers=(*base.observers, Observer("standing", np.array([0.35, 1.0]), 0.0)))
    cfg = cfgs["head-turn"]  # the same compiled rollout as head-turn's (an observer is no static obstacle)
    assert RolloutConfig(scn.config, record_plans=True) == cfg and cfg.safety
    w = scn.weights._replace(obstacle=jnp.float32(0.0), approach=jnp.float32(0.0), lambda_sim=jnp.float32(0.0),
                             lambda_fov=jnp.float32(0.0))  # blind to people: a stalled cold replan (optimize.stalled) finds no way round
    unfiltered = _python_run(scn, weights=w, safety=False, max_time=10.0)
    assert unfiltered.collisions > 0
    filtered = _python_run(scn, weights=w, max_time=10.0)
    res = jax.device_get(rollout(rollout_scene(scn, cfg, max_time=10.0), w, cfg, steps))
    assert int(res.collisions) == filtered.collisions == 0
    assert float(res.min_clearance) >= 0.0 and int(res.safety_interventions) > 0
    assert abs(int(res.safety_interventions) - filtered.safety_interventions) <= 3
    tj = trajectory(res)
    assert len(tj) == len(filtered.trajectory)
    # both robots are held in front of the person by the filter (not by the planner, told to ignore it): at the
    # end each is within a few cm of the filter's 5 cm margin, and the two runs drive the same path
    for run_xy, t_end in ((tj[-1, 1:3], tj[-1, 0]), (filtered.trajectory[-1, 1:3], filtered.trajectory[-1, 0])):
        assert 0.0 <= clearance_at(scn, run_xy, t_end, observers=True) <= 0.15
    assert path_distance(tj[:, 1:3], filtered.trajectory[:, 1:3]).max() <= DEFAULTS["path"]


def test_fewer_circle_slots_plan_the_same():
    """The rollout's planner scenes hold ``circle_slots`` discs (lone observers + walker slots), not the loop's 16:
    the empty slots add nothing, so a cold and a warm plan agree with the 16-slot ones; too few slots is an error."""
    from legibot_jax.optimize import plan_step
    from legibot_jax.rollout import planner_scene

    # one planner config for both scenes (two programs), with the 16 slots of PlannerConfig's default
    base = lj.load_scenario("crossing-pedestrian").config.replace(max_circles=16)
    for name in ("crossing-pedestrian", "fig1-two-goals"):  # a walker in its slot; two lone observers
        scn = lj.load_scenario(name)
        plans = []
        for slots in (None, 4):
            cfg = RolloutConfig(base, circle_slots=slots)
            pc = cfg.planner_config
            assert pc.max_circles == (base.max_circles if slots is None else 4)
            rs = rollout_scene(scn, cfg)
            assert rs.scene.circles.shape == (pc.max_circles, 3)
            sc = planner_scene(rs, jnp.float32(2.0), rs.scene.robot_xy, rs.scene.robot_yaw, jnp.array([0.3, 0.1]))
            assert int(np.sum(np.asarray(sc.circle_mask))) == (1 if name == "crossing-pedestrian" else 2)
            t1, g = pc.horizon + 1, pc.max_goals
            cold = plan_step(sc, scn.weights, jnp.zeros((t1, 2)), jnp.zeros((g, t1, 2)), False, 0.0,
                             jnp.zeros((pc.n_starts, t1, 2)), jnp.int32(0), config=pc)  # warm's types: one program
            sc2 = sc._replace(robot_xy=cold.path[1])
            warm = plan_step(sc2, scn.weights, cold.path, cold.expected_paths, True, pc.dt, cold.candidates,
                             cold.start, config=pc)
            plans.append((np.asarray(cold.path), np.asarray(warm.path)))
        for a, b in zip(*plans):
            np.testing.assert_allclose(a, b, atol=1e-4)
    with pytest.raises(CapacityError) as e:  # two lone observers and two walker slots do not fit in three
        rollout_scene(scn, RolloutConfig(scn.config, circle_slots=3))
    assert e.value.field == "circles"
    with pytest.raises(InputError) as e:
        RolloutConfig(scn.config, circle_slots=1)  # fewer than max_people = 2
    assert e.value.field == "rollout.circle_slots"


def test_a_chunked_batch_is_the_batch_of_its_rollouts():
    """``rollout_fn(..., chunk=2)`` runs a batch of 6 as three vmapped chunks: every rollout keeps its own
    weights and scene, in order (each rollout ends at its own tick, as one run alone does)."""
    from legibot_jax.rollout import stack

    scn = lj.load_scenario("toy-two-goals")
    pc = scn.config.replace(horizon=4, task_iters=6, legible_iters=6, warm_iters=6, n_starts=1)
    cfg = RolloutConfig(pc)
    rs = rollout_scene(scn, cfg, max_time=1.0)
    lams = [0.0, 5.0, 10.0, 20.0, 40.0, 80.0]
    ws = [scn.weights._replace(lambda_sim=jnp.float32(v)) for v in lams]
    short = rollout_scene(scn, cfg, max_time=0.5)  # a rollout that ends first, in the middle chunk
    scenes = [rs, rs, short, rs, rs, rs]
    chunked = jax.device_get(rollout_fn(cfg, 24, True, (), 2)(stack(scenes), stack(ws)))
    whole = jax.device_get(rollout_fn(cfg, 24, True, (), None)(stack(scenes), stack(ws)))
    assert [int(n) for n in chunked.n_rows] == [int(n) for n in whole.n_rows] == [21, 21, 11, 21, 21, 21]
    np.testing.assert_allclose(chunked.trajectory, whole.trajectory, atol=1e-4)
    ends = np.asarray(chunked.trajectory)[:, -1, 1:3]
    assert len({tuple(np.round(e, 4)) for e in ends}) >= 5  # the λ reached their own rollouts
    with pytest.raises(InputError) as e:
        rollout_fn(cfg, 24, True, (), 0)
    assert e.value.field == "chunk"


def test_a_batch_filler_ends_at_once_and_leaves_the_real_rollouts_as_they_are():
    """``ended_item`` fills a batch's empty slots with a run that ends at its first row, beside real runs (the
    third chunk of 2 holds one of each) and alone; the real runs' results are those of the batch padded with
    copies, bit for bit, through ``run_batches`` too (its rate counts items, not slots). An ended run plans no
    iterations (``plan_step(active=False)``), also where it would plan cold: before its first plan, or stalled
    short of its goal (a plan that would otherwise hold every vmapped lane at the cold counts)."""
    from legibot_jax.batching import run_batches
    from legibot_jax.optimize import plan_step
    from legibot_jax.rollout import ended_item, planner_scene, stack

    scn = lj.load_scenario("toy-two-goals")
    pc = scn.config.replace(horizon=4, task_iters=6, legible_iters=6, warm_iters=6, n_starts=1)
    cfg = RolloutConfig(pc)
    rs = rollout_scene(scn, cfg, max_time=1.0)
    ws = [scn.weights._replace(lambda_sim=jnp.float32(v)) for v in (0.0, 5.0, 10.0, 20.0, 40.0)]
    e_rs, e_w = ended_item(rs, ws[-1])
    f = rollout_fn(cfg, 24, True, (), 2)
    copies = jax.device_get(f(stack([rs] * 6), stack(ws + ws[-1:])))
    filled = jax.device_get(f(stack([rs] * 5 + [e_rs]), stack(ws + [e_w])))
    for a, b in zip(jax.tree_util.tree_leaves(copies), jax.tree_util.tree_leaves(filled)):
        np.testing.assert_array_equal(np.asarray(a)[:5], np.asarray(b)[:5])
    assert int(filled.n_rows[5]) == 1 and int(filled.replans[5]) == 0 and int(copies.replans[5]) > 0
    alone = jax.device_get(f(stack([e_rs] * 6), stack([e_w] * 6)))
    assert [int(n) for n in alone.n_rows] == [1] * 6 and int(np.sum(alone.replans)) == 0

    # 7 items in batches of 6 (f's program again): the first batch is ``copies``' input, the second one item
    # and five fillers
    make = lambda shard: rollout_fn(cfg, 24, True, shard, 2)  # noqa: E731
    items = ws + ws[-1:] * 2
    out, timing = run_batches(pc, [rs] * 7, items, batch_size=6, make_fn=make, pad=ended_item)
    repeated, _ = run_batches(pc, [rs] * 7, items, batch_size=6, make_fn=make)  # the default: the last item again
    np.testing.assert_array_equal(out.trajectory, repeated.trajectory)
    np.testing.assert_array_equal(out.trajectory, np.concatenate([copies.trajectory, copies.trajectory[5:]]))
    assert timing["batches"] == 2 and timing["plans"] == 7
    assert timing["plans_per_s"] == pytest.approx(1 / timing["run_s"])  # one item after the first batch, not 6

    sc = planner_scene(rs, jnp.float32(0.0), rs.scene.robot_xy, rs.scene.robot_yaw, jnp.zeros(2, jnp.float32))
    t1 = pc.horizon + 1
    zeros = (jnp.zeros((t1, 2), jnp.float32), jnp.zeros((pc.max_goals, t1, 2), jnp.float32))
    for warm in (False, True):  # a first plan, and a warm one of a robot at rest at its start (stalled: cold)
        live = plan_step(sc, ws[1], *zeros, jnp.asarray(warm), jnp.float32(0.0), config=pc)
        ended = plan_step(sc, ws[1], *zeros, jnp.asarray(warm), jnp.float32(0.0), active=jnp.asarray(False),
                          config=pc)
        same = plan_step(sc, ws[1], *zeros, jnp.asarray(warm), jnp.float32(0.0), active=jnp.asarray(True), config=pc)
        assert int(np.max(live.iterations)) == 6 and int(np.max(ended.iterations)) == 0
        np.testing.assert_allclose(same.path, live.path, atol=1e-6)  # another program: float32 rounding
        assert np.all(np.isfinite(ended.path))


@pytest.mark.parametrize("name", ["crossing-pedestrian", "restaurant-s1-target0"])
def test_rollout_clearance_is_the_loops_with_a_map(name):
    """The rollout's clearance is the run's ``min_clearance`` quantity (obstacles incl. the map grid and the walkers,
    observers aside), and with ``observers=True`` the loop's collision check, at points and times all over the scene."""
    from legibot_jax.rollout import clearance as rollout_clearance

    scn = lj.load_scenario(name)
    res = 0.1
    origin = np.array([-12.0, -12.0])
    ys = origin[1] + res * np.arange(241)
    xs = origin[0] + res * np.arange(241)
    gx, gy = np.meshgrid(xs, ys)
    sdf = np.minimum(gy + 9.0, np.hypot(gx - 3.0, gy - 0.5) - 0.4).astype(np.float32)  # a floor edge and a post
    mapped = dataclasses.replace(scn, grid=(sdf, origin, res))
    rs = rollout_scene(mapped, RolloutConfig(mapped.config))
    rng = np.random.default_rng(3)
    pts = rng.uniform(-10.0, 10.0, (64, 2))
    ts = rng.uniform(0.0, 20.0, 64)
    for observers in (False, True):
        f = jax.jit(jax.vmap(lambda p, t: rollout_clearance(rs, p, t, observers=observers)))
        got = np.asarray(f(jnp.asarray(pts, jnp.float32), jnp.asarray(ts, jnp.float32)))
        want = np.array([clearance_at(mapped, p, t, observers=observers) for p, t in zip(pts, ts)])
        np.testing.assert_allclose(got, want, atol=2e-3)
    # the map matters: somewhere it is the nearest obstacle, and without it the clearance would be larger there
    plain = np.array([clearance_at(scn, p, t) for p, t in zip(pts, ts)])
    assert np.any(want < plain - 0.05)
    # a scene without a map reads the placeholder grid, which is never the minimum
    rs0 = rollout_scene(scn, RolloutConfig(scn.config))
    got0 = np.asarray(jax.vmap(lambda p, t: rollout_clearance(rs0, p, t))(jnp.asarray(pts, jnp.float32),
                                                                             jnp.asarray(ts, jnp.float32)))
    np.testing.assert_allclose(got0, plain, atol=2e-3)


def test_rollout_planner_scene_has_the_nodes_observers():
    """With ``planner.observers = "all"`` the rollout plans with every seated diner watching, as the planner node of
    the Python loop does (O* first, their own head heading, O*'s FOV); with "target" with O* alone. A diner other
    than O* with a head schedule, and more diners than ``max_observers``, are errors naming the field."""
    from legibot_jax.planner import LegibilityPlanner
    from legibot_jax.rollout import planner_scene
    from legibot_jax.scenario_random import random_restaurant
    from legibot_jax.stack import Bus
    from legibot_jax.stack.messages import Odom
    from legibot_jax.stack.nodes import PlannerNode, WorldNode

    base = random_restaurant(2000, 5)  # 4 occupied tables, one diner each
    for who in ("target", "all"):
        scn = dataclasses.replace(base, planner={**base.planner, "observers": who})
        bus = Bus()
        node = PlannerNode(scn, bus, LegibilityPlanner(scn.config), scn.weights)
        WorldNode(scn, bus).tick(0.0)
        bus.publish("/odom", Odom(0.0, scn.robot.xy.copy(), scn.robot.yaw, np.zeros(2), 0.0))
        want = np.asarray(node.scene_at(0.0).observers)[np.asarray(node.scene_at(0.0).observer_mask)]
        rs = rollout_scene(scn, RolloutConfig(scn.config))
        sc = planner_scene(rs, jnp.float32(0.0), jnp.asarray(scn.robot.xy, jnp.float32), jnp.float32(scn.robot.yaw),
                           jnp.zeros(2))
        got = np.asarray(sc.observers)[np.asarray(sc.observer_mask)]
        assert len(got) == len(want) == (1 if who == "target" else len(scn.observers))
        np.testing.assert_allclose(got[0], want[0], atol=1e-5)  # O* first
        wrap = lambda a: np.c_[a[:, :2], np.remainder(a[:, 2], 2 * np.pi), a[:, 3]]  # noqa: E731
        np.testing.assert_allclose(sorted(map(tuple, wrap(got))), sorted(map(tuple, wrap(want))), atol=1e-5)
    scn = dataclasses.replace(base, planner={**base.planner, "observers": "all"})
    other = next(i for i, o in enumerate(scn.observers) if i != scn.target_observer_index)
    turned = list(scn.observers)
    turned[other] = dataclasses.replace(turned[other], heading_schedule=np.array([[0.0, 0.0], [2.0, 1.0]]))
    with pytest.raises(InputError, match=rf"observers\[{other}\].heading_schedule"):
        rollout_scene(dataclasses.replace(scn, observers=tuple(turned)), RolloutConfig(scn.config))
    small = dataclasses.replace(base, planner={**base.planner, "observers": "all", "max_observers": 2})
    with pytest.raises(CapacityError, match="observers"):
        rollout_scene(small, RolloutConfig(small.config))


def test_closed_loop_objective_gradient_over_any_two_weights():
    """``objective_grad_fn(axes=...)`` differentiates J = L_soft − μ·overhead through a short rollout with respect to
    any two registered weights (here λ_sim and the preferred speed), matching central differences of J; the axes are
    a traced argument of one jitted function per config, so another pair needs no new program."""
    from legibot_jax.rollout import _objective_grad, objective_grad_fn, stack

    scn = lj.load_scenario("toy-two-goals")
    # "unrolled": the derivative of the 6-iteration plans themselves, which central differences measure (the
    # default "implicit" one is the minimiser's, tests/test_core_gradients.py)
    pc = scn.config.replace(horizon=4, task_iters=6, legible_iters=6, warm_iters=6, n_starts=1, tol=1e-9,
                            derivative="unrolled")
    cfg = RolloutConfig(pc)
    scenes, weights = stack([rollout_scene(scn, cfg)]), stack([scn.weights])
    base = jnp.ones(1, jnp.float32)
    axes = ("lambda_sim", "preferred_speed")
    fn = objective_grad_fn(cfg, 24, 0.5, 1.0, axes)
    theta = np.array([5.0, 0.3], np.float32)
    J, g, _ = fn(jnp.asarray(theta), scenes, weights, base)
    g = np.asarray(g, np.float64)
    assert np.all(np.isfinite(g)) and abs(g[1]) > 1e-3  # the speed really moves the executed run
    for k, eps in ((0, 0.5), (1, 0.003)):  # J is smooth on these scales (a larger speed step crosses kinks)
        e = np.eye(2, dtype=np.float32)[k] * eps
        fd = (float(fn(jnp.asarray(theta + e), scenes, weights, base)[0])
              - float(fn(jnp.asarray(theta - e), scenes, weights, base)[0])) / (2 * eps)
        assert fd == pytest.approx(g[k], rel=0.15, abs=0.05 * float(np.abs(g).max())), (axes[k], fd, g[k])
    # λ_fov instead of the speed: the same program, and at the scenario's own λ_fov the same J as before
    lam = objective_grad_fn(cfg, 24, 0.5, 1.0, ("lambda_sim", "lambda_fov"))
    J2, g2, _ = lam(jnp.asarray([5.0, float(scn.weights.lambda_fov)], jnp.float32), scenes,
                    weights._replace(preferred_speed=np.full(1, 0.3, np.float32)), base)
    assert float(J2) == pytest.approx(float(J), abs=1e-5) and np.all(np.isfinite(np.asarray(g2)))
    assert _objective_grad(cfg, 24, 0.5, 1.0) is _objective_grad(cfg, 24, 0.5, 1.0)  # one program per config
    for bad in (("lambda_sim", "lambda_speed"), ("lambda_sim", "lambda_sim"), ()):
        with pytest.raises(InputError) as err:
            objective_grad_fn(cfg, 24, 0.5, 1.0, bad)
        assert err.value.field == "axes"
