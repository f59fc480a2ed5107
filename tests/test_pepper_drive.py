"""PepperDrive against the qi-served simulated Pepper on loopback (real qi messaging)."""

from __future__ import annotations

import logging
import math
import socket
import time

import numpy as np
import pytest

from legibot_jax.errors import InputError
from legibot_jax.control.limits import RobotLimits
from legibot_jax.robot.pepper import (BRAKE_ACCEL, ENV_PASSWORD, CommandMode, MoveToState, PepperConnectionError,
                                      PepperDrive, mask_userinfo, parse_robot_url, self_limiting_move_to)
from legibot_jax.robot.pepper_sim import PepperSim
from legibot_jax.stack.messages import CmdVel

PERIOD = 0.05  # the test loops' control period, s
MODES = [m.value for m in CommandMode]


@pytest.fixture
def sim():
    with PepperSim("tcp://127.0.0.1:0") as s:
        yield s


def wait_for(pred, timeout: float, period: float = 0.01) -> bool:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if pred():
            return True
        time.sleep(period)
    return pred()


def drive_for(drive: PepperDrive, cmd: CmdVel, seconds: float) -> None:
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        drive.send(cmd)
        time.sleep(PERIOD)


def closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


FWD = CmdVel(0.0, 0.3, 0.0, 0.2)


def commands_received(sim, mode: str, since: float = 0.0) -> list[tuple]:
    """The calls of ``mode``'s kind the robot received since ``since``: ``move`` or ``moveTo`` args."""
    name = "move" if mode == "velocity" else "moveTo"
    return [args for t, n, args in sim.calls() if n == name and t >= since]


@pytest.mark.parametrize("mode", MODES)
def test_commands_arrive_and_move_the_base_toward_the_target(sim, mode):
    target = np.array([0.45, 0.2])
    with PepperDrive(sim.url, command_mode=mode) as drive:
        drive.anchor((0.0, 0.0), 0.0)
        d0 = np.linalg.norm(target - drive.odom().xy)
        t_end = time.monotonic() + 10.0
        while time.monotonic() < t_end:
            o = drive.odom()
            err = target - o.xy
            if np.linalg.norm(err) < 0.05:
                break
            c, s = math.cos(o.yaw), math.sin(o.yaw)
            v = 1.0 * err
            drive.send(CmdVel(o.stamp, c * v[0] + s * v[1], -s * v[0] + c * v[1], -0.5 * o.yaw))
            time.sleep(PERIOD)
        final = drive.odom()
    st = sim.state()
    assert d0 > 0.45
    assert np.linalg.norm(target - final.xy) < 0.08
    np.testing.assert_allclose(st["xy"], final.xy, atol=0.05)  # what the client reads is the robot's pose
    assert len(commands_received(sim, mode)) > 10
    assert st["target"] == (0.0, 0.0, 0.0) and st["mode"] in ("stopping", "idle")  # leaving the block stopped it


