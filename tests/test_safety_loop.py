"""Issue #14 items 1, 2, 4, 5: the safety filter, the loop's collision check, weight ranges, maxima, atomic writes.

The restaurant's post at (0.4, -0.5) lies on the straight line from the start to table-0. A planner
that ignores obstacles (injected through ``plan_fn``, so the test does not depend on the optimiser)
drives into it unless the filter stops it; the real planner with extreme weights (obstacle terms 0,
task terms and λ at their maxima) reuses the session's compiled restaurant planner.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import stat
import warnings

import numpy as np
import pytest

import legibot_jax as lj
from legibot_jax.errors import InputError
from legibot_jax.outputs import atomic_path, write_json
from legibot_jax.robot.sim_base import SimulatedBase
from legibot_jax.control.controller import clamp_twist
from legibot_jax.control.limits import RobotLimits
from legibot_jax.control.safety import Obstacles, clamp_commands, disc_clearance, safe_command
from legibot_jax.stack.messages import CmdVel
from legibot_jax.types import PLANNER_MAXIMA, WEIGHT_RANGES, PlannerConfig, make_weights

LIMITS = RobotLimits(max_speed=0.5, max_accel=0.5)
DT = 0.05
TABLE = Obstacles(np.array([[2.0, 0.0, 0.4]]), np.zeros((1, 2)), np.zeros((0, 4)))
WALL = Obstacles(np.zeros((0, 3)), np.zeros((0, 2)), np.array([[1.0, -5.0, 1.0, 5.0]]))


def _drive(obstacles, request, steps=200, safety=True, xy=(0.0, 0.0)):
    """A simulated base sent ``request`` (robot frame) every step; returns the clearance at each step."""
    base = SimulatedBase(np.array(xy, float), 0.0, LIMITS, DT)
    clear = []
    for _ in range(steps):
        cmd = request
        if safety:
            cmd, _, _ = safe_command(base.xy, base.yaw, request, base.cmd, obstacles, 0.3, LIMITS, DT)
        base.send(CmdVel(0.0, *map(float, cmd)))
        base.advance(DT)
        clear.append(float(disc_clearance(base.xy, np.zeros(()), obstacles, 0.3)))
    return np.array(clear), base


@pytest.mark.parametrize("obstacles", [TABLE, WALL], ids=["table", "wall"])
def test_filter_stops_a_full_speed_request_into_an_obstacle(obstacles):
    unsafe, _ = _drive(obstacles, (0.5, 0.0, 0.0), safety=False)
    assert unsafe.min() < 0  # the request alone drives into it
    clear, base = _drive(obstacles, (0.5, 0.0, 0.0))
    assert clear.min() >= 0.0
    assert clear[-1] < 0.2 and np.hypot(*base.cmd[:2]) < 1e-9  # it came close, then stopped


def test_filter_lets_a_robot_inside_the_margin_move_away_but_not_closer():
    xy = (1.0 - 0.3 - 0.01, 0.0)  # 1 cm from the wall
    away, _, _ = safe_command(xy, 0.0, (-0.3, 0.0, 0.0), (0.0, 0.0, 0.0), WALL, 0.3, LIMITS, DT)
    closer, _, _ = safe_command(xy, 0.0, (0.3, 0.0, 0.0), (0.0, 0.0, 0.0), WALL, 0.3, LIMITS, DT)
    assert away[0] < 0 and closer[0] == 0.0


def test_batched_clamp_is_the_drives_clamp():
    rng = np.random.default_rng(0)
    cmd, prev = rng.normal(size=(50, 3)), rng.normal(size=(50, 3)) * 0.3
    got = clamp_commands(cmd, prev, LIMITS, DT)
    want = np.array([clamp_twist(c, p, DT, LIMITS) for c, p in zip(cmd, prev)])
    np.testing.assert_allclose(got, want, atol=1e-12)


@pytest.fixture(scope="module")
def reckless(restaurant):
    """Weights at their range limits that ignore obstacles: the task terms at their maxima, obstacle terms 0."""
    hi = {k: WEIGHT_RANGES[k][1] for k in ("goal", "speed", "preferred_speed", "limits", "lambda_sim", "lambda_fov")}
    return make_weights(**hi, obstacle=0.0, approach=0.0, clearance=0.0)


@pytest.mark.parametrize("kind", ["baseline", "legible"])
def test_closed_loop_with_extreme_weights_never_touches_anything(planner, restaurant, reckless, kind):
    from legibot_jax.sim import simulate

    run = simulate(restaurant, kind, weights=reckless, max_time=12.0)
    assert run.collisions == 0 and run.min_clearance >= 0.0
    doc = run.to_json()
    assert doc["collision"] is False and doc["success"] == run.success == run.reached


def _straight_at_the_target(speed=0.5):
    """An injected planner that ignores every obstacle: a straight path from the robot to G* at ``speed``."""
    from legibot_jax.types import Plan, Status

    def plan_fn(scene, weights, prev, elapsed):
        xy, goal = np.asarray(scene.robot_xy, float), np.asarray(scene.goals[int(scene.target)], float)
        d = goal - xy
        n = float(np.hypot(*d))
        dt, w = 0.4, 20
        s = np.minimum(np.arange(w + 1) * dt * speed, n)[:, None]
        path = xy + s * (d / max(n, 1e-9))
        return Plan(path=path, expected_paths=np.repeat(path[None], scene.goals.shape[0], 0), costs={"total": 0.0},
                    status=np.int32(Status.CONVERGED), iterations=np.int32(0), start=np.int32(0))

    return plan_fn


def _fig1_with_a_standing_observer():
    """fig1-two-goals plus a person standing on the straight line to the target (issue #14 item 1)."""
    import dataclasses

    from legibot_jax.scenario import Observer

    fig1 = lj.load_scenario("fig1-two-goals")
    return dataclasses.replace(fig1, observers=(*fig1.observers, Observer("standing", np.array([3.0, 0.5]), math.pi)))


@pytest.mark.parametrize("scene", ["restaurant-post", "standing-observer"])
def test_a_planner_that_steers_into_contact_is_stopped_and_unfiltered_contact_is_reported(scene):
    """Independent of the cost: whatever path the planner returns, the filter stops short of contact; without
    the filter the loop's own ground-truth check reports the collision, and the run is no success."""
    from legibot_jax.evaluation import evaluate_run
    from legibot_jax.evaluation.metrics import people_gaps
    from legibot_jax.sim import simulate

    scn = lj.load_scenario("restaurant-s1-target0") if scene == "restaurant-post" else _fig1_with_a_standing_observer()
    kw = dict(plan_fn=_straight_at_the_target(), max_time=15.0)
    bad = simulate(scn, "baseline", safety=False, **kw)
    assert bad.collisions > 0 and not bad.success
    doc = bad.to_json()
    assert doc["collision"] is True and doc["success"] is False
    m = evaluate_run(scn, bad.trajectory)["metrics"]
    assert m["collision"] and not m["success"]

    good = simulate(scn, "baseline", **kw)
    assert good.collisions == 0 and good.min_clearance >= 0.0 and good.safety_interventions > 0
    assert people_gaps(scn, good.trajectory).min() >= 0.0
    assert not good.reached  # the path is blocked: it waits in front of the obstacle instead


def test_evaluate_run_file_trusts_the_simulators_collision_count(tmp_path, restaurant):
    from legibot_jax.evaluation.evaluate import evaluate_run_file

    traj = [[0.1 * i, 0.0, 3.5 - 0.45 * 0.1 * i, -math.pi / 2] for i in range(200)]
    path = tmp_path / "run.json"
    path.write_text(json.dumps({"scenario": restaurant.name, "trajectory": traj, "reached": True, "collisions": 3}))
    m = evaluate_run_file(restaurant, path)["metrics"]
    assert m["collision"] and not m["success"]


def test_deadline_warning_from_the_warm_up_timing(planner, restaurant):
    from legibot_jax.sim.loop import DeadlineWarning, check_replan_deadline

    scene = restaurant.build_scene(planner.config)
    with pytest.warns(DeadlineWarning, match="planner.horizon"):
        lat, msg = check_replan_deadline(planner, scene, restaurant.weights, deadline=1e-9, repeats=1)
    assert lat > 1e-9 and "deadline" in msg
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert check_replan_deadline(planner, scene, restaurant.weights, deadline=1e3, repeats=1)[1] is None


@pytest.mark.parametrize("name", sorted(WEIGHT_RANGES))
def test_every_weight_has_a_range_checked_by_make_weights(name):
    lo, hi = WEIGHT_RANGES[name]
    assert lo <= lj.DEFAULT_WEIGHTS[name] <= hi
    make_weights(**{name: lo})
    make_weights(**{name: hi})
    for bad in (lo - 1.0, hi * 2 + 1.0, float("nan")):
        with pytest.raises(InputError, match=rf"weights\.{name}: expected .*\[{lo:g}, {hi:g}\]"):
            make_weights(**{name: bad})


@pytest.mark.parametrize("name", sorted(PLANNER_MAXIMA))
def test_planner_maxima_are_checked_with_the_field_and_limit(name):
    top = PLANNER_MAXIMA[name]
    PlannerConfig(**{name: top})
    with pytest.raises(InputError, match=rf"planner\.{name}: expected an integer ≤ {top}"):
        PlannerConfig(**{name: top + 1})


def test_atomic_writes_refuse_non_regular_targets(tmp_path):
    for target in ("/dev/full", "/dev/null", str(tmp_path)):
        with pytest.raises(InputError, match="regular file"):
            write_json(target, {"a": 1})
    assert stat.S_ISCHR(os.stat("/dev/full").st_mode) and stat.S_ISCHR(os.stat("/dev/null").st_mode)
    with pytest.raises(RuntimeError):
        with atomic_path(tmp_path / "x.json") as tmp:
            tmp.write_text("partial")
            raise RuntimeError("writer failed")
    write_json(tmp_path / "ok.json", {"a": 1})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ok.json"]


# ---- one clearance against one definition of the obstacles (issue 13) ------------------------------

def _scenario_with_everything():
    from legibot_jax.scenario import parse_scenario

    scn = parse_scenario({
        "name": "clear", "robot": {"xy": [0.0, 0.0], "radius": 0.3, "arrive_distance": 0.5},
        "goals": [{"name": "G", "xy": [6.0, 0.0], "target": True}],
        "observers": [{"name": "O", "xy": [3.0, 2.5], "heading_deg": -90.0, "fov_deg": 120.0, "target": True}],
        "obstacles": {"circles": [[3.0, -1.5, 0.4]], "segments": [[-1.0, 3.5, 7.0, 3.5]]},
        "people": [{"name": "w", "radius": 0.25, "waypoints": [[0.0, 5.0, -2.0], [10.0, 5.0, 2.0]]}]})
    return scn


def test_the_one_clearance_counts_the_static_map_and_the_walkers_at_their_time():
    from legibot_jax.obstacles import clearance, scenario_obstacles
    from legibot_jax.stack.loop import clearance_at

    scn = _scenario_with_everything()
    q = np.array([[3.0, 0.0], [5.0, 0.0], [5.0, 0.0]])
    t = np.array([0.0, 0.0, 5.0])
    c = clearance(scn, q, t)
    assert c[0] == pytest.approx(1.5 - 0.4 - 0.3)            # the table
    assert c[1] == pytest.approx(2.0 - 0.25 - 0.3)           # the walker, 2 m away at t = 0
    assert c[2] == pytest.approx(0.0 - 0.25 - 0.3)           # ... and on the robot at t = 5 s
    assert clearance(scn, q).tolist() == pytest.approx([0.8, 1.8, 1.8], abs=1e-9)  # the static map alone
    for qi, ti, ci in zip(q, t, c):                         # the loop's check is the same function
        assert clearance_at(scn, qi, ti) == pytest.approx(ci, abs=1e-12)
    # the observers only where asked (the collision check): the seated body at (3, 2.5), r = 0.3
    assert clearance(scn, np.array([3.0, 1.6]), 0.0, observer_radius=0.3) == pytest.approx(0.9 - 0.3 - 0.3)
    assert clearance(scn, np.array([3.0, 1.6]), 0.0) == pytest.approx(3.5 - 1.6 - 0.3)   # the wall
    obs = scenario_obstacles(scn, 5.0, observer_radius=0.3)
    assert obs.circles.shape == (3, 3) and obs.circle_vel[2].tolist() == pytest.approx([0.0, 0.4])


def test_the_loops_collision_check_is_clearance_at_with_and_without_the_observers():
    """``CollisionCheck`` (the loop's per-tick check, static obstacles built once) gives exactly ``clearance_at`` and
    the collision verdict of ``clearance_at(..., observers=True) < 0``, at points all over the scene and near bodies."""
    from legibot_jax.obstacles import CollisionCheck
    from legibot_jax.stack.loop import clearance_at

    scn = _scenario_with_everything()
    check = CollisionCheck(scn)
    rng = np.random.default_rng(5)
    pts = np.concatenate([rng.uniform(-1.0, 8.0, (300, 2)), [[3.0, 2.1], [3.0, 2.0], [3.0, -0.9], [0.1, 3.3]],
                          rng.normal([3.0, 2.5], 0.5, (100, 2))])  # around the observer's body
    times = rng.uniform(0.0, 12.0, len(pts))
    hits = 0
    for q, t in zip(pts, times):
        c, hit = check.check(q, t)
        assert c == clearance_at(scn, q, t)  # the same number, not an approximation
        assert hit == (clearance_at(scn, q, t, observers=True) < 0)
        hits += hit
    assert 0 < hits < len(pts)
    assert any(clearance_at(scn, q, t) >= 0 and check.check(q, t)[1] for q, t in zip(pts, times))  # observer only
    alone = CollisionCheck(dataclasses.replace(scn, observers=()))
    assert alone.bodies is None and alone.check(np.array([3.0, 2.5]), 0.0)[1] is False


def test_the_braking_rollout_stops_stepping_at_rest_with_the_same_positions():
    """The numpy braking rollout skips the steps after every candidate is at rest; the positions are those of the
    full rollout of the same step (integrate, then brake), bit for bit."""
    from legibot_jax.control.safety import braking_steps, integrate, stopping_rollout

    lim = RobotLimits(max_speed=0.5, max_accel=0.5)
    rng = np.random.default_rng(11)
    for _ in range(50):
        cmds = rng.normal(0.0, 0.4, (12, 3)) * rng.uniform(0.0, 1.0, (12, 1))
        cmds = clamp_commands(cmds, cmds, lim, 0.05)
        xy, yaw = rng.uniform(-3.0, 3.0, 2), rng.uniform(-3.0, 3.0)
        pos, th, cmd, want = np.broadcast_to(xy, (12, 2)), np.full(12, yaw), cmds, []
        for _ in range(braking_steps(lim, 0.05) + 1):
            pos, th = integrate(pos, th, cmd, 0.05)
            cmd = clamp_commands(np.zeros_like(cmd), cmd, lim, 0.05)
            want.append(pos)
        got = stopping_rollout(xy, yaw, cmds, lim, 0.05)
        assert got.shape == (12, len(want), 2) and np.array_equal(got, np.stack(want, axis=1))
    slow = np.tile([0.3, 0.0, 0.2], (12, 1))
    steps = 0
    cmd = slow
    while cmd.any():
        cmd, steps = clamp_commands(np.zeros_like(cmd), cmd, lim, 0.05), steps + 1
    assert steps < braking_steps(lim, 0.05)  # from 0.3 m/s the robot is at rest before the rollout's end


def test_stopping_reach_bounds_the_stopping_rollout_tightly():
    from legibot_jax.control.safety import stopping_reach, stopping_rollout

    rng = np.random.default_rng(5)
    cmds = clamp_commands(np.c_[rng.uniform(-0.6, 0.6, (200, 2)), rng.uniform(-2, 2, 200)],
                          np.c_[rng.uniform(-0.3, 0.3, (200, 2)), np.zeros(200)], LIMITS, DT)
    pos = stopping_rollout(np.array([1.0, -2.0]), 0.4, cmds, LIMITS, DT)
    travel = np.max(np.hypot(pos[..., 0] - 1.0, pos[..., 1] + 2.0), axis=1)
    reach = np.array([stopping_reach(float(np.hypot(*c[:2])), LIMITS, DT) for c in cmds])
    assert np.all(travel <= reach)
    straight = np.abs(cmds[:, 2]) < 0.05  # without a turn the bound is the distance itself
    np.testing.assert_allclose(travel[straight], reach[straight], rtol=1e-3, atol=1e-6)
    assert straight.sum() > 0 and np.median(travel / reach) > 0.8


@pytest.mark.parametrize("with_grid", [False, True])
def test_the_fast_path_sends_what_the_full_check_would(monkeypatch, with_grid):
    """Where the request's own stopping rollout cannot reach the margin, numpy skips the rollouts: its command
    and scale must be those of the full check (forced here by a reach that is never small enough)."""
    import legibot_jax.control.safety as safety

    rng = np.random.default_rng(7)
    circles = np.c_[rng.uniform(-3, 3, (6, 2)), rng.uniform(0.2, 0.5, 6)]
    vel = np.zeros((6, 2))
    vel[:2] = rng.normal(0, 0.8, (2, 2))  # two walkers
    walls = np.array([[-4.0, -4.0, 4.0, -4.0], [4.0, -4.0, 4.0, 4.0]])
    grid = (rng.uniform(0.5, 3.0, (9, 9)), np.array([-4.0, -4.0]), 1.0) if with_grid else None
    obs = Obstacles(circles, vel, walls, grid)
    cases = fast = slowed = 0
    for _ in range(300):
        i, a = rng.integers(6), rng.uniform(-np.pi, np.pi)  # near a disc: 6 cm to 0.6 m from its margin
        u = np.array([np.cos(a), np.sin(a)])
        xy, yaw = circles[i, :2] + u * (circles[i, 2] + 0.3 + rng.uniform(0.06, 0.6)), rng.uniform(-3, 3)
        if disc_clearance(xy, np.zeros(()), obs, 0.3) < 0:
            continue
        c, s_ = np.cos(yaw), np.sin(yaw)
        toward = -u * rng.uniform(0.1, 0.5)  # mostly towards the disc, in the robot's frame
        cmd = np.r_[c * toward[0] + s_ * toward[1], -s_ * toward[0] + c * toward[1], rng.uniform(-1, 1)]
        cmd[:2] += rng.normal(0, 0.15, 2)
        prev = np.r_[rng.uniform(-0.5, 0.5, 2) * 0.5, rng.uniform(-1, 1) * 0.5]
        got = safe_command(xy, yaw, cmd, prev, obs, 0.3, LIMITS, DT)
        with monkeypatch.context() as m:
            m.setattr(safety, "stopping_reach", lambda *a: np.inf)
            full = safe_command(xy, yaw, cmd, prev, obs, 0.3, LIMITS, DT)
        cases += 1
        fast += got[2] != full[2]  # the fast path reports its bound, not the rollout's worst clearance
        np.testing.assert_array_equal(got[0], full[0])
        assert got[1] == full[1]
        slowed += full[1] != 1.0
    assert cases > 150 and fast > 30 and slowed > 10  # both paths were exercised, and the check intervened


def test_the_traced_fast_path_is_the_full_check_bit_for_bit_and_branches_per_batch(monkeypatch):
    """jax.numpy: the skip is a lax.cond that sends the full check's command and scale bit for bit (the full check
    forced by an infinite FAST_SLACK); under vmap it is one branch for the whole batch, taken only when no active
    member needs the rollouts. Which branch ran shows in the third output: the fast one reports its bound."""
    import jax
    import jax.numpy as jnp

    import legibot_jax.control.safety as safety

    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    obs = Obstacles(f32([[2.0, 0.0, 0.4], [-1.0, 1.5, 0.3]]), f32(np.zeros((2, 2))), f32([[-3.0, -3.0, 3.0, -3.0]]),
                    (f32(np.full((9, 9), 2.5)), f32([-4.0, -4.0]), 1.0), jnp.array([True, True]), jnp.array([True]))
    law = lambda xy, yaw, cmd, prev, active: safe_command(xy, yaw, cmd, prev, obs, 0.3, LIMITS, DT,  # noqa: E731
                                                          active=active, xp=jnp)
    rng = np.random.default_rng(24)
    n = 64
    xy = f32(rng.uniform(-2.5, 2.5, (n, 2)))
    yaw, cmd = f32(rng.uniform(-3, 3, n)), f32(np.c_[rng.normal(0, 0.4, (n, 2)), rng.normal(0, 0.5, n)])
    prev = f32(np.c_[rng.normal(0, 0.2, (n, 2)), np.zeros(n)])
    on = jnp.ones(n, bool)
    one = jax.jit(law)
    got = [one(xy[i], yaw[i], cmd[i], prev[i], True) for i in range(n)]
    with monkeypatch.context() as m:
        m.setattr(safety, "FAST_SLACK", np.inf)
        full_one = jax.jit(lambda *a: law(*a))  # a new function: traced under the patched slack
        want = [full_one(xy[i], yaw[i], cmd[i], prev[i], True) for i in range(n)]
        full_batch = jax.jit(jax.vmap(lambda *a: law(*a)))(xy, yaw, cmd, prev, on)
    fast = np.array([float(g[2]) != float(w[2]) for g, w in zip(got, want)])
    assert 10 < fast.sum() < n - 10  # both branches were taken, one member at a time
    for g, w in zip(got, want):
        np.testing.assert_array_equal(np.asarray(g[0]), np.asarray(w[0]))
        assert float(g[1]) == float(w[1])
    bound = np.array([float(safety.reach_bound(xy[i], g[0], disc_clearance(xy[i], jnp.zeros(()), obs, 0.3, jnp), obs,
                                               0.3, LIMITS, DT, jnp)) for i, g in enumerate(got)])
    close = lambda a, b: np.testing.assert_allclose(a, b, rtol=0, atol=1e-5)  # noqa: E731 (eager vs jit rounding)
    close(np.array([float(g[2]) for g in got])[fast], bound[fast])
    assert np.all(np.abs(np.array([float(w[2]) for w in want])[fast] - bound[fast]) > 1e-3)  # tells them apart
    batch = jax.jit(jax.vmap(law))
    mixed = batch(xy, yaw, cmd, prev, on)  # some member needs the rollouts: every member gets the full check
    for k in range(3):
        np.testing.assert_array_equal(np.asarray(mixed[k]), np.asarray(full_batch[k]))
    far = np.flatnonzero(fast)
    skipped = batch(xy[far], yaw[far], cmd[far], prev[far], on[far])  # no member needs them: the bound for all
    close(np.asarray(skipped[2]), bound[far])
    np.testing.assert_array_equal(np.asarray(skipped[0]), np.asarray(full_batch[0])[far])
    near = int(np.flatnonzero(~fast)[0])
    idx = np.r_[far, near]
    ended = batch(xy[idx], yaw[idx], cmd[idx], prev[idx], jnp.asarray(np.r_[np.ones(len(far), bool), False]))
    close(np.asarray(ended[2])[:-1], bound[far])  # an ended member does not count
    assert "cond" in str(jax.make_jaxpr(jax.vmap(law))(xy, yaw, cmd, prev, on))  # a branch, not a select


@pytest.mark.parametrize("k", [1, 2, 3, 11, 22, 32])
def test_min_last_is_the_reduction_bit_for_bit(k):
    import jax
    import jax.numpy as jnp

    from legibot_jax.geometry import min_last

    rng = np.random.default_rng(k)
    a = rng.normal(size=(8, 5, k)).astype(np.float32)
    a[0, 0, rng.integers(k)] = np.nan  # a NaN anywhere in a row is that row's minimum
    a[1, 0] = np.inf
    a[2, 0, :] = -0.0
    want = np.min(a, axis=-1)
    got = np.asarray(jax.jit(jax.vmap(lambda x: min_last(x, jnp)))(a))
    assert got.shape == want.shape
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))  # NaN in the same places
    real = ~np.isnan(want)
    np.testing.assert_array_equal(got.view(np.uint32)[real], want.view(np.uint32)[real])  # the same bits, -0.0 too
    assert np.isnan(got[0, 0]) and got[1, 0] == np.inf and np.signbit(got[2, 0])
    np.testing.assert_array_equal(min_last(a, np), want)


