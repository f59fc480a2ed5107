"""The registry of cost terms and weights (issue 13, item 1).

A toy term registered from outside the package (``tests/toy_term.py``, one function and one
``register_term`` call, no edit of any project file) is found in ``Weights``, the defaults, the
ranges, the baseline, the breakdown and the optimiser's costs, the gradient-check suite, the
``[planner]`` keys of a scenario file, the CLI's ``--weight``, the sweep's kept costs and axes, and
the notebook's sliders. Registration changes process-wide state, so the toy runs in subprocesses.
"""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import legibot_jax as lj
from legibot_jax import costs, registry
from legibot_jax.errors import InputError

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent

BUILTIN = ("lambda_sim", "lambda_fov", "lambda_route", "goal", "obstacle", "approach", "accel", "jerk", "speed",
           "limits", "preferred_speed", "clearance", "sim_early", "sim_confident")


def _run(code: str, *args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]),
           "LEGIBOT_JAX_CACHE": "off", "JAX_PLATFORMS": "cpu"}
    return subprocess.run([sys.executable, *(["-c", textwrap.dedent(code)] if code else []), *args], cwd=ROOT,
                          env=env, capture_output=True, text=True, timeout=timeout)


# ---- the built-in registrations --------------------------------------------------------------

def test_builtin_weights_keep_their_order_defaults_and_ranges():
    assert registry.weight_names() == BUILTIN
    assert lj.Weights._fields == BUILTIN
    assert registry.legibility_weight_names() == ("lambda_sim", "lambda_fov", "lambda_route")
    assert lj.DEFAULT_WEIGHTS["lambda_sim"] == 40.0 and lj.DEFAULT_WEIGHTS["clearance"] == 0.15
    assert lj.types.WEIGHT_RANGES["preferred_speed"] == (0.0, 0.55)
    assert list(costs.TERMS) == ["goal", "obstacle", "approach", "accel", "jerk", "speed", "limits", "sim", "fov",
                                 "route"]
    assert {n: t.weight for n, t in costs.TERMS.items() if not t.task} == {"sim": "lambda_sim", "fov": "lambda_fov",
                                                                           "route": "lambda_route"}
    assert all(t.task == (registry.WEIGHTS[t.weight].role == "task") for t in costs.TERMS.values())


def test_readme_parameter_table_lists_every_registered_weight():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    for s in registry.WEIGHTS.values():
        row = next((line for line in text.splitlines() if line.startswith(f"| `{s.name}` | ")), None)
        assert row is not None, s.name
        assert row.split("|")[2].strip() == repr(s.default) and row.split("|")[3].strip() == s.unit, row


def test_weights_behave_like_the_namedtuple_they_replace():
    w = lj.make_weights(lambda_sim=2.0)
    assert float(w.lambda_sim) == 2.0 and w._fields == BUILTIN and len(w) == len(BUILTIN)
    assert list(w._asdict()) == list(BUILTIN) and float(list(w)[1]) == 1.0 and float(w[3]) == 1.0
    w2 = w._replace(lambda_fov=jnp.float32(3.0))
    assert float(w2.lambda_fov) == 3.0 and float(w.lambda_fov) == 1.0
    with pytest.raises(ValueError):
        w._replace(lambda_typo=1.0)
    with pytest.raises(AttributeError):
        w.lambda_sim = 1.0
    with pytest.raises(TypeError):
        lj.Weights(lambda_sim=1.0)
    assert float(pickle.loads(pickle.dumps(w)).lambda_sim) == 2.0
    leaves, treedef = jax.tree_util.tree_flatten(w)
    assert len(leaves) == len(BUILTIN) and float(jax.tree_util.tree_unflatten(treedef, leaves).goal) == 1.0
    paths = [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(w)[0]]
    assert paths[0] == ".lambda_sim"
    stacked = jax.tree_util.tree_map(lambda x: jnp.stack([x, 2 * x]), w)
    np.testing.assert_allclose(jax.jit(jax.vmap(lambda v: v.lambda_sim * v.goal))(stacked), [2.0, 8.0])


def test_baseline_zeroes_every_legibility_weight_only():
    w = lj.make_weights(lambda_sim=7.0, lambda_fov=2.0)
    b = registry.baseline(w)
    assert float(b.lambda_sim) == 0.0 and float(b.lambda_fov) == 0.0 and float(b.goal) == 1.0
    for name in registry.weight_names():
        assert float(getattr(b, name)) == float(getattr(lj.baseline_weights(w), name))


