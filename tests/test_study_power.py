"""A-priori power analysis of the Wilcoxon–Mann–Whitney test (G*Power's A.R.E. method, normal parent)."""

import argparse
import math

import pytest
from scipy import optimize, stats

from legibot_jax.errors import InputError
from legibot_jax.evaluation import power_wmw, power_wmw_details
from legibot_jax.evaluation.commands import register
from legibot_jax.evaluation.study import _t_power


def test_paper_inputs_give_106():
    assert power_wmw(0.5, 0.05, 0.8) == 106
    r = power_wmw_details(0.5, 0.05, 0.8, tails=1)
    assert r["n_per_group"] == 53 and r["t_test_n_per_group"] == 51      # the t test alone: 102
    assert r["actual_power"] >= 0.8
    assert _t_power(52, 0.5, 0.05, 1, 3 / math.pi) < 0.8                  # 52 per group is not enough


def test_equals_real_t_test_n_divided_by_are():
    # The same procedure stated the other way: the real-valued t-test n per group, / (3/π), rounded up.
    for d, alpha, power, tails in [(0.5, 0.05, 0.8, 1), (0.5, 0.05, 0.95, 1), (0.8, 0.05, 0.8, 2),
                                   (0.3, 0.01, 0.9, 1), (0.5, 0.05, 0.8, 2)]:
        n_t = optimize.brentq(lambda n: _t_power(n, d, alpha, tails, 1.0) - power, 2.0, 1e5)
        assert power_wmw(d, alpha, power, tails) == 2 * math.ceil(n_t / (3 / math.pi))


def test_t_power_is_the_noncentral_t():
    n, d = 40, 0.5
    df, ncp = 2 * n - 2, d * math.sqrt(n / 2)
    crit = stats.t.ppf(0.95, df)
    assert _t_power(n, d, 0.05, 1, 1.0) == pytest.approx(stats.nct.sf(crit, df, ncp))


def test_two_tails_and_monotonicity():
    assert power_wmw(0.5, 0.05, 0.8, tails=2) == 134
    assert power_wmw(0.8, 0.05, 0.8) < power_wmw(0.5, 0.05, 0.8) < power_wmw(0.5, 0.05, 0.9)


@pytest.mark.parametrize("kw, field", [
    (dict(effect_size=0.0), "effect_size"), (dict(effect_size=-1.0), "effect_size"),
    (dict(alpha=1.5), "alpha"), (dict(power=1.0), "power"), (dict(power=0.01), "power"), (dict(tails=3), "tails"),
])
def test_bad_inputs(kw, field):
    args = dict(effect_size=0.5, alpha=0.05, power=0.8, tails=1) | kw
    with pytest.raises(InputError) as e:
        power_wmw(**args)
    assert e.value.field == field


def test_cli_power(capsys):
    parser = argparse.ArgumentParser(prog="legibot")
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["study", "power", "--effect-size", "0.5", "--alpha", "0.05", "--power", "0.8"])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "total N = 106" in out and "n per group = 53" in out
