"""A toy legibility term registered from outside the package: the only code a new term needs.

Imported by ``tests/test_registry.py``'s subprocesses (and as a pytest plugin, ``-p toy_term``, so that
the gradient-check suite collects it); it edits no project file.
"""

import jax.numpy as jnp

from legibot_jax.registry import register_term


def toy_cost(path, scene, weights, ctx, config, exact=False):
    r"""Squared distance of the path's end to its goal: :math:`C_{toy} = \lVert\xi_w - G\rVert^2`."""
    return jnp.sum((path[-1] - ctx.goal) ** 2)


register_term("toy", toy_cost, task=False, default=0.5, low=0.0, high=10.0, unit="1/m²",
              doc="squared distance of the last waypoint to the goal (a toy)", slider=(0.0, 2.0, 0.1))
