"""The pepper-sim / run / replay subcommands, end to end on loopback."""

from __future__ import annotations

import argparse
import math
import os
import socket
import subprocess
import sys

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from legibot_jax import aot
from legibot_jax.errors import InputError
from legibot_jax.robot import commands
from legibot_jax.robot.pepper_sim import PepperSim
from legibot_jax.ros2 import commands as ros2_commands


def parse(argv):
    parser = argparse.ArgumentParser(prog="legibot")
    sub = parser.add_subparsers(dest="command", required=True)
    commands.register(sub)
    ros2_commands.register(sub)  # replay
    return parser.parse_args(argv)


def closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_pepper_sim_serves_and_exits(capsys):
    args = parse(["pepper-sim", "--listen", "tcp://127.0.0.1:0", "--pose", "1", "2", "90", "--duration", "0.3"])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "pepper-sim listening on tcp://127.0.0.1:" in out
    with pytest.raises(InputError, match="--listen"):
        args = parse(["pepper-sim", "--listen", "tcps://127.0.0.1:0"])
        args.func(args)


def test_run_drives_the_simulated_pepper_and_records_a_bag(tmp_path, capsys, request):
    bag = tmp_path / "run.mcap"
    # as `legibot run` plans (its compilation cache on): through the exported program, here in a fresh folder
    # (a warm start once compiled its program a second time there, inside the loop: no plan was in time)
    aot.enable(tmp_path / "aot")
    request.addfinalizer(aot.disable)  # back to the test session's setting (conftest.pytest_configure)
    # the robot's odometry frame is not the map: it woke up somewhere else
    with PepperSim("tcp://127.0.0.1:0", xy=(1.0, -1.0), yaw=0.5) as sim:
        args = parse(["run", "toy-two-goals", "--robot", sim.url, "--planner", "baseline", "--max-time", "8",
                      "--record", str(bag)])
        rc = args.func(args)
        st = sim.state()
        move_tos = [args for _, name, args in sim.calls() if name == "moveTo"]
        moves = sim.moves()
    out = capsys.readouterr().out
    # 8 s is not enough to reach G1 (≥ 6 m at ≤ 0.35 m/s: ≤ 2.8 m); the run's summary line is in the messages
    assert rc == 1 and "timeout" in out and str(bag) in out, out
    assert st["target"] == (0.0, 0.0, 0.0)  # stopped at the end
    # the default command mode: self-limiting moveTos, capped at the speed limit; move() only to stop
    assert move_tos and all(dict(a[3])["MaxVelXY"] <= 0.35 + 1e-9 for a in move_tos), out
    assert all((x, y, w) == (0.0, 0.0, 0.0) for _, (x, y, w) in moves)
    # map → odom: the scenario start (0, 0, 0) is where the robot woke up, (1, -1, 0.5) in its odometry
    c, s = math.cos(-0.5), math.sin(-0.5)
    rot = np.array([[c, -s], [s, c]])
    t_map_odom = -rot @ np.array([1.0, -1.0])
    d_map = rot @ (st["xy"] - np.array([1.0, -1.0]))  # the displacement seen in the map
    assert np.linalg.norm(d_map) > 0.2 and d_map[1] > 0.1  # it moved, toward the goals (both at y ≥ 6)

    with AnyReader([bag]) as reader:
        topics = {c.topic for c in reader.connections}
        odoms, tfs = [], []
        for conn, _, raw in reader.messages():
            if conn.topic == "/odom":
                odoms.append(reader.deserialize(raw, conn.msgtype))
            elif conn.topic == "/tf":
                tfs.append(reader.deserialize(raw, conn.msgtype))
    assert {"/odom", "/tf", "/cmd_vel", "/plan", "/expected_paths", "/observer"} <= topics
    # the bag ends once the stopped robot has braked to rest, where the robot is now
    last = odoms[-1].pose.pose.position  # /odom is in Pepper's odometry frame
    assert (last.x, last.y) == pytest.approx((st["xy"][0], st["xy"][1]), abs=0.01)
    twist = odoms[-1].twist.twist
    assert math.hypot(twist.linear.x, twist.linear.y) < 1e-3 and abs(twist.angular.z) < 1e-3
    assert st["velocity"] == pytest.approx((0.0, 0.0, 0.0), abs=1e-3)
    m2o = next(t.transform for tf in tfs for t in tf.transforms if t.child_frame_id == "odom")
    assert (m2o.translation.x, m2o.translation.y) == pytest.approx(tuple(t_map_odom), abs=1e-3)
    assert 2 * math.atan2(m2o.rotation.z, m2o.rotation.w) == pytest.approx(-0.5, abs=1e-3)


def test_run_checks_the_robot_url_before_compiling(tmp_path, monkeypatch):
    from legibot_jax.stack import loop

    built = []
    monkeypatch.setattr(loop, "shared_planner", lambda config: built.append(config))  # would compile
    url = f"tcp://127.0.0.1:{closed_port()}"
    args = parse(["run", "toy-two-goals", "--robot", url, "--record", str(tmp_path / "x.mcap")])
    with pytest.raises(InputError) as e:
        args.func(args)
    assert e.value.field == "--robot" and f"Pepper at {url}: cannot connect" in str(e.value)
    assert "refused" in str(e.value)
    assert built == []  # the error came before the planner was built
    assert list(tmp_path.iterdir()) == []  # no partial bag


