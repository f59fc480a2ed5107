"""PepperDrive's link state machine: every transition (pure), and qi's own signals and future states moving it."""

from __future__ import annotations

import itertools
import logging
import time

import pytest

from legibot_jax.robot.pepper import (LINK_UP, TRANSITIONS, LinkEvent, LinkState, PepperDrive, PepperLink, _LinkDown,
                                      link_transition)
from legibot_jax.robot.pepper_sim import PepperSim
from legibot_jax.stack.messages import CmdVel

S, E = LinkState, LinkEvent

#: The specification, written out independently of the table in pepper.py.
EXPECTED = [
    (S.DISCONNECTED, E.CONNECT, S.CONNECTING),
    (S.CONNECTING, E.CONNECTED, S.STOPPED),
    (S.CONNECTING, E.CONNECT_FAILED, S.DISCONNECTED),
    (S.STOPPED, E.SENT, S.MOVING),
    (S.MOVING, E.STOPPED, S.STOPPED),
    (S.STOPPED, E.LOST, S.DOWN),
    (S.MOVING, E.LOST, S.DOWN),
    (S.HELD, E.LOST, S.DOWN),
    (S.DOWN, E.RECONNECTED, S.HELD),
    (S.HELD, E.RESUMED, S.STOPPED),
    (S.DISCONNECTED, E.CLOSE, S.CLOSED),
    (S.CONNECTING, E.CLOSE, S.CLOSED),
    (S.STOPPED, E.CLOSE, S.CLOSED),
    (S.MOVING, E.CLOSE, S.CLOSED),
    (S.HELD, E.CLOSE, S.CLOSED),
    (S.DOWN, E.CLOSE, S.CLOSED),
]


@pytest.mark.parametrize("state, event, after", EXPECTED, ids=[f"{s.name}-{e.name}" for s, e, _ in EXPECTED])
def test_each_transition(state, event, after):
    assert link_transition(state, event) is after


def test_the_table_holds_exactly_the_specified_transitions():
    assert {(s, e): a for s, e, a in EXPECTED} == TRANSITIONS


@pytest.mark.parametrize("state, event", [(s, e) for s, e in itertools.product(LinkState, LinkEvent)
                                          if (s, e) not in {(a, b) for a, b, _ in EXPECTED}])
def test_every_other_pair_leaves_the_state_alone(state, event):
    assert link_transition(state, event) is state


def test_after_a_loss_the_robot_moves_again_only_after_resume():
    """From DOWN, no sequence of events without RESUMED reaches MOVING (the command in flight is never replayed)."""
    seen, frontier = {S.DOWN}, [S.DOWN]
    while frontier:
        s = frontier.pop()
        for e in LinkEvent:
            n = link_transition(s, e)
            if e is not E.RESUMED and n not in seen:
                seen.add(n)
                frontier.append(n)
    assert S.MOVING not in seen and S.STOPPED not in seen
    assert seen == {S.DOWN, S.HELD, S.CLOSED}
    assert LINK_UP == {S.STOPPED, S.MOVING, S.HELD}


# ---- the link reads qi's future states, never error text ---------------------------------------------

class _FakeSession:
    """``isConnected()`` answers ``connected``, or the scripted answers in turn (the last one repeats)."""

    def __init__(self, connected=True, answers=()):
        self.connected = connected
        self.answers = list(answers)

    def isConnected(self):
        if self.answers:
            return self.answers.pop(0) if len(self.answers) > 1 else self.answers[0]
        return self.connected


class _FakeMotion:
    """``ALMotion`` whose ``getRobotVelocity`` returns a qi future that the test settles (or never does)."""

    def __init__(self, future):
        self.future = future

    def getRobotVelocity(self, _async=True):
        return self.future


def _link(lost):
    return PepperLink("tcp://127.0.0.1:9559", "nao", None, connect_timeout=1.0, call_timeout=0.2,
                      disable_autonomous_life=False, backoff=(0.1, 0.2), on_lost=lost.append,
                      on_reconnected=lambda *a: None)