def test_anchor_maps_odometry_into_the_scenario_frame(sim):
    with PepperDrive(sim.url) as drive:
        drive.anchor((2.0, 1.0), math.pi / 2)
        drive_for(drive, CmdVel(0.0, 0.3, 0.0, 0.0), 1.0)
        moving = drive.odom()
        # compare poses at rest: a slow machine can take a while between two reads, and the robot brakes
        drive.stop()
        assert wait_for(lambda: sim.state()["velocity"] == (0.0, 0.0, 0.0), 3.0)
        o = drive.odom()
        st = sim.state()
    # the robot drove forward along its own x: along +y in the anchored map frame
    assert st["xy"][0] > 0.1 and abs(st["xy"][1]) < 0.02
    assert o.xy[1] - 1.0 == pytest.approx(st["xy"][0], abs=0.03)
    assert o.xy[0] == pytest.approx(2.0, abs=0.03)
    assert o.yaw == pytest.approx(math.pi / 2, abs=0.02)
    assert moving.vel_world[1] > 0.1 and abs(moving.vel_world[0]) < 0.02


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("limits", [RobotLimits(), RobotLimits(max_speed=0.5, max_omega=1.5, max_accel=0.5)])
def test_clamps_hold_on_every_command(sim, limits, mode):
    rng = np.random.default_rng(0)
    wild = [CmdVel(0.0, 10.0, 5.0, 10.0)] * 15 + [CmdVel(0.0, *rng.uniform(-5, 5, 3)) for _ in range(15)]
    wild += [CmdVel(0.0, math.nan, math.inf, -math.inf), CmdVel(0.0, 10.0, 10.0, 10.0), CmdVel(0.0, -10.0, 0.0, -10.0)]
    with PepperDrive(sim.url, limits=limits, control_dt=PERIOD, command_mode=mode) as drive:
        t0 = time.monotonic()
        for cmd in wild:
            drive.send(cmd)
            time.sleep(PERIOD)
        received = commands_received(sim, mode, t0)
        lead = drive.move_to_lead
    assert len(received) >= len(wild)
    if mode == "velocity":
        sent = [args[:3] for args in received]
    else:  # a moveTo carries its velocity in the move config (MaxVelXY, MaxVelTheta) and its direction
        sent = []
        for x, y, theta, config in received:
            cfg = dict(config)
            d = math.hypot(x, y)
            speed = cfg["MaxVelXY"] if d > 0 else 0.0
            assert d == pytest.approx(speed * lead + speed ** 2 / (2 * cfg["MaxAccXY"]), abs=1e-9)  # self-limiting
            assert cfg["MaxAccXY"] <= BRAKE_ACCEL
            alpha = cfg["MaxAccTheta"]  # |θ| = |ω| lead + ω² / (2 α), solved for |ω|
            omega = math.copysign(alpha * (math.sqrt(lead ** 2 + 2 * abs(theta) / alpha) - lead), theta)
            assert cfg["MaxVelTheta"] == pytest.approx(max(abs(omega), 0.01), abs=1e-9)
            sent.append((x / d * speed if d else 0.0, y / d * speed if d else 0.0, omega))
    prev = (0.0, 0.0, 0.0)
    for vx, vy, wz in sent:
        assert all(math.isfinite(c) for c in (vx, vy, wz))
        assert math.hypot(vx, vy) <= limits.max_speed + 1e-9
        assert abs(wz) <= limits.max_omega + 1e-9
        assert math.hypot(vx - prev[0], vy - prev[1]) <= limits.max_accel * PERIOD + 1e-9
        assert abs(wz - prev[2]) <= limits.max_alpha * PERIOD + 1e-9
        prev = (vx, vy, wz)
    top = max(math.hypot(v[0], v[1]) for v in sent)
    assert top == pytest.approx(15 * limits.max_accel * PERIOD, rel=0.05)  # accelerated as fast as allowed
    if limits.max_speed > 0.35 and mode == "velocity":  # above Pepper's default the move config raises MaxVelXY
        configs = [args[3] for _, name, args in sim.calls() if name == "move" and len(args) == 4]
        assert configs and ["MaxVelXY", 0.5] in configs[0]


def test_the_self_limiting_move_to_covers_lead_then_braking():
    (x, y, theta), config = self_limiting_move_to((0.3, -0.4, -1.0), 0.1, brake_accel=0.5, brake_alpha=2.0)
    assert math.hypot(x, y) == pytest.approx(0.5 * 0.1 + 0.25 / 1.0)
    assert (x / 0.3, y / -0.4) == pytest.approx((math.hypot(x, y) / 0.5,) * 2)  # along the command
    assert theta == pytest.approx(-(0.1 + 1.0 / 4.0))
    assert dict(config) == {"MaxVelXY": 0.5, "MaxAccXY": 0.5, "MaxVelTheta": 1.0, "MaxAccTheta": 2.0}
    (x, y, theta), config = self_limiting_move_to((0.0, 0.0, 0.0), 0.1)
    assert (x, y, theta) == (0.0, 0.0, 0.0) and all(v > 0 for _, v in config)  # a stop, still a valid config
    for name, kw in (("command_mode", {"command_mode": "moveto"}), ("move_to_lead", {"move_to_lead": 0.0}),
                     ("brake_accel", {"brake_accel": 0.9}), ("brake_alpha", {"brake_alpha": -1.0})):
        with pytest.raises(InputError, match=name):
            PepperDrive("tcp://127.0.0.1:9559", **kw)


