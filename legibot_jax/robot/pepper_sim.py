"""A simulated Pepper served over real qi messaging (NAOqi's RPC protocol).

:class:`PepperSim` opens a standalone qi session (``qi.Session().listenStandalone``)
and registers ``ALMotion``, ``ALMemory`` and ``ALAutonomousLife`` stand-ins with
the methods :class:`~legibot_jax.robot.pepper.PepperDrive` and most NAOqi clients
use for the base. Behind them a :class:`~legibot_jax.robot.sim_base.SimulatedBase`
is integrated in real time by a background thread, with Pepper's move-config
limits, so a client cannot tell it from a robot at this level.

What it models, on purpose, like a real Pepper:

* One **move task** at a time (:class:`MoveState`), as in ALMotion: ``move`` /
  ``moveToward`` set a target velocity in FRAME_ROBOT that the base tracks within the
  acceleration limits and keeps until told otherwise; ``moveTo(x, y, theta)`` drives
  to a pose given in FRAME_ROBOT at the time of the call and then stops by itself;
  ``stopMove`` decelerates to rest. Every new ``move`` / ``moveToward`` / ``moveTo`` /
  ``stopMove`` (and ``rest``) replaces the task in progress; an interrupted ``moveTo``
  returns False, one that reached its goal returns True.
* ``moveTo`` is a blocking call: the qi method returns a future that completes when
  the move ends, so a plain call waits and ``moveTo(..., _async=True)`` (NAOqi's
  ``post.moveTo``) returns at once; the server stays free for other calls meanwhile.
* There is **no** server-side watchdog and a dropped client link does not stop the
  base (NAOqi does not either). :meth:`PepperSim.restart` closes and reopens the
  server on the same URL with the same moving base, which is how the tests emulate
  a link drop.
* Moves are ignored while the robot is not awake; ``ALAutonomousLife.setState("disabled")``
  puts the robot to rest, so a client must ``wakeUp`` after it.

The velocity profile of ``moveTo`` is not documented by NAOqi; the one simulated
here is the time-optimal one a base controller uses: the speed toward the goal is
``min(MaxVelXY, sqrt(2 · MaxAccXY · distance))`` (the same for the yaw with
MaxVelTheta / MaxAccTheta), reached within the acceleration limits, so the robot
arrives at rest and overshoots (then comes back) only when the goal is closer than
its stopping distance.

Example::

    with PepperSim("tcp://127.0.0.1:0") as sim:
        print(sim.url)          # e.g. tcp://127.0.0.1:40123
"""

from __future__ import annotations

import collections
import enum
import logging
import math
import threading
import time
from typing import Any

from legibot_jax.errors import InputError
from legibot_jax.geometry import wrap_angle
from legibot_jax.control.limits import PEPPER_BOUNDS, RobotLimits
from legibot_jax.robot.pepper import mask_userinfo
from legibot_jax.robot.sim_base import SimulatedBase
from legibot_jax.stack.messages import CmdVel

log = logging.getLogger(__name__)

#: ALMotion move-config keys the simulator honours: key → (RobotLimits field, default, hard maximum).
MOVE_CONFIG_KEYS = {
    "MaxVelXY": ("max_speed",) + PEPPER_BOUNDS["max_speed"],
    "MaxAccXY": ("max_accel",) + PEPPER_BOUNDS["max_accel"],
    "MaxVelTheta": ("max_omega",) + PEPPER_BOUNDS["max_omega"],
    "MaxAccTheta": ("max_alpha",) + PEPPER_BOUNDS["max_alpha"],
}


def _finite3(method: str, x: Any, y: Any, theta: Any) -> tuple[float, float, float]:
    out = []
    for name, v in (("x", x), ("y", y), ("theta", theta)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"ALMotion.{method}: {name} must be a finite number, got {v!r}")
        out.append(float(v))
    return out[0], out[1], out[2]


#: moveTo arrival tolerances: distance (m) and yaw (rad) within which the goal counts as reached.
MOVE_TO_TOLERANCE = (1e-3, 2e-3)


