"""The closed loop: arrival, limits, fallbacks, target changes, people, random scenes."""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pytest

import legibot_jax as lj
from legibot_jax.optimize import plan_step
from legibot_jax.control.limits import RobotLimits
from legibot_jax.scenario import Goal, Observer, Person, RobotSpec, Scenario
from legibot_jax.sim import simulate
from legibot_jax.sim.loop import clearance_at
from legibot_jax.stack.bus import Bus

from conftest import RESTAURANT


def _limits_hold(run, scn):
    cmds = run.commands
    assert len(cmds) > 10
    v = np.hypot(cmds[:, 1], cmds[:, 2])
    assert np.all(v <= scn.robot.max_speed + 1e-6)
    dv = np.hypot(np.diff(cmds[:, 1]), np.diff(cmds[:, 2])) / run.control_dt
    assert np.all(dv <= scn.robot.max_accel + 1e-6)
    assert np.all(np.abs(cmds[:, 3]) <= RobotLimits().max_omega + 1e-6)
    # the executed speed (finite differences of the trajectory) respects the limit too
    tr = run.trajectory
    speed = np.hypot(*np.diff(tr[:, 1:3], axis=0).T) / np.diff(tr[:, 0])
    assert np.all(speed <= scn.robot.max_speed + 1e-3)


@pytest.mark.parametrize("name", RESTAURANT)
@pytest.mark.parametrize("kind", ["legible", "baseline"])
def test_restaurant_runs_arrive_safely_within_limits(restaurant_runs, name, kind):
    run = restaurant_runs[name, kind]
    scn = run.scenario
    assert run.reached and run.stop_reason == "arrived"
    assert run.collisions == 0 and run.min_clearance >= 0.0
    d = np.linalg.norm(run.trajectory[-1, 1:3] - scn.target_goal.xy)
    assert d <= scn.robot.arrive_distance
    _limits_hold(run, scn)
    assert all(r["status"] in ("converged", "max_iterations") for r in run.replans)


