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
* **Reconnect** with exponential backoff after the link drops, on a thread of its own (not the
  watchdog's). A drop is what qi reports: the session's ``disconnected`` signal, ``ALMotion``
  unregistered, or a call whose future is still running after ``call_timeout``, never the text of an
  error. After a reconnect the robot is stopped and *held*: commands are refused until
  :meth:`resume` (or, with ``resume_after_reconnect=True``, until the caller has
  read fresh odometry). The command in flight before the drop is never replayed.

The parts: :class:`PepperLink` (the connection: session, services, loss detection, the reconnect
thread), :class:`Watchdog` (its thread and the deadlines) and :class:`PepperDrive` (command shaping and
the refusals that keep the robot safe). Where the drive stands is one :class:`LinkState`, changed only
through :func:`link_transition`, whose whole table is :data:`TRANSITIONS`.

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
from legibot_jax.control.limits import PEPPER_BOUNDS, RobotLimits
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
    """Internal: a qi call could not be made or answered because the link is gone."""


# ---- the link's state machine -------------------------------------------------------------------------

class LinkState(enum.Enum):
    """Where a :class:`PepperDrive` stands with its robot (see :data:`TRANSITIONS`, :func:`link_transition`).

    It replaces six flags of earlier versions (link up, closed, connected once, down since, held,
    stopped): each combination that could occur is one state here.
    """

    DISCONNECTED = "disconnected"  # made, never connected (or the first connect failed): nothing can be sent
    CONNECTING = "connecting"  # connect() is opening the session and waking the robot up
    STOPPED = "stopped"  # link up, the last thing sent was a stop: the next command moves the robot
    MOVING = "moving"  # link up, a motion command is in effect: the watchdog is armed
    HELD = "held"  # link up again after a reconnect, robot stopped: commands refused until resume()
    DOWN = "down"  # link lost: commands dropped, the reconnect thread retries with backoff
    CLOSED = "closed"  # close() was called (terminal)


class LinkEvent(enum.Enum):
    """What happens to a :class:`PepperDrive`; :func:`link_transition` maps (state, event) to the next state."""

    CONNECT = "connect"  # connect() starts
    CONNECTED = "connected"  # the session is open and the robot awake and stopped
    CONNECT_FAILED = "connect-failed"  # connect() raised
    SENT = "sent"  # a motion command went out
    STOPPED = "stopped"  # a stop went out (watchdog, stale input, stop(), leaving the with block)
    LOST = "lost"  # qi said the link is gone: the session's disconnected signal, ALMotion unregistered,
    #                or a call's future did not finish within call_timeout
    RECONNECTED = "reconnected"  # the reconnect thread opened a new session (the robot is stopped by the setup)
    RESUMED = "resumed"  # resume(), or fresh odometry with resume_after_reconnect
    CLOSE = "close"  # close()


_S, _E = LinkState, LinkEvent

#: Every transition of the link, in one table: ``(state, event) → next state``. Every pair not listed
#: leaves the state as it is (a stop while down or held, a second LOST, anything after CLOSED).
TRANSITIONS: dict[tuple[LinkState, LinkEvent], LinkState] = {
    (_S.DISCONNECTED, _E.CONNECT): _S.CONNECTING,
    (_S.CONNECTING, _E.CONNECTED): _S.STOPPED,
    (_S.CONNECTING, _E.CONNECT_FAILED): _S.DISCONNECTED,
    (_S.STOPPED, _E.SENT): _S.MOVING,
    (_S.MOVING, _E.STOPPED): _S.STOPPED,
    (_S.STOPPED, _E.LOST): _S.DOWN,
    (_S.MOVING, _E.LOST): _S.DOWN,
    (_S.HELD, _E.LOST): _S.DOWN,
    (_S.DOWN, _E.RECONNECTED): _S.HELD,  # never straight back to MOVING: the command in flight is not replayed
    (_S.HELD, _E.RESUMED): _S.STOPPED,
    **{(s, _E.CLOSE): _S.CLOSED for s in LinkState if s is not _S.CLOSED},
}

#: States in which the link is up (qi calls can be made).
LINK_UP = frozenset({_S.STOPPED, _S.MOVING, _S.HELD})


def link_transition(state: LinkState, event: LinkEvent) -> LinkState:
    """The next state of the link after ``event`` (pure: the whole state machine is :data:`TRANSITIONS`).

    ::

        DISCONNECTED ─connect→ CONNECTING ─connected→ STOPPED ⇄ MOVING   (sent / stopped)
              ↑                     │                    │         │
              └──connect-failed─────┘                   lost      lost
                                                         ↓         ↓
                       STOPPED ←resumed─ HELD ←reconnected─ DOWN ←lost─ HELD
        any ─close→ CLOSED

    Args:
        state: The current state.
        event: What happened.

    Returns:
        The next state (``state`` itself for a pair the table does not list).
    """
    return TRANSITIONS.get((state, event), state)


# ---- the connection -----------------------------------------------------------------------------------

class PepperLink:
    """The connection: a qi session to NAOqi, its service handles, link-loss detection and reconnection.

    The link is lost when qi says so, never by reading error text: the session's ``disconnected``
    signal, its ``serviceUnregistered`` signal for ``ALMotion``, or a call whose future is still
    running after ``call_timeout`` (:class:`qi.FutureState`). A call that finished with an error while
    the session is connected and ALMotion registered is the robot's refusal (a ``RuntimeError``).

    Reconnection runs on its own thread (``pepper-reconnect``), not on the watchdog's: it waits until
    the link is lost, then opens a new session with exponential backoff and hands it over with
    ``on_reconnected(session, motion, life)``.

    Args:
        url: The normalised robot URL.
        user: NAOqi user (``tcps://``).
        secret: The password, or None.
        connect_timeout: Seconds for one connection attempt.
        call_timeout: Seconds for one call before the link counts as lost.
        disable_autonomous_life: Disable ``ALAutonomousLife`` in :meth:`setup_robot`.
        backoff: ``(first, max)`` delays between reconnection attempts, s.
        on_lost: ``on_lost(reason)``, called once per lost session, from any thread (a qi thread for a
            signal): it must not block on I/O.
        on_reconnected: ``on_reconnected(session, motion, life, attempts)``, called on the reconnect thread.
    """

    def __init__(self, url: str, user: str, secret: "_Secret | None", *, connect_timeout: float, call_timeout: float,
                 disable_autonomous_life: bool, backoff: tuple[float, float],
                 on_lost: Callable[[str], None], on_reconnected: Callable[..., None]):
        self.url = url
        self._user = user
        self._secret = secret
        self.connect_timeout = connect_timeout
        self.call_timeout = call_timeout
        self.disable_autonomous_life = disable_autonomous_life
        self.backoff = backoff
        self._on_lost = on_lost
        self._on_reconnected = on_reconnected
        self.session = None
        self.motion = None
        self.life = None
        self._session_lost = False  # qi reported the current session lost (reset by adopt)
        self._lost_lock = threading.Lock()
        self._wake = threading.Event()  # set when the link is lost (or on close): the reconnect thread runs
        self._closing = threading.Event()
        self._thread: threading.Thread | None = None

    def redact(self, text: object) -> str:
        """``text`` with the password replaced by ``***``."""
        text = str(text)
        if self._secret is not None and self._secret.value:
            text = text.replace(self._secret.value, _REDACTED)
        return text

    # -- sessions
    def open(self):
        """Open a session and fetch the services; returns ``(session, motion, life)``.

        Raises:
            PepperConnectionError: The robot cannot be reached; the message names the URL and the cause.
            ModuleNotFoundError: The ``qi`` package is not installed.
        """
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
            state = fut.wait(ms)
            if state == qi.FutureState.Running:
                fut.cancel()
                raise PepperConnectionError(self.url, f"no answer within {self.connect_timeout:g} s "
                                                      "(is the robot on and on this network?)")
            if state != qi.FutureState.FinishedWithValue:
                reason = self.redact(fut.error() if fut.hasError() else state)
                hint = ""  # the hints only word the message; the failure itself is the future's state
                if "refused" in reason.lower():
                    hint = " (is NAOqi running there? Pepper listens on 9559 for tcp://, 9503 for tcps://)"
                elif "not found" in reason.lower():
                    hint = " (check the robot's IP address or host name)"
                raise PepperConnectionError(self.url, f"cannot connect: {reason}{hint}")
            fut = session.service("ALMotion", _async=True)
            if fut.wait(ms) != qi.FutureState.FinishedWithValue:
                reason = self.redact(fut.error()) if fut.hasError() else "no answer"
                raise PepperConnectionError(self.url, f"connected, but no ALMotion service: {reason}")
            motion = fut.value()
            fut = session.service("ALAutonomousLife", _async=True)
            life = fut.value() if fut.wait(ms) == qi.FutureState.FinishedWithValue else None
        except BaseException:
            try:
                session.close()
            except RuntimeError:
                pass
            raise
        session.disconnected.connect(lambda reason=None, s=session: self._lost(s, f"disconnected ({self.redact(reason)})"))
        session.serviceUnregistered.connect(
            lambda sid=None, name=None, s=session: name == "ALMotion" and self._lost(s, "ALMotion unregistered"))
        return session, motion, life

    def setup_robot(self, motion, life) -> None:
        """Disable autonomous life (optional), wake up, keep collision protection on, stop.

        Raises:
            PepperConnectionError: A setup call failed.
        """
        def call(proxy, method, *args):
            return _wait(proxy, method, args, max(self.call_timeout, 30.0))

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
                log.warning("%s: could not enable move collision protection: %s", self.url, self.redact(e))
            call(motion, "move", 0.0, 0.0, 0.0)
            call(motion, "stopMove")
        except RuntimeError as e:
            raise PepperConnectionError(self.url, f"robot setup failed: {self.redact(e)}") from None

    def adopt(self, session, motion, life):
        """Make ``session`` the current one; returns the previous session (to be closed by the caller)."""
        with self._lost_lock:
            old, self.session, self.motion, self.life = self.session, session, motion, life
            self._session_lost = False
        return old

    def _lost(self, session, reason: str) -> None:
        """qi reported ``session`` lost (a signal, or a call's future state): tell the drive once, wake the reconnect."""
        with self._lost_lock:
            if session is not self.session or self._session_lost or self._closing.is_set():
                return  # a replaced or closed session is no news, and a lost one is reported once
            self._session_lost = True
        self._on_lost(reason)
        self._wake.set()

    def is_lost(self, session=None) -> bool:
        """Whether ``session`` (default: the current one) is lost: replaced, reported lost by qi, or not connected."""
        session = self.session if session is None else session
        if session is None or session is not self.session or self._session_lost:
            return True
        try:
            return not session.isConnected()
        except RuntimeError:
            return True

    # -- calls
    def call(self, method: str, *args):
        """``ALMotion.method(*args)``, answered within ``call_timeout``.

        Raises:
            _LinkDown: The link is lost (reported to ``on_lost``).
            RuntimeError: The robot refused the call (the link is up).
        """
        session, proxy = self.session, self.motion
        self._check_usable(session, proxy, method)
        import qi

        fut = getattr(proxy, method)(*args, _async=True)
        state = fut.wait(int(self.call_timeout * 1000))
        if state == qi.FutureState.FinishedWithValue:
            return fut.value()
        if state == qi.FutureState.Running:
            fut.cancel()
            self._lost(session, f"{method} got no answer within {self.call_timeout:g} s")
            raise _LinkDown(method)
        self.check_failure(session, method, fut)
        raise RuntimeError(f"Pepper at {self.url}: ALMotion.{method} failed: {self.redact(_failure(fut))}")

    def post(self, method: str, *args):
        """Start ``ALMotion.method(*args)`` without waiting (NAOqi's ``post``); returns its qi future.

        Raises:
            _LinkDown: The link is lost.
        """
        session, proxy = self.session, self.motion
        self._check_usable(session, proxy, method)
        try:
            return getattr(proxy, method)(*args, _async=True)
        except RuntimeError as e:  # the proxy could not even send: the session is gone
            self._lost(session, f"{method} could not be sent: {self.redact(e)}")
            raise _LinkDown(method) from None

    def _check_usable(self, session, proxy, method: str) -> None:
        """Raise :class:`_LinkDown` (reporting the loss) unless ``session`` is the current, connected one."""
        if proxy is None:
            raise _LinkDown(method)
        if self.is_lost(session):
            self._lost(session, f"{method}: the session is not connected")
            raise _LinkDown(method)

    def check_failure(self, session, method: str, fut) -> None:
        """A call on ``session`` finished with an error: raise :class:`_LinkDown` if the link is why.

        The session's own state decides (its signals and ``isConnected()``), not the error's text. qi
        may fail a pending call a moment before it emits ``disconnected``, so a failure on a session
        that still looks connected waits up to 0.1 s for the signal before it counts as the robot's.
        """
        t_end = time.monotonic() + min(0.1, self.call_timeout)
        while True:
            if session is not self.session or self.is_lost(session):
                self._lost(session, f"{method} failed: {self.redact(_failure(fut))}")
                raise _LinkDown(method)
            if time.monotonic() >= t_end:
                return
            time.sleep(0.005)

    # -- reconnection
    def start_reconnector(self) -> None:
        """Start the reconnect thread (once)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._reconnect_forever, name="pepper-reconnect", daemon=True)
            self._thread.start()

    def _reconnect_forever(self) -> None:
        while True:
            self._wake.wait()
            if self._closing.is_set():
                return
            self._wake.clear()
            self._reconnect_once()

    def _reconnect_once(self) -> None:
        """Reconnect with backoff: the first attempt after ``backoff[0]``, then doubling up to ``backoff[1]``."""
        delay, attempt = self.backoff[0], 0
        while not self._closing.wait(delay if attempt == 0 else 0.0):
            attempt += 1
            try:
                session, motion, life = self.open()
                self.setup_robot(motion, life)  # ends with move(0, 0, 0) + stopMove()
            except PepperConnectionError as e:
                delay = min(2.0 * delay, self.backoff[1])
                log.info("reconnect attempt %d to %s failed: %s; next in %.1f s", attempt, self.url,
                         str(e).split(": ", 1)[-1], delay)
                if self._closing.wait(delay):
                    return
                continue
            if self._closing.is_set():
                _close_quietly(session)
                return
            self._on_reconnected(session, motion, life, attempt)
            return

    def close(self) -> None:
        """Stop the reconnect thread and close the session (the drive has stopped the robot first)."""
        self._closing.set()
        self._wake.set()
        session = self.adopt(None, None, None)
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=self.connect_timeout + 1.0)
        _close_quietly(session)


def _wait(proxy, method: str, args: tuple, timeout: float):
    """``proxy.method(*args)`` within ``timeout`` s; a failure or a timeout is a RuntimeError (set-up calls)."""
    import qi

    fut = getattr(proxy, method)(*args, _async=True)
    state = fut.wait(int(timeout * 1000))
    if state == qi.FutureState.FinishedWithValue:
        return fut.value()
    if state == qi.FutureState.Running:
        fut.cancel()
        raise RuntimeError(f"{method}: no answer within {timeout:g} s")
    raise RuntimeError(f"{method}: {_failure(fut)}")


def _failure(fut) -> str:
    """What a finished, unsuccessful qi future says: its error, or that it was cancelled."""
    return str(fut.error()) if fut.hasError() else ("cancelled" if fut.isCanceled() else "no value")


def _close_quietly(session) -> None:
    if session is not None:
        try:
            session.close()
        except RuntimeError:
            pass


# ---- the watchdog -------------------------------------------------------------------------------------

class Watchdog:
    """Deadlines on the commands and on registered inputs, checked by a background thread.

    The thread (``pepper-watchdog``) calls ``on_tick()`` every ``period`` seconds until :meth:`stop`;
    the drive's tick asks :meth:`expired` whether to stop the robot and refreshes the moveTo. All
    methods take ``now`` on the drive's clock and are called with the drive's lock held.

    Args:
        timeout: Stop when no command was :meth:`feed`-ed for this long, s.
        on_tick: Called on the watchdog thread every ``period``.
        period: s (default ``min(0.02, timeout / 5)``).
    """

    def __init__(self, timeout: float, on_tick: Callable[[], None], period: float | None = None):
        self.timeout = float(timeout)
        self.period = min(0.02, self.timeout / 5.0) if period is None else float(period)
        self._on_tick = on_tick
        self.last_command: float | None = None
        self._channels: dict[str, list[float]] = {}  # name -> [max_age, last time fed]
        self._stale_logged: set[str] = set()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def feed(self, now: float) -> None:
        """A command arrived at ``now``."""
        self.last_command = now

    def require(self, name: str, max_age: float, now: float) -> None:
        """Watch input ``name`` from ``now`` on: stale when not :meth:`mark`-ed within ``max_age`` s."""
        self._channels[name] = [float(max_age), now]

    def mark(self, name: str, now: float) -> None:
        """Input ``name`` is fresh at ``now`` (ignored unless :meth:`require`-d)."""
        if name in self._channels:
            self._channels[name][1] = now
            self._stale_logged.discard(name)

    def stale(self, now: float) -> list[str]:
        """The watched inputs older than their ``max_age`` at ``now``."""
        return [n for n, (age, last) in self._channels.items() if now - last > age]

    def newly_stale(self, now: float) -> list[str]:
        """:meth:`stale` inputs not reported by this method since they were last fresh (log each once)."""
        new = [n for n in self.stale(now) if n not in self._stale_logged]
        self._stale_logged.update(new)
        return new

    def expired(self, now: float) -> str | None:
        """Why the robot must stop at ``now`` (no command for ``timeout``, or a stale input), or None."""
        if self.last_command is None:
            return None
        silent = now - self.last_command
        stale = self.stale(now)
        if stale:
            return f"stale input: {', '.join(stale)}"
        if silent > self.timeout:
            return f"no command for {silent:.2f} s (limit {self.timeout:g} s)"
        return None

    def start(self) -> None:
        """Start the thread (once)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="pepper-watchdog", daemon=True)
            self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            self._on_tick()

    def stop(self, join_timeout: float = 2.0) -> None:
        """Stop the thread (from any thread but its own, it is joined)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=join_timeout)


# ---- the drive ----------------------------------------------------------------------------------------

class PepperDrive:
    """A :class:`~legibot_jax.robot.drive.Drive` for Pepper's base over NAOqi.

    Three parts: the connection (:class:`PepperLink`: session, services, link loss from qi's
    signals and future states, the reconnect thread), the :class:`Watchdog` (its thread and
    deadlines), and the drive itself (this class: command shaping, the refusals that keep the
    robot safe, odometry). Where the drive stands is one :class:`LinkState` (:attr:`state`),
    changed only by :func:`link_transition` over the :data:`TRANSITIONS` table:

    ============  ==============================================================  =========================
    state         meaning                                                         left by
    ============  ==============================================================  =========================
    DISCONNECTED  made, not connected; every call raises ``PepperConnectionError``  connect → CONNECTING
    CONNECTING    connect() opens the session, wakes the robot up                 connected → STOPPED,
                                                                                  connect-failed → DISCONNECTED
    STOPPED       link up, the last thing sent was a stop                         sent → MOVING, lost → DOWN
    MOVING        link up, a command is in effect; the watchdog is armed          stopped → STOPPED, lost → DOWN
    DOWN          link lost: commands are dropped, odometry is the last one       reconnected → HELD
                  read; after ``reconnect_timeout`` both raise
    HELD          reconnected, robot stopped; commands become stops until         resumed → STOPPED, lost → DOWN
                  resume() (or fresh odometry with ``resume_after_reconnect``)
    CLOSED        close() was called (from any state)                             —
    ============  ==============================================================  =========================

    In ``MOVE_TO`` mode the command channel has its own small machine, :class:`MoveToState`.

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
        scheme = self.url.split("://", 1)[0]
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
        self.reconnect_timeout = float(reconnect_timeout)
        self.resume_after_reconnect = bool(resume_after_reconnect)
        self.clock = clock

        password = password if password is not None else os.environ.get(ENV_PASSWORD)
        user = user if user is not None else os.environ.get(ENV_USER)
        self._secret = _Secret(password) if password else None
        self._user = user or "nao"
        if scheme == "tcps" and self._secret is None:
            raise InputError(ENV_PASSWORD, f"a NAOqi password for {self.url} (argument or environment variable)")
        if scheme == "tcp" and self._secret is not None:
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

        self._lock = threading.RLock()  # serialises qi calls and guards the drive's state below
        self._state_lock = threading.Lock()  # guards _state only; never held across I/O (qi threads take it)
        self._state = LinkState.DISCONNECTED
        self._down_since: float | None = None  # when the link was lost, on ``clock``
        self.link = PepperLink(self.url, self._user, self._secret, connect_timeout=float(connect_timeout),
                               call_timeout=float(call_timeout), disable_autonomous_life=bool(disable_autonomous_life),
                               backoff=(float(backoff[0]), float(backoff[1])),
                               on_lost=self._on_lost, on_reconnected=self._on_reconnected)
        self.watchdog = Watchdog(watchdog_timeout, self._on_watchdog_tick)
        self._prev = (0.0, 0.0, 0.0)
        self._t_prev: float | None = None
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
    # the state machine
    @property
    def state(self) -> LinkState:
        """The drive's :class:`LinkState`."""
        return self._state

    def _apply(self, event: LinkEvent) -> LinkState:
        """Move the state by ``event`` (:func:`link_transition`); returns the new state."""
        with self._state_lock:
            self._state = link_transition(self._state, event)
            return self._state

    @property
    def connected(self) -> bool:
        """Whether the link to NAOqi is up."""
        return self._state in LINK_UP

    @property
    def held(self) -> bool:
        """Whether the robot is held stopped (after a reconnect) until :meth:`resume`."""
        return self._state is LinkState.HELD

    # settings that live in the parts, readable (and settable) here as before
    watchdog_timeout = property(lambda self: self.watchdog.timeout,
                                lambda self, v: setattr(self.watchdog, "timeout", float(v)))
    connect_timeout = property(lambda self: self.link.connect_timeout)
    call_timeout = property(lambda self: self.link.call_timeout)
    backoff = property(lambda self: self.link.backoff)
    disable_autonomous_life = property(lambda self: self.link.disable_autonomous_life)

    # ------------------------------------------------------------------------------------------------
    # connection
    def __repr__(self) -> str:
        return f"PepperDrive({self.url!r}, user={self._user!r}, password={'***' if self._secret else None})"

    def probe(self) -> None:
        """Check that NAOqi answers at :attr:`url` with an ``ALMotion`` service, without touching the robot.

        Opens a session (with the credentials, for ``tcps://``), looks ``ALMotion`` up and closes
        the session again: no wake-up, no command. ``legibot run`` calls it before compiling the
        planner, so that a wrong URL is reported at once.

        Raises:
            PepperConnectionError: The robot cannot be reached; the message names the URL and the cause.
            ModuleNotFoundError: The ``qi`` package is not installed.
        """
        session, _, _ = self.link.open()
        _close_quietly(session)

    def connect(self) -> "PepperDrive":
        """Connect, wake the robot up (robot stopped) and start the watchdog and reconnect threads.

        Raises:
            PepperConnectionError: The robot cannot be reached; the message names the URL.
            ModuleNotFoundError: The ``qi`` package is not installed.
        """
        if self._state is LinkState.CLOSED:
            raise PepperConnectionError(self.url, "this PepperDrive was closed; make a new one")
        if self._state is not LinkState.DISCONNECTED:
            return self
        self._apply(LinkEvent.CONNECT)
        try:
            session, motion, life = self.link.open()
            try:
                self.link.setup_robot(motion, life)
            except BaseException:
                _close_quietly(session)
                raise
        except BaseException:
            self._apply(LinkEvent.CONNECT_FAILED)
            raise
        with self._lock:
            self.link.adopt(session, motion, life)
            self._prev, self._t_prev = (0.0, 0.0, 0.0), None
            self._move_to_transition("stop")
            self.watchdog.feed(self.clock())
            self._down_since = None
            self._apply(LinkEvent.CONNECTED)
        log.info("connected to Pepper at %s", self.url)
        self.watchdog.start()
        self.link.start_reconnector()
        return self

    def _on_lost(self, reason: str) -> None:
        # From PepperLink, on any thread (a qi thread for a signal): only the state and a stamp change here.
        if self._apply(LinkEvent.LOST) is LinkState.DOWN and self._down_since is None:
            self._down_since = self.clock()
            log.warning("lost the link to Pepper at %s: %s; reconnecting", self.url, reason)

    def _on_reconnected(self, session, motion, life, attempt: int) -> None:
        """On the reconnect thread: adopt the new session; the robot is stopped (setup) and held."""
        with self._lock:
            if self._state is LinkState.CLOSED:  # closed meanwhile
                _close_quietly(session)
                return
            old = self.link.adopt(session, motion, life)
            self._prev, self._t_prev = (0.0, 0.0, 0.0), None
            self._move_to_transition("stop")  # the old session's moveTo is gone with it
            self._down_since = None
            self.reconnects += 1
            self._apply(LinkEvent.RECONNECTED)
            if self.link.is_lost():  # the new session dropped before it was adopted: down again, retried
                self._on_lost("the new session was lost while reconnecting")
        _close_quietly(old)
        log.warning("reconnected to Pepper at %s after %d attempt(s); robot stopped and held until %s",
                    self.url, attempt,
                    "fresh odometry is read (--resume-after-reconnect)" if self.resume_after_reconnect else
                    "resume() is called (with `legibot run`, pass --resume-after-reconnect to resume "
                    "once fresh odometry is read)")

    # ------------------------------------------------------------------------------------------------
    # the watchdog's tick
    def _on_watchdog_tick(self) -> None:
        """On the watchdog thread: stop on an expired deadline; in MOVE_TO mode, refresh the moveTo.

        In MOVE_TO mode it re-posts the moveTo of the last command whenever none was posted for
        ``control_dt``, as long as that command is fresh (younger than ``watchdog_timeout``): a
        control loop that runs late (a slow replan) then does not make the robot brake, while a
        frozen process (this thread freezes with it) or a dead link still lets it stop by itself.
        The watchdog never reconnects: that is the reconnect thread's job.
        """
        now = self.clock()
        with self._lock:
            if self._state is not LinkState.MOVING:
                return
            why = self.watchdog.expired(now)
            if why is not None:
                log.warning("watchdog: %s; stopping Pepper at %s", why, self.url)
                self.watchdog_stops += 1
                self._stop_locked()
            elif self.command_mode is CommandMode.MOVE_TO and now - self._t_posted >= self.control_dt:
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
            self.watchdog.require(name, max_age, self.clock())

    def mark_fresh(self, name: str) -> None:
        """Record that input ``name`` (registered with :meth:`require_fresh`) is fresh now."""
        with self._lock:
            self.watchdog.mark(name, self.clock())

    # ------------------------------------------------------------------------------------------------
    # the Drive protocol
    def _check_link(self) -> bool:
        """True if the link is up; False if down within reconnect_timeout; raises after it."""
        state = self._state
        if state is LinkState.CLOSED:
            raise PepperConnectionError(self.url, "the drive is closed")
        if state in (LinkState.DISCONNECTED, LinkState.CONNECTING):
            raise PepperConnectionError(self.url, "not connected; call connect() or use 'with PepperDrive(...)'")
        if state in LINK_UP:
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
            self.watchdog.feed(now)
            if not self._check_link():
                return
            if self._state is LinkState.HELD:
                return  # held means stopped: nothing to send
            if self.watchdog.stale(now):
                new = self.watchdog.newly_stale(now)
                if new:
                    log.warning("refusing to move Pepper: stale input %s", ", ".join(new))
                if self._state is LinkState.MOVING:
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
            self._apply(LinkEvent.SENT)
            self.history.append((now,) + tuple(v))

    def _send_velocity(self, v: tuple[float, float, float]) -> None:
        """VELOCITY mode: ``move(vx, vy, ω[, config])``, acknowledged. Call with the lock held."""
        if self._move_config:
            self.link.call("move", v[0], v[1], v[2], self._move_config)
        else:
            self.link.call("move", v[0], v[1], v[2])

    def _send_move_to(self, v: tuple[float, float, float]) -> None:
        """MOVE_TO mode: post the self-limiting moveTo for ``v``, replacing the one in flight (lock held)."""
        self._move_to_transition("poll")
        (x, y, theta), config = self_limiting_move_to(v, self.move_to_lead, self.brake_accel, self.brake_alpha)
        self._move_to_future = self.link.post("moveTo", x, y, theta, config)
        self._t_posted = self.clock()
        self._move_to_transition("posted")

    def _move_to_transition(self, event: str) -> MoveToState:
        """The MOVE_TO channel's transitions (see :class:`MoveToState`), in one place. Lock held.

        Events: ``"posted"`` (a moveTo was just sent), ``"poll"`` (look at the one in flight),
        ``"stop"`` (stopped, reconnected or closed: forget it).

        Raises:
            RuntimeError: On ``"poll"``, the robot refused the last moveTo (not a link failure).
            _LinkDown: On ``"poll"``, the last moveTo failed because the link is lost.
        """
        fut = self._move_to_future
        if event == "stop":
            self._move_to_future, self._move_to_state = None, MoveToState.IDLE
        elif event == "posted":
            self._move_to_state = MoveToState.RUNNING
        elif event == "poll" and self._move_to_state is MoveToState.RUNNING and fut is not None and fut.isFinished():
            if fut.hasError():
                self._move_to_future, self._move_to_state = None, MoveToState.IDLE
                self.link.check_failure(self.link.session, "moveTo", fut)  # raises _LinkDown if the link is why
                raise RuntimeError(f"Pepper at {self.url}: ALMotion.moveTo failed: {self.link.redact(_failure(fut))}")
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
        self._apply(LinkEvent.STOPPED)
        try:
            self._move_to_transition("poll")  # count a moveTo that already ran out
        except (RuntimeError, _LinkDown):
            pass
        self._move_to_transition("stop")  # move(0, 0, 0) interrupts a moveTo in flight
        if self._state not in LINK_UP:
            return False
        try:
            self.link.call("move", 0.0, 0.0, 0.0)
            self.link.call("stopMove")
        except _LinkDown:
            log.error("could not stop Pepper at %s: the link is down", self.url)
            return False
        except RuntimeError as e:
            log.error("could not stop Pepper at %s: %s", self.url, self.link.redact(e))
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
            if self._state is LinkState.HELD:
                log.info("Pepper at %s: hold released", self.url)
            self._apply(LinkEvent.RESUMED)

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
                ox, oy, oyaw = self.link.call("getRobotPosition", True)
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
                x, y, th = self.link.call("getRobotPosition", True)
                vx, vy, wz = self.link.call("getRobotVelocity")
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
            if self._state is LinkState.HELD and self.resume_after_reconnect:
                log.info("Pepper at %s: fresh odometry after reconnect; hold released", self.url)
                self._apply(LinkEvent.RESUMED)
            return self._last_odom

    # ------------------------------------------------------------------------------------------------
    # lifetime
    def close(self) -> None:
        """Stop the robot, stop the watchdog and reconnect threads and close the session. Idempotent."""
        if self._state is LinkState.CLOSED:
            return
        with self._lock:
            if self._state in LINK_UP:
                self._stop_locked()
            self._apply(LinkEvent.CLOSE)
            self._move_to_transition("stop")
        self.watchdog.stop(join_timeout=self.connect_timeout + 1.0)
        self.link.close()

    def __enter__(self) -> "PepperDrive":
        return self.connect()

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is not None:
            log.warning("stopping Pepper at %s because of %s", self.url, exc_type.__name__)
        self.close()  # stops the robot first
        return False
