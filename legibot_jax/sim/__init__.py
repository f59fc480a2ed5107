"""The simulator: :func:`simulate` runs the closed loop of :mod:`legibot_jax.stack.loop` on a simulated base."""

from legibot_jax.sim.loop import RunResult, SimClock, WallClock, run_closed_loop, simulate

__all__ = ["RunResult", "SimClock", "WallClock", "run_closed_loop", "simulate"]
