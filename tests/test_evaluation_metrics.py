"""Navigation and social metrics."""

import math

import numpy as np
import pytest

from legibot_jax.evaluation import heading_reversals, navigation_metrics, obstacle_clearance, people_gaps
from legibot_jax.evaluation.metrics import jerk_series
from legibot_jax.evaluation.handmade import polyline_trajectory
from legibot_jax.scenario import parse_scenario


def scene(**extra):
    d = {"name": "metrics", "robot": {"xy": [0.0, 0.0], "radius": 0.3, "arrive_distance": 1.0},
         "goals": [{"name": "G0", "xy": [10.0, 0.0], "target": True}, {"name": "G1", "xy": [10.0, 5.0]}],
         "observers": [{"name": "O", "xy": [12.0, 0.0], "heading_deg": 180.0, "fov_deg": 120.0, "target": True}]}
    d.update(extra)
    return parse_scenario(d)


def test_straight_run():
    m = navigation_metrics(scene(), polyline_trajectory([[0, 0], [9.5, 0]], speed=0.5, dt=0.05))
    assert m["reached"] and m["success"] and not m["collision"]
    assert m["path_length"] == pytest.approx(9.5)
    assert m["path_ratio"] == pytest.approx(1.0)
    assert m["path_irregularity"] == pytest.approx(0.0, abs=1e-12)
    assert m["heading_reversals"] == 0
    assert m["jerk"] == pytest.approx(0.0, abs=1e-6)
    assert m["duration"] == pytest.approx(19.0)
    assert m["time_to_goal"] == pytest.approx(18.0)            # 9 m at 0.5 m/s: 1 m from G0
    assert m["min_clearance"] is None                           # no obstacles
    assert m["target_visibility_pct"] == pytest.approx(100.0)
    # the observer at (12, 0): nearest body gap at x = 9.5 is 2.5 - 0.3 - 0.3
    assert m["min_person_distance"] == pytest.approx(1.9)
    assert m["intrusion_personal_pct"] == 0.0


def test_not_reached_is_no_success():
    m = navigation_metrics(scene(), polyline_trajectory([[0, 0], [5.0, 0]]))
    assert not m["reached"] and not m["success"] and m["time_to_goal"] is None


def test_path_ratio_and_irregularity_of_a_right_angle():
    m = navigation_metrics(scene(), polyline_trajectory([[0, 0], [3.0, 0], [3.0, 4.0]]))
    # the samples (every 2.25 cm) cut the corner by a hair
    assert m["path_ratio"] == pytest.approx(7.0 / 5.0, rel=1e-3)
    assert m["path_irregularity"] == pytest.approx((math.pi / 2) / 7.0, rel=1e-3)   # 90° over 7 m


def test_heading_reversals_counts_zigzags():
    zig = [[0, 0], [1, 1], [2, 0], [3, 1], [4, 0]]          # 4 legs: turns right, left, right
    assert heading_reversals(polyline_trajectory(zig)) == 2
    assert heading_reversals(polyline_trajectory(zig + [[5, 1], [6, 0]])) == 4
    assert heading_reversals(polyline_trajectory([[0, 0], [2, 1], [4, 1], [6, 0]])) == 0   # one arc (right turns)
    assert heading_reversals(polyline_trajectory([[0, 0], [2, 0], [3, 1], [4, 1]])) == 1   # an S-bend
    # jitter of ±2° around a straight line stays below the 10° threshold
    x = np.linspace(0, 5, 101)
    y = 0.002 * np.sin(np.arange(101) * np.pi / 2)
    jitter = np.c_[x / 0.5, x, y, np.zeros(101)]
    assert heading_reversals(jitter) == 0
    assert heading_reversals(jitter, threshold=math.radians(0.1)) > 10


def test_clearance_to_circles_and_segments():
    scn = scene(obstacles={"circles": [[5.0, 1.5, 0.5]], "segments": [[0.0, -2.0, 10.0, -2.0]]})
    traj = polyline_trajectory([[0, 0], [9.0, 0]])
    c = obstacle_clearance(scn, traj)
    assert c.min() == pytest.approx(1.5 - 0.5 - 0.3, abs=1e-4)       # the circle is nearer than the wall
    m = navigation_metrics(scn, traj)
    assert m["min_clearance"] == pytest.approx(0.7, abs=1e-4) and not m["collision"]
    hit = scene(obstacles={"circles": [[5.0, 0.5, 0.5]]})
    m = navigation_metrics(hit, traj)
    assert m["min_clearance"] == pytest.approx(-0.3, abs=1e-4) and m["collision"] and not m["success"]
    wall = scene(obstacles={"segments": [[3.0, -1.0, 3.0, 1.0]]})
    assert navigation_metrics(wall, traj)["min_clearance"] == pytest.approx(-0.3, abs=0.012)  # 2.25 cm samples


