"""The argparse pieces shared by every command module: ``type=`` converters and the planner's options.

The converters raise :class:`argparse.ArgumentTypeError` with the expected form and the text it got,
so argparse reports ``error: argument --flag: expected ..., got '...'`` and exits with status 2. They
check only the form of a value (a number, ``NAME=VALUE``). Its meaning (a weight's range, a horizon of
at least 3, a known C_Sim form) is checked once, by the library where the value enters
(:func:`legibot_jax.registry.check_weight`, :class:`~legibot_jax.types.PlannerConfig`, the scenario
loader), and :func:`load_with_overrides` / :func:`with_objective_args` only rename the field of such an
:class:`~legibot_jax.errors.InputError` to the flag that set it.
"""

from __future__ import annotations

import argparse
import dataclasses
import math

from legibot_jax.errors import InputError
from legibot_jax.registry import check_weight, spec, weight_names
from legibot_jax.scenario import load_scenario
from legibot_jax.types import OBSERVER_SETS, ROUTES, SIM_FORMS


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


# ---- the planner's options (plan, simulate, demo, sweep, tune) ---------------------------------------

def load_with_overrides(args) -> "object":
    """Load ``args.scenario`` and apply the ``--weight``, ``--lambda-sim``, ``--lambda-fov``, ``--horizon`` overrides.

    Every value is checked by the library (the weight registry, :class:`~legibot_jax.types.PlannerConfig`);
    an error of an overridden field is re-raised naming its flag.

    Raises:
        InputError: naming the scenario's field or the flag.
    """
    scn = load_scenario(args.scenario)
    over = {**scn.planner, **weight_overrides(args)}
    if getattr(args, "horizon", None) is not None:
        over["horizon"] = args.horizon
    scn = dataclasses.replace(scn, planner=over)
    try:
        scn = with_objective_args(scn, args)
        scn.config, scn.weights  # validate
    except InputError as e:
        if e.field == "planner.horizon" and getattr(args, "horizon", None) is not None:
            raise InputError("--horizon", e.expected, e.got) from None
        raise
    return scn


#: ``PlannerConfig`` fields that choose the legibility objective, and their CLI flags.
OBJECTIVE_FLAGS = {"sim_form": "--sim-form", "observers": "--observers", "route": "--route"}


def add_objective_args(p: argparse.ArgumentParser) -> None:
    """``--sim-form``, ``--observers`` and ``--route`` (the scenario's ``[planner]`` values otherwise)."""
    p.add_argument("--sim-form", metavar="FORM", help=f"C_Sim form: {', '.join(SIM_FORMS)} "
                   "(default: the scenario's planner.sim_form, else belief)")
    p.add_argument("--observers", metavar="WHO", help=f"who must read the intent: {', '.join(OBSERVER_SETS)} "
                   "(default: the scenario's planner.observers, else target)")
    p.add_argument("--route", metavar="ROUTE", help=f"the delivery's route: {', '.join(ROUTES)} (legible: searched "
                   "once per delivery and tracked, weight lambda_route; default: the scenario's planner.route, "
                   "else none)")


def objective_overrides(args) -> dict:
    """The ``PlannerConfig`` overrides given by ``--sim-form`` / ``--observers`` / ``--route`` (unchecked here:
    :class:`~legibot_jax.types.PlannerConfig` checks them, see :func:`with_objective_args`)."""
    return {key: getattr(args, key) for key in OBJECTIVE_FLAGS if getattr(args, key, None) is not None}


def with_objective_args(scn, args):
    """``scn`` with the ``--sim-form`` / ``--observers`` / ``--route`` overrides in its ``[planner]`` table, validated.

    Raises:
        InputError: naming the flag (and the ``planner.`` field) of a bad value or combination.
    """
    over = objective_overrides(args)
    if not over:
        return scn
    scn = dataclasses.replace(scn, planner={**scn.planner, **over})
    try:
        scn.config
    except InputError as e:
        key = e.field[len("planner."):] if e.field.startswith("planner.") else None
        if key in over:
            raise InputError(f"{OBJECTIVE_FLAGS[key]} ({e.field})", e.expected, e.got) from None
        raise
    return scn


#: The weights that also have a flag of their own (``--lambda-sim X`` is ``--weight lambda_sim=X``).
WEIGHT_FLAGS = {"lambda_sim": "--lambda-sim", "lambda_fov": "--lambda-fov"}


def weight_overrides(args) -> dict[str, float]:
    """The weights given by ``--weight NAME=VALUE`` (repeatable) and ``--lambda-sim`` / ``--lambda-fov``.

    A flag of its own wins over ``--weight`` for the same weight.

    Raises:
        InputError: naming the option (``--weight NAME`` or the flag) on an unknown weight or a value
            outside its registered range (:func:`legibot_jax.registry.check_weight`, the library's check).
    """
    over = {}
    for key, value in getattr(args, "weight", None) or ():
        over[key] = check_weight(key, value, f"--weight {key}")
    for key, flag in WEIGHT_FLAGS.items():
        if getattr(args, key, None) is not None:
            over[key] = check_weight(key, getattr(args, key), flag)  # InputError naming the flag and range
    return over


def add_weight_args(p: argparse.ArgumentParser) -> None:
    """``--weight NAME=VALUE`` for every registered weight, plus ``--lambda-sim`` and ``--lambda-fov``."""
    for key, flag in WEIGHT_FLAGS.items():
        s = spec(key)
        p.add_argument(flag, type=finite_float,
                       help=f"{key.replace('lambda_', 'λ_')} in [{s.low:g}, {s.high:g}] "
                            f"(default: the scenario's, else {s.default:g})")
    p.add_argument("--weight", type=weight_assignment, action="append", metavar="NAME=VALUE",
                   help="set any weight (repeatable): " + ", ".join(weight_names()) + " (ranges and defaults: README, "
                        "Parameters; default: the scenario's [planner] value, else the registered default)")
    add_objective_args(p)
