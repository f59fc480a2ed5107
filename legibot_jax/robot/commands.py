"""CLI subcommands for robots: ``pepper-sim`` and ``run`` (bag replay is in :mod:`legibot_jax.ros2.commands`).

The main CLI calls :func:`register` with its ``add_subparsers()`` object; each
subcommand sets ``func=handler`` with ``handler(args) -> int``. Bad input raises
:class:`~legibot_jax.errors.InputError` (the main CLI exits 2), and so does a robot
that cannot be reached at start-up (checked before the planner is compiled); a link
lost for good during a run prints one line naming the URL and returns 1.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time

from legibot_jax.errors import InputError
from legibot_jax.control.limits import PEPPER_BOUNDS, RobotLimits
from legibot_jax.robot.pepper import PepperConnectionError, PepperDrive, parse_robot_url
from legibot_jax.robot.pepper_sim import PepperSim
from legibot_jax.ros2.record import BagRecorder  # rosbags itself is imported only when a bag is written
from legibot_jax.scenario import load_scenario
from legibot_jax.stack.bus import Bus
from legibot_jax.stack import loop

log = logging.getLogger(__name__)


def register(subparsers) -> None:
    """Add the ``pepper-sim`` and ``run`` subcommands to ``subparsers``."""
    p = subparsers.add_parser(
        "pepper-sim", help="serve a simulated Pepper (ALMotion, ALMemory, ALAutonomousLife) over qi",
        description="Serve a simulated Pepper base over real qi messaging until Ctrl-C.")
    p.add_argument("--listen", default="tcp://127.0.0.1:9559", metavar="URL",
                   help="tcp://HOST:PORT to listen on; port 0 picks a free one (default: %(default)s)")
    p.add_argument("--pose", nargs=3, type=float, default=(0.0, 0.0, 0.0), metavar=("X", "Y", "YAW_DEG"),
                   help="start pose in the odometry frame, m and degrees (default: 0 0 0)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="exit after S seconds instead of waiting for Ctrl-C")
    p.set_defaults(func=cmd_pepper_sim)

    p = subparsers.add_parser(
        "run", help="run the closed loop on a real or simulated Pepper",
        description="Run the legibility-aware control loop on a Pepper over NAOqi. The robot is assumed to "
                    "stand at the scenario's start pose. For tcps:// set LEGIBOT_PEPPER_USER and "
                    "LEGIBOT_PEPPER_PASSWORD (there is deliberately no password option).")
    p.add_argument("scenario", help="built-in scenario name or TOML file")
    p.add_argument("--robot", required=True, metavar="URL", help="tcp://HOST:9559 or tcps://HOST:9503")
    p.add_argument("--user", default=None, help="NAOqi user for tcps:// (default: $LEGIBOT_PEPPER_USER or nao)")
    p.add_argument("--record", default=None, metavar="BAG", help="record a ROS 2 bag (MCAP) here, e.g. run.mcap")
    p.add_argument("--planner", choices=("legible", "baseline"), default="legible")
    p.add_argument("--max-time", type=float, default=None, metavar="S", help="stop after S seconds")
    p.add_argument("--max-speed", type=float, default=0.35, metavar="M_S",
                   help="speed limit, m/s (Pepper default 0.35, at most 0.55)")
    p.add_argument("--disable-autonomous-life", action="store_true",
                   help="set ALAutonomousLife to disabled before waking up")
    p.add_argument("--resume-after-reconnect", action="store_true",
                   help="after a reconnect, resume once fresh odometry is read (default: stay stopped)")
    p.add_argument("--command-mode", choices=("move-to", "velocity"), default="move-to",
                   help="move-to (default): every command is an ALMotion.moveTo that carries the robot 0.1 s "
                        "further and then brakes, replaced by the next command before it ends, so the robot stops "
                        "by itself if this process freezes or the link dies; velocity: ALMotion.move, which the "
                        "robot keeps executing until told otherwise")
    p.add_argument("--input-timeout", type=float, default=1.0, metavar="S",
                   help="stop the robot when /plan or /humans is older than S seconds (default: %(default)s)")
    p.set_defaults(func=cmd_run)


def _fail(msg: str) -> int:
    print(f"error: {msg}", file=sys.stderr)
    return 1


def cmd_pepper_sim(args: argparse.Namespace) -> int:
    """``legibot pepper-sim``: serve until Ctrl-C (or ``--duration``)."""
    x, y, yaw_deg = args.pose
    if not all(math.isfinite(v) for v in (x, y, yaw_deg)):
        raise InputError("--pose", "finite numbers", list(args.pose))
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise InputError("--duration", "a positive number of seconds", args.duration)
    sim = PepperSim(args.listen, xy=(x, y), yaw=math.radians(yaw_deg))
    try:
        url = sim.start()
    except OSError as e:
        raise InputError("--listen", "a free local tcp://HOST:PORT to listen on", f"{args.listen} ({e})") from None
    print(f"pepper-sim listening on {url} (Ctrl-C to stop)", flush=True)
    sim.serve_forever(duration=args.duration)
    return 0


def _odom_until_rest(drive: PepperDrive, bus: Bus, clock, period: float = 0.1, timeout: float = 3.0,
                     still: float = 1e-3) -> bool:
    """Publish ``/odom`` while the stopped robot brakes, until it is at rest or ``timeout`` s have passed.

    ``run_closed_loop`` stops the drive as it ends; Pepper then decelerates over a few tenths of a second.
    Publishing the odometry meanwhile makes a recorded bag end with the pose the robot came to rest at.

    Args:
        drive: The connected drive, already stopped.
        bus: The run's bus (a recorder attached to it writes each ``/odom``).
        clock: The loop's clock (``now()``, ``sleep(s)``).
        period: Seconds between odometry reads.
        timeout: Give up after this many seconds (the robot is then reported as still moving).
        still: Speed below which the robot counts as at rest, m/s and rad/s.

    Returns:
        Whether the robot was seen at rest. A link lost meanwhile ends the wait (False, logged); the run's
        bag is kept. While the link is down the drive repeats its last odometry, which is not published again.
    """
    t_end = clock.now() + timeout
    last = None
    while True:
        try:
            odom = drive.odom()
        except PepperConnectionError as e:
            log.warning("after the stop: %s", e)
            return False
        if last is None or odom.stamp != last:
            bus.publish("/odom", odom)
            last = odom.stamp
        if math.hypot(*odom.vel_world) < still and abs(odom.omega) < still:
            return True
        if clock.now() >= t_end:
            log.warning("Pepper at %s: still moving %.1f s after the stop", drive.url, timeout)
            return False
        clock.sleep(period)


def cmd_run(args: argparse.Namespace) -> int:
    """``legibot run SCENARIO --robot URL``: the closed loop on a Pepper, optionally recorded.

    The robot's URL is checked (:meth:`PepperDrive.probe`) before the planner is compiled, so a
    wrong one is an :class:`InputError` on ``--robot`` (exit 2) within the connect timeout.
    """
    parse_robot_url(args.robot)
    for name, v in (("--max-time", args.max_time), ("--input-timeout", args.input_timeout)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise InputError(name, "a positive number of seconds", v)
    scn = load_scenario(args.scenario)
    limits = RobotLimits(max_speed=args.max_speed, max_accel=min(scn.robot.max_accel, PEPPER_BOUNDS["max_accel"][0]),
                         kinematics=scn.robot.kinematics)

    drive = PepperDrive(args.robot, user=args.user, limits=limits, command_mode=args.command_mode,
                        disable_autonomous_life=args.disable_autonomous_life,
                        resume_after_reconnect=args.resume_after_reconnect)
    try:  # a wrong URL is reported now, not after the compile
        drive.probe()
    except PepperConnectionError as e:
        raise InputError("--robot", f"a reachable NAOqi robot ({e})") from None
    # Compile before touching the robot: the loop's wall clock must not run through the compile.
    loop.shared_planner(scn.config).warmup(scn.scene, scn.weights)
    clock = loop.WallClock()
    drive.clock = clock.now  # odometry stamps and the watchdog on the loop's clock
    recorder = None
    if args.record:
        recorder = BagRecorder(args.record, time_offset=time.time() - clock.now())
    bus = Bus()

    watched: set[str] = set()

    def freshness(name: str):
        def on_message(_msg) -> None:  # watched from its first message on: a topic never published never blocks
            if name not in watched:
                watched.add(name)
                drive.require_fresh(name, args.input_timeout)
            drive.mark_fresh(name)
        return on_message

    try:
        with drive:
            drive.anchor(scn.robot.xy, scn.robot.yaw)
            if recorder is not None:
                recorder.set_map_from_odom(drive.map_from_odom)
                recorder.attach(bus)
            bus.subscribe("/plan", freshness("plan"))
            bus.subscribe("/humans", freshness("humans"))
            t0 = time.monotonic()
            result = loop.run_closed_loop(scn, drive, planner=args.planner, clock=clock, bus=bus, max_time=args.max_time)
            _odom_until_rest(drive, bus, clock)  # the bag ends where the robot came to rest, not where it was stopped
    except PepperConnectionError as e:
        if recorder is not None:
            recorder.abort()
        return _fail(str(e))
    except KeyboardInterrupt:
        # The robot is stopped (the with block); keep what was recorded up to the interrupt.
        if recorder is not None:
            print(f"interrupted; wrote {recorder.close()}", file=sys.stderr)
        return 130
    except BaseException:
        if recorder is not None:
            recorder.abort()
        raise
    if recorder is not None:
        recorder.close()
    reached = bool(getattr(result, "reached", False))
    print(f"run on {drive.url}: {getattr(result, 'stop_reason', '?')} after {time.monotonic() - t0:.1f} s "
          f"(reached: {reached}, watchdog stops: {drive.watchdog_stops}, self stops: {drive.self_stops}, "
          f"reconnects: {drive.reconnects})"
          + (f"; wrote {args.record}" if args.record else ""))
    return 0 if reached else 1  # like `simulate`: 1 when the target was not reached