class MoveState(enum.Enum):
    """What the (single) simulated move task is doing.

    Transitions, all in :meth:`PepperSim._begin` and :meth:`PepperSim._step_task`:

    * any state → ``VELOCITY`` on ``move`` / ``moveToward``;
    * any state → ``MOVE_TO`` on ``moveTo`` (a robot asleep refuses it: the call returns False);
    * any state → ``STOPPING`` on ``stopMove``; any state → ``IDLE`` on ``rest``;
    * ``MOVE_TO`` → ``IDLE`` when the goal is reached and the base is at rest (the call returns True);
    * ``STOPPING`` or ``VELOCITY`` with a zero target → ``IDLE`` once the base is at rest.

    Leaving ``MOVE_TO`` any other way interrupts it: its call returns False.
    """

    IDLE = "idle"
    VELOCITY = "velocity"
    MOVE_TO = "move_to"
    STOPPING = "stopping"


def _move_args(method: str, args: tuple) -> tuple[float, float, float, Any]:
    if len(args) not in (3, 4):
        raise TypeError(f"ALMotion.{method} takes (x, y, theta[, moveConfig]), got {len(args)} arguments")
    x, y, theta = _finite3(method, *args[:3])
    return x, y, theta, (args[3] if len(args) == 4 else None)


class _ALMotion:
    """The ``ALMotion`` stand-in. Public methods are exposed over qi; state is private."""

    def __init__(self, sim: "PepperSim"):
        self._sim = sim

    # -- locomotion -------------------------------------------------------------------------
    # qi binds one signature per Python method and ignores default values, so the optional
    # moveConfig argument of NAOqi's overloads is taken through *args.
    def move(self, *args):
        """``move(x, y, theta[, moveConfig])``: velocity in FRAME_ROBOT, m/s and rad/s.

        The target is capped to MaxVelXY / MaxVelTheta (defaults, or ``moveConfig``
        ``[[name, value], ...]`` up to Pepper's maxima); the base tracks it within
        MaxAccXY / MaxAccTheta until the next move or ``stopMove``.
        """
        x, y, theta, config = _move_args("move", args)
        self._sim._set_velocity("move", (x, y, theta), config)

    def moveToward(self, *args):
        """``moveToward(x, y, theta[, moveConfig])``: each in [-1, 1], a fraction of the max velocity."""
        fx, fy, ft, config = _move_args("moveToward", args)
        for name, v in (("x", fx), ("y", fy), ("theta", ft)):
            if abs(v) > 1.0:
                raise ValueError(f"ALMotion.moveToward: {name} must be in [-1, 1], got {v!r}")
        lim = self._sim._limits_for(config)
        cmd = (fx * lim.max_speed, fy * lim.max_speed, ft * lim.max_omega)
        self._sim._set_velocity("moveToward", cmd, config)

    def moveTo(self, *args):
        """``moveTo(x, y, theta[, moveConfig])``: go to a pose given in FRAME_ROBOT, m and rad; blocking.

        ``theta`` is in [-π, π]. Returns (through a qi future, so the server is not
        blocked) True when the robot reached the pose, False when another move,
        ``stopMove`` or ``rest`` interrupted it or the robot is not awake.
        """
        import qi

        x, y, theta, config = _move_args("moveTo", args)
        if abs(theta) > math.pi + 1e-6:
            raise ValueError(f"ALMotion.moveTo: theta must be in [-3.1415, 3.1415] rad, got {theta!r}")
        promise = qi.Promise()
        self._sim._move_to((x, y, theta), config, promise)
        return promise.future()

    def stopMove(self):
        """Decelerate to rest within the acceleration limits (interrupts a moveTo)."""
        self._sim._record("stopMove", ())
        self._sim._begin(MoveState.STOPPING)

    def moveIsActive(self):
        """True while a move task runs: a moveTo in progress, a non-zero target, or the base still moving."""
        with self._sim._lock:
            return self._sim._state is not MoveState.IDLE or any(abs(c) > 1e-6 for c in self._sim.base.cmd)

    # -- state -----------------------------------------------------------------------------
    def getRobotPosition(self, useSensors):
        """``[x, y, theta]`` of the base in FRAME_WORLD (the odometry frame), m and rad."""
        with self._sim._lock:
            b = self._sim.base
            return [float(b.xy[0]), float(b.xy[1]), float(b.yaw)]

    def getRobotVelocity(self):
        """``[vx, vy, vtheta]`` of the base in FRAME_ROBOT, m/s and rad/s."""
        with self._sim._lock:
            return [float(c) for c in self._sim.base.cmd]

    # -- stiffness / safety ----------------------------------------------------------------------
    def wakeUp(self):
        """Wake the robot up (motors on); moves are accepted afterwards."""
        self._sim._record("wakeUp", ())
        with self._sim._lock:
            self._sim._awake = True

    def rest(self):
        """Go to rest: the base stops and moves are ignored until :meth:`wakeUp`."""
        self._sim._record("rest", ())
        with self._sim._lock:
            self._sim._awake = False
        self._sim._begin(MoveState.IDLE)

    def robotIsWakeUp(self):
        """Whether the robot is awake."""
        with self._sim._lock:
            return self._sim._awake

    def setExternalCollisionProtectionEnabled(self, pName, pEnable):
        """Record the collision-protection flag for ``"Move"``, ``"Arms"``, ``"LArm"``, ``"RArm"`` or ``"All"``."""
        if pName not in ("Move", "Arms", "LArm", "RArm", "All"):
            raise ValueError(f"ALMotion.setExternalCollisionProtectionEnabled: unknown name {pName!r}")
        self._sim._record("setExternalCollisionProtectionEnabled", (pName, bool(pEnable)))
        with self._sim._lock:
            names = ("Move", "LArm", "RArm") if pName == "All" else ("LArm", "RArm") if pName == "Arms" else (pName,)
            for n in names:
                self._sim._protection[n] = bool(pEnable)

    def getExternalCollisionProtectionEnabled(self, pName):
        """The collision-protection flag of ``pName``."""
        with self._sim._lock:
            if pName == "All":
                return all(self._sim._protection.values())
            if pName == "Arms":
                return self._sim._protection["LArm"] and self._sim._protection["RArm"]
            return self._sim._protection[pName]


