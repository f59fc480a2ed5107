"""Issue #12: the safety filter slides along an obstacle instead of deadlocking at its margin.

The geometry of the deadlock: a plan that passes a clutter disc 2 cm closer than the filter's 5 cm
margin (the planner's soft obstacle cost allows it). With only scaled copies of the request, every
candidate that moves the robot along the plan brings it closer than the margin, so the filter sends
zero, and the plan (replanned from where the robot stands) keeps pointing the same way: the robot
stands still for good. The sliding candidates remove the velocity component into the disc.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from legibot_jax.control.limits import RobotLimits
from legibot_jax.control.safety import (SAFETY_MARGIN, Obstacles, clearance_normal, disc_clearance,
                                        safe_command)
from legibot_jax.robot.sim_base import SimulatedBase
from legibot_jax.stack.messages import CmdVel

LIMITS = RobotLimits(max_speed=0.5, max_accel=0.5)
DT = 0.05
RADIUS = 0.3
#: a clutter disc whose margin the straight line y = 0.72 crosses (centre distance 0.72 < 0.4 + 0.3 + 0.05)
DISC = Obstacles(np.array([[2.0, 0.0, 0.4]]), np.zeros((1, 2)), np.zeros((0, 4)))
WALL = Obstacles(np.zeros((0, 3)), np.zeros((0, 2)), np.array([[-5.0, 1.0, 10.0, 1.0]]))


def _follow_line(obstacles, y_line, slide, steps=300, xy=(0.0, 0.72), speed=0.4, x_goal=4.0):
    """A base that follows the line y = ``y_line`` toward x = ``x_goal`` through the filter (a plan that ignores
    the obstacle, re-aimed from where the robot stands at every step, as a replan does); returns the positions
    and clearances at every step."""
    base = SimulatedBase(np.array(xy, float), 0.0, LIMITS, DT)
    xs, clear = [], []
    for _ in range(steps):
        to = np.array([x_goal - base.xy[0], 1.2 * (y_line - base.xy[1])])
        v = speed * to / max(np.linalg.norm(to), 1e-9) if x_goal - base.xy[0] > 0.05 else np.zeros(2)
        c, s = np.cos(base.yaw), np.sin(base.yaw)
        req = (c * v[0] + s * v[1], -s * v[0] + c * v[1], 0.0)
        cmd, _, _ = safe_command(base.xy, base.yaw, req, base.cmd, obstacles, RADIUS, LIMITS, DT, slide=slide)
        base.send(CmdVel(0.0, *map(float, cmd)))
        base.advance(DT)
        xs.append(base.xy.copy())
        clear.append(float(disc_clearance(base.xy, np.zeros(()), obstacles, RADIUS)))
    return np.array(xs), np.array(clear)


def test_scale_only_filter_deadlocks_at_the_margin_and_sliding_passes_the_disc():
    stuck, clear_stuck = _follow_line(DISC, 0.72, slide=False)
    assert clear_stuck.min() >= 0.0
    assert stuck[-1, 0] < 2.0  # stopped in front of the disc, never passed it
    assert np.hypot(*(stuck[-1] - stuck[-50])) < 1e-6  # and stood still for the last 2.5 s
    moved, clear = _follow_line(DISC, 0.72, slide=True)
    assert clear.min() >= 0.0  # never touches it
    assert clear.min() >= SAFETY_MARGIN - 0.01  # and keeps (about) the margin while sliding
    assert moved[-1, 0] > 3.9  # passed the disc and reached the end of the line


def test_sliding_along_a_wall_keeps_the_margin_and_progress():
    """A request at 30° into a wall: the robot slides along it instead of stopping."""
    xy = np.array([0.0, 1.0 - RADIUS - 0.06])
    moved, clear = _follow_line(WALL, 1.5, slide=True, xy=xy, steps=160)
    assert clear.min() >= 0.0 and clear.min() >= SAFETY_MARGIN - 0.01
    assert moved[-1, 0] > 2.0  # went along the wall
    stuck, clear_stuck = _follow_line(WALL, 1.5, slide=False, xy=xy, steps=160)
    assert clear_stuck.min() >= 0.0 and stuck[-1, 0] < 1.0


def test_a_request_straight_into_an_obstacle_still_stops():
    """Nothing to slide along when the request points at the disc's centre: the filter stops as before."""
    xy = (2.0 - 0.4 - RADIUS - 0.04, 0.0)  # 4 cm from the disc, inside the margin
    cmd, scale, _ = safe_command(xy, 0.0, (0.3, 0.0, 0.0), (0.0, 0.0, 0.0), DISC, RADIUS, LIMITS, DT)
    assert cmd[0] == 0.0 and abs(cmd[1]) < 1e-9 and 0.0 <= scale < 1.0


def test_an_unobstructed_request_passes_unchanged():
    cmd, scale, _ = safe_command((0.0, 0.0), 0.3, (0.2, 0.05, 0.1), (0.2, 0.05, 0.1), DISC, RADIUS, LIMITS, DT)
    np.testing.assert_allclose(cmd, (0.2, 0.05, 0.1), atol=1e-12)
    assert scale == 1.0


def test_clearance_normal_points_away_from_the_nearest_obstacle():
    n = clearance_normal(np.array([2.0, 1.0]), DISC, RADIUS)
    np.testing.assert_allclose(n, (0.0, 1.0), atol=1e-6)
    n = clearance_normal(np.array([3.0, 0.2]), WALL, RADIUS)
    np.testing.assert_allclose(n, (0.0, -1.0), atol=1e-6)
    empty = Obstacles(np.zeros((0, 3)), np.zeros((0, 2)), np.zeros((0, 4)))
    assert np.all(clearance_normal(np.array([0.0, 0.0]), empty, RADIUS) == 0.0)  # no obstacle: no normal, no NaN


@pytest.mark.parametrize("obstacles", [DISC, WALL], ids=["disc", "wall"])
def test_sliding_choice_is_the_same_in_numpy_and_jax(obstacles):
    """At the margin, with a request into the obstacle, numpy and jax.numpy both slide (scale > 1) the same way."""
    law = jax.jit(lambda xy, yaw, cmd, prev: safe_command(xy, yaw, cmd, prev, obstacles, RADIUS, LIMITS, DT, xp=jnp))
    rng = np.random.default_rng(12)
    slid = 0
    for _ in range(20):
        if obstacles is DISC:
            a = rng.uniform(0.3, 1.2)
            xy = np.array([2.0, 0.0]) + (0.4 + RADIUS + rng.uniform(0.03, 0.06)) * np.array([-np.cos(a), np.sin(a)])
        else:
            xy = np.array([rng.uniform(-1, 1), 1.0 - RADIUS - rng.uniform(0.03, 0.06)])
        yaw = rng.uniform(-3, 3)
        world = np.array([0.3, 0.3 if obstacles is WALL else -0.1])
        c, s = np.cos(yaw), np.sin(yaw)
        cmd = np.array([c * world[0] + s * world[1], -s * world[0] + c * world[1], 0.0])
        prev = np.zeros(3)  # stopped at the margin: the deadlock state
        want, scale, _ = safe_command(xy, yaw, cmd, prev, obstacles, RADIUS, LIMITS, DT)
        got, g_scale, _ = law(*(jnp.asarray(v, jnp.float32) for v in (xy, yaw, cmd, prev)))
        np.testing.assert_allclose(np.asarray(got), want, atol=1e-5)
        assert float(g_scale) == pytest.approx(scale, abs=1e-6)
        assert np.all(np.isfinite(np.asarray(got)))
        slid += scale > 1.0
    assert slid >= 5