def test_a_move_to_that_no_successor_replaces_stops_the_robot_by_itself(sim):
    import qi

    with PepperDrive(sim.url) as drive:
        assert drive.move_to_state is MoveToState.IDLE
        drive_for(drive, FWD, 0.5)
        assert drive.move_to_state is MoveToState.RUNNING and sim.state()["mode"] == "move_to"
        # Freeze the drive in process: with its clock stopped, neither the watchdog nor the moveTo
        # refresh acts (the SIGSTOP of a whole process is in test_pepper_freeze.py).
        clock, t_frozen = drive.clock, drive.clock()
        drive.clock = lambda: t_frozen
        time.sleep(0.05)  # a refresh that read the clock just before the freeze has gone out
        t_last = time.monotonic()
        assert wait_for(lambda: sim.state()["mode"] == "idle", 3.0)  # no successor: it ended by itself
        assert sim.state()["velocity"] == (0.0, 0.0, 0.0)
        assert not [n for t, n, _ in sim.calls() if t > t_last]  # nothing was sent to stop it
        # the robot is idle in the simulator's own process at once; its moveTo's answer still has to reach the drive
        assert wait_for(lambda: drive.move_to_state is MoveToState.RAN_OUT, 1.0) and drive.self_stops == 1
        drive.clock = clock
        drive_for(drive, FWD, 0.2)  # the next command moves it again
        assert drive.move_to_state is MoveToState.RUNNING and sim.state()["target"] != (0.0, 0.0, 0.0)
        other = qi.Session()  # another client stops the robot: the moveTo in flight is interrupted
        other.connect(sim.url)
        try:
            other.service("ALMotion").stopMove()
        finally:
            other.close()
        assert wait_for(lambda: drive.move_to_state is MoveToState.IDLE, 2.0) and drive.self_stops == 1
    assert drive.move_to_state is MoveToState.IDLE


@pytest.mark.parametrize("mode", MODES)
def test_watchdog_stops_the_base_when_the_loop_stalls(sim, mode):
    with PepperDrive(sim.url, watchdog_timeout=0.3, command_mode=mode) as drive:
        drive_for(drive, FWD, 0.6)
        assert sim.state()["target"] != (0.0, 0.0, 0.0)
        # the loop stalls here; the watchdog counts from the last command it was fed (the drive's clock is
        # time.monotonic, as the simulator's stamps): the test thread's own time.monotonic() after drive_for
        # returned came up to 50 ms later than that on a loaded CI machine (t_stop - t_last = 0.2498)
        t_last = drive.watchdog.last_command
        def stop_moves():
            return [t for t, name, _ in sim.calls() if name == "stopMove" and t > t_last]

        assert wait_for(lambda: stop_moves(), 1.0)
        t_stop = stop_moves()[0]
        assert sim.state()["target"] == (0.0, 0.0, 0.0)
        assert 0.25 <= t_stop - t_last <= 0.6
        assert drive.watchdog_stops == 1
        assert wait_for(lambda: sim.state()["velocity"] == (0.0, 0.0, 0.0), 2.0)  # decelerated to rest
        drive_for(drive, FWD, 0.3)  # a fresh command moves it again
        assert sim.state()["target"] != (0.0, 0.0, 0.0)


def test_watchdog_stops_the_base_when_an_input_goes_stale(sim):
    with PepperDrive(sim.url) as drive:
        drive.require_fresh("plan", 0.2)
        drive.mark_fresh("plan")
        drive_for(drive, FWD, 0.15)
        assert sim.state()["target"] != (0.0, 0.0, 0.0)
        drive_for(drive, FWD, 0.6)  # commands keep coming, but the planner stopped answering
        assert sim.state()["target"] == (0.0, 0.0, 0.0)
        drive.mark_fresh("plan")
        drive_for(drive, FWD, 0.1)
        assert sim.state()["target"] != (0.0, 0.0, 0.0)


