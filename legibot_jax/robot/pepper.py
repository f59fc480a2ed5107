"""PepperDrive: drive a Pepper base over NAOqi (the ``qi`` package) safely.

:class:`PepperDrive` implements the :class:`~legibot_jax.robot.drive.Drive`
protocol on top of ``ALMotion``:

* **Connect** with a plain :class:`qi.Session` (not ``qi.Application``, a process
  singleton) to ``tcp://IP:9559`` or, on NAOqi 2.9, ``tcps://IP:9503`` with a user
  and password. Credentials come from arguments or the environment variables
  :data:`ENV_USER` / :data:`ENV_PASSWORD`; they are never logged nor put in errors.
* **Drive**: wake up (after optionally disabling autonomous life), then send every
  command, clamped by :meth:`RobotLimits.clamp`, in one of the two :class:`CommandMode` values:

  - ``MOVE_TO`` (default, self-limiting): ``ALMotion.moveTo(x, y, θ)`` posted
    asynchronously, to the pose where the robot ends up if it keeps the command for
    ``move_to_lead`` seconds and then brakes (:func:`self_limiting_move_to`). Each command
    replaces the previous moveTo before it ends, so the robot follows the commanded
    velocity; when no successor comes (the client froze, the link died), the last moveTo
    ends and the robot stops by itself within ``v·lead + v²/(2·brake_accel)``. Between
    commands the watchdog thread re-posts the last command's moveTo every ``control_dt``
    while that command is fresh, so a late control loop does not make the robot brake.
  - ``VELOCITY``: ``ALMotion.move(vx, vy, ω)``, which NAOqi keeps executing until told
    otherwise; only this client's watchdog stops it.

  Odometry comes from ``getRobotPosition(True)`` and ``getRobotVelocity()``.
* **Stop**: ``move(0, 0, 0)`` then ``stopMove()`` (either cancels a moveTo in progress).
* **Watchdog**: a background thread (which also refreshes the moveTo) stops the robot
  when no fresh command came within ``watchdog_timeout`` (0.3 s), or when a channel registered with
  :meth:`require_fresh` (planner, perception) goes stale. Leaving the ``with``
  block, on an exception or KeyboardInterrupt too, stops the robot.
* **Reconnect** with exponential backoff after the link drops. After a
  reconnect the robot is stopped and *held*: commands are refused until
  :meth:`resume` (or, with ``resume_after_reconnect=True``, until the caller has
  read fresh odometry). The command in flight before the drop is never replayed.

Frames (REP-103/105): Pepper's FRAME_WORLD is the ``odom`` frame. :meth:`anchor`
fixes a ``map → odom`` transform so that :meth:`odom` reports poses in the map
(scenario) frame.

Example::

    with PepperDrive("tcp://192.168.1.10:9559") as drive:
        drive.anchor(scn.robot.xy, scn.robot.yaw)
        drive.send(CmdVel(0.0, 0.2, 0.0, 0.0))
"""

from __future__ import annotations

import collections
import enum
import logging
import math
import os
import threading
import time
from typing import Callable
from urllib.parse import urlsplit

import numpy as np

from legibot_jax.errors import InputError
from legibot_jax.geometry import se2_compose
from legibot_jax.robot.limits import PEPPER_BOUNDS, RobotLimits
from legibot_jax.stack.messages import CmdVel, Odom

log = logging.getLogger(__name__)

#: Environment variable holding the NAOqi user for ``tcps://`` (default ``"nao"``).
ENV_USER = "LEGIBOT_PEPPER_USER"
#: Environment variable holding the NAOqi password for ``tcps://``.
ENV_PASSWORD = "LEGIBOT_PEPPER_PASSWORD"

_DEFAULT_PORTS = {"tcp": 9559, "tcps": 9503}
_REDACTED = "***"


class CommandMode(enum.Enum):
    """How :meth:`PepperDrive.send` turns a velocity command into ALMotion calls."""

    #: ``moveTo`` of the next stretch of motion, replaced before it ends: the robot stops by itself
    #: when no successor comes (safe against a frozen client or a dead link).
    MOVE_TO = "move-to"
    #: ``move(vx, vy, ω)``: NAOqi keeps the velocity until told otherwise (only the client-side watchdog stops it).
    VELOCITY = "velocity"


class MoveToState(enum.Enum):
    """The self-limiting command channel of :attr:`CommandMode.MOVE_TO` (see :meth:`PepperDrive.move_to_state`).

    Transitions, all in ``PepperDrive._move_to_transition``: ``IDLE``/``RUNNING``/``RAN_OUT`` →
    ``RUNNING`` when a moveTo is posted; ``RUNNING`` → ``RAN_OUT`` when that moveTo reached its goal
    (returned True) before a successor replaced it, i.e. the robot stopped by itself; ``RUNNING`` →
    ``IDLE`` when something else on the robot interrupted it (returned False); any → ``IDLE`` on a
    stop, a reconnect or close. The state is brought up to date when a command is sent, on a stop,
    and when :attr:`PepperDrive.move_to_state` is read.
    """

    IDLE = "idle"  # nothing in flight: the robot was stopped by this side, or never moved
    RUNNING = "running"  # a moveTo executes; the next command replaces it
    RAN_OUT = "ran-out"  # the last moveTo ended by itself: no successor came in time, the robot stopped