@pytest.mark.parametrize("case", ["closed_port", "password_in_url"])
def test_run_refuses_a_bad_robot_url_in_a_subprocess(tmp_path, case):
    url = {"closed_port": f"tcp://127.0.0.1:{closed_port()}",
           "password_in_url": "tcps://nao:Zq1@Yp2:Xw3/Vu4@127.0.0.1:9503"}[case]
    bag = tmp_path / "x.mcap"
    proc = subprocess.run([sys.executable, "-m", "legibot_jax.cli", "run", "toy-two-goals", "--robot", url,
                           "--record", str(bag)], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "LEGIBOT_JAX_CACHE": "off"})
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith("error: --robot: expected ") and "Traceback" not in proc.stderr
    if case == "closed_port":
        assert f"a reachable NAOqi robot (Pepper at {url}: cannot connect" in proc.stderr
    else:
        assert "user:password" in proc.stderr and "***@127.0.0.1:9503" in proc.stderr
        assert not [p for p in ("Zq1", "Yp2", "Xw3", "Vu4") if p in proc.stderr + proc.stdout]
    assert list(tmp_path.iterdir()) == []  # no bag
    assert [line for line in proc.stdout.splitlines() if not line.startswith(("[I]", "[W]"))] == []  # qi's log only


@pytest.mark.parametrize("loads_qi", [True, False])
def test_a_process_that_loaded_qi_exits_without_finalising_the_interpreter(tmp_path, loads_qi):
    """Stop 44's CI: ``run --robot`` printed its error, then the process died of SIGABRT (-6), not status 2.

    libqi's threads can ask for the GIL while CPython finalises; the forced unwind that ends them is
    swallowed by libqi and the C++ runtime aborts. The race is rare, so this checks the mechanism that
    removes it: once ``qi`` is loaded, :func:`legibot_jax.cli.entry` leaves before finalisation (an
    ``atexit`` hook never runs); a command that never loads ``qi`` finalises as usual.
    """
    argv = (["run", "toy-two-goals", "--robot", f"tcp://127.0.0.1:{closed_port()}"] if loads_qi
            else ["plan", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "plan.json")])
    code = ("import atexit, sys\n"
            "atexit.register(lambda: print('finalised', file=sys.stderr))\n"
            "from legibot_jax.cli import entry\n"
            f"entry({argv!r})\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "LEGIBOT_JAX_CACHE": "off"})
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith("error: ") and "Traceback" not in proc.stderr
    assert ("finalised" in proc.stderr) is not loads_qi, proc.stderr


def test_run_reports_bad_input(tmp_path):
    url = f"tcp://127.0.0.1:{closed_port()}"
    for argv, field in ((["run", "toy-two-goals", "--robot", "http://x"], "--robot"),
                        (["run", "toy-two-goals", "--robot", "tcps://nao:p@ss/w:rd@10.0.0.2"], "--robot"),
                        (["run", "no-such-scenario", "--robot", url], "scenario"),
                        (["run", "toy-two-goals", "--robot", url, "--max-speed", "0.9"], "max_speed"),
                        (["run", "toy-two-goals", "--robot", url, "--max-time", "-1"], "--max-time"),
                        (["replay", str(tmp_path / "missing.mcap")], "bag")):
        args = parse(argv)
        with pytest.raises(InputError) as e:
            args.func(args)
        assert field in str(e.value) and "ss/w" not in str(e.value)
    assert parse(["run", "x", "--robot", url]).command_mode == "move-to"  # the safe mode is the default
    assert parse(["run", "x", "--robot", url, "--command-mode", "velocity"]).command_mode == "velocity"
    with pytest.raises(SystemExit):
        parse(["run", "x", "--robot", url, "--command-mode", "moveto"])


def test_the_bag_waits_for_rest_at_most_its_timeout_and_warns(caplog):
    """`run` records /odom after the stop until the robot is at rest, but never waits for ever."""
    from legibot_jax.stack.bus import Bus
    from legibot_jax.stack.messages import Odom

    class Clock:  # simulated seconds: sleep advances now()
        t = 0.0

        def now(self):
            return self.t

        def sleep(self, dt):
            self.t += dt

    class Drive:  # a base that brakes at 0.5 m/s² from 0.3 m/s, or never (stuck rolling)
        url = "tcp://fake:9559"

        def __init__(self, clock, brakes):
            self.clock, self.brakes = clock, brakes

        def odom(self):
            v = max(0.0, 0.3 - 0.5 * self.clock.now()) if self.brakes else 0.3
            return Odom(self.clock.now(), np.zeros(2), 0.0, np.array([v, 0.0]), 0.0)

    class Lost(Drive):  # the link drops after three reads: the first two fresh, then the last one repeated
        n = 0

        def odom(self):
            self.n += 1
            if self.n > 3:
                raise commands.PepperConnectionError(self.url, "link lost")
            return Odom(min(self.n, 2) * 1.0, np.zeros(2), 0.0, np.array([0.3, 0.0]), 0.0)

    clock, bus, seen = Clock(), Bus(), []
    bus.subscribe("/odom", seen.append)
    assert commands._odom_until_rest(Lost(clock, False), bus, clock) is False
    assert [o.stamp for o in seen] == [1.0, 2.0] and "link lost" in caplog.text  # no repeated pose; no raise

    for brakes in (True, False):
        clock, bus, seen = Clock(), Bus(), []
        bus.subscribe("/odom", seen.append)
        caplog.clear()
        at_rest = commands._odom_until_rest(Drive(clock, brakes), bus, clock, period=0.1, timeout=3.0)
        assert at_rest is brakes
        assert seen and all(b.stamp > a.stamp for a, b in zip(seen, seen[1:]))  # one /odom per read, in order
        if brakes:  # stopped at the first read at rest (0.6 s), not at the timeout
            assert seen[-1].stamp == pytest.approx(0.6) and seen[-1].vel_world[0] == 0.0
            assert "still moving" not in caplog.text
        else:
            assert seen[-1].stamp == pytest.approx(3.0, abs=0.11) and "still moving 3.0 s after the stop" in caplog.text