@pytest.mark.parametrize("exc", [KeyboardInterrupt, RuntimeError])
def test_ctrl_c_and_exceptions_stop_the_base(sim, exc):
    with pytest.raises(exc):
        with PepperDrive(sim.url) as drive:
            drive_for(drive, FWD, 0.5)
            assert sim.state()["target"] != (0.0, 0.0, 0.0)
            t_raise = time.monotonic()
            raise exc()
    # stopped synchronously on the way out, well before the watchdog could have
    assert sim.state()["target"] == (0.0, 0.0, 0.0)
    stops = [t for t, name, _ in sim.calls() if name == "stopMove" and t >= t_raise]
    assert stops and stops[0] - t_raise < 0.2
    assert any(args[:3] == (0.0, 0.0, 0.0) for t, name, args in sim.calls() if name == "move" and t >= t_raise)


@pytest.mark.parametrize("mode", MODES)
def test_reconnect_after_server_restart_leaves_the_robot_stopped(sim, mode, caplog):
    caplog.set_level(logging.WARNING)
    with PepperDrive(sim.url, backoff=(0.05, 0.2), command_mode=mode) as drive:
        drive_for(drive, FWD, 0.8)
        assert sim.state()["target"] != (0.0, 0.0, 0.0)
        url = sim.url
        sim.restart()  # same port; the base keeps moving, like a robot whose link dropped
        t_restart = time.monotonic()  # what the old server received before it closed is not the reconnect's business
        assert sim.url == url
        if mode == CommandMode.VELOCITY.value:  # a move-to command may already have run out and stopped the base
            assert sim.state()["target"] != (0.0, 0.0, 0.0)
        t_end = time.monotonic() + 5.0
        while drive.reconnects == 0 and time.monotonic() < t_end:
            drive.send(FWD)  # the loop goes on sending through the outage
            time.sleep(PERIOD)
        assert drive.reconnects == 1 and drive.connected and drive.held
        drive_for(drive, FWD, 0.5)  # still sending the old command: it must not be resumed
        after = [(name, args) for t, name, args in sim.calls() if t > t_restart]
        assert ("stopMove", ()) in after
        assert all(args[:3] == (0.0, 0.0, 0.0) for name, args in after if name == "move")
        assert not [name for name, _ in after if name in ("moveTo", "moveToward")]
        assert drive.move_to_state is MoveToState.IDLE
        def held_messages():  # logged on the reconnect thread right after the counter moves
            return [r.getMessage() for r in caplog.records if "held until" in r.getMessage()]

        assert wait_for(lambda: bool(held_messages()), 2.0)
        held = held_messages()
        assert held and "--resume-after-reconnect" in held[0] and "resume()" in held[0]  # names the CLI flag
        assert sim.state()["target"] == (0.0, 0.0, 0.0)
        assert wait_for(lambda: sim.state()["velocity"] == (0.0, 0.0, 0.0), 2.0)
        drive.resume()  # an explicit decision resumes
        drive_for(drive, FWD, 0.2)
        assert sim.state()["target"] != (0.0, 0.0, 0.0)
        assert commands_received(sim, mode, t_restart)


def test_reconnect_can_resume_on_fresh_odometry(sim):
    with PepperDrive(sim.url, backoff=(0.05, 0.2), resume_after_reconnect=True) as drive:
        drive_for(drive, FWD, 0.3)
        sim.restart()
        assert wait_for(lambda: drive.reconnects == 1, 5.0)
        drive_for(drive, FWD, 0.2)
        assert sim.state()["target"] == (0.0, 0.0, 0.0)  # no blind resume
        drive.odom()
        drive_for(drive, FWD, 0.2)
        assert sim.state()["target"] != (0.0, 0.0, 0.0)


def test_wakes_up_after_disabling_autonomous_life(sim):
    with PepperDrive(sim.url, disable_autonomous_life=True) as drive:
        st = sim.state()
        assert st["autonomous_life"] == "disabled" and st["awake"]
        drive_for(drive, FWD, 0.2)
        assert sim.state()["target"] != (0.0, 0.0, 0.0)
    names = [name for _, name, _ in sim.calls()]
    assert names.index("ALAutonomousLife.setState") < names.index("wakeUp")
    assert ("setExternalCollisionProtectionEnabled", ("Move", True)) in [(n, a) for _, n, a in sim.calls()]