#: Pepper's largest accepted MaxAccXY (m/s²) and MaxAccTheta (rad/s²): how hard a self-limiting
#: moveTo brakes when no successor comes.
BRAKE_ACCEL = PEPPER_BOUNDS["max_accel"][1]
BRAKE_ALPHA = PEPPER_BOUNDS["max_alpha"][1]


def self_limiting_move_to(v: tuple[float, float, float], lead: float, brake_accel: float = BRAKE_ACCEL,
                          brake_alpha: float = BRAKE_ALPHA) -> tuple[tuple[float, float, float], list]:
    r"""The ``moveTo`` that carries the robot at velocity ``v`` now and stops it by itself later.

    The goal lies along ``v`` at the distance covered by keeping ``v`` for ``lead`` seconds and
    then braking at ``brake_accel`` (the yaw likewise with ``brake_alpha``):

    .. math:: d = \|v\|\,T_{lead} + rac{\|v\|^2}{2\,a_{brake}},\qquad
        	heta = \omega\,T_{lead} + rac{\omega\,|\omega|}{2\,lpha_{brake}}

    The move config caps the speed at ``‖v‖`` (MaxVelXY) and the yaw rate at ``|ω|``
    (MaxVelTheta), so the robot cruises at the commanded velocity instead of hurrying to the
    goal, and sets the braking accelerations (MaxAccXY, MaxAccTheta). If no new command
    replaces it, the robot travels at most ``d`` and turns at most ``|θ|`` and stops.

    Args:
        v: Clamped robot-frame command (vx, vy, ω), m/s and rad/s.
        lead: Seconds of motion at ``v`` before braking (more than the command period).
        brake_accel: m/s², at most Pepper's MaxAccXY maximum.
        brake_alpha: rad/s², at most Pepper's MaxAccTheta maximum.

    Returns:
        ``((x, y, θ), move_config)`` for ``ALMotion.moveTo(x, y, θ, move_config)`` (FRAME_ROBOT, m and rad).
    """
    vx, vy, wz = v
    speed = math.hypot(vx, vy)
    if speed > 1e-6:
        d = speed * lead + speed * speed / (2.0 * brake_accel)
        x, y = vx / speed * d, vy / speed * d
    else:
        x = y = 0.0
    theta = wz * lead + wz * abs(wz) / (2.0 * brake_alpha)
    theta = max(-math.pi, min(math.pi, theta))
    floor = 0.01  # a zero MaxVelXY / MaxVelTheta is not a valid move config
    config = [["MaxVelXY", max(speed, floor)], ["MaxAccXY", brake_accel],
              ["MaxVelTheta", max(abs(wz), floor)], ["MaxAccTheta", brake_alpha]]
    return (x, y, theta), config


class PepperConnectionError(ConnectionError):
    """NAOqi could not be reached, or the link stayed down too long. The message names the URL.

    Attributes:
        url: The robot URL (never contains credentials).
    """

    def __init__(self, url: str, reason: str):
        self.url = url
        super().__init__(f"Pepper at {url}: {reason}")


def parse_robot_url(url: str) -> str:
    """Validate a NAOqi URL and return it normalised as ``scheme://host:port``.

    Args:
        url: ``tcp://HOST[:PORT]`` (default port 9559) or ``tcps://HOST[:PORT]`` (default 9503).

    Raises:
        InputError: Not such a URL, or it embeds credentials (use the environment instead).
    """
    expected = "tcp://HOST:PORT or tcps://HOST:PORT"
    if not isinstance(url, str) or not url:
        raise InputError("--robot", expected, url)
    if "@" in url:  # credentials, whatever their characters: never parsed, never shown
        raise InputError("--robot", f"{expected} without user:password (set {ENV_USER} and {ENV_PASSWORD})",
                         mask_userinfo(url))
    try:
        parts = urlsplit(url)
        port = parts.port
    except ValueError:
        raise InputError("--robot", expected, mask_userinfo(url)) from None
    if parts.scheme not in _DEFAULT_PORTS or not parts.hostname or parts.path not in ("", "/") or parts.query:
        raise InputError("--robot", expected, mask_userinfo(url))
    host = f"[{parts.hostname}]" if ":" in parts.hostname else parts.hostname
    return f"{parts.scheme}://{host}:{port or _DEFAULT_PORTS[parts.scheme]}"


def mask_userinfo(url: str) -> str:
    """``url`` with everything between ``//`` (or the start) and its **last** ``@`` replaced by ``***``.

    A password may itself contain ``@``, ``:``, ``/``, ``?`` or ``#``, so the authority cannot be
    trusted to end at the first ``/``: everything up to the last ``@`` is masked (a robot URL
    has no ``@`` anywhere else). Non-strings are returned unchanged.
    """
    if not isinstance(url, str):
        return url
    at = url.rfind("@")
    if at < 0:
        return url
    start = url.find("//")
    start = start + 2 if 0 <= start < at else 0
    return f"{url[:start]}{_REDACTED}{url[at:]}"


