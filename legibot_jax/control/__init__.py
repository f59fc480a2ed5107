"""From a plan to a safe velocity command: the trajectory controller, the command limits, the base's
kinematics and the safety filter.

Everything here is array-generic (numpy for the Python loop and the robot, ``jax.numpy`` for the
batched rollout), so the production loop (:mod:`legibot_jax.stack`), the simulator, the drives
(:mod:`legibot_jax.robot`) and :mod:`legibot_jax.rollout` all run the same functions.
"""