def test_a_call_with_no_answer_within_call_timeout_is_a_lost_link():
    import qi

    lost = []
    link = _link(lost)
    never = qi.Promise()  # kept alive and never settled: the robot does not answer
    link.adopt(_FakeSession(), _FakeMotion(never.future()), None)
    t0 = time.monotonic()
    with pytest.raises(_LinkDown):
        link.call("getRobotVelocity")
    assert 0.15 < time.monotonic() - t0 < 1.0
    assert len(lost) == 1 and "no answer within 0.2 s" in lost[0]
    with pytest.raises(_LinkDown):  # the lost session takes no further call
        link.call("getRobotVelocity")
    assert len(lost) == 1  # reported once


def test_a_call_on_a_session_that_says_it_is_not_connected_reports_the_loss():
    lost = []
    link = _link(lost)
    link.adopt(_FakeSession(connected=False), _FakeMotion(None), None)
    with pytest.raises(_LinkDown):
        link.call("getRobotVelocity")
    with pytest.raises(_LinkDown):
        link.post("getRobotVelocity")
    assert lost == ["getRobotVelocity: the session is not connected"]


@pytest.mark.parametrize("connected", [True, False])
def test_a_failed_call_is_the_robots_refusal_only_while_the_session_is_connected(connected):
    import qi

    lost = []
    link = _link(lost)
    p = qi.Promise()
    p.setError("Socket is not connected")  # the same text either way: only the session's state decides
    link.adopt(_FakeSession(answers=[True, connected]), _FakeMotion(p.future()), None)  # checked up, then…
    if connected:
        with pytest.raises(RuntimeError, match="getRobotVelocity failed"):
            link.call("getRobotVelocity")
        assert lost == []
    else:
        with pytest.raises(_LinkDown):
            link.call("getRobotVelocity")
        assert len(lost) == 1


def test_only_the_current_session_reports_a_loss_and_only_once():
    lost = []
    link = _link(lost)
    old, new = _FakeSession(), _FakeSession()
    link.adopt(old, None, None)
    link.adopt(new, None, None)
    link._lost(old, "disconnected (old)")  # a late signal of a replaced session
    assert lost == []
    link._lost(new, "disconnected (a)")
    link._lost(new, "disconnected (b)")
    assert lost == ["disconnected (a)"]


# ---- a real qi session: the disconnected signal moves the drive's state -------------------------------

def _wait_for(pred, timeout: float) -> bool:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if pred():
            return True
        time.sleep(0.01)
    return pred()


def test_a_link_drop_moves_the_state_through_the_qi_signal(caplog):
    caplog.set_level(logging.WARNING)
    with PepperSim("tcp://127.0.0.1:0") as sim:
        drive = PepperDrive(sim.url, backoff=(0.05, 0.1))
        assert drive.state is S.DISCONNECTED
        with drive:
            assert drive.state is S.STOPPED  # connected; nothing sent, so the drive makes no qi call from here
            n_calls = len(sim.calls())
            sim.close_server()  # qi's disconnected signal is the only thing that can tell the drive
            assert _wait_for(lambda: drive.state is S.DOWN, 2.0)
            assert len(sim.calls()) == n_calls
            assert not drive.connected

            def lost_messages():
                return [r.getMessage() for r in caplog.records if "lost the link" in r.getMessage()]

            # The qi thread moves the state first and logs right after, so the record may trail the state.
            assert _wait_for(lambda: bool(lost_messages()), 2.0)
            lost = lost_messages()
            assert lost and ("disconnected" in lost[0] or "ALMotion unregistered" in lost[0])  # qi's signals
            sim.restart()
            assert _wait_for(lambda: drive.state is S.HELD, 5.0) and drive.reconnects == 1
            drive.send(CmdVel(0.0, 0.2, 0.0, 0.0))
            assert drive.state is S.HELD  # refused
            drive.resume()
            assert drive.state is S.STOPPED
            drive.send(CmdVel(0.0, 0.2, 0.0, 0.0))
            assert drive.state is S.MOVING
            assert _wait_for(lambda: drive.state is S.STOPPED, 2.0) and drive.watchdog_stops == 1  # no more commands
        assert drive.state is S.CLOSED
