"""How the package's programs are compiled: one set of XLA compile options for every program that holds the planner.

On XLA:CPU the package compiles with the legacy loop emitters (``xla_cpu_use_fusion_emitters = False``,
:data:`FAST_COMPILE`), set per program (``jax.jit(..., compiler_options=...)``), never through ``XLA_FLAGS``, so
other JAX code in the process keeps XLA's defaults. Measured on the project's 2-core CPU (README, "XLA:CPU
options"): the planner's first plan compiles about a third faster (backend compile 7.8 → 5.4 s) and the warm
replan takes 0.2–0.4 ms longer (well inside the replan period); batched closed-loop rollouts run at the same rate
and compile faster. The two code generators round float32 kernels differently, and the closed loop amplifies
that (README, "Single closed-loop runs are chaotic"): every program that plans (``optimize.plan_step``, its
stored export in :mod:`legibot_jax.aot`, the rollouts, the batched planners) takes the same options, so the
Python loop and the JAX rollout plan with the same rounding.

``LEGIBOT_JAX_XLA`` chooses, read when a program is first called:

* ``fast-compile`` (the default): :data:`FAST_COMPILE` on the CPU backend, XLA's defaults elsewhere;
* ``default``: XLA's defaults everywhere.

A jaxlib that does not know an option refuses the first compile with it; the package then compiles with XLA's
defaults, with one warning (no probe compile: a process that loads a stored executable compiles nothing).
"""

from __future__ import annotations

import functools
import os
import warnings

import jax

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


#: Set when this jaxlib has refused :data:`FAST_COMPILE` (an unknown option fails the compile, not the jit).
_REFUSED: list = []


def compiler_options() -> dict | None:
    """The compile options of the package's programs on the default backend: a dict, or None for XLA's defaults."""
    if mode() == "default" or _REFUSED or jax.default_backend() != "cpu":
        return None
    return dict(FAST_COMPILE)


def _refused(e: Exception, options: dict | None) -> bool:
    """Whether ``e`` is this jaxlib refusing ``options``; if so, remember it and warn (once per process)."""
    if not options or "No such compile option" not in str(e):
        return False
    if not _REFUSED:
        warnings.warn(f"{ENV}=fast-compile: this jaxlib refuses the compile options {options} ({e}); the package "
                      f"compiles with XLA's defaults", RuntimeWarning, stacklevel=3)
    _REFUSED.append(options)
    return True


def compile_lowered(lowered):
    """``lowered.compile()`` with the package's options (XLA's defaults where this jaxlib refuses them)."""
    options = compiler_options()
    try:
        return lowered.compile(compiler_options=options)
    except Exception as e:  # noqa: BLE001 - an unknown option is an INVALID_ARGUMENT of the runtime
        if not _refused(e, options):
            raise
        return lowered.compile()


try:  # whether no transformation is tracing: JAX refuses compile options on a jit nested inside another
    from jax._src.core import trace_state_clean as _trace_state_clean
except ImportError:  # pragma: no cover - another JAX: judge by the arguments
    _trace_state_clean = None


def _at_top_level(args, kwargs) -> bool:
    """Whether a call with these arguments compiles a program of its own (no jit, vmap or grad is tracing it)."""
    if _trace_state_clean is not None:
        return _trace_state_clean()
    return not any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves((args, kwargs)))


class _Jit:
    """``jax.jit(fun, compiler_options=compiler_options(), **kw)``, built when first called or inspected.

    Called inside another transformation (a jit, vmap or grad tracing it), it is ``jax.jit(fun, **kw)``: the
    enclosing program is compiled with its own options (JAX refuses them on a nested jit). Built lazily so that
    importing the package neither starts a JAX backend nor fixes the options before the user has set
    ``LEGIBOT_JAX_XLA`` or the platform. Attributes (``trace``, ``lower``, ``_cache_size``, …) are the top-level
    jitted function's.
    """

    def __init__(self, fun, kw: dict):
        self._fun, self._kw, self._jitted, self._nested, self._options = fun, kw, None, None, None
        functools.update_wrapper(self, fun)

    def _get(self):
        if self._jitted is None:
            self._options = compiler_options()
            self._jitted = jax.jit(self._fun, compiler_options=self._options, **self._kw)
        return self._jitted

    def __call__(self, *args, **kwargs):
        if _at_top_level(args, kwargs):
            try:
                return self._get()(*args, **kwargs)
            except Exception as e:  # noqa: BLE001 - an unknown option is an INVALID_ARGUMENT of the runtime
                if not _refused(e, self._options):
                    raise
                self._jitted, self._options = jax.jit(self._fun, **self._kw), None
                return self._jitted(*args, **kwargs)
        if self._nested is None:
            self._nested = jax.jit(self._fun, **self._kw)
        return self._nested(*args, **kwargs)

    def __getattr__(self, name):
        if name.startswith("__") or name in ("_fun", "_kw", "_jitted", "_nested", "_options"):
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
