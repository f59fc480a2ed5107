"""Scenario loading and the CLI's handling of bad input: a message naming the field, exit 2, no output."""

from __future__ import annotations

import json
import textwrap

import numpy as np
import pytest

import legibot_jax as lj
from legibot_jax import cli

GOOD = """
name = "t"
[robot]
xy = [0.0, 0.0]
yaw_deg = 0.0
[[goals]]
name = "a"
xy = [4.0, 1.0]
target = true
[[goals]]
name = "b"
xy = [4.0, -1.0]
[[observers]]
name = "o"
xy = [5.0, 1.0]
heading_deg = 180.0
[obstacles]
circles = [[2.0, 0.0, 0.3]]
"""

BAD = {
    "missing_target": (GOOD.replace("target = true\n", ""), "goals.target"),
    "two_targets": (GOOD.replace('xy = [4.0, -1.0]', 'xy = [4.0, -1.0]\ntarget = true'), "goals.target"),
    "nan_coordinate": (GOOD.replace("xy = [4.0, 1.0]", "xy = [nan, 1.0]"), "goals[0].xy"),
    "inf_coordinate": (GOOD.replace("xy = [0.0, 0.0]", "xy = [inf, 0.0]"), "robot.xy"),
    "negative_radius": (GOOD.replace("[[2.0, 0.0, 0.3]]", "[[2.0, 0.0, -0.3]]"), "obstacles.circles[0]"),
    "fov_zero": (GOOD.replace("heading_deg = 180.0", "heading_deg = 180.0\nfov_deg = 0.0"), "observers[0].fov_deg"),
    "fov_too_big": (GOOD.replace("heading_deg = 180.0", "heading_deg = 180.0\nfov_deg = 400.0"), "observers[0].fov_deg"),
    "unknown_key": (GOOD.replace("yaw_deg = 0.0", "yaw_deg = 0.0\nwheels = 3"), "robot.wheels"),
    "wrong_type": (GOOD.replace("yaw_deg = 0.0", 'yaw_deg = "north"'), "robot.yaw_deg"),
    "no_goals": (GOOD.split("[[goals]]")[0] + "[obstacles]\n", "goals"),
    "over_capacity": (GOOD + "[planner]\nmax_goals = 1\n", "goals"),
    "toml_syntax": (GOOD.replace("[robot]", "[robot"), "TOML syntax"),
    "speed_over_pepper": (GOOD.replace("yaw_deg = 0.0", "yaw_deg = 0.0\nmax_speed = 0.9"), "robot.max_speed"),
    "bad_planner_key": (GOOD + "[planner]\nlambda_typo = 1.0\n", "planner.lambda_typo"),
    "bad_planner_value": (GOOD + "[planner]\nhorizon = 0\n", "planner.horizon"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_scenario_is_rejected_with_the_field_named(tmp_path, capsys, case):
    text, field = BAD[case]
    path = tmp_path / f"{case}.toml"
    path.write_text(textwrap.dedent(text))
    out = tmp_path / "plan.json"
    plot = tmp_path / "plan.png"
    code = cli.main(["plan", str(path), "--out", str(out), "--plot", str(plot)])
    err = capsys.readouterr().err
    assert code == 2
    assert field in err, err
    assert str(path) in err or case == "over_capacity"
    assert not out.exists() and not plot.exists()
    assert list(tmp_path.iterdir()) == [path]  # no partial or temporary files left behind


def test_missing_file_is_rejected(tmp_path, capsys):
    out = tmp_path / "plan.json"
    assert cli.main(["plan", str(tmp_path / "nope.toml"), "--out", str(out)]) == 2
    assert "nope.toml" in capsys.readouterr().err and not out.exists()


def test_bad_cli_argument_exits_2(tmp_path):
    with pytest.raises(SystemExit) as e:
        cli.main(["plan", "restaurant-s1-target0", "--lambda-sim", "nan", "--out", str(tmp_path / "p.json")])
    assert e.value.code == 2
    assert not (tmp_path / "p.json").exists()


def test_every_builtin_scenario_loads():
    names = lj.builtin_scenarios()
    for must in ("restaurant-s1-target0", "restaurant-s1-target1", "restaurant-s2-target0", "restaurant-s2-target1",
                 "toy-two-goals", "fig1-two-goals", "fig5-obstacle", "fig6-head-110", "fig6-head-90", "fig6-head-70",
                 "crossing-pedestrian", "head-turn"):
        assert must in names
    for name in names:
        scn = lj.load_scenario(name)
        assert sum(g.target for g in scn.goals) == 1
        assert scn.scene.goals.shape == (scn.config.max_goals, 2)


def test_a_scenarios_goal_capacity_is_its_goal_count_unless_its_planner_table_sets_it():
    import dataclasses

    scn = lj.load_scenario("toy-two-goals")
    assert scn.config.max_goals == len(scn.goals) == 2 and scn.scene.goal_mask.tolist() == [True, True]
    wide = dataclasses.replace(scn, planner={**scn.planner, "max_goals": 5})
    assert wide.config.max_goals == 5 and int(np.sum(np.asarray(wide.scene.goal_mask))) == 2
    assert scn.weights is scn.weights  # built once per scenario object
    assert float(wide.weights.lambda_sim) == float(scn.weights.lambda_sim)


def test_restaurant_matches_the_shared_scenario_file():
    scn = lj.load_scenario("restaurant-s1-target0")
    assert len(scn.segments) == 25 and len(scn.circles) == 5
    np.testing.assert_allclose(scn.goals[0].xy, [0.7, -5.2])
    assert scn.observers[0].fov == pytest.approx(np.radians(120.0))


def test_head_schedule_is_interpolated():
    scn = lj.load_scenario("head-turn")
    o = scn.observers[0]
    assert o.heading_at(0.0) == pytest.approx(np.radians(110))
    assert o.heading_at(8.5) == pytest.approx(np.radians(80), abs=0.02)
    assert o.heading_at(99.0) == pytest.approx(np.radians(70))


def test_plan_command_writes_the_documented_schema(tmp_path, capsys):
    out, plot = tmp_path / "plan.json", tmp_path / "plan.png"
    assert cli.main(["plan", "fig1-two-goals", "--out", str(out), "--plot", str(plot), "--lambda-sim", "20"]) == 0
    data = json.loads(out.read_text())
    for key in ("scenario", "dt", "weights", "goals", "observers", "plans", "expected_paths", "timing"):
        assert key in data
    assert data["weights"]["lambda_sim"] == 20.0
    leg = data["plans"]["legible"]
    assert len(leg["path"]) == 21 and leg["path"][0] == [0.0, 0.0]
    assert leg["status"] in ("converged", "max_iterations")
    assert set(data["expected_paths"]) == {"left", "right"}
    assert [g["target"] for g in data["goals"]] == [True, False]
    assert "sim" in leg["costs"] and "total" in data["plans"]["baseline"]["costs"]
    assert plot.stat().st_size > 10_000


def test_scenarios_command_lists_builtins(capsys):
    assert cli.main(["scenarios"]) == 0
    out = capsys.readouterr().out
    assert "restaurant-s2-target1" in out and "fig6-head-110" in out


def test_simulate_command_writes_run_json_and_bag_without_obstacles(tmp_path):
    """fig1-two-goals has no obstacles: the clearance is null, not inf, and the recording is kept."""
    out, bag = tmp_path / "run.json", tmp_path / "run.mcap"
    assert cli.main(["simulate", "fig1-two-goals", "--out", str(out), "--record", str(bag)]) == 0
    run = json.loads(out.read_text())
    assert run["reached"] and run["min_clearance"] is None
    assert bag.stat().st_size > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.json", "run.mcap"]  # nothing left behind