def test_a_wrong_url_gives_a_clear_error_naming_it():
    url = f"tcp://127.0.0.1:{closed_port()}"
    t0 = time.monotonic()
    with pytest.raises(PepperConnectionError) as err:
        PepperDrive(url, connect_timeout=2.0).connect()
    assert url in str(err.value) and "refused" in str(err.value)
    assert err.value.url == url
    assert time.monotonic() - t0 < 2.0
    for bad in ("http://pepper:9559", "pepper:9559", "tcp://", "tcp://host:notaport", ""):
        with pytest.raises(InputError) as e:
            parse_robot_url(bad)
        assert "tcp://HOST:PORT" in str(e.value)
    assert parse_robot_url("tcp://10.0.0.2") == "tcp://10.0.0.2:9559"
    assert parse_robot_url("tcps://10.0.0.2") == "tcps://10.0.0.2:9503"
    with pytest.raises(PepperConnectionError, match="not connected"):
        PepperDrive(url).send(FWD)
    with pytest.raises(PepperConnectionError) as err:  # the check `legibot run` makes before compiling
        PepperDrive(url, connect_timeout=2.0).probe()
    assert url in str(err.value) and "refused" in str(err.value)


def test_probe_checks_the_robot_without_touching_it():
    with PepperSim("tcp://127.0.0.1:0", awake=False) as sim:
        PepperDrive(sim.url).probe()
        assert sim.calls() == [] and not sim.state()["awake"]  # no wake-up, no command


SECRET_PARTS = ("Zq1", "Yp2", "Xw3", "Vu4")


@pytest.mark.parametrize("password", ["Zq1@Yp2", "Zq1:Yp2", "Zq1/Yp2", "Zq1@Yp2:Xw3/Vu4", "Zq1/Yp2@Xw3:Vu4@",
                                      "12/Zq1@Yp2", "12?Zq1@Yp2#Xw3", "@Zq1@@Yp2:"])
@pytest.mark.parametrize("scheme", ["tcp", "tcps"])
def test_a_password_in_the_url_is_masked_whatever_its_characters(password, scheme):
    url = f"{scheme}://nao:{password}@10.0.0.2:9503"
    assert mask_userinfo(url) == f"{scheme}://***@10.0.0.2:9503"
    with pytest.raises(InputError) as e:
        parse_robot_url(url)
    text = f"{e.value} {e.value!r} {e.value.got}"
    assert "user:password" in text and "***@10.0.0.2:9503" in text
    assert not [p for p in SECRET_PARTS if p in text], text
    with pytest.raises(InputError) as e:  # the simulator's --listen too
        PepperSim(url.replace("tcps://", "tcp://").replace("10.0.0.2:9503", "127.0.0.1:0"))
    assert not [p for p in SECRET_PARTS if p in str(e.value)]
    assert mask_userinfo("nao:Zq1@Yp2@host") == "***@host"  # no scheme
    assert mask_userinfo("tcp://10.0.0.2:9559") == "tcp://10.0.0.2:9559"


def test_a_password_never_appears_in_logs_or_errors(sim, monkeypatch, caplog, capfd):
    secret = "s3cr3t-Pepper-pw"
    monkeypatch.setenv(ENV_PASSWORD, secret)
    caplog.set_level(logging.DEBUG)
    texts = []
    with pytest.raises(InputError) as e:  # tcps:// without any password
        monkeypatch.delenv(ENV_PASSWORD)
        PepperDrive("tcps://127.0.0.1:9503")
    monkeypatch.setenv(ENV_PASSWORD, secret)
    texts.append(str(e.value))
    tls_to_plain = sim.url.replace("tcp://", "tcps://")  # TLS against a plain server: fails after the password is set
    for url in (tls_to_plain, f"tcps://127.0.0.1:{closed_port()}"):
        drive = PepperDrive(url, connect_timeout=2.0)
        texts.append(repr(drive))
        with pytest.raises(PepperConnectionError) as err:
            drive.connect()
        texts += [str(err.value), repr(err.value)]
        assert url in str(err.value)
    with PepperDrive(sim.url) as drive:  # plain tcp: the password is dropped with a warning
        texts.append(repr(drive))
        drive_for(drive, FWD, 0.1)
    with pytest.raises(InputError) as e:
        parse_robot_url(f"tcps://nao:{secret}@10.0.0.2:9503")
    texts.append(str(e.value))
    out, errout = capfd.readouterr()
    texts += [out, errout, caplog.text]
    assert "credentials ignored" in caplog.text
    assert all(secret not in t for t in texts)
