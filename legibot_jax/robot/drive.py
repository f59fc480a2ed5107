"""The Drive protocol: what the control loop needs from a robot base."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from legibot_jax.stack.messages import CmdVel, Odom


@runtime_checkable
class Drive(Protocol):
    """A robot base that takes robot-frame velocity commands and reports odometry.

    Implementations: :class:`legibot_jax.robot.sim_base.SimulatedBase`,
    ``legibot_jax.robot.pepper.PepperDrive`` (NAOqi over qi).
    """

    def send(self, cmd: CmdVel) -> None:
        """Command (vx, vy, ω) in the robot frame; the base clamps to its limits."""

    def odom(self) -> Odom:
        """The latest odometry pose and velocity in the world (odom) frame."""

    def stop(self) -> None:
        """Stop now: zero velocity and stop any motion in progress."""
