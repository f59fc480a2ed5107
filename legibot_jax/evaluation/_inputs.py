"""Validation of the evaluator's array and number inputs (every failure is an :class:`InputError`)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from legibot_jax.errors import InputError, positive  # noqa: F401  (re-exported: the evaluation's checks)


def as_trajectory(trajectory: Any, field: str = "trajectory", *, min_samples: int = 1) -> np.ndarray:
    """A validated ``(N, 4)`` float64 trajectory with rows ``[t s, x m, y m, yaw rad]``.

    Accepts an array-like of shape ``(N, 3)`` (``t, x, y``; yaw is then filled with 0) or ``(N, 4)``,
    a ``RunResult``-like object with a ``.trajectory`` attribute, or a run dict with a ``"trajectory"`` key.
    A run to evaluate needs ``min_samples=2``.

    Raises:
        InputError: not a finite ``(N ≥ 1, 3|4)`` array, fewer than ``min_samples`` rows, or times not
            non-decreasing.
    """
    if isinstance(trajectory, dict):
        if "trajectory" not in trajectory:
            raise InputError(field, "a run with a 'trajectory' key", sorted(trajectory))
        trajectory = trajectory["trajectory"]
    elif hasattr(trajectory, "trajectory"):
        trajectory = trajectory.trajectory
    try:
        a = np.asarray(trajectory, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(field, "rows of numbers [t, x, y, yaw]", type(trajectory).__name__) from None
    if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] not in (3, 4):
        raise InputError(field, "an (N ≥ 1, 4) array of rows [t, x, y, yaw]", a.shape)
    if not np.all(np.isfinite(a)):
        bad = int(np.argwhere(~np.isfinite(a))[0, 0])
        raise InputError(f"{field}[{bad}]", "finite numbers", a[bad].tolist())
    if a.shape[1] == 3:
        a = np.c_[a, np.zeros(len(a))]
    dt = np.diff(a[:, 0])
    if np.any(dt < 0):
        bad = int(np.argmax(dt < 0)) + 1
        raise InputError(f"{field}[{bad}][0]", "non-decreasing times t (s)", float(a[bad, 0]))
    if len(a) < min_samples:
        raise InputError(field, f"at least {min_samples} samples", len(a))
    return a


def probability(value: Any, field: str, *, lo_open: bool = True, hi_open: bool = True) -> float:
    """A float in (0, 1) (bounds closed where asked)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise InputError(field, "a number in (0, 1)", value)
    v = float(value)
    ok = math.isfinite(v) and (v > 0 if lo_open else v >= 0) and (v < 1 if hi_open else v <= 1)
    if not ok:
        raise InputError(field, f"a number in {'(' if lo_open else '['}0, 1{')' if hi_open else ']'}", v)
    return v


def prior_vector(prior: Any, n_goals: int) -> np.ndarray:
    """The goal prior P(G) as a normalised ``(G,)`` vector; ``None`` is uniform.

    Raises:
        InputError: wrong length, negative or non-finite entries, or all zero.
    """
    if prior is None:
        return np.full(n_goals, 1.0 / n_goals)
    try:
        p = np.asarray(prior, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InputError("prior", f"{n_goals} non-negative numbers", prior) from None
    if p.shape != (n_goals,) or not np.all(np.isfinite(p)) or np.any(p < 0) or p.sum() <= 0:
        raise InputError("prior", f"{n_goals} non-negative finite numbers, not all 0 (one per goal)",
                         np.asarray(prior).tolist())
    return p / p.sum()
