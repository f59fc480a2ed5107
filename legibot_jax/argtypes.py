"""argparse ``type=`` converters shared by every command module.

Each raises :class:`argparse.ArgumentTypeError` with the expected form and the text it got, so
argparse reports ``error: argument --flag: expected ..., got '...'`` and exits with status 2.
"""

from __future__ import annotations

import argparse
import math


def _int_at_least(s: str, low: int, what: str) -> int:
    try:
        v = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {s!r}") from None
    if v < low:
        raise argparse.ArgumentTypeError(f"expected {what}, got {s!r}")
    return v


def positive_int(s: str) -> int:
    """An integer ≥ 1."""
    return _int_at_least(s, 1, "a positive integer")


def non_negative_int(s: str) -> int:
    """An integer ≥ 0."""
    return _int_at_least(s, 0, "a non-negative integer")


def finite_float(s: str) -> float:
    """A finite number (no ``nan`` or ``inf``)."""
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {s!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {s!r}")
    return v


def positive_float(s: str) -> float:
    """A finite number > 0 (``--max-time``, ``--distance``)."""
    v = finite_float(s)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {s!r}")
    return v


def assignment(s: str) -> tuple[str, str]:
    """``NAME=TEXT`` (``--axis lambda_sim=0:80:33``) as ``(name, text)``; the name is checked by its user."""
    name, sep, text = s.partition("=")
    name = name.strip().replace("-", "_")
    if not sep or not name.isidentifier() or not text.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {s!r}")
    return name, text.strip()


def weight_assignment(s: str) -> tuple[str, float]:
    """``NAME=NUMBER`` (``--weight clearance=0.3``) as ``(name, value)``; the name and range are checked later."""
    name, text = assignment(s)
    try:
        return name, finite_float(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected NAME=NUMBER with a finite number, got {s!r}") from None
