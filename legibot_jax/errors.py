"""Errors raised at the boundary between user input and the jitted core."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


class InputError(ValueError):
    """Bad user input: a scenario file, a CLI argument, a CSV row, a message.

    Attributes:
        field: Dotted name of the offending field (``"goals[1].xy"``) or a file path.
        expected: What a valid value looks like.
    """

    def __init__(self, field: str, expected: str, got: object = None, *, source: str | None = None):
        self.field = field
        self.expected = expected
        self.got = got
        self.source = source
        where = f"{source}: " if source else ""
        msg = f"{where}{field}: expected {expected}"
        if got is not None:
            msg += f", got {_plain(got)!r}"
        super().__init__(msg)

    def __reduce__(self):
        # Pickled with its fields, so that it crosses a process boundary (the demo's drawing worker) whole:
        # the default would call ``InputError(message)`` and fail for the missing ``expected``.
        return _rebuild, (type(self), self.field, self.expected, self.got, self.source)


def _rebuild(cls, field, expected, got, source):
    return cls(field, expected, got, source=source)


def _plain(got: object) -> object:
    """``got`` with numpy scalars and arrays as plain Python numbers and lists (``-0.3``, not ``np.float64(-0.3)``)."""
    if hasattr(got, "tolist") and type(got).__module__ == "numpy":
        return got.tolist()
    if isinstance(got, (list, tuple)):
        return type(got)(_plain(g) for g in got)
    return got


class CapacityError(InputError):
    """More goals, observers or obstacles than the planner's static capacity."""


def positive(value: Any, field: str, *, allow_zero: bool = False) -> float:
    """A finite float > 0 (≥ 0 with ``allow_zero``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise InputError(field, "a number", value)
    v = float(value)
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise InputError(field, "a finite number ≥ 0" if allow_zero else "a finite number > 0", v)
    return v