@pytest.mark.parametrize("kw, field", [
    (dict(name="2bad", default=1.0, low=0.0, high=1.0), "weight name"),
    (dict(name="toy_w", default=5.0, low=0.0, high=1.0), "weights.toy_w.default"),
    (dict(name="toy_w", default=0.0, low=1.0, high=0.0), "weights.toy_w.range"),
    (dict(name="toy_w", default=0.0, low=0.0, high=float("inf")), "weights.toy_w.range"),
    (dict(name="toy_w", default=0.0, low=0.0, high=1.0, role="other"), "weights.toy_w.role"),
    (dict(name="clearance", default=0.3, low=0.0, high=2.0), "weights.clearance"),
])
def test_bad_registrations_name_the_field(kw, field):
    before = dict(registry.WEIGHTS)
    with pytest.raises(InputError) as e:
        registry.register_weight(**kw)
    assert e.value.field == field
    assert registry.WEIGHTS == before


def test_bad_term_registrations_name_the_field():
    with pytest.raises(InputError) as e:
        registry.register_term("toy_x", costs.goal_cost, task=True)
    assert e.value.field == "terms.toy_x.weight"
    with pytest.raises(InputError) as e:
        registry.register_term("toy_x", costs.goal_cost, task=True, default=1.0)
    assert e.value.field == "terms.toy_x.high"
    with pytest.raises(InputError) as e:
        registry.register_term("goal", costs.jerk_cost, task=True, weight="goal")
    assert e.value.field == "terms.goal"
    assert "toy_x" not in costs.TERMS and "toy_x" not in registry.WEIGHTS
    registry.register_term("goal", costs.goal_cost, task=True, weight="goal")  # the same again: a no-op
    assert list(costs.TERMS)[0] == "goal"


def test_check_weight_names_the_field_and_range():
    assert registry.check_weight("clearance", 0.3) == 0.3
    with pytest.raises(InputError, match=r"\[0, 2\]") as e:
        registry.check_weight("clearance", 3.0, "--weight clearance")
    assert e.value.field == "--weight clearance"
    with pytest.raises(InputError) as e:
        registry.check_weight("clearence", 0.3)
    assert e.value.field == "weights.clearence"


def test_cli_weight_option_sets_any_weight_and_names_bad_ones(tmp_path):
    from legibot_jax.cli import build_parser, load_with_overrides, main

    args = build_parser().parse_args(["plan", "restaurant-s1-target0", "--weight", "clearance=0.3", "--weight",
                                      "lambda-sim=12", "--lambda-fov", "2", "--out", str(tmp_path / "p.json")])
    w = load_with_overrides(args).weights
    assert (float(w.clearance), float(w.lambda_sim), float(w.lambda_fov)) == pytest.approx((0.3, 12.0, 2.0))
    args = build_parser().parse_args(["plan", "restaurant-s1-target0", "--weight", "lambda_sim=12",
                                      "--lambda-sim", "3", "--out", str(tmp_path / "p.json")])
    assert float(load_with_overrides(args).weights.lambda_sim) == 3.0  # the flag of its own wins
    for bad in ("clearence=0.3", "clearance=9", "sim_early=-1"):
        assert main(["plan", "restaurant-s1-target0", "--weight", bad, "--out", str(tmp_path / "p.json")]) == 2
    assert not (tmp_path / "p.json").exists()
    for bad in ("clearance", "clearance=abc", "=1", "clearance=nan"):
        with pytest.raises(SystemExit) as e:
            build_parser().parse_args(["plan", "restaurant-s1-target0", "--weight", bad, "--out", "p.json"])
        assert e.value.code == 2


# ---- a toy term, registered with no other edit ------------------------------------------------

TOY_SCENARIO = """
name = "toy"
[robot]
xy = [0.0, 0.0]
[[goals]]
name = "a"
xy = [3.0, 1.0]
target = true
[[goals]]
name = "b"
xy = [3.0, -1.0]
[[observers]]
name = "o"
xy = [4.0, 1.5]
heading_deg = 180.0
fov_deg = 120.0
[planner]
horizon = 6
task_iters = 20
legible_iters = 20
lambda_toy = 2.0
"""

