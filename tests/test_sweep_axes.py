"""Sweeps and tuning over any two registered weights (issue 13, item 2): ``sweep(axes=...)``, ``tune(axes=...)``,
``legibot sweep --axis`` and ``legibot tune --axis``.

Open loop and a short horizon keep it fast; a grid point must equal one planner call with the same weights.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import legibot_jax as lj
from legibot_jax.cli import main
from legibot_jax.errors import InputError
from legibot_jax.scenario import parse_scenario
from legibot_jax.sweep import DEFAULT_AXES, common_config, parse_axes, sweep, tune

NAME = "head-turn"
AXES = {"lambda_sim": [0.0, 20.0], "preferred_speed": [0.3, 0.5]}
SMALL = ["--horizon", "8", "--iters", "30", "--batch-size", "8", "--cpu-devices", "1", "--open-loop"]


@pytest.fixture(autouse=True)
def no_persistent_cache(monkeypatch):
    monkeypatch.setenv("LEGIBOT_JAX_CACHE", "off")


@pytest.fixture(scope="module")
def cfg():
    return common_config([lj.load_scenario(NAME)]).replace(horizon=8, task_iters=30, legible_iters=30)


@pytest.fixture(scope="module")
def res(cfg):
    return sweep([NAME], config=cfg, batch_size=8, open_loop=True, axes=AXES)


def test_axes_name_the_result_and_the_json(res):
    assert res.axes == ("lambda_sim", "preferred_speed")
    assert res.legibility.shape == (1, 2, 2)
    np.testing.assert_allclose(res.lambda_sim, AXES["lambda_sim"])
    np.testing.assert_allclose(res.lambda_fov, AXES["preferred_speed"])
    d = json.loads(json.dumps(res.to_dict()))
    assert d["axes"] == ["lambda_sim", "preferred_speed"] and d["preferred_speed"] == [0.3, 0.5]
    assert "lambda_fov" not in d
    p = res.point(0, 1, 1)
    assert p["lambda_sim"] == 20.0 and p["preferred_speed"] == 0.5 and "lambda_fov" not in p


@pytest.mark.parametrize("i,j", [(1, 1), (0, 1), (1, 0)])
def test_a_grid_point_equals_one_planner_call_with_those_weights(res, cfg, i, j):
    scn = lj.load_scenario(NAME)
    w = scn.weights._replace(lambda_sim=jnp.float32(AXES["lambda_sim"][i]),
                             preferred_speed=jnp.float32(AXES["preferred_speed"][j]))
    plan = lj.plan_to_numpy(lj.LegibilityPlanner(cfg).plan(scn.build_scene(cfg), w))
    np.testing.assert_allclose(res.paths[0, i, j], plan.path, atol=1e-4)
    np.testing.assert_allclose(res.costs["total"][0, i, j], float(plan.costs["total"]), rtol=1e-4, atol=1e-4)


def test_the_second_axis_changes_the_plans(res):
    length = res.path_length[0]
    assert np.all(length[:, 1] > length[:, 0] + 0.02), length  # a faster cruise speed, a longer plan


def test_default_axes_keep_the_lambda_json():
    assert DEFAULT_AXES == ("lambda_sim", "lambda_fov")
    names, grids = parse_axes({"lambda_sim": "0:80:33", "lambda_fov": "0:4:17"})
    assert names == DEFAULT_AXES and [len(g) for g in grids] == [33, 17]


@pytest.mark.parametrize("axes, field", [
    ({"lambda_sim": [0.0]}, "axes"),
    ({"lambda_sim": [0.0], "clearence": [0.2]}, "axes.clearence"),
    ({"lambda_sim": [0.0], "clearance": [0.2, 3.0]}, "clearance"),
    ({"lambda_sim": [0.0], "clearance": "0.2:0.1:3"}, "clearance"),
])
def test_bad_axes_name_the_field(cfg, axes, field):
    with pytest.raises(InputError) as e:
        sweep([NAME], config=cfg, open_loop=True, axes=axes)
    assert e.value.field == field


def test_tune_refuses_other_axes(res):
    """A coarse sweep over other axes than the tune's (default λ_sim × λ_fov) is refused, naming ``axes``."""
    with pytest.raises(InputError) as e:
        tune([NAME], 0.5, coarse=res)
    assert e.value.field == "axes"


def test_tune_over_a_task_weight_chooses_it_and_writes_its_key(res):
    target = float(np.median(res.legibility_soft.min(axis=0)))
    choice = tune([NAME], target, mode="soft", axes=AXES, coarse=res, refine=False, neighbourhood=0)
    assert choice.axes == ("lambda_sim", "preferred_speed") and set(choice.choice) == set(AXES)
    feas = res.legibility_soft.min(axis=0) >= target
    i = AXES["lambda_sim"].index(choice.lambda_sim)
    j = AXES["preferred_speed"].index(choice.preferred_speed)
    assert feas[i, j] and res.overhead[0, i, j] == pytest.approx(res.overhead[0][feas].min())
    assert choice.n_feasible == int(feas.sum())
    text = choice.to_toml()
    assert tomllib.loads(text)["planner"] == {"lambda_sim": choice.lambda_sim,
                                              "preferred_speed": choice.preferred_speed}
    assert "# grid: lambda_sim 0..20 (2), preferred_speed 0.3..0.5 (2)" in text
    merged = Path(lj.load_scenario("toy-two-goals").source).read_text() + "\n" + text
    scn = parse_scenario(tomllib.loads(merged), source="merged")
    assert float(scn.weights.preferred_speed) == pytest.approx(choice.preferred_speed)
    d = choice.to_dict()
    assert d["axes"] == ["lambda_sim", "preferred_speed"] and d["preferred_speed"] == choice.preferred_speed
    assert "lambda_fov" not in d and "λ_sim = " in choice.message() and "preferred_speed = " in choice.message()
    with pytest.raises(AttributeError):
        choice.lambda_fov  # noqa: B018  (not an axis of this tune)