class _ALMemory:
    """A key-value ``ALMemory`` stand-in (``getData`` raises on unknown keys, like NAOqi)."""

    def __init__(self, sim: "PepperSim"):
        self._sim = sim
        self._data: dict[str, Any] = {
            "RobotConfig/Body/Type": "Pepper",
            "Device/SubDeviceList/Battery/Charge/Sensor/Value": 1.0,
        }

    def getData(self, key):
        """The value stored under ``key``."""
        with self._sim._lock:
            if key not in self._data:
                raise KeyError(f"ALMemory.getData: no data named {key!r}")
            return self._data[key]

    def insertData(self, key, value):
        """Store ``value`` under ``key``."""
        with self._sim._lock:
            self._data[str(key)] = value

    def getDataListName(self):
        """All keys."""
        with self._sim._lock:
            return sorted(self._data)


class _ALAutonomousLife:
    """``ALAutonomousLife`` stand-in: ``setState("disabled")`` puts the robot to rest, as on Pepper."""

    _STATES = ("solitary", "interactive", "disabled", "safeguard")

    def __init__(self, sim: "PepperSim"):
        self._sim = sim
        self._state = "solitary"
        self._abilities: dict[str, bool] = {"BasicAwareness": True, "AutonomousBlinking": True,
                                            "BackgroundMovement": True, "ListeningMovement": True,
                                            "SpeakingMovement": True}

    def getState(self):
        """``"solitary"``, ``"interactive"``, ``"disabled"`` or ``"safeguard"``."""
        with self._sim._lock:
            return self._state

    def setState(self, state):
        """Change state; ``"disabled"`` sends the robot to rest."""
        if state not in self._STATES:
            raise ValueError(f"ALAutonomousLife.setState: unknown state {state!r}")
        self._sim._record("ALAutonomousLife.setState", (state,))
        with self._sim._lock:
            self._state = state
            if state == "disabled":
                self._sim._awake = False
        if state == "disabled":
            self._sim._begin(MoveState.IDLE)

    def setAutonomousAbilityEnabled(self, name, enabled):
        """Enable or disable an autonomous ability."""
        with self._sim._lock:
            if name not in self._abilities:
                raise ValueError(f"ALAutonomousLife.setAutonomousAbilityEnabled: unknown ability {name!r}")
            self._abilities[name] = bool(enabled)

    def getAutonomousAbilityEnabled(self, name):
        """Whether an autonomous ability is enabled."""
        with self._sim._lock:
            return self._abilities[name]