def test_personal_space_intrusions():
    # A seated observer at (5, 1.4): gap = dist - 0.3 - 0.3; personal space when the gap < 1.2 m.
    scn = scene(observers=[{"name": "O", "xy": [5.0, 1.4], "heading_deg": -90.0, "fov_deg": 120.0, "target": True}])
    traj = polyline_trajectory([[0, 0], [10.0, 0]], speed=0.5, dt=0.05)
    gaps = people_gaps(scn, traj)
    assert gaps.shape == (len(traj), 1)
    m = navigation_metrics(scn, traj)
    assert m["min_person_distance"] == pytest.approx(1.4 - 0.6)
    # gap < 1.2 m ⇔ |x - 5| < sqrt(1.8² - 1.4²)
    half = math.sqrt(1.8**2 - 1.4**2)
    expected = 100.0 * np.mean(np.abs(traj[:, 1] - 5.0) < half)
    assert m["intrusion_personal_pct"] == pytest.approx(expected)
    assert 10.0 < m["intrusion_personal_pct"] < 30.0
    assert m["intrusion_intimate_pct"] == 0.0


def test_moving_person_collision_and_intimate_space():
    people = [{"name": "walker", "radius": 0.3, "waypoints": [[0.0, 5.0, 3.0], [10.0, 5.0, -3.0]]}]
    traj = polyline_trajectory([[0, 0], [10.0, 0]], speed=1.0, dt=0.05)   # both at (5, 0) at t = 5 s
    m = navigation_metrics(scene(people=people), traj)
    assert m["collision"] and m["min_person_distance"] < 0
    assert m["intrusion_intimate_pct"] > 0


def test_target_visibility():
    # O* at (5, 2) looks along +x with a 90° FOV: the robot is visible once x > 5 + 2 (45° cone).
    scn = scene(observers=[{"name": "O", "xy": [5.0, 2.0], "heading_deg": 0.0, "fov_deg": 90.0, "target": True}])
    traj = polyline_trajectory([[0, 0], [10.0, 0]], speed=0.5, dt=0.05)
    expected = 100.0 * np.mean(traj[:, 1] >= 7.0 - 1e-9)
    assert navigation_metrics(scn, traj)["target_visibility_pct"] == pytest.approx(expected, abs=0.6)
    assert 25.0 < expected < 35.0


def test_jerk_of_a_cubic():
    t = np.linspace(0, 2, 201)
    x = 0.5 * t**3                                               # jerk = 3 m/s³
    traj = np.c_[t, x, np.zeros_like(t), np.zeros_like(t)]
    j = jerk_series(traj)
    assert np.median(j) == pytest.approx(3.0, rel=1e-6)


def test_min_clearance_is_the_loops_clearance_walkers_included():
    # issue 13: the evaluator's min_clearance is the run's (legibot_jax.obstacles.clearance): the
    # static map and the walking people at each sample's time; seated observers are min_person_distance.
    from legibot_jax.stack.loop import clearance_at

    people = [{"name": "walker", "radius": 0.3, "waypoints": [[0.0, 5.0, 3.0], [10.0, 5.0, -3.0]]}]
    scn = scene(people=people, obstacles={"circles": [[2.0, 2.0, 0.5]]})
    traj = polyline_trajectory([[0, 0], [10.0, 0]], speed=1.0, dt=0.05)   # meets the walker at (5, 0), t = 5 s
    c = obstacle_clearance(scn, traj)
    loop = np.array([clearance_at(scn, row[1:3], row[0]) for row in traj])
    np.testing.assert_allclose(c, loop, atol=1e-12)
    m = navigation_metrics(scn, traj)
    assert m["min_clearance"] == pytest.approx(loop.min()) and m["min_clearance"] < -0.5
    assert m["collision"] and m["min_person_distance"] == pytest.approx(m["min_clearance"], abs=1e-9)


def test_path_distance_is_the_distance_to_the_nearest_segment():
    from legibot_jax.evaluation.metrics import path_distance

    poly = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    pts = np.array([[1.0, 0.0], [1.0, -0.5], [3.0, 1.0], [-1.0, 0.0], [2.5, 2.5], [2.0, 0.0]])
    np.testing.assert_allclose(path_distance(pts, poly), [0.0, 0.5, 1.0, 1.0, np.hypot(0.5, 0.5), 0.0], atol=1e-12)
    # a repeated vertex (a held sample) is a zero-length segment, not a division by zero
    held = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0]])
    np.testing.assert_allclose(path_distance(np.array([[0.0, 1.0], [0.5, 0.2]]), held), [1.0, 0.2], atol=1e-12)
