"""The simulator: :func:`simulate` runs the closed loop of :mod:`legibot_jax.stack.loop` on a simulated base;
:func:`simulate_jax` runs the same loop as one compiled JAX program (:mod:`legibot_jax.sim.jax_engine`)."""

from legibot_jax.sim.jax_engine import simulate_jax
from legibot_jax.sim.loop import RunResult, SimClock, WallClock, run_closed_loop, simulate

__all__ = ["RunResult", "SimClock", "WallClock", "run_closed_loop", "simulate", "simulate_jax"]