def test_tune_over_other_axes_refines_on_their_grid(res):
    target = float(res.legibility_soft.min(axis=0).min())
    choice = tune([NAME], target, mode="soft", axes=AXES, coarse=res, refine_points=3, batch_size=8)
    assert len(choice.sweeps) == 2 and choice.sweeps[1].axes == ("lambda_sim", "preferred_speed")
    assert choice.sweeps[1].legibility.shape == (1, 3, 3) and choice.feasible
    lo, hi = AXES["preferred_speed"]
    assert lo <= choice.preferred_speed <= hi and choice.min_legibility >= target - 1e-9
    with pytest.raises(InputError) as e:  # the gradient is taken through the closed loop, not an open-loop sweep
        tune([NAME], target, axes=AXES, coarse=res, refine="gradient")
    assert e.value.field == "refine"


def test_cli_axis_sweeps_any_weight(tmp_path, capsys):
    out = tmp_path / "s.json"
    assert main(["sweep", NAME, "--axis", "lambda_sim=0:20:2", "--axis", "clearance=0.2:0.5:2", *SMALL,
                 "--out", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["axes"] == ["lambda_sim", "clearance"] and d["lambda_sim"] == [0.0, 20.0] and d["clearance"] == [0.2, 0.5]
    assert "1 scenario(s) × 2 λ_sim × 2 clearance = 4 plans" in capsys.readouterr().out


@pytest.mark.parametrize("bad", [
    ["--axis", "lambda_sim=0:20:2"],
    ["--axis", "lambda_sim=0:20:2", "--axis", "lambda_sim=0:1:2"],
    ["--axis", "lambda_sim=0:20:2", "--axis", "clearence=0.2:0.5:2"],
    ["--axis", "lambda_sim=0:20:2", "--axis", "clearance=0.2:5:2"],
    ["--axis", "lambda_sim=0:20:2", "--axis", "clearance=0.2:0.5:2", "--lambda-fov", "0:1:2"],
])
def test_cli_bad_axis_exits_2_and_writes_nothing(tmp_path, capsys, bad):
    out = tmp_path / "s.json"
    assert main(["sweep", NAME, *SMALL, *bad, "--out", str(out)]) == 2
    assert "--axis" in capsys.readouterr().err and not out.exists()


def test_cli_malformed_axis_and_bad_tune_axis_exit_2(tmp_path):
    with pytest.raises(SystemExit) as e:
        main(["sweep", NAME, *SMALL, "--axis", "clearance", "--out", str(tmp_path / "s.json")])
    assert e.value.code == 2
    assert main(["tune", NAME, *SMALL, "--target-legibility", "0.5", "--axis", "lambda_sim=0:1:2", "--axis",
                 "clearance=0.2:0.5:2", "--lambda-sim", "0:1:2"]) == 2
    assert main(["tune", NAME, *SMALL, "--target-legibility", "0.5", "--axis", "lambda_sim=0:1:2", "--axis",
                 "clearance=0.2:0.5:2", "--refine", "gradient"]) == 2
    assert main(["tune", NAME, *SMALL, "--target-legibility", "0.5", "--axis", "lambda_sim=0:1:2"]) == 2


def test_cli_tune_axis_writes_the_chosen_weights(tmp_path, capsys):
    out, ev = tmp_path / "choice.toml", tmp_path / "tune.json"
    assert main(["tune", NAME, *SMALL, "--target-legibility", "0", "--mode", "soft", "--no-refine", "--axis",
                 "lambda_sim=0:20:2", "--axis", "clearance=0.2:0.5:2", "--out", str(out), "--evidence", str(ev)]) == 0
    choice = tomllib.loads(out.read_text())["planner"]
    assert set(choice) == {"lambda_sim", "clearance"}
    assert choice["lambda_sim"] in (0.0, 20.0) and choice["clearance"] in (0.2, 0.5)
    evidence = json.loads(ev.read_text())
    assert evidence["choice"]["axes"] == ["lambda_sim", "clearance"]
    assert evidence["sweeps"][0]["axes"] == ["lambda_sim", "clearance"]
    assert "clearance = " in capsys.readouterr().out


def test_the_batch_runner_sits_below_the_rollout_and_the_sweep():
    """``legibot_jax.batching`` imports neither; the rollout imports it, not the sweep (no cycle, any import order)."""
    import importlib.util
    import os
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("import_graph", root / "tools" / "import_graph.py")
    graph = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(graph)
    edges = {(a, b) for a, b, _ in graph.edges(root / "legibot_jax")}
    assert ("legibot_jax.rollout", "legibot_jax.batching") in edges
    assert not [e for e in edges if e[0] == "legibot_jax.rollout" and e[1].startswith("legibot_jax.sweep")]
    assert not [e for e in edges if e[0] == "legibot_jax.batching"
                and e[1].split(".")[1] in ("rollout", "sweep", "evaluation", "sim")]
    code = ("import legibot_jax.rollout as r, legibot_jax.sweep as s, legibot_jax.batching as b; "
            "assert r.shard_batch is b.shard_batch and s.run_batches is b.run_batches")
    subprocess.run([sys.executable, "-c", code], check=True, env={**os.environ, "JAX_PLATFORMS": "cpu"})
