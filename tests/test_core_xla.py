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


def test_the_options_reach_the_compiler_and_a_jaxlib_that_refuses_them_gets_xla_defaults(monkeypatch):
    """An option the compiler does not know fails the first compile of a program built by ``xla.jit`` (so the
    options are passed): the package then warns once and compiles that program, and every later one, with XLA's
    defaults. No probe compile: a process that loads a stored executable compiles nothing."""
    monkeypatch.setenv(xla.ENV, "fast-compile")
    if jax.default_backend() != "cpu":  # the options apply to XLA:CPU only
        assert xla.compiler_options() is None
        return
    monkeypatch.setattr(xla, "FAST_COMPILE", {"xla_cpu_no_such_option": True})
    monkeypatch.setattr(xla, "_REFUSED", [])
    f = xla.jit(lambda x: jnp.sin(x) * 2)
    with pytest.warns(RuntimeWarning, match="refuses the compile options"):
        assert float(f(jnp.float32(1.0))) == pytest.approx(2 * 0.841471, abs=1e-5)
    assert xla.compiler_options() is None
    lowered = jax.jit(lambda x: x * 3).lower(jnp.float32(2.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # one warning per process
        assert float(xla.jit(lambda x: x * 3)(jnp.float32(2.0))) == 6.0
        assert float(xla.compile_lowered(lowered)(jnp.float32(2.0))) == 6.0


def test_compile_lowered_passes_the_options(monkeypatch):
    monkeypatch.setenv(xla.ENV, "fast-compile")
    if jax.default_backend() != "cpu":
        assert xla.compiler_options() is None
        return
    lowered = jax.jit(lambda x: x * 3).lower(jnp.float32(2.0))
    assert float(xla.compile_lowered(lowered)(jnp.float32(2.0))) == 6.0  # the real options are accepted
    monkeypatch.setattr(xla, "FAST_COMPILE", {"xla_cpu_no_such_option_either": True})
    monkeypatch.setattr(xla, "_REFUSED", [])
    with pytest.warns(RuntimeWarning, match="xla_cpu_no_such_option_either"):
        assert float(xla.compile_lowered(lowered)(jnp.float32(2.0))) == 6.0


def test_a_jitted_function_keeps_its_name_doc_and_jit_attributes():
    from legibot_jax.optimize import plan_step

    assert plan_step.__name__ == "plan_step" and "replanning step" in plan_step.__doc__
    assert callable(plan_step.trace) and isinstance(plan_step._cache_size(), int)


def test_a_program_nested_in_another_transformation_takes_the_enclosing_programs_options():
    """JAX refuses compile options on a nested jit: inside jit, vmap or grad the function is a plain jit."""
    f = xla.jit(lambda x: jnp.sin(x) * x)
    x = jnp.linspace(0.0, 1.0, 3, dtype=jnp.float32)
    np_ref = jnp.sin(x) * x
    assert jnp.allclose(f(x), np_ref)
    assert jnp.allclose(xla.jit(lambda y: f(y) + 1.0)(x), np_ref + 1.0)
    assert jnp.allclose(jax.vmap(f)(x), np_ref)
    assert float(jax.grad(lambda y: f(y).sum())(x)[1]) == pytest.approx(float(jnp.sin(0.5) + 0.5 * jnp.cos(0.5)), abs=1e-5)