def test_run_gif_shows_the_robot_moving_frame_by_frame(restaurant_runs, tmp_path):
    """animate_run writes one frame per half simulated second (plus a held last frame) of the figure size at its dpi,
    and the frames follow the run: the robot's disc (dark pixels) moves from the start toward the goal."""
    from PIL import Image, ImageSequence

    from legibot_jax.sim.animate import animate_run

    run = restaurant_runs["restaurant-s1-target0", "legible"]
    n = animate_run(run, tmp_path / "run.gif", dpi=50)
    assert n == len(np.arange(0.0, run.trajectory[-1, 0] + 1e-9, 0.5)) + 3
    with Image.open(tmp_path / "run.gif") as im:
        assert im.size == (230, 280)  # figsize (4.6, 5.6) in at 50 dpi
        frames = [np.asarray(f.convert("L"), float) for f in ImageSequence.Iterator(im)]
    assert len(frames) >= n - 3  # Pillow may merge the identical held frames into one
    dark = [np.argwhere(f < 60).mean(axis=0) for f in (frames[0], frames[len(frames) // 2], frames[-1])]
    assert np.linalg.norm(dark[1] - dark[0]) > 5 and np.linalg.norm(dark[2] - dark[1]) > 5  # pixels (row, column)
    assert not list(tmp_path.glob("*.tmp*"))  # written atomically


@pytest.mark.parametrize("name", [n for n in lj.builtin_scenarios() if not n.startswith("restaurant")])
def test_other_builtin_scenarios_arrive_without_collision(planner, name):
    scn = lj.load_scenario(name)
    for kind in ("legible", "baseline"):
        run = simulate(scn, kind)
        assert run.reached, (name, kind, run.stop_reason)
        assert run.collisions == 0, (name, kind, run.min_clearance)
        _limits_hold(run, scn)


@pytest.mark.parametrize("kind", ["legible", "baseline"])
def test_crossing_pedestrian_is_avoided(planner, kind):
    scn = lj.load_scenario("crossing-pedestrian")
    run = simulate(scn, kind)
    assert run.reached and run.collisions == 0
    # the walker really crossed the robot's way: at its closest, the robot came within 1.5 m of them,
    # and no nearer than their two bodies (0.3 m + 0.3 m)
    gaps = [np.linalg.norm(scn.people_at(t)[0][0] - xy) for t, *xy in run.trajectory[:, :3]]
    assert 0.6 < min(gaps) < 1.5


def test_slow_planner_leads_to_a_stop_within_the_hold_time(planner, restaurant):
    calls = {"n": 0}

    def slow_after_a_while(scene, weights, prev, elapsed):
        calls["n"] += 1
        if calls["n"] > 5:
            time.sleep(0.3)  # misses the 0.2 s deadline
        return planner.plan(scene, weights, warm_start=prev, elapsed=elapsed if prev is not None else None)

    run = simulate(restaurant, "legible", plan_fn=slow_after_a_while, max_time=6.0)
    assert not run.reached and run.stop_reason == "stopped"
    # the last valid plan came at t = 0.8 s (5th replan at 5 Hz): commands go to zero within the hold time
    t_last = 0.8
    cmds = run.commands
    late = cmds[cmds[:, 0] > t_last + 0.5 + 1e-9]
    # a zero command is asked for right after the hold time; the base decelerates within its limit
    v = np.hypot(late[:, 1], late[:, 2])
    decel_time = 0.5 / restaurant.robot.max_accel
    assert np.all(v[late[:, 0] > t_last + 0.5 + decel_time + 0.1] < 1e-6)


def test_failing_planner_status_is_not_followed(planner, restaurant):
    def failing(scene, weights, prev, elapsed):
        plan = planner.plan(scene, weights)
        return plan._replace(status=plan.status * 0 + lj.Status.NONFINITE_FALLBACK)

    run = simulate(restaurant, "legible", plan_fn=failing, max_time=3.0)
    assert np.all(np.abs(run.commands[:, 1:]) < 1e-9)  # never moved
    assert not run.reached


def test_stale_perception_stops_the_robot(planner, restaurant):
    class FrozenPerception:
        """Publishes ground truth for one second, then nothing (a dead camera)."""

        def __init__(self, scn):
            self.world = None
            self.scn = scn

        def step(self, t, xy, yaw, bus):
            from legibot_jax.stack.nodes import WorldNode

            if self.world is None:
                self.world = WorldNode(self.scn, bus)
            if t <= 1.0:
                self.world.tick(t)

    run = simulate(restaurant, "legible", perception=FrozenPerception(restaurant), max_time=6.0)
    assert run.stop_reason == "stopped" and not run.reached
    stale = [r for r in run.replans if r["status"] == "stale_input"]
    assert stale and stale[0]["t"] <= 1.0 + 0.5 + 0.2 + 1e-9


def test_mid_run_target_change_turns_toward_the_new_target(planner):
    scn = lj.load_scenario("restaurant-s1-target0")
    run = simulate(scn, "legible", target_changes=[(6.0, 1)])
    assert run.reached and run.target_index == 1
    end = run.trajectory[-1, 1:3]
    assert np.linalg.norm(end - scn.goals[1].xy) <= scn.robot.arrive_distance
    assert np.linalg.norm(end - scn.goals[0].xy) > np.linalg.norm(end - scn.goals[1].xy)


def test_changing_number_of_people_does_not_recompile(planner, restaurant):
    """Within one circle capacity, any number of people shares one compiled planner. A scenario's own capacity
    fits its people and observers in buckets of 4 (2 observers + 0–2 walkers: 4 slots; + 3 walkers: 8)."""
    from legibot_jax.scenario import circle_capacity

    walkers = tuple(Person(f"w{i}", 0.3, np.array([[0.0, -2.0 + i, 0.0], [60.0, 2.0 + i, 0.0]]))
                    for i in range(3))
    assert [dataclasses.replace(restaurant, people=walkers[:k]).config.max_circles for k in range(4)] == [4, 4, 4, 8]
    assert [circle_capacity(n) for n in (0, 1, 4, 5, 9)] == [4, 4, 4, 8, 12]
    fixed = {**restaurant.planner, "max_circles": 4}  # a [planner] key wins over the fit
    assert dataclasses.replace(restaurant, people=walkers, planner=fixed).config.max_circles == 4
    simulate(restaurant, "legible", max_time=1.0)  # the shared planner's program (4 slots)
    before = plan_step._cache_size()
    for k in range(3):  # 2 observers + 0, 1, 2 walkers: within the 4 slots
        scn = dataclasses.replace(restaurant, people=walkers[:k])
        assert scn.config == restaurant.config
        run = simulate(scn, "legible", max_time=1.0)
        assert len(run.replans) >= 4
    assert plan_step._cache_size() == before


def _random_restaurant(rng, base: Scenario) -> Scenario:
    """Two or three tables with diners, the robot 4–7 m away, a stray obstacle."""
    n = int(rng.integers(2, 4))
    xs = np.sort(rng.uniform(-2.5, 2.5, n))
    while n > 1 and np.min(np.diff(xs)) < 1.3:
        xs = np.sort(rng.uniform(-2.5, 2.5, n))
    y = rng.uniform(-1.0, 1.0)
    tables = np.c_[xs, np.full(n, y)]
    diners = tables - [0.0, 0.8]
    target = int(rng.integers(0, n))
    goals = tuple(Goal(f"table-{i}", tables[i], i == target) for i in range(n))
    observers = tuple(Observer(f"diner-{i}", diners[i], math.pi / 2 + rng.normal(0, 0.3)) for i in range(n))
    start = np.array([rng.uniform(-2.0, 2.0), y + rng.uniform(4.0, 6.5)])
    circles = [np.r_[tables[i], 0.5] for i in range(n)] + [np.r_[diners[i], 0.3] for i in range(n)]
    mid = (start + tables[target]) / 2 + rng.normal(0, 0.6, 2)
    if np.linalg.norm(mid - start) > 1.2 and np.linalg.norm(mid - tables[target]) > 1.8:
        circles.append(np.r_[mid, rng.uniform(0.1, 0.3)])
    robot = RobotSpec(xy=start, yaw=-math.pi / 2)
    return Scenario(name="random-restaurant", robot=robot, goals=goals, observers=observers,
                    circles=np.array(circles), segments=np.zeros((0, 4)))


def test_fifty_random_restaurant_scenes_arrive_without_collision(planner):
    rng = np.random.default_rng(2026)
    base = lj.load_scenario("restaurant-s1-target0")
    failures = []
    cfg = planner.config.replace(max_goals=3)  # up to three tables; the built-in scenes' config holds two goals
    for i in range(50):
        scn = _random_restaurant(rng, base)
        scn = dataclasses.replace(scn, planner={"max_segments": cfg.max_segments, "max_circles": cfg.max_circles,
                                                "max_goals": cfg.max_goals,
                                                "grid_shape": cfg.grid_shape})  # the baked grid's shape too
        assert scn.config == cfg  # same compiled planner for every scene
        run = simulate(scn, "legible", max_time=60.0)
        if not run.reached or run.collisions:
            failures.append((i, run.stop_reason, run.collisions, round(run.min_clearance, 3)))
    assert not failures, failures


def test_clearance_helper_matches_geometry():
    scn = lj.load_scenario("fig5-obstacle")
    cx, cy, r = scn.circles[0]
    assert abs(clearance_at(scn, np.array([cx + r + 1.0, cy]), 0.0) - (1.0 - scn.robot.radius)) < 1e-9


@pytest.mark.parametrize("name", ["restaurant-s1-target0", "restaurant-s2-target1"])
def test_closed_loop_on_synthetic_perception_reaches_the_target(planner, name, monkeypatch):
    """People, the observer and the map (walls, tables) all come from the synthetic camera + LIDAR. Perceived
    tracks are not the scenario's people, so the loop plans with the default 16 circle slots, not the
    scenario's fitted 4."""
    from legibot_jax.stack import loop as stack_loop

    scn = lj.load_scenario(name)
    asked = []
    shared = stack_loop.shared_planner
    monkeypatch.setattr(stack_loop, "shared_planner", lambda c: asked.append(c) or shared(c))
    bus = Bus()
    seen = {"map": 0, "observer": 0}
    bus.subscribe("/map", lambda m: seen.__setitem__("map", seen["map"] + 1))
    bus.subscribe("/observer", lambda m: seen.__setitem__("observer", seen["observer"] + 1))
    run = simulate(scn, "legible", perception="synthetic", bus=bus)
    assert run.reached and run.collisions == 0, (run.stop_reason, run.min_clearance)
    assert seen["map"] > 10 and seen["observer"] > 10
    assert sum(r["status"] == "stale_input" for r in run.replans) <= 3
    assert scn.config.max_circles == 4 and [c.max_circles for c in asked] == [16]


# ---- legibot demo: the main job, end to end ------------------------------------------------------------------

def test_demo_writes_its_table_runs_plot_and_gif(planner, tmp_path, capsys):
    """``legibot demo`` on one restaurant scene: both planners arrive without collision, every file is written
    whole (plots and GIFs by the drawing worker when a second core is free), and the summary's rows agree with
    the run files and with the observer's legibility of their trajectories."""
    import json

    from PIL import Image

    from legibot_jax import cli
    from legibot_jax.evaluation import evaluate_run

    name = "restaurant-s1-target0"
    out = tmp_path / "demo"
    assert cli.main(["demo", "--scenarios", name, "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [f"{name}.png", f"{name}-legible.gif", f"{name}-legible.json", f"{name}-baseline.json", "summary.json"])
    rows = json.loads((out / "summary.json").read_text())["rows"]
    assert [r["planner"] for r in rows] == ["legible", "baseline"]
    scn = lj.load_scenario(name)
    for row in rows:
        run = json.loads((out / f"{name}-{row['planner']}.json").read_text())
        assert row["arrived"] and row["collisions"] == 0 and run["planner"] == row["planner"]
        ev = evaluate_run(scn, np.asarray(run["trajectory"], float))
        # the run file's rows are rounded to 0.1 mm (and the run's yaw to 10⁻⁴ rad): L_soft moves by ~10⁻⁶ with that
        assert ev["L_soft"] == pytest.approx(row["L_soft"], abs=1e-4)
    assert rows[0]["L_soft"] > rows[1]["L_soft"]  # the legible run reads as going to its target sooner
    with Image.open(out / f"{name}-legible.gif") as im:
        assert im.n_frames > 10
    with Image.open(out / f"{name}.png") as im:
        assert im.size == (550, 700)  # figsize (5.5, 7) at 100 dpi
    assert "restaurant-s1-target0" in capsys.readouterr().out


def test_demo_refuses_a_folder_in_the_way_of_one_of_its_files_before_any_run(tmp_path, capsys):
    """Every file the demo would write is checked first: a folder where a plot goes is bad input (exit 2, the
    path named), and nothing is written."""
    from legibot_jax import cli

    name = "restaurant-s1-target0"
    out = tmp_path / "demo"
    (out / f"{name}.png").mkdir(parents=True)
    assert cli.main(["demo", "--scenarios", name, "--out", str(out), "--no-gif"]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and f"{name}.png" in err and "a regular file" in err
    assert [p.name for p in out.iterdir()] == [f"{name}.png"]


@pytest.mark.parametrize("spare", [1, 0], ids=["worker", "inline"])
def test_the_demos_drawing_worker_raises_a_failed_calls_error_whole(tmp_path, spare):
    """The demo's writer (a spawned worker process when a core is spare, else inline) raises the error of a
    failed call again with its fields (InputError pickles whole), and runs the calls in order."""
    from legibot_jax.errors import InputError
    from legibot_jax.outputs import write_json
    from legibot_jax.sim.commands import _Renderer

    (tmp_path / "adir.json").mkdir()
    done = []
    with pytest.raises(InputError) as e:
        with _Renderer(spare) as r:
            r.submit(write_json, tmp_path / "a.json", {"a": 1}, done=lambda: done.append("a"))
            r.submit(write_json, tmp_path / "adir.json", {"b": 2})
            r.wait()
    assert e.value.field == str(tmp_path / "adir.json") and "regular file" in e.value.expected
    assert (tmp_path / "a.json").read_text().strip().startswith("{") and done == ["a"]
