"""argparse ``type=`` converters shared by every command module.

Each raises :class:`argparse.ArgumentTypeError` with the expected form and the text it got, so
argparse reports ``error: argument --flag: expected ..., got '...'`` and exits with status 2.
"""

from __future__ import annotations

import argparse
import math


def positive_int(s: str) -> int:
    """An integer ≥ 1."""
    try:
        v = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {s!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {s!r}")
    return v


def non_negative_int(s: str) -> int:
    """An integer ≥ 0."""
    try:
        v = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {s!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {s!r}")
    return v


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
