"""Small array-generic helpers of :mod:`legibot_jax.control`: numpy's own ops without its Python wrappers.

The Python loop calls the controller, the kinematics and the safety filter on 3-vectors and batches of a
dozen rows thousands of times per run, where numpy's argument handling costs more than the arithmetic
(``np.clip`` ≈ 8 µs against ≈ 3.5 µs for the same ``minimum(maximum(…))``, ``np.stack`` ≈ 11 µs against
≈ 0.5 µs for ``np.array``, ``np.moveaxis`` ≈ 10 µs against a ``.T`` view). Each helper gives numpy the
cheap form, which computes the same numbers bit for bit, and leaves ``jax.numpy`` (the traced rollout)
exactly as it was.
"""

from __future__ import annotations

import numpy as np


def clip(x, lo, hi, xp=np):
    """``xp.clip(x, lo, hi)``; numpy's clip is defined as ``minimum(maximum(x, lo), hi)``, which this is."""
    return np.minimum(np.maximum(x, lo), hi) if xp is np else xp.clip(x, lo, hi)


def stack(arrays, xp=np):
    """``xp.stack(arrays)`` along a new first axis (numpy: ``np.array`` of equal-shape arrays is the same)."""
    return np.array(arrays) if xp is np else xp.stack(arrays)


def last_first(a, xp=np):
    """``moveaxis(a, -1, 0)``; for numpy arrays of ≤ 2 dimensions the same view as ``a.T``."""
    return a.T if xp is np and a.ndim <= 2 else xp.moveaxis(a, -1, 0)


def first_last(a, xp=np):
    """``moveaxis(a, 0, -1)`` (see :func:`last_first`)."""
    return a.T if xp is np and a.ndim <= 2 else xp.moveaxis(a, 0, -1)
