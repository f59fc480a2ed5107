"""A sweep's axes: two registered weights and their grids, parsed and checked before anything compiles.

A grid is ``"start:stop:count"`` (an inclusive linspace), a comma list ``"a,b,c"``, one number, or an
array; its values must lie in the weight's registered range (:mod:`legibot_jax.registry`). The axes are
``{name: grid}`` of exactly two registered weights; by default λ_sim × λ_fov over :data:`DEFAULT_GRIDS`.

Example:
    >>> from legibot_jax.sweep.ranges import parse_axes
    >>> names, (a, b) = parse_axes({"lambda_sim": "0:80:33", "clearance": "0.2:0.6:5"})
    >>> names, len(a), len(b)
    (('lambda_sim', 'clearance'), 33, 5)
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from legibot_jax.errors import InputError
from legibot_jax.registry import WEIGHTS, check_weight, spec

#: The weights a sweep (and :func:`legibot_jax.sweep.tune`) varies when it is not told (``axes``).
DEFAULT_AXES = ("lambda_sim", "lambda_fov")
#: Default grids of the default axes (``"start:stop:count"``): what ``legibot sweep`` / ``legibot tune`` use.
DEFAULT_GRIDS = {"lambda_sim": "0:80:33", "lambda_fov": "0:4:17"}
#: The default λ_sim and λ_fov grids (the keyword defaults of :func:`~legibot_jax.sweep.sweep`).
DEFAULT_LAMBDA_SIM = DEFAULT_GRIDS["lambda_sim"]
DEFAULT_LAMBDA_FOV = DEFAULT_GRIDS["lambda_fov"]


def short_name(name: str) -> str:
    """A weight's name for people: ``lambda_sim`` → ``λ_sim``; any other name as it is."""
    return name.replace("lambda_", "λ_")


def axis_label(name: str) -> str:
    """A plot axis label: the short name and the registered unit (``clearance [m]``, ``λ_sim``)."""
    unit = WEIGHTS[name].unit if name in WEIGHTS else "–"
    return short_name(name) + ("" if unit == "–" else f" [{unit}]")


def parse_range(text, field: str = "lambda", weight: str | None = None) -> np.ndarray:
    """A grid ``(N,)`` from ``"start:stop:count"`` (inclusive linspace), ``"a,b,c"``, one number, or an array.

    Args:
        text: The grid, as text or numbers.
        field: Name to give in an error (``"--lambda-sim"``).
        weight: The weight the grid is for; every value must then lie in its registered range.

    Raises:
        InputError: malformed text, a count < 1 or > 100000, a non-finite or negative value,
            ``stop < start``, or a value outside ``weight``'s range.
    """
    expected = '"start:stop:count" (e.g. 0:2:33), a comma list, or one number, with values ≥ 0'
    if isinstance(text, str):
        s = text.strip()
        try:
            if ":" in s:
                parts = s.split(":")
                if len(parts) != 3:
                    raise ValueError
                a, b = float(parts[0]), float(parts[1])
                n = int(parts[2])
                if not (math.isfinite(a) and math.isfinite(b)) or n < 1 or n > 100_000 or b < a:
                    raise ValueError
                if n == 1 and a != b:
                    raise ValueError
                vals = np.linspace(a, b, n)
            else:
                vals = np.array([float(p) for p in s.split(",")])
        except ValueError:
            raise InputError(field, expected, text) from None
    else:
        try:
            vals = np.asarray(text, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise InputError(field, expected, text) from None
    if vals.size == 0 or not np.all(np.isfinite(vals)) or np.any(vals < 0):
        raise InputError(field, expected, text if isinstance(text, str) else vals.tolist())
    if weight is not None:
        for v in (vals.min(), vals.max()):
            check_weight(weight, float(v), field)
    return vals.astype(np.float64)


def parse_axes(axes, field: str | None = None) -> tuple[tuple[str, str], tuple[np.ndarray, np.ndarray]]:
    """The names and grids of a sweep's two axes, from ``{name: grid}``.

    Args:
        axes: A mapping of exactly two registered weight names (:mod:`legibot_jax.registry`) to grids
            (anything :func:`parse_range` takes).
        field: Prefix of the field named in an error (``"--axis"`` gives ``"--axis clearance"``); default:
            the weight's name alone.

    Returns:
        ``((name0, name1), (values0 (N0,), values1 (N1,)))``.

    Raises:
        InputError: not two distinct registered weights, or a grid that :func:`parse_range` refuses
            (naming the axis).
    """
    if not isinstance(axes, Mapping) or len(axes) != 2:
        raise InputError(field or "axes", "{name: grid} of exactly two registered weights",
                         list(axes) if isinstance(axes, Mapping) else axes)
    names = tuple(axes)
    for n in names:
        spec(n, f"{field} {n}" if field else f"axes.{n}")
    grids = tuple(parse_range(axes[n], f"{field} {n}" if field else n, weight=n) for n in names)
    return names, grids