class PepperSim:
    """A simulated Pepper base served over qi on ``url``.

    Args:
        url: Listen URL, ``tcp://HOST:PORT``; port 0 picks a free port (read :attr:`url` after :meth:`start`).
        xy: Start position in the odometry frame, m.
        yaw: Start yaw, rad.
        rate_hz: Integration rate of the background thread, Hz.
        awake: Whether the robot starts awake (a real Pepper usually does, under autonomous life).

    Attributes:
        base: The simulated base (read it under :attr:`lock` from other threads).
        received: The last 10 000 calls that change state, as ``(monotonic time s, method, args)``.
    """

    def __init__(self, url: str = "tcp://127.0.0.1:0", *, xy=(0.0, 0.0), yaw: float = 0.0,
                 rate_hz: float = 100.0, awake: bool = True):
        if not (isinstance(url, str) and url.startswith("tcp://")) or "@" in url:
            # Serving tcps:// needs SSL certificates that the qi Python API cannot configure.
            raise InputError("--listen", "a tcp://HOST:PORT URL (no user:password)", mask_userinfo(url))
        if not (isinstance(rate_hz, (int, float)) and 1.0 <= rate_hz <= 1000.0):
            raise InputError("rate_hz", "a rate in [1, 1000] Hz", rate_hz)
        self._requested_url = url
        self._url: str | None = None
        self._period = 1.0 / float(rate_hz)
        self._lock = threading.RLock()
        hard = RobotLimits(max_speed=PEPPER_BOUNDS["max_speed"][1], max_omega=PEPPER_BOUNDS["max_omega"][1])
        self.base = SimulatedBase(xy, yaw, limits=hard, control_dt=self._period)
        self._config = RobotLimits()  # the active move config (defaults)
        # the move task (see MoveState): its state, the velocity it asks for now (FRAME_ROBOT), and for
        # MOVE_TO the goal pose in the odometry frame, its move config and the promise its call waits on
        self._state = MoveState.IDLE
        self._target = (0.0, 0.0, 0.0)
        self._goal: tuple[float, float, float] | None = None
        self._goal_limits = RobotLimits()
        self._promise = None
        self._done = None  # a moveTo promise that reached its goal this tick, settled outside the lock
        self._awake = bool(awake)
        self._protection = {"Move": True, "LArm": True, "RArm": True}
        self.received: collections.deque = collections.deque(maxlen=10_000)
        self._motion = _ALMotion(self)
        self._memory = _ALMemory(self)
        self._life = _ALAutonomousLife(self)
        self._session = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- lifecycle -------------------------------------------------------------------------------
    @property
    def url(self) -> str:
        """The URL clients connect to (the resolved port once started)."""
        return self._url or self._requested_url

    @property
    def lock(self) -> threading.RLock:
        """The lock guarding :attr:`base` and the simulator state."""
        return self._lock

    def start(self) -> str:
        """Listen, register the services and start the integration thread. Returns :attr:`url`."""
        self._serve(self._requested_url)
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._integrate, name="pepper-sim", daemon=True)
            self._thread.start()
        return self.url

    def _serve(self, url: str) -> None:
        import qi

        session = qi.Session()
        try:
            session.listenStandalone(url)
        except RuntimeError as e:
            raise OSError(f"pepper-sim: cannot listen on {url}: {e}") from None
        session.registerService("ALMotion", self._motion)
        session.registerService("ALMemory", self._memory)
        session.registerService("ALAutonomousLife", self._life)
        endpoints = [e for e in session.endpoints() if e.startswith("tcp://")]
        self._url = endpoints[0] if endpoints else url
        self._session = session
        log.info("pepper-sim listening on %s", self._url)

    def close_server(self) -> None:
        """Close the qi server (clients are disconnected); the base keeps moving, like a robot."""
        session, self._session = self._session, None
        if session is not None:
            session.close()

    def restart(self) -> str:
        """Close the server and listen again on the same URL, keeping the (possibly moving) base.

        Emulates a dropped network link or a NAOqi service restart that the
        robot's motion survives. Returns :attr:`url`.
        """
        url = self.url
        self.close_server()
        self._serve(url)
        return self.url

    def close(self) -> None:
        """Stop serving and stop the integration thread (a moveTo in progress returns False)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._begin(MoveState.IDLE)
        self.close_server()

    def __enter__(self) -> "PepperSim":
        self.start()
        return self

    def __exit__(self, *exc) -> bool:
        self.close()
        return False

    def serve_forever(self, duration: float | None = None) -> None:
        """Block until KeyboardInterrupt (or ``duration`` seconds), then :meth:`close`."""
        t_end = None if duration is None else time.monotonic() + duration
        try:
            while t_end is None or time.monotonic() < t_end:
                time.sleep(0.1 if t_end is None else max(0.0, min(0.1, t_end - time.monotonic())))
        except KeyboardInterrupt:
            pass
        finally:
            self.close()

    # -- state, for tests and the CLI ----------------------------------------------------------------
    def state(self) -> dict:
        """A snapshot of the robot.

        Keys: ``t``; ``xy``, ``yaw`` (odometry frame); ``velocity`` (FRAME_ROBOT); ``mode`` (the
        :class:`MoveState` value); ``target``, the velocity the move task asks for now
        (FRAME_ROBOT; zero when idle or stopping); ``goal``, the moveTo goal pose in the odometry
        frame or None; ``awake``; ``autonomous_life``.
        """
        with self._lock:
            b = self.base
            return {"t": b.t, "xy": b.xy.copy(), "yaw": b.yaw, "velocity": tuple(b.cmd), "mode": self._state.value,
                    "target": self._target, "goal": self._goal, "awake": self._awake,
                    "autonomous_life": self._life._state}

    def calls(self) -> list[tuple[float, str, tuple]]:
        """A snapshot of :attr:`received`: ``(monotonic time s, method, args)``, oldest first."""
        with self._lock:
            return list(self.received)

    def moves(self) -> list[tuple[float, tuple]]:
        """The ``move`` calls received, as ``(monotonic time s, (x, y, theta))``."""
        return [(t, args[:3]) for t, name, args in self.calls() if name == "move"]

    # -- internals -----------------------------------------------------------------------------------
    def _record(self, name: str, args: tuple) -> None:
        with self._lock:
            self.received.append((time.monotonic(), name, tuple(args)))

    def _limits_for(self, config) -> RobotLimits:
        kw = {}
        for item in config or ():
            if not (isinstance(item, (list, tuple)) and len(item) == 2 and isinstance(item[0], str)):
                raise ValueError(f"ALMotion: moveConfig entries are [name, value] pairs, got {item!r}")
            key, value = item
            if key not in MOVE_CONFIG_KEYS:
                continue  # other keys (MaxJerkXY, TorsoWy, ...) are accepted and ignored
            field, _, hi = MOVE_CONFIG_KEYS[key]
            if not (isinstance(value, (int, float)) and 0.0 < float(value) <= hi):
                raise ValueError(f"ALMotion: {key} must be in (0, {hi}], got {value!r}")
            kw[field] = float(value)
        return RobotLimits(**kw)

    def _cap(self, cmd: tuple[float, float, float], lim: RobotLimits) -> tuple[float, float, float]:
        vx, vy, wz = cmd
        sp = math.hypot(vx, vy)
        if sp > lim.max_speed:
            vx, vy = vx * lim.max_speed / sp, vy * lim.max_speed / sp
        return vx, vy, max(-lim.max_omega, min(lim.max_omega, wz))

    def _apply_config(self, lim: RobotLimits) -> None:
        """Make ``lim``'s accelerations the base's (call with the lock held)."""
        if lim != self._config:
            self._config = lim
            hard = self.base.limits
            self.base.limits = RobotLimits(max_speed=hard.max_speed, max_omega=hard.max_omega,
                                           max_accel=lim.max_accel, max_alpha=lim.max_alpha)

    def _begin(self, state: MoveState, target=(0.0, 0.0, 0.0), goal=None, promise=None) -> None:
        """Replace the move task: the one place where a task starts (see :class:`MoveState`).

        A moveTo in progress is interrupted (its call returns False). A new moveTo's target is the velocity
        it asks for at once (not zero until the next integration tick: the drive re-posts its moveTo from a
        background thread, and a snapshot taken in between read a moving robot as one asked to stop).
        """
        with self._lock:
            interrupted, self._promise = self._promise, promise
            self._state, self._target, self._goal = state, tuple(target), goal
            if state is MoveState.MOVE_TO and goal is not None:
                self._target = self._move_to_command(self._period) or (0.0, 0.0, 0.0)
        if interrupted is not None:
            interrupted.setValue(False)

    def _set_velocity(self, method: str, cmd: tuple[float, float, float], config) -> None:
        self._record(method, cmd + ((list(map(list, config)),) if config else ()))
        lim = self._limits_for(config)
        with self._lock:
            if not self._awake:
                log.warning("ALMotion.%s ignored: the robot is not awake (call wakeUp)", method)
                return
            self._apply_config(lim)
        self._begin(MoveState.VELOCITY, target=self._cap(cmd, lim))

    def _move_to(self, rel: tuple[float, float, float], config, promise) -> None:
        self._record("moveTo", rel + ((list(map(list, config)),) if config else ()))
        lim = self._limits_for(config)
        with self._lock:
            awake = self._awake
            if awake:
                self._apply_config(lim)
                self._goal_limits = lim
                b = self.base
                c, s = math.cos(b.yaw), math.sin(b.yaw)
                goal = (float(b.xy[0] + c * rel[0] - s * rel[1]), float(b.xy[1] + s * rel[0] + c * rel[1]),
                        float(wrap_angle(b.yaw + rel[2])))
        if not awake:
            log.warning("ALMotion.moveTo ignored: the robot is not awake (call wakeUp)")
            promise.setValue(False)
            return
        self._begin(MoveState.MOVE_TO, goal=goal, promise=promise)

    def _move_to_command(self, dt: float) -> tuple[float, float, float] | None:
        """The FRAME_ROBOT velocity that takes the base to the moveTo goal now; None once it is there at rest."""
        b, lim = self.base, self._goal_limits
        gx, gy, gyaw = self._goal
        rx, ry = gx - float(b.xy[0]), gy - float(b.xy[1])
        dist = math.hypot(rx, ry)
        eyaw = float(wrap_angle(gyaw - b.yaw))
        if dist < MOVE_TO_TOLERANCE[0] and abs(eyaw) < MOVE_TO_TOLERANCE[1]:
            return None if all(abs(c) < 1e-9 for c in b.cmd) else (0.0, 0.0, 0.0)
        speed = min(lim.max_speed, math.sqrt(2.0 * lim.max_accel * dist), dist / dt)
        omega = math.copysign(min(lim.max_omega, math.sqrt(2.0 * lim.max_alpha * abs(eyaw)), abs(eyaw) / dt), eyaw)
        wx, wy = (rx / dist * speed, ry / dist * speed) if dist > 0.0 else (0.0, 0.0)
        c, s = math.cos(b.yaw), math.sin(b.yaw)
        return c * wx + s * wy, -s * wx + c * wy, omega

    def _step_task(self, dt: float) -> tuple[float, float, float]:
        """The command of the move task for this tick, and its automatic transitions (lock held).

        Returns the FRAME_ROBOT velocity to send to the base; a finished moveTo's promise is
        left in ``self._done`` for the caller to settle outside the lock.
        """
        at_rest = all(abs(c) < 1e-9 for c in self.base.cmd)
        if not self._awake:
            return 0.0, 0.0, 0.0
        if self._state is MoveState.MOVE_TO:
            cmd = self._move_to_command(dt)
            if cmd is None:  # arrived: the blocking call returns True
                self._done, self._promise = self._promise, None
                self._state, self._goal, self._target = MoveState.IDLE, None, (0.0, 0.0, 0.0)
                return 0.0, 0.0, 0.0
            self._target = cmd
            return cmd
        if self._state in (MoveState.STOPPING, MoveState.VELOCITY) and not any(self._target) and at_rest:
            self._state = MoveState.IDLE
        return self._target if self._state is MoveState.VELOCITY else (0.0, 0.0, 0.0)

    def _integrate(self) -> None:
        last = time.monotonic()
        while not self._stop.wait(self._period):
            now = time.monotonic()
            dt = min(now - last, 0.1)
            last = now
            with self._lock:
                self._done = None
                b = self.base
                b.control_dt = max(dt, 1e-4)
                b.send(CmdVel(b.t, *self._step_task(b.control_dt)))
                b.advance(dt)
                if len(b.history) > 1000:
                    del b.history[:-100]
                done, self._done = self._done, None
            if done is not None:
                done.setValue(True)
