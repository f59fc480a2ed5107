"""How the package's programs are compiled: one set of XLA compile options for every program that holds the planner.

On XLA:CPU the package compiles with the legacy loop emitters (``xla_cpu_use_fusion_emitters = False``,
:data:`FAST_COMPILE`), set per program (``jax.jit(..., compiler_options=...)``), never through ``XLA_FLAGS``, so other
JAX code in the process keeps XLA's defaults. Measured on the project's 2-core CPU (README, "XLA:CPU options"): the
planner's first plan compiles about a third faster (backend compile 5.8 → 4.0 s) and the warm replan takes about
20 % longer (1.18 → 1.44 ms, well inside the replan period); batched closed-loop rollouts run at the same rate and
compile faster. The two code generators round float32 kernels differently, and the closed loop amplifies that
(README, "Single closed-loop runs are chaotic"): every program that plans (``optimize.plan_step``, its stored
export in :mod:`legibot_jax.aot`, the rollouts, the batched planners) takes the same options, so the Python loop
and the JAX rollout plan with the same rounding.

``LEGIBOT_JAX_XLA`` chooses, read when a program is first called:

* ``fast-compile`` (the default): :data:`FAST_COMPILE` on the CPU backend, XLA's defaults elsewhere;
* ``default``: XLA's defaults everywhere.

A jaxlib that does not know an option (it would refuse every program) gets XLA's defaults, with one warning.
"""

from __future__ import annotations

import functools
import os
import warnings

import jax
import numpy as np

from legibot_jax.errors import InputError

ENV = "LEGIBOT_JAX_XLA"
MODES = ("fast-compile", "default")
#: The compile options of ``fast-compile`` on XLA:CPU.
FAST_COMPILE = {"xla_cpu_use_fusion_emitters": False}


def mode() -> str:
    """``LEGIBOT_JAX_XLA`` (default ``fast-compile``).

    Raises:
        InputError: Naming ``LEGIBOT_JAX_XLA`` when it is set to anything but :data:`MODES`.
    """
    m = os.environ.get(ENV, "fast-compile").strip().lower() or "fast-compile"
    if m not in MODES:
        raise InputError(ENV, " or ".join(f'"{x}"' for x in MODES), os.environ.get(ENV))
    return m


@functools.cache
def _accepted(items: tuple) -> bool:
    """Whether this jaxlib compiles a program with these options (a one-element program, once per process)."""
    try:
        jax.jit(lambda x: x + 1, compiler_options=dict(items)).lower(np.float32(0)).compile()
    except Exception as e:  # noqa: BLE001 - an unknown option is an INVALID_ARGUMENT of the runtime
        warnings.warn(f"{ENV}=fast-compile: this jaxlib refuses the compile options {dict(items)} ({e}); "
                      f"the package compiles with XLA's defaults", RuntimeWarning, stacklevel=3)
        return False
    return True


def compiler_options() -> dict | None:
    """The compile options of the package's programs on the default backend: a dict, or None for XLA's defaults."""
    if mode() == "default" or jax.default_backend() != "cpu":
        return None
    items = tuple(sorted(FAST_COMPILE.items()))
    return dict(items) if _accepted(items) else None


class _Jit:
    """``jax.jit(fun, compiler_options=compiler_options(), **kw)``, built when first called or inspected.

    Built lazily so that importing the package neither starts a JAX backend nor fixes the options before the
    user has set ``LEGIBOT_JAX_XLA`` or the platform. Attributes (``trace``, ``lower``, ``_cache_size``, …) are
    the jitted function's.
    """

    def __init__(self, fun, kw: dict):
        self._fun, self._kw, self._jitted = fun, kw, None
        functools.update_wrapper(self, fun)

    def _get(self):
        if self._jitted is None:
            self._jitted = jax.jit(self._fun, compiler_options=compiler_options(), **self._kw)
        return self._jitted

    def __call__(self, *args, **kwargs):
        return self._get()(*args, **kwargs)

    def __getattr__(self, name):
        if name.startswith("__") or name in ("_fun", "_kw", "_jitted"):
            raise AttributeError(name)
        return getattr(self._get(), name)


def jit(fun=None, **kw):
    """:func:`jax.jit` with the package's compile options; usable as ``jit(f, ...)`` or ``@jit(static_argnames=...)``.

    Args:
        fun: The function; None returns a decorator.
        **kw: :func:`jax.jit`'s other arguments (not ``compiler_options``).
    """
    if fun is None:
        return lambda f: _Jit(f, kw)
    return _Jit(fun, kw)