TOY_CHECKS = """
import json, sys
import numpy as np
import jax.numpy as jnp
import legibot_jax as lj
from legibot_jax import costs, registry, sweep
from legibot_jax.cli import build_parser, load_with_overrides, main
import toy_term  # the registration: one function and one register_term call

toml, out = sys.argv[1], sys.argv[2]
w = lj.make_weights()
assert "lambda_toy" in lj.Weights._fields and float(w.lambda_toy) == 0.5, "Weights"
assert lj.DEFAULT_WEIGHTS["lambda_toy"] == 0.5 and lj.types.WEIGHT_RANGES["lambda_toy"] == (0.0, 10.0), "defaults"
assert registry.legibility_weight_names() == ("lambda_sim", "lambda_fov", "lambda_route", "lambda_toy"), \
    "legibility weights"
b = registry.baseline(w._replace(lambda_toy=jnp.float32(3.0)))
assert float(b.lambda_toy) == 0.0 and float(b.lambda_sim) == 0.0 and float(b.goal) == 1.0, "baseline"
assert float(lj.baseline_weights(w._replace(lambda_toy=jnp.float32(3.0))).lambda_toy) == 0.0, "optimize.baseline_weights"

scn = lj.load_scenario(toml)  # [planner] lambda_toy = 2.0 is a key it accepts
assert float(scn.weights.lambda_toy) == 2.0, "TOML key"
path = jnp.linspace(jnp.zeros(2), jnp.array([2.0, 0.5]), scn.config.horizon + 1)
ctx = costs.CostContext(scn.scene.goals[0], jnp.stack([path] * scn.config.max_goals))
br = costs.breakdown(path, scn.scene, scn.weights, ctx, scn.config)
manual = sum(float(getattr(scn.weights, t.weight)) * float(br[n]) for n, t in costs.TERMS.items())
assert "toy" in br and abs(float(br["total"]) - manual) < 1e-3 * max(1.0, abs(manual)), "breakdown"
assert abs(float(costs.legible_cost(path, scn.scene, scn.weights, ctx, scn.config, exact=True)) - manual) < 1e-2, "C_LA"
assert abs(float(costs.task_cost(path, scn.scene, scn.weights, ctx, scn.config, exact=True)) - float(br["task"])) < 1e-3

args = build_parser().parse_args(["plan", toml, "--weight", "lambda_toy=3", "--out", out])
assert float(load_with_overrides(args).weights.lambda_toy) == 3.0, "--weight"
assert main(["plan", toml, "--weight", "lambda_toy=11", "--out", out]) == 2, "--weight range"
assert main(["plan", toml, "--weight", "lambda_toy=3", "--out", out]) == 0, "legibot plan"
report = json.load(open(out))
assert report["weights"]["lambda_toy"] == 3.0, "plan.json weights"
assert "toy" in report["plans"]["legible"]["costs"] and "toy" in report["plans"]["baseline"]["costs"], "Plan.costs"

assert "toy" in sweep.kept_costs(), "sweep costs"
print("OK")
"""


def test_a_toy_term_needs_no_other_edit(tmp_path):
    toml = tmp_path / "toy.toml"
    toml.write_text(TOY_SCENARIO)
    r = _run(TOY_CHECKS, str(toml), str(tmp_path / "plan.json"))
    assert r.returncode == 0 and r.stdout.strip().endswith("OK"), r.stdout[-3000:] + r.stderr[-3000:]


def test_a_toy_term_is_in_the_gradient_check_suite():
    r = _run("", "-m", "pytest", "-p", "toy_term", "-rA", "-x", "-k", "toy", "-p", "no:cacheprovider",
             str(TESTS / "test_core_gradients.py"))
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    passed = [line for line in r.stdout.splitlines() if "test_check_grads_every_term[" in line and "PASSED" in line]
    assert len(passed) == 7 and all("toy" in line for line in passed), r.stdout[-2000:]  # one per singular case


def test_without_the_toy_the_scenario_key_is_unknown(tmp_path):
    toml = tmp_path / "toy.toml"
    toml.write_text(TOY_SCENARIO)
    with pytest.raises(InputError) as e:
        lj.load_scenario(str(toml))
    assert "lambda_toy" in str(e.value)


def test_the_notebook_sliders_come_from_the_registry():
    src = (ROOT / "notebooks" / "lambda_exploration.py").read_text(encoding="utf-8")
    assert "LAMBDAS = legibility_weight_names()" in src
    assert "for k in LAMBDAS}" in src and "WEIGHTS[k].slider" in src
    assert registry.WEIGHTS["lambda_sim"].slider == (0.0, 120.0, 1.0)
    assert registry.WEIGHTS["lambda_fov"].slider == (0.0, 5.0, 0.05)
