"""The package's compile options (:mod:`legibot_jax.xla`): chosen by LEGIBOT_JAX_XLA, passed to every program."""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import pytest

from legibot_jax import cli, xla
from legibot_jax.errors import InputError


def test_the_mode_is_fast_compile_unless_set_and_a_bad_value_names_the_variable(monkeypatch):
    monkeypatch.delenv(xla.ENV, raising=False)
    assert xla.mode() == "fast-compile"
    assert xla.compiler_options() == (xla.FAST_COMPILE if jax.default_backend() == "cpu" else None)
    monkeypatch.setenv(xla.ENV, "Default")
    assert xla.mode() == "default" and xla.compiler_options() is None
    monkeypatch.setenv(xla.ENV, "fastest")
    with pytest.raises(InputError, match="LEGIBOT_JAX_XLA"):
        xla.mode()


def test_the_cli_refuses_a_bad_mode_before_any_work(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv(xla.ENV, "fastest")
    out = tmp_path / "plan.json"
    assert cli.main(["plan", "toy-two-goals", "--out", str(out)]) == 2
    assert "LEGIBOT_JAX_XLA" in capsys.readouterr().err and not out.exists()


def test_the_options_reach_the_compiler(monkeypatch):
    """An option the compiler does not know fails the program built by ``xla.jit``: the options are passed, and
    only there (``jax.jit`` compiles the same function)."""
    if jax.default_backend() != "cpu":  # the options apply to XLA:CPU only
        assert xla.compiler_options() is None
        return
    f = lambda x: jnp.sin(x) * 2  # noqa: E731
    monkeypatch.setattr(xla, "FAST_COMPILE", {"xla_cpu_no_such_option": True})
    monkeypatch.setattr(xla, "_accepted", lambda items: True)  # as if the probe had accepted it
    with pytest.raises(Exception, match="xla_cpu_no_such_option"):
        xla.jit(f)(jnp.float32(1.0))
    assert float(jax.jit(f)(jnp.float32(1.0))) == pytest.approx(2 * 0.841471, abs=1e-5)


def test_a_jaxlib_that_refuses_the_options_gets_xla_defaults_with_one_warning(monkeypatch):
    if jax.default_backend() != "cpu":
        assert xla.compiler_options() is None
        return
    monkeypatch.setattr(xla, "FAST_COMPILE", {"xla_cpu_no_such_option_either": True})
    with pytest.warns(RuntimeWarning, match="refuses the compile options"):
        assert xla.compiler_options() is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert xla.compiler_options() is None  # the probe is cached: no second warning
    g = xla.jit(lambda x: x * 3)
    assert float(g(jnp.float32(2.0))) == 6.0


def test_a_jitted_function_keeps_its_name_doc_and_jit_attributes():
    from legibot_jax.optimize import plan_step

    assert plan_step.__name__ == "plan_step" and "replanning step" in plan_step.__doc__
    assert callable(plan_step.trace) and isinstance(plan_step._cache_size(), int)