class _Authenticator:
    """qi client authenticator: NAOqi 2.9 expects ``{"user": ..., "token": password}``."""

    def __init__(self, user: str, secret: "_Secret"):
        self._user = user
        self._secret = secret

    def initialAuthData(self):
        return {"user": self._user, "token": self._secret.value}

    def __repr__(self) -> str:
        return f"_Authenticator(user={self._user!r}, token={_REDACTED})"


class _AuthenticatorFactory:
    def __init__(self, user: str, secret: "_Secret"):
        self._user = user
        self._secret = secret

    def newAuthenticator(self):
        return _Authenticator(self._user, self._secret)

    def authVersionMajor(self):
        return 1

    def authVersionMinor(self):
        return 0

    def __repr__(self) -> str:
        return f"_AuthenticatorFactory(user={self._user!r}, token={_REDACTED})"


class _Secret:
    """A password that does not print itself."""

    __slots__ = ("value",)

    def __init__(self, value: str):
        self.value = value

    def __repr__(self) -> str:
        return _REDACTED

    __str__ = __repr__


class _LinkDown(Exception):
    """Internal: a qi call failed because the session is disconnected."""


class PepperDrive:
    """A :class:`~legibot_jax.robot.drive.Drive` for Pepper's base over NAOqi.

    Construction validates the arguments only; :meth:`connect` (or entering the
    ``with`` block) connects, wakes the robot up and starts the watchdog.

    Args:
        url: ``tcp://HOST:9559`` or ``tcps://HOST:9503``.
        user: NAOqi user for ``tcps://``; default ``$LEGIBOT_PEPPER_USER``, else ``"nao"``.
        password: NAOqi password for ``tcps://``; default ``$LEGIBOT_PEPPER_PASSWORD``.
            Ignored (with a warning) over plain ``tcp://``, where it would travel in clear.
        limits: Command limits (Pepper's move-config defaults); speeds above the
            defaults are sent with a matching move config.
        control_dt: Nominal command period, s; the acceleration clamp never
            allows more change than ``max_accel * min(elapsed, control_dt)``.
        command_mode: :class:`CommandMode` (or its value, ``"move-to"`` / ``"velocity"``);
            ``MOVE_TO`` (default) makes every command self-limiting.
        move_to_lead: In ``MOVE_TO`` mode, seconds of motion each command covers before its
            braking starts, in (0, 1] s; more than the command period, so that the next command
            replaces it first (default 0.1 s: two periods at 20 Hz).
        brake_accel: In ``MOVE_TO`` mode, the braking acceleration of a moveTo that no successor
            replaced, m/s² (default: Pepper's largest MaxAccXY, 0.55).
        brake_alpha: The same for the yaw, rad/s² (default: Pepper's largest MaxAccTheta, 3.0).
        watchdog_timeout: Stop when no command arrived for this long, s.
        disable_autonomous_life: Set ``ALAutonomousLife`` to ``"disabled"`` before waking up.
        connect_timeout: Seconds for one connection attempt.
        call_timeout: Seconds for one ALMotion call before the link counts as down.
        reconnect_timeout: After this long without a link, :meth:`send` and
            :meth:`odom` raise :class:`PepperConnectionError`, s.
        backoff: ``(first, max)`` delay between reconnection attempts, s (doubling).
        resume_after_reconnect: If True, a reconnect holds the robot only until
            the next :meth:`odom` call; if False (default) until :meth:`resume`.
        clock: Monotonic time source for stamps and the watchdog, s (the ``clock`` attribute; settable).

    Raises:
        InputError: Bad URL or arguments, or ``tcps://`` without a password.
    """

    def __init__(self, url: str, *, user: str | None = None, password: str | None = None,
                 limits: RobotLimits | None = None, control_dt: float = 0.05,
                 command_mode: CommandMode | str = CommandMode.MOVE_TO, move_to_lead: float = 0.1,
                 brake_accel: float = BRAKE_ACCEL, brake_alpha: float = BRAKE_ALPHA, watchdog_timeout: float = 0.3,
                 disable_autonomous_life: bool = False, connect_timeout: float = 5.0,
                 call_timeout: float = 1.0, reconnect_timeout: float = 10.0,
                 backoff: tuple[float, float] = (0.1, 2.0), resume_after_reconnect: bool = False,
                 clock: Callable[[], float] = time.monotonic):
        self.url = parse_robot_url(url)
        self._scheme = self.url.split("://", 1)[0]
        try:
            self.command_mode = CommandMode(command_mode)
        except ValueError:
            raise InputError("command_mode", " or ".join(repr(m.value) for m in CommandMode), command_mode) from None
        for name, v, hi in (("brake_accel", brake_accel, BRAKE_ACCEL), ("brake_alpha", brake_alpha, BRAKE_ALPHA)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0.0 < v <= hi):
                raise InputError(name, f"a deceleration in (0, {hi}] (Pepper's maximum)", v)
        for name, v, hi in (("control_dt", control_dt, 1.0), ("move_to_lead", move_to_lead, 1.0),
                            ("watchdog_timeout", watchdog_timeout, 10.0),
                            ("connect_timeout", connect_timeout, 120.0), ("call_timeout", call_timeout, 60.0),
                            ("reconnect_timeout", reconnect_timeout, 3600.0)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0.0 < v <= hi):
                raise InputError(name, f"a duration in (0, {hi}] s", v)
        if not (len(backoff) == 2 and 0.0 < backoff[0] <= backoff[1] <= 60.0):
            raise InputError("backoff", "(first, max) delays with 0 < first ≤ max ≤ 60 s", backoff)
        self.limits = limits or RobotLimits()
        if not isinstance(self.limits, RobotLimits):
            raise InputError("limits", "a RobotLimits", type(self.limits).__name__)
        self.control_dt = float(control_dt)
        self.move_to_lead = float(move_to_lead)
        self.brake_accel = float(brake_accel)
        self.brake_alpha = float(brake_alpha)
        self.watchdog_timeout = float(watchdog_timeout)
        self.disable_autonomous_life = bool(disable_autonomous_life)
        self.connect_timeout = float(connect_timeout)
        self.call_timeout = float(call_timeout)
        self.reconnect_timeout = float(reconnect_timeout)
        self.backoff = (float(backoff[0]), float(backoff[1]))
        self.resume_after_reconnect = bool(resume_after_reconnect)
        self.clock = clock

        password = password if password is not None else os.environ.get(ENV_PASSWORD)
        user = user if user is not None else os.environ.get(ENV_USER)
        self._secret = _Secret(password) if password else None
        self._user = user or "nao"
        if self._scheme == "tcps" and self._secret is None:
            raise InputError(ENV_PASSWORD, f"a NAOqi password for {self.url} (argument or environment variable)")
        if self._scheme == "tcp" and self._secret is not None:
            log.warning("credentials ignored for %s: plain tcp:// would send them in clear; use tcps://", self.url)
            self._secret = None

        # move config sent with every move when the limits exceed Pepper's defaults
        cfg = []
        if self.limits.max_speed > PEPPER_BOUNDS["max_speed"][0]:
            cfg.append(["MaxVelXY", self.limits.max_speed])
        if self.limits.max_omega > PEPPER_BOUNDS["max_omega"][0]:
            cfg.append(["MaxVelTheta", self.limits.max_omega])
        if cfg:
            cfg += [["MaxAccXY", self.limits.max_accel], ["MaxAccTheta", self.limits.max_alpha]]
        self._move_config = cfg

        self._lock = threading.RLock()  # serialises qi calls and guards the state below
        self._session = None
        self._motion = None
        self._life = None
        self._link_up = threading.Event()
        self._closed = threading.Event()
        self._connected_once = False
        self._down_since: float | None = None
        self._thread: threading.Thread | None = None
        self._prev = (0.0, 0.0, 0.0)
        self._t_prev: float | None = None
        self._last_cmd_time: float | None = None
        self._stopped = True  # the last thing sent was a stop
        self._held: str | None = None  # reason the robot is held stopped ("reconnect"), or None
        self._fresh: dict[str, list[float]] = {}  # name -> [max_age, last time fed]
        self._stale_logged: set[str] = set()
        self._map_from_odom = (0.0, 0.0, 0.0)
        self._last_odom: Odom | None = None
        self._move_to_state = MoveToState.IDLE
        self._move_to_future = None  # the qi future of the moveTo in flight (MOVE_TO mode)
        self._t_posted = -math.inf  # when the last moveTo was posted, on ``clock``
        #: Every command actually sent, as ``(time s, vx, vy, ω)`` (the last 10 000; the watchdog thread's
        #: re-posts of the same command in MOVE_TO mode are not repeated here).
        self.history: collections.deque = collections.deque(maxlen=10_000)
        #: Counters: watchdog stops, reconnects, and (MOVE_TO mode) moveTos that ended by themselves.
        self.watchdog_stops = 0
        self.reconnects = 0
        self.self_stops = 0

    # ------------------------------------------------------------------------------------------------
    # connection
    def __repr__(self) -> str:
        return f"PepperDrive({self.url!r}, user={self._user!r}, password={'***' if self._secret else None})"

    def _redact(self, text: object) -> str:
        text = str(text)
        if self._secret is not None and self._secret.value:
            text = text.replace(self._secret.value, _REDACTED)
        return text

    def _open(self):
        """Open a session and fetch the services; returns (session, motion, life) or raises PepperConnectionError."""
        try:
            import qi
        except ImportError:
            raise ModuleNotFoundError(
                "PepperDrive needs the 'qi' package (NAOqi's Python SDK): pip install 'legibot_jax[pepper]'"
            ) from None
        session = qi.Session()
        if self._secret is not None:
            session.setClientAuthenticatorFactory(_AuthenticatorFactory(self._user, self._secret))
        ms = int(self.connect_timeout * 1000)
        try:
            fut = session.connect(self.url, _async=True)
            try:
                fut.value(ms)
            except RuntimeError as e:
                if not fut.isFinished():
                    fut.cancel()
                    raise PepperConnectionError(self.url, f"no answer within {self.connect_timeout:g} s "
                                                          "(is the robot on and on this network?)") from None
                reason = self._redact(e)
                hint = ""
                if "refused" in reason.lower():
                    hint = " (is NAOqi running there? Pepper listens on 9559 for tcp://, 9503 for tcps://)"
                elif "not found" in reason.lower():
                    hint = " (check the robot's IP address or host name)"
                raise PepperConnectionError(self.url, f"cannot connect: {reason}{hint}") from None
            try:
                motion = session.service("ALMotion", _async=True).value(ms)
            except RuntimeError as e:
                raise PepperConnectionError(self.url, f"connected, but no ALMotion service: {self._redact(e)}") from None
            try:
                life = session.service("ALAutonomousLife", _async=True).value(ms)
            except RuntimeError:
                life = None
        except BaseException:
            try:
                session.close()
            except RuntimeError:
                pass
            raise
        session.disconnected.connect(lambda reason=None, s=session: self._on_disconnected(s, reason))
        return session, motion, life

    def _call(self, proxy, method: str, *args):
        """Call ``proxy.method(*args)`` with :attr:`call_timeout`; raise _LinkDown if the link is gone."""
        if proxy is None:
            raise _LinkDown(method)
        try:
            return getattr(proxy, method)(*args, _async=True).value(int(self.call_timeout * 1000))
        except RuntimeError as e:
            session = self._session
            connected = False
            try:
                connected = session is not None and session.isConnected()
            except RuntimeError:
                pass
            if not connected or "Future timeout" in str(e) or "not connected" in str(e).lower():
                self._mark_down(f"{method} failed: {self._redact(e)}")
                raise _LinkDown(method) from None
            raise RuntimeError(f"Pepper at {self.url}: ALMotion.{method} failed: {self._redact(e)}") from None

    def _post(self, proxy, method: str, *args):
        """Start ``proxy.method(*args)`` without waiting (NAOqi's ``post``); returns its qi future."""
        if proxy is None:
            raise _LinkDown(method)
        try:
            return getattr(proxy, method)(*args, _async=True)
        except RuntimeError as e:
            self._mark_down(f"{method} failed: {self._redact(e)}")
            raise _LinkDown(method) from None

    def _setup_robot(self, motion, life) -> None:
        """Disable autonomous life (optional), wake up, keep collision protection on, stop."""
        def call(proxy, method, *args):
            return getattr(proxy, method)(*args, _async=True).value(int(max(self.call_timeout, 30.0) * 1000))

        try:
            if self.disable_autonomous_life:
                if life is None:
                    raise PepperConnectionError(self.url, "ALAutonomousLife is not available to disable")
                if call(life, "getState") != "disabled":
                    call(life, "setState", "disabled")
                    log.info("%s: autonomous life disabled", self.url)
            if not call(motion, "robotIsWakeUp"):
                call(motion, "wakeUp")
                log.info("%s: robot woken up", self.url)
            try:
                call(motion, "setExternalCollisionProtectionEnabled", "Move", True)
            except RuntimeError as e:
                log.warning("%s: could not enable move collision protection: %s", self.url, self._redact(e))
            call(motion, "move", 0.0, 0.0, 0.0)
            call(motion, "stopMove")
        except RuntimeError as e:
            raise PepperConnectionError(self.url, f"robot setup failed: {self._redact(e)}") from None

    def probe(self) -> None:
        """Check that NAOqi answers at :attr:`url` with an ``ALMotion`` service, without touching the robot.

        Opens a session (with the credentials, for ``tcps://``), looks ``ALMotion`` up and closes
        the session again: no wake-up, no command. ``legibot run`` calls it before compiling the
        planner, so that a wrong URL is reported at once.

        Raises:
            PepperConnectionError: The robot cannot be reached; the message names the URL and the cause.
            ModuleNotFoundError: The ``qi`` package is not installed.
        """
        session, _, _ = self._open()
        try:
            session.close()
        except RuntimeError:
            pass

    def connect(self) -> "PepperDrive":
        """Connect, wake the robot up (robot stopped) and start the watchdog thread.

        Raises:
            PepperConnectionError: The robot cannot be reached; the message names the URL.
            ModuleNotFoundError: The ``qi`` package is not installed.
        """
        if self._closed.is_set():
            raise PepperConnectionError(self.url, "this PepperDrive was closed; make a new one")
        if self._link_up.is_set():
            return self
        session, motion, life = self._open()
        try:
            self._setup_robot(motion, life)
        except BaseException:
            session.close()
            raise
        with self._lock:
            self._session, self._motion, self._life = session, motion, life
            self._prev, self._t_prev, self._stopped = (0.0, 0.0, 0.0), None, True
            self._move_to_transition("stop")
            self._last_cmd_time = self.clock()
            self._down_since = None
            self._connected_once = True
            self._link_up.set()
        log.info("connected to Pepper at %s", self.url)
        if self._thread is None:
            self._thread = threading.Thread(target=self._supervise, name="pepper-watchdog", daemon=True)
            self._thread.start()
        return self

    @property
    def connected(self) -> bool:
        """Whether the link to NAOqi is up."""
        return self._link_up.is_set()

    @property
    def held(self) -> bool:
        """Whether the robot is held stopped (after a reconnect) until :meth:`resume`."""
        return self._held is not None

    def _on_disconnected(self, session, reason=None) -> None:
        # Called on a qi thread: only flip flags. Ignore sessions already replaced (or closed by us).
        if not self._closed.is_set() and session is self._session:
            self._mark_down(f"disconnected ({self._redact(reason)})")

    def _mark_down(self, reason: str) -> None:
        if self._link_up.is_set():
            self._link_up.clear()
            self._down_since = self.clock()
            log.warning("lost the link to Pepper at %s: %s; reconnecting", self.url, reason)

    def _reconnect_loop(self) -> None:
        delay = self.backoff[0]
        attempt = 0
        while not self._closed.is_set() and not self._link_up.is_set():
            attempt += 1
            try:
                session, motion, life = self._open()
                self._setup_robot(motion, life)  # ends with move(0, 0, 0) + stopMove()
            except PepperConnectionError as e:
                log.info("reconnect attempt %d to %s failed: %s; next in %.1f s", attempt, self.url,
                         str(e).split(": ", 1)[-1], delay)
                if self._closed.wait(delay):
                    return
                delay = min(2.0 * delay, self.backoff[1])
                continue
            old = None
            with self._lock:
                old = self._session
                self._session, self._motion, self._life = session, motion, life
                self._prev, self._t_prev, self._stopped = (0.0, 0.0, 0.0), None, True
                self._move_to_transition("stop")  # the old session's moveTo is gone with it
                self._held = "reconnect"
                self._down_since = None
                self.reconnects += 1
                self._link_up.set()
            try:
                if old is not None:
                    old.close()
            except RuntimeError:
                pass
            log.warning("reconnected to Pepper at %s after %d attempt(s); robot stopped and held until %s",
                        self.url, attempt,
                        "fresh odometry is read (--resume-after-reconnect)" if self.resume_after_reconnect else
                        "resume() is called (with `legibot run`, pass --resume-after-reconnect to resume "
                        "once fresh odometry is read)")

    def _supervise(self) -> None:
        """Watchdog, moveTo refresh and reconnection thread.

        In MOVE_TO mode it also re-posts the moveTo of the last command whenever none was posted
        for ``control_dt``, as long as that command is fresh (younger than ``watchdog_timeout``):
        a control loop that runs late (a slow replan) then does not make the robot brake, while
        a frozen process (this thread freezes with it) or a dead link still lets it stop by itself.
        """
        period = min(0.02, self.watchdog_timeout / 5.0)
        while not self._closed.wait(period):
            if not self._link_up.is_set():
                self._reconnect_loop()
                continue
            now = self.clock()
            with self._lock:
                if self._stopped or self._last_cmd_time is None:
                    continue
                silent = now - self._last_cmd_time
                stale = self._stale_channels(now)
                if silent > self.watchdog_timeout or stale:
                    why = (f"no command for {silent:.2f} s (limit {self.watchdog_timeout:g} s)" if not stale
                           else f"stale input: {', '.join(stale)}")
                    log.warning("watchdog: %s; stopping Pepper at %s", why, self.url)
                    self.watchdog_stops += 1
                    self._stop_locked()
                elif (self.command_mode is CommandMode.MOVE_TO and self._held is None
                      and now - self._t_posted >= self.control_dt):
                    self._refresh_move_to_locked()

    def _refresh_move_to_locked(self) -> None:
        """Re-post the moveTo of the last command sent (MOVE_TO mode; lock held); stop on a robot error."""
        try:
            self._send_move_to(self._prev)
        except _LinkDown:
            pass
        except RuntimeError as e:
            log.error("%s; stopping", e)
            self._stop_locked()

    # ------------------------------------------------------------------------------------------------
    # freshness of other inputs
    def require_fresh(self, name: str, max_age: float) -> None:
        """Stop the robot whenever ``name`` was not :meth:`mark_fresh`-ed within ``max_age`` seconds.

        Use it for the planner and perception: the watchdog then stops the robot
        when either goes stale, and :meth:`send` refuses to move until it is fresh.
        The clock for ``name`` starts now.
        """
        if isinstance(max_age, bool) or not isinstance(max_age, (int, float)) or not max_age > 0:
            raise InputError(f"require_fresh({name!r}).max_age", "a duration > 0 s", max_age)
        with self._lock:
            self._fresh[name] = [float(max_age), self.clock()]

    def mark_fresh(self, name: str) -> None:
        """Record that input ``name`` (registered with :meth:`require_fresh`) is fresh now."""
        with self._lock:
            if name in self._fresh:
                self._fresh[name][1] = self.clock()
                self._stale_logged.discard(name)

    def _stale_channels(self, now: float) -> list[str]:
        return [n for n, (age, last) in self._fresh.items() if now - last > age]

    # ------------------------------------------------------------------------------------------------
    # the Drive protocol
    def _check_link(self) -> bool:
        """True if the link is up; False if down within reconnect_timeout; raises after it."""
        if self._closed.is_set():
            raise PepperConnectionError(self.url, "the drive is closed")
        if not self._connected_once:
            raise PepperConnectionError(self.url, "not connected; call connect() or use 'with PepperDrive(...)'")
        if self._link_up.is_set():
            return True
        down = self._down_since
        if down is not None and self.clock() - down > self.reconnect_timeout:
            raise PepperConnectionError(self.url, f"link down for more than {self.reconnect_timeout:g} s")
        return False

    def send(self, cmd: CmdVel) -> None:
        """Send a robot-frame velocity command, clamped to :attr:`limits`.

        Dropped (robot untouched) while the link is down; turned into a stop
        while the robot is held after a reconnect or an input is stale.

        Raises:
            PepperConnectionError: The link has been down longer than ``reconnect_timeout``.
        """
        if not isinstance(cmd, CmdVel):
            raise InputError("cmd", "a CmdVel", type(cmd).__name__)
        now = self.clock()
        with self._lock:
            self._last_cmd_time = now
            if not self._check_link():
                return
            if self._held is not None:
                if not self._stopped:
                    self._stop_locked()
                return
            stale = self._stale_channels(now)
            if stale:
                new = [n for n in stale if n not in self._stale_logged]
                if new:
                    log.warning("refusing to move Pepper: stale input %s", ", ".join(new))
                    self._stale_logged.update(new)
                if not self._stopped:
                    self._stop_locked()
                return
            dt = self.control_dt if self._t_prev is None else min(max(now - self._t_prev, 0.0), self.control_dt)
            v = self.limits.clamp((cmd.vx, cmd.vy, cmd.wz), self._prev, dt)
            try:
                if self.command_mode is CommandMode.MOVE_TO:
                    self._send_move_to(v)
                else:
                    self._send_velocity(v)
            except _LinkDown:
                return
            self._prev, self._t_prev = v, now
            self._stopped = False
            self.history.append((now,) + tuple(v))

    def _send_velocity(self, v: tuple[float, float, float]) -> None:
        """VELOCITY mode: ``move(vx, vy, ω[, config])``, acknowledged. Call with the lock held."""
        if self._move_config:
            self._call(self._motion, "move", v[0], v[1], v[2], self._move_config)
        else:
            self._call(self._motion, "move", v[0], v[1], v[2])

    def _send_move_to(self, v: tuple[float, float, float]) -> None:
        """MOVE_TO mode: post the self-limiting moveTo for ``v``, replacing the one in flight (lock held)."""
        self._move_to_transition("poll")
        (x, y, theta), config = self_limiting_move_to(v, self.move_to_lead, self.brake_accel, self.brake_alpha)
        self._move_to_future = self._post(self._motion, "moveTo", x, y, theta, config)
        self._t_posted = self.clock()
        self._move_to_transition("posted")

    def _move_to_transition(self, event: str) -> MoveToState:
        """The MOVE_TO channel's transitions (see :class:`MoveToState`), in one place. Lock held.

        Events: ``"posted"`` (a moveTo was just sent), ``"poll"`` (look at the one in flight),
        ``"stop"`` (stopped, reconnected or closed: forget it).

        Raises:
            RuntimeError: On ``"poll"``, the robot refused the last moveTo (not a link failure).
        """
        fut = self._move_to_future
        if event == "stop":
            self._move_to_future, self._move_to_state = None, MoveToState.IDLE
        elif event == "posted":
            self._move_to_state = MoveToState.RUNNING
        elif event == "poll" and self._move_to_state is MoveToState.RUNNING and fut is not None and fut.isFinished():
            if fut.hasError():
                err = self._redact(fut.error())
                self._move_to_future, self._move_to_state = None, MoveToState.IDLE
                if "not connected" in err.lower() or not self._session_connected():
                    self._mark_down(f"moveTo failed: {err}")
                    raise _LinkDown("moveTo")
                raise RuntimeError(f"Pepper at {self.url}: ALMotion.moveTo failed: {err}")
            if fut.value() is True:  # reached its goal before a successor came: the robot stopped by itself
                self._move_to_state = MoveToState.RAN_OUT
                self.self_stops += 1
                log.info("Pepper at %s: a moveTo ran out before the next command; the robot stopped by itself",
                         self.url)
            else:  # interrupted or refused, but not by this drive (which replaces or stops only after polling)
                self._move_to_future, self._move_to_state = None, MoveToState.IDLE
                log.warning("Pepper at %s: a moveTo was interrupted or refused on the robot (another move command, "
                            "or the robot is not awake)", self.url)
        return self._move_to_state

    def _session_connected(self) -> bool:
        try:
            return self._session is not None and self._session.isConnected()
        except RuntimeError:
            return False

    @property
    def move_to_state(self) -> MoveToState:
        """The state of the MOVE_TO command channel, brought up to date (``IDLE`` in VELOCITY mode)."""
        with self._lock:
            try:
                return self._move_to_transition("poll")
            except (RuntimeError, _LinkDown):
                return self._move_to_state

    def _stop_locked(self) -> bool:
        """move(0, 0, 0) + stopMove(); returns whether the robot acknowledged. Call with the lock held."""
        self._prev, self._t_prev = (0.0, 0.0, 0.0), self.clock()
        self._stopped = True
        try:
            self._move_to_transition("poll")  # count a moveTo that already ran out
        except (RuntimeError, _LinkDown):
            pass
        self._move_to_transition("stop")  # move(0, 0, 0) interrupts a moveTo in flight
        if not self._link_up.is_set():
            return False
        try:
            self._call(self._motion, "move", 0.0, 0.0, 0.0)
            self._call(self._motion, "stopMove")
        except _LinkDown:
            log.error("could not stop Pepper at %s: the link is down", self.url)
            return False
        except RuntimeError as e:
            log.error("could not stop Pepper at %s: %s", self.url, self._redact(e))
            return False
        self.history.append((self._t_prev, 0.0, 0.0, 0.0))
        return True

    def stop(self) -> bool:
        """Stop now: ``move(0, 0, 0)`` then ``stopMove()``. Never raises.

        Returns:
            Whether the robot acknowledged the stop (False while the link is down).
        """
        with self._lock:
            return self._stop_locked()

    def resume(self) -> None:
        """Release the hold placed after a reconnect; the next :meth:`send` moves the robot."""
        with self._lock:
            if self._held is not None:
                log.info("Pepper at %s: hold released", self.url)
            self._held = None

    def anchor(self, xy, yaw: float) -> None:
        """Declare that the robot is now at ``(xy, yaw)`` in the map frame (sets map → odom).

        Raises:
            PepperConnectionError: The link is down.
        """
        xy = np.asarray(xy, dtype=float).reshape(2)
        if not (np.all(np.isfinite(xy)) and math.isfinite(yaw)):
            raise InputError("anchor", "a finite pose", (xy.tolist(), yaw))
        with self._lock:
            if not self._check_link():
                raise PepperConnectionError(self.url, "cannot anchor while the link is down")
            try:
                ox, oy, oyaw = self._call(self._motion, "getRobotPosition", True)
            except _LinkDown:
                raise PepperConnectionError(self.url, "cannot anchor while the link is down") from None
            dyaw = float(yaw) - oyaw
            c, s = math.cos(dyaw), math.sin(dyaw)
            self._map_from_odom = (xy[0] - (c * ox - s * oy), xy[1] - (s * ox + c * oy), dyaw)

    @property
    def map_from_odom(self) -> tuple[float, float, float]:
        """The ``map → odom`` transform ``(x, y, yaw)`` set by :meth:`anchor` (identity by default)."""
        return self._map_from_odom

    def odom(self) -> Odom:
        """Odometry in the map frame: ``getRobotPosition(True)`` and ``getRobotVelocity()``.

        While the link is down this returns the last odometry (its stamp does not advance).

        Raises:
            PepperConnectionError: Never connected, or the link has been down longer than ``reconnect_timeout``.
        """
        with self._lock:
            if not self._check_link():
                if self._last_odom is None:
                    raise PepperConnectionError(self.url, "no odometry yet and the link is down")
                return self._last_odom
            try:
                x, y, th = self._call(self._motion, "getRobotPosition", True)
                vx, vy, wz = self._call(self._motion, "getRobotVelocity")
            except _LinkDown:
                if self._last_odom is None:
                    raise PepperConnectionError(self.url, "no odometry yet and the link is down") from None
                return self._last_odom
            stamp = self.clock()
            px, py, yaw = se2_compose(self._map_from_odom, (x, y, th))
            xy = np.array([px, py])
            cy, sy = math.cos(yaw), math.sin(yaw)
            vel = np.array([cy * vx - sy * vy, sy * vx + cy * vy])
            self._last_odom = Odom(stamp, xy, yaw, vel, float(wz))
            if self._held == "reconnect" and self.resume_after_reconnect:
                log.info("Pepper at %s: fresh odometry after reconnect; hold released", self.url)
                self._held = None
            return self._last_odom

    # ------------------------------------------------------------------------------------------------
    # lifetime
    def close(self) -> None:
        """Stop the robot, stop the watchdog and close the session. Idempotent."""
        if self._closed.is_set():
            return
        with self._lock:
            if self._link_up.is_set():
                self._stop_locked()
            self._closed.set()
            self._move_to_transition("stop")
            session, self._session, self._motion, self._life = self._session, None, None, None
            self._link_up.clear()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=self.connect_timeout + 1.0)
        if session is not None:
            try:
                session.close()
            except RuntimeError:
                pass

    def __enter__(self) -> "PepperDrive":
        return self.connect()

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is not None:
            log.warning("stopping Pepper at %s because of %s", self.url, exc_type.__name__)
        self.close()  # stops the robot first
        return False
