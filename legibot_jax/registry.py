r"""The one registry of cost terms and weights: everything about a weight is written here once.

A cost term is one function plus one :func:`register_term` call (in :mod:`legibot_jax.costs` for the
built-in terms); a tunable that is not a term's weight (a speed, a clearance) is one
:func:`register_weight` call. The registration carries the weight's name, default, unit, valid range,
meaning and role (part of C_Task, a legibility term's λ, or a tunable). Everything else derives
from it, at the time it is used, so a term registered after import is seen everywhere:

* :class:`legibot_jax.types.Weights` (its fields), :data:`legibot_jax.types.DEFAULT_WEIGHTS`,
  :data:`legibot_jax.types.WEIGHT_RANGES`, :func:`legibot_jax.types.make_weights` and
  :func:`check_weight`;
* :func:`baseline` (every legibility λ set to 0);
* :func:`legibot_jax.costs.breakdown`, :func:`~legibot_jax.costs.task_cost`,
  :func:`~legibot_jax.costs.legible_cost` and the gradient-check suite (they iterate :data:`TERMS`);
* the ``[planner]`` keys of a scenario file, the CLI's ``--weight NAME=VALUE``, the sweep's axes and
  kept costs, and the notebook's sliders.

Example, a toy legibility term (its weight is ``lambda_toy``)::

    from legibot_jax.registry import register_term

    def toy_cost(path, scene, weights, ctx, config, exact=False):
        return jnp.sum((path[-1] - ctx.goal) ** 2)

    register_term("toy", toy_cost, task=False, default=0.5, low=0.0, high=10.0, unit="1/m²",
                  doc="squared distance of the last waypoint to the goal")
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from typing import Callable, NamedTuple

import jax.numpy as jnp

from legibot_jax.errors import InputError

#: The roles a weight can have. Field order of :class:`~legibot_jax.types.Weights` is by role (in
#: this order), then by registration.
ROLES = ("legibility", "task", "tunable")


class WeightSpec(NamedTuple):
    """One registered weight or tunable.

    Attributes:
        name: Field name in :class:`~legibot_jax.types.Weights`, ``[planner]`` key and CLI name.
        default: Default value.
        low, high: Valid range, both ends included (checked by :func:`check_weight`).
        unit: Unit for people ("–" when dimensionless).
        doc: One-line meaning (the README's parameter table).
        role: "legibility" (a λ of C_LA; 0 in the baseline planner), "task" (a weight of C_Task) or
            "tunable" (a parameter the terms read, not a term's weight).
        slider: ``(low, high, step)`` of an interactive slider or a default sweep axis: the useful
            part of the valid range.
    """

    name: str
    default: float
    low: float
    high: float
    unit: str
    doc: str
    role: str
    slider: tuple[float, float, float]


class Term(NamedTuple):
    """One entry of :data:`TERMS`.

    Attributes:
        fn: ``fn(path, scene, weights, ctx, config, exact=False) -> ()``.
        weight: Name of its weight in :data:`WEIGHTS`.
        task: Whether it is part of C_Task (else it is a legibility term of C_LA).
    """

    fn: Callable
    weight: str
    task: bool


#: name → WeightSpec, in registration order.
WEIGHTS: dict[str, WeightSpec] = {}
#: name → Term, in registration order. C_Task is the sum of the ``task`` terms; C_LA adds the others (Eq. 8).
TERMS: dict[str, Term] = {}


def register_weight(name: str, default: float, *, low: float, high: float, unit: str = "–", doc: str = "",
                    role: str = "tunable", slider: tuple[float, float, float] | None = None) -> WeightSpec:
    """Register a weight or tunable; a second identical registration is a no-op.

    Args:
        name: A Python identifier, not yet registered differently.
        default: Default value, inside ``[low, high]``.
        low, high: Valid range.
        unit: Unit for people.
        doc: One-line meaning.
        role: One of :data:`ROLES`.
        slider: ``(low, high, step)``; default: the valid range in 100 steps.

    Returns:
        The spec.

    Raises:
        InputError: on a bad name, role, range or default, or a conflicting earlier registration.
    """
    field = f"weights.{name}"
    if not isinstance(name, str) or not name.isidentifier() or name.startswith("_"):
        raise InputError("weight name", "a Python identifier not starting with '_'", name)
    if role not in ROLES:
        raise InputError(f"{field}.role", " or ".join(f'"{r}"' for r in ROLES), role)
    if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in (low, high)) or not low <= high:
        raise InputError(f"{field}.range", "finite numbers low ≤ high", (low, high))
    if not isinstance(default, (int, float)) or not low <= default <= high:
        raise InputError(f"{field}.default", f"a number in [{low:g}, {high:g}]", default)
    if slider is None:
        slider = (float(low), float(high), (float(high) - float(low)) / 100 or 1.0)
    spec = WeightSpec(name, float(default), float(low), float(high), unit, doc, role,
                      tuple(float(v) for v in slider))
    old = WEIGHTS.get(name)
    if old is not None and old != spec:
        raise InputError(field, "a name not yet registered (it is, differently)", name)
    WEIGHTS[name] = spec
    return spec


def register_term(name: str, fn: Callable, *, task: bool, default: float | None = None, low: float = 0.0,
                  high: float | None = None, unit: str = "–", doc: str = "", weight: str | None = None,
                  slider: tuple[float, float, float] | None = None) -> Term:
    """Register a cost term and its weight; everything else derives from this call.

    Args:
        name: The term's name (its key in the breakdown, ``Plan.costs`` and the JSON outputs).
        fn: ``fn(path, scene, weights, ctx, config, exact=False) -> ()``, pure and jittable.
        task: Whether it is part of C_Task (the observer's model of efficient motion, also used for the
            expected paths); else it is a legibility term, with weight 0 in the baseline planner.
        default, low, high, unit, doc, slider: Its weight's registration (:func:`register_weight`);
            leave ``default`` None to reuse an already registered weight.
        weight: Its weight's name; default ``name`` for a task term, ``"lambda_" + name`` otherwise.

    Returns:
        The table entry.

    Raises:
        InputError: on a bad registration, or a term name already registered with another function.
    """
    weight = weight or (name if task else f"lambda_{name}")
    if default is not None:
        if high is None:
            raise InputError(f"terms.{name}.high", "the upper end of its weight's valid range", high)
        register_weight(weight, default, low=low, high=high, unit=unit, doc=doc,
                        role="task" if task else "legibility", slider=slider)
    elif weight not in WEIGHTS:
        raise InputError(f"terms.{name}.weight", f"a registered weight (or give a default for {weight!r})", weight)
    term = Term(fn, weight, bool(task))
    old = TERMS.get(name)
    if old is not None and old != term:
        raise InputError(f"terms.{name}", "a term name not yet registered (it is, differently)", name)
    TERMS[name] = term
    return term


def weight_names() -> tuple[str, ...]:
    """Every registered weight, in :class:`~legibot_jax.types.Weights` field order (by role, then registration)."""
    return tuple(n for role in ROLES for n, s in WEIGHTS.items() if s.role == role)


def legibility_weight_names() -> tuple[str, ...]:
    """The λ of every legibility term (``lambda_sim``, ``lambda_fov``, …): what the baseline sets to 0."""
    return tuple(n for n in weight_names() if WEIGHTS[n].role == "legibility")


def spec(name: str, field: str | None = None) -> WeightSpec:
    """The registration of weight ``name``.

    Raises:
        InputError: naming ``field`` (default ``weights.<name>``) when no such weight is registered.
    """
    if name not in WEIGHTS:
        raise InputError(field or f"weights.{name}", f"one of {sorted(WEIGHTS)}", name)
    return WEIGHTS[name]


def check_weight(name: str, value, field: str | None = None) -> float:
    """``value`` as a float if it is a finite number within weight ``name``'s registered range.

    Args:
        name: The weight's name.
        value: The value to check.
        field: Name to give in the error (default ``weights.<name>``; e.g. ``"--lambda-sim"``).

    Raises:
        InputError: naming the field and the range.
    """
    field = field or f"weights.{name}"
    s = spec(name, field)
    lo, hi = s.low, s.high
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise InputError(field, f"a finite number in [{lo:g}, {hi:g}]", value)
    if not lo <= value <= hi:
        raise InputError(field, f"a number in [{lo:g}, {hi:g}]", float(value))
    return float(value)


def baseline(weights):
    """The baseline planner's weights: the same, with every legibility λ set to 0.

    Args:
        weights: :class:`~legibot_jax.types.Weights` (any leaf shape).

    Returns:
        Weights of the same structure.
    """
    return weights._replace(**{n: jnp.zeros_like(getattr(weights, n)) for n in legibility_weight_names()})


class _Derived(Mapping):
    """A read-only mapping computed from the registry on every access (so it sees later registrations)."""

    def __init__(self, value: Callable[[WeightSpec], object], doc: str):
        self._value = value
        self.__doc__ = doc

    def __getitem__(self, name: str):
        if name not in WEIGHTS:
            raise KeyError(name)
        return self._value(WEIGHTS[name])

    def __iter__(self) -> Iterator[str]:
        return iter(weight_names())

    def __len__(self) -> int:
        return len(WEIGHTS)

    def __repr__(self) -> str:
        return repr(dict(self))


#: name → default of every registered weight (a live view of :data:`WEIGHTS`).
DEFAULTS: Mapping[str, float] = _Derived(lambda s: s.default, "name → default of every registered weight.")
#: name → ``(low, high)`` valid range of every registered weight (a live view of :data:`WEIGHTS`).
RANGES: Mapping[str, tuple[float, float]] = _Derived(lambda s: (s.low, s.high),
                                                     "name → (low, high) of every registered weight.")
