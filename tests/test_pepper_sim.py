"""The simulated Pepper's ALMotion locomotion semantics, called over real qi messaging on loopback.

What NAOqi documents (and the README lists): ``moveTo(x, y, theta)`` goes to a pose relative to
FRAME_ROBOT, is a blocking call (``_async=True``, NAOqi's ``post``, returns at once) and returns True
when it terminated successfully, False when it was interrupted; ``move`` takes a velocity in m/s and
rad/s and ``moveToward`` one normalised to [-1, 1], both non-blocking; ``stopMove`` stops the move
task; ``moveIsActive`` tells whether it runs.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from legibot_jax.robot.pepper_sim import MOVE_TO_TOLERANCE, PepperSim

FAST = [["MaxAccXY", 0.55], ["MaxAccTheta", 3.0]]  # short moves for short tests


@pytest.fixture
def robot():
    """``(sim, ALMotion proxy)``: a simulated Pepper at (1, -1) facing 90°, and a client of it."""
    import qi

    with PepperSim("tcp://127.0.0.1:0", xy=(1.0, -1.0), yaw=math.pi / 2) as sim:
        session = qi.Session()
        session.connect(sim.url)
        try:
            yield sim, session.service("ALMotion")
        finally:
            session.close()


def wait_for(pred, timeout: float) -> bool:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end and not pred():
        time.sleep(0.01)
    return pred()


def test_move_to_is_blocking_relative_to_the_robot_frame_and_returns_true(robot):
    sim, motion = robot
    assert motion.moveTo(0.15, 0.05, 0.3, FAST) is True  # returns only once the robot is there
    st = sim.state()
    # FRAME_ROBOT at the call: x forward (+y in the odometry frame, the robot faces 90°), y to the left (-x)
    np.testing.assert_allclose(st["xy"], [1.0 - 0.05, -1.0 + 0.15], atol=2 * MOVE_TO_TOLERANCE[0])
    assert st["yaw"] == pytest.approx(math.pi / 2 + 0.3, abs=2 * MOVE_TO_TOLERANCE[1])
    assert st["velocity"] == (0.0, 0.0, 0.0) and st["mode"] == "idle" and not motion.moveIsActive()


def test_a_new_move_to_replaces_the_one_in_progress(robot):
    sim, motion = robot
    first = motion.moveTo(1.0, 0.0, 0.0, FAST, _async=True)  # post: returns at once
    assert not first.isFinished()
    assert wait_for(lambda: math.hypot(*sim.state()["velocity"][:2]) > 0.2, 3.0)
    assert motion.moveIsActive() and sim.state()["mode"] == "move_to"
    at_second = sim.state()
    second = motion.moveTo(0.0, 0.1, 0.0, FAST, _async=True)  # relative to the pose at this call
    assert first.value(2000) is False  # the first one was interrupted
    # what the simulator took for "the pose at this call" + (0, 0.1), once it has taken the second call
    assert wait_for(lambda: sim.state()["goal"] not in (None, at_second["goal"]), 2.0)
    goal = sim.state()["goal"]
    assert second.value(10000) is True
    st = sim.state()
    c, s = math.cos(at_second["yaw"]), math.sin(at_second["yaw"])
    # the robot moves (≤ 0.55 m/s) between the state read and the call's arrival: a few cm at most
    np.testing.assert_allclose(goal[:2], at_second["xy"] + [-s * 0.1, c * 0.1], atol=0.03)
    np.testing.assert_allclose(st["xy"], goal[:2], atol=2 * MOVE_TO_TOLERANCE[0])  # and it ends there
    assert st["xy"][1] - (-1.0) < 0.6  # nowhere near the first goal, 1 m ahead


def test_move_and_stop_move_interrupt_a_move_to(robot):
    sim, motion = robot
    fut = motion.moveTo(1.0, 0.0, 0.0, _async=True)
    assert wait_for(lambda: math.hypot(*sim.state()["velocity"][:2]) > 0.05, 3.0)
    motion.move(0.0, 0.0, 0.4)  # a velocity command takes over
    assert fut.value(2000) is False
    assert wait_for(lambda: sim.state()["velocity"] == pytest.approx((0.0, 0.0, 0.4)), 3.0)
    assert sim.state()["mode"] == "velocity" and sim.state()["goal"] is None
    fut = motion.moveTo(0.0, 0.0, -1.0, _async=True)
    assert wait_for(lambda: sim.state()["velocity"][2] < 0.0, 3.0)
    motion.stopMove()
    assert fut.value(2000) is False
    assert wait_for(lambda: not motion.moveIsActive(), 3.0)
    assert sim.state()["velocity"] == (0.0, 0.0, 0.0) and sim.state()["mode"] == "idle"


def test_move_and_move_toward_keep_their_velocity_until_replaced(robot):
    sim, motion = robot
    motion.moveToward(0.5, 0.0, -1.0, FAST)  # fractions of MaxVelXY 0.35 and MaxVelTheta 1.0
    assert wait_for(lambda: sim.state()["velocity"] == pytest.approx((0.175, 0.0, -1.0)), 3.0)
    time.sleep(0.2)
    assert sim.state()["velocity"] == pytest.approx((0.175, 0.0, -1.0)) and motion.moveIsActive()
    with pytest.raises(RuntimeError, match="in \\[-1, 1\\]"):
        motion.moveToward(1.5, 0.0, 0.0)
    motion.move(0.0, 0.5, 0.0, [["MaxVelXY", 0.2]] + FAST)  # m/s, capped by the move config
    assert wait_for(lambda: sim.state()["velocity"] == pytest.approx((0.0, 0.2, 0.0)), 3.0)
    motion.move(0.0, 0.0, 0.0, FAST)
    assert wait_for(lambda: sim.state()["mode"] == "idle", 3.0)


def test_move_to_caps_its_speed_by_the_move_config_and_refuses_bad_input(robot):
    sim, motion = robot
    fut = motion.moveTo(0.12, 0.0, 0.0, [["MaxVelXY", 0.1], ["MaxAccXY", 0.55]], _async=True)
    top = 0.0
    while not fut.isFinished():
        top = max(top, math.hypot(*sim.state()["velocity"][:2]))
        time.sleep(0.01)
    assert fut.value() is True and top == pytest.approx(0.1, abs=1e-6)
    with pytest.raises(RuntimeError, match="theta"):
        motion.moveTo(0.0, 0.0, 4.0)
    with pytest.raises(RuntimeError, match="finite"):
        motion.moveTo(float("nan"), 0.0, 0.0)
    with pytest.raises(RuntimeError, match="MaxAccXY"):
        motion.moveTo(0.1, 0.0, 0.0, [["MaxAccXY", 2.0]])


def test_move_to_is_refused_while_asleep_and_interrupted_by_rest(robot):
    sim, motion = robot
    fut = motion.moveTo(1.0, 0.0, 0.0, _async=True)
    assert wait_for(lambda: math.hypot(*sim.state()["velocity"][:2]) > 0.05, 3.0)
    motion.rest()
    assert fut.value(2000) is False
    xy = sim.state()["xy"].copy()
    assert motion.moveTo(0.2, 0.0, 0.0) is False  # asleep: not executed
    time.sleep(0.2)
    assert np.linalg.norm(sim.state()["xy"] - xy) < 0.05 and sim.state()["mode"] == "idle"