def test_circle_distance_is_the_reduction_form_in_float64():
    from legibot_jax.geometry import circle_distance

    rng = np.random.default_rng(3)
    p, times = rng.normal(size=(200, 2)) * 4, rng.uniform(0, 3, 200)
    circles, vel = np.c_[rng.normal(size=(11, 2)) * 4, rng.uniform(0.1, 1, 11)], rng.normal(size=(11, 2))
    r = p[:, None] - (circles[None, :, :2] + times[:, None, None] * vel[None])
    want = np.sqrt(np.sum(r * r, axis=-1)) - circles[None, :, 2]
    np.testing.assert_array_equal(circle_distance(p, circles, vel, times, xp=np), want)  # the loop's numbers


def test_disc_clearance_is_the_same_in_numpy_and_jax_with_a_grid_and_masks():
    import jax.numpy as jnp

    from legibot_jax.obstacles import Obstacles as O2
    from legibot_jax.obstacles import disc_clearance as dc2

    assert O2 is Obstacles and dc2 is disc_clearance        # the safety filter re-exports the one kernel
    rng = np.random.default_rng(0)
    sdf = rng.uniform(0.0, 2.0, (7, 9))
    obs = Obstacles(np.array([[1.0, 1.0, 0.3], [9.0, 9.0, 5.0]]), np.array([[0.2, 0.0], [0.0, 0.0]]),
                    np.array([[0.0, 2.0, 3.0, 2.0], [9.0, 9.0, 9.0, 9.5]]), (sdf, np.array([-1.0, -1.0]), 0.5),
                    circle_mask=np.array([True, False]), segment_mask=np.array([True, False]))
    pts = rng.uniform(-1.0, 4.0, (50, 2))
    times = rng.uniform(0.0, 2.0, 50)
    want = disc_clearance(pts, times, obs, 0.25)
    got = disc_clearance(jnp.asarray(pts, jnp.float32), jnp.asarray(times, jnp.float32),
                         obs._replace(circle_mask=jnp.asarray(obs.circle_mask), segment_mask=jnp.asarray(obs.segment_mask)),
                         0.25, xp=jnp)
    np.testing.assert_allclose(np.asarray(got), want, atol=2e-5)
    # by hand: the unmasked circle moving at its velocity, the unmasked wall, the bilinear grid
    circ = np.hypot(pts[:, 0] - (1.0 + 0.2 * times), pts[:, 1] - 1.0) - 0.3
    wall = np.hypot(pts[:, 0] - np.clip(pts[:, 0], 0.0, 3.0), pts[:, 1] - 2.0)
    from scipy.ndimage import map_coordinates

    grid = map_coordinates(sdf, [np.clip((pts[:, 1] + 1) / 0.5, 0, 6), np.clip((pts[:, 0] + 1) / 0.5, 0, 8)], order=1)
    np.testing.assert_allclose(want, np.minimum(np.minimum(circ, wall), grid) - 0.25, atol=1e-9)
