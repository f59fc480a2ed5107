"""The λ sweep API: closed-loop grid points equal single rollouts, open-loop ones single plans, sharded equals
unsharded, tune meets its target (grid and gradient refinement).

Everything shares one small config (w = 8, 30 iterations) and one batch size, so the batched rollout and the
batched planner compile once each in this process (and the rollout once more in the 2-device subprocess, which
starts first and compiles while this process does).
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import legibot_jax as lj
from legibot_jax.errors import InputError
from legibot_jax.scenario import parse_scenario
from legibot_jax.evaluation import evaluate_run
from legibot_jax.rollout import RolloutConfig, default_steps, rollout, rollout_scene, trajectory
from legibot_jax.sweep import (common_config, overheads, pareto_front, parse_range, path_to_trajectory, score_path,
                               sweep, tune)

NAMES = ["head-turn", "crossing-pedestrian"]  # short runs; a head-turn schedule and a walking person
LS = [0.0, 3.0]
LF = [0.0, 0.5, 1.0]
BATCH = 8  # 2 scenarios × 6 points + 2 baselines = 14 runs (or plans): two batches, the last one padded


def small_config():
    return common_config([lj.load_scenario(n) for n in NAMES]).replace(horizon=8, task_iters=30, legible_iters=30)


SHARDED_SCRIPT = textwrap.dedent("""
    import sys
    import jax
    import numpy as np
    import legibot_jax as lj
    from legibot_jax.sweep import batched_planner, common_config, sweep

    assert len(jax.devices()) == 2, jax.devices()
    names = {names!r}
    cfg = common_config([lj.load_scenario(n) for n in names]).replace(horizon=8, task_iters=30, legible_iters=30)
    from legibot_jax.rollout import RolloutConfig, default_steps, rollout_fn, rollout_scene

    res = sweep(names, {ls!r}, {lf!r}, config=cfg, batch_size={batch})
    # the batch really is split across both devices
    rcfg = RolloutConfig(cfg)
    fn = rollout_fn(rcfg, default_steps([lj.load_scenario(n) for n in names], rcfg), True, tuple(jax.devices()))
    scn = lj.load_scenario(names[0])
    stack = lambda t: jax.tree_util.tree_map(lambda x: np.stack([np.asarray(x)] * {batch}), t)
    out = fn(stack(rollout_scene(scn, rcfg)), stack(scn.weights))
    # the open-loop sweep's batches, with the leaves their items share replicated on both devices
    res_open = sweep(names, {ls!r}, {lf!r}, config=cfg, batch_size={batch}, open_loop=True)
    np.savez(sys.argv[1], paths=res.paths, open_paths=res_open.paths, open_devices=res_open.timing["devices"],
             arrived=res.arrived, soft=res.legibility_soft, overhead=res.overhead,
             devices=res.timing["devices"], out_devices=len(out.trajectory.sharding.device_set))
""")


@pytest.fixture(scope="module")
def sharded_run(tmp_path_factory):
    """Start the 2-device sweep in a subprocess (XLA_FLAGS must be set before jax is imported)."""
    out = tmp_path_factory.mktemp("sharded") / "sharded.npz"
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2").strip()
    env["JAX_PLATFORMS"] = "cpu"
    env["LEGIBOT_JAX_CACHE"] = "off"
    script = SHARDED_SCRIPT.format(names=NAMES, ls=LS, lf=LF, batch=BATCH)
    proc = subprocess.Popen([sys.executable, "-c", script, str(out)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    yield proc, out
    if proc.poll() is None:
        proc.kill()
        proc.wait()


@pytest.fixture(scope="module")
def cfg():
    return small_config()


@pytest.fixture(scope="module")
def res(sharded_run, cfg):
    """The closed-loop sweep (the default)."""
    return sweep(NAMES, LS, LF, config=cfg, batch_size=BATCH)


@pytest.fixture(scope="module")
def res_open(cfg):
    return sweep(NAMES, LS, LF, config=cfg, batch_size=BATCH, open_loop=True)


@pytest.fixture(scope="module")
def planner(cfg):
    return lj.LegibilityPlanner(cfg)


# ---- pure helpers (no planning) ----------------------------------------------------------------

def test_parse_range_forms():
    assert np.allclose(parse_range("0:2:5"), [0, 0.5, 1, 1.5, 2])
    assert np.allclose(parse_range("0.5"), [0.5])
    assert np.allclose(parse_range("0,1.5, 3"), [0, 1.5, 3])
    assert np.allclose(parse_range("1:1:1"), [1])
    assert np.allclose(parse_range([0, 2]), [0, 2])


@pytest.mark.parametrize("bad", ["0:2", "0:2:0", "a:b:3", "2:0:3", "0:1:2.5", "-1:1:3", "0:inf:3", "", "1:2:1",
                                 "0:1:2:3"])
def test_parse_range_rejects(bad):
    with pytest.raises(InputError) as e:
        parse_range(bad, "--lambda-sim")
    assert e.value.field == "--lambda-sim"


def test_parse_range_checks_the_weights_documented_range():
    assert np.allclose(parse_range("0:1000:3", "--lambda-sim", weight="lambda_sim"), [0, 500, 1000])
    with pytest.raises(InputError, match=r"--lambda-sim.*\[0, 1000\]") as e:
        parse_range("0:1e9:3", "--lambda-sim", weight="lambda_sim")
    assert e.value.field == "--lambda-sim"
    with pytest.raises(InputError, match=r"--lambda-fov.*\[0, 100\]"):
        parse_range("0,200", "--lambda-fov", weight="lambda_fov")


def test_pareto_front_keeps_only_undominated_points():
    L = np.array([0.5, 0.6, 0.55, 0.7, 0.7, np.nan])
    oh = np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.0])
    assert pareto_front(L, oh).tolist() == [0, 1, 3]  # 2 is beaten by 1, 4 by 3, 5 is NaN


def test_path_to_trajectory_times_and_direction_of_travel():
    p = np.array([[0, 0], [1, 0], [1, 1], [1, 1]], float)
    tr = path_to_trajectory(p, 0.4, yaw0=0.3)
    assert np.allclose(tr[:, 0], [0, 0.4, 0.8, 1.2])
    assert np.allclose(tr[:, 1:3], p)
    assert np.allclose(tr[:, 3], [0, np.pi / 2, np.pi / 2, np.pi / 2])  # the resting last step keeps the yaw


def test_overheads_detour_is_not_fooled_by_a_slow_plan():
    # a plan half as fast on the same straight line: 50 % shorter, but no detour
    length_oh, oh = overheads(np.array([[1.0]]), np.array([[1.0]]), [2.0], [2.0])
    assert np.isclose(length_oh[0, 0], -0.5) and np.isclose(oh[0, 0], 0.0)
    length_oh, oh = overheads(np.array([[3.0, 1.0]]), np.array([[2.0, 0.0]]), [2.0], [2.0])
    assert np.isclose(oh[0, 0], 0.5) and np.isinf(oh[0, 1])  # a detour; no progress at all


# ---- the sweep ---------------------------------------------------------------------------------

def test_closed_loop_sweep_runs_to_the_goal(res, cfg):
    S, Ns, Nf = len(NAMES), len(LS), len(LF)
    assert res.closed_loop and res.names == NAMES
    for a in (res.legibility, res.legibility_soft, res.overhead, res.reversals, res.arrived, res.collisions,
              res.time, res.min_clearance):
        assert a.shape == (S, Ns, Nf)
    assert res.timing["batches"] == 2 and res.timing["plans"] == 14
    assert res.arrived.all() and (res.collisions == 0).all()
    for k, n in enumerate(NAMES):
        scn = lj.load_scenario(n)
        end = res.paths[k, np.arange(Ns)[:, None], np.arange(Nf)[None], res.n_rows[k] - 1]
        assert np.all(np.linalg.norm(end - scn.target_goal.xy, axis=-1) <= scn.robot.arrive_distance + 1e-6)
        assert np.allclose(res.paths[k, :, :, 0], scn.robot.xy, atol=1e-5)
    # λ = 0 on the grid is the closed-loop baseline, whose overhead is 0
    assert np.allclose(res.overhead[:, 0, 0], 0.0, atol=1e-4)
    assert [b["length"] for b in res.baseline] == pytest.approx(res.path_length[:, 0, 0].tolist())
    # each run took the time it needed: the scores are of whole runs, not of one 8 s plan
    assert np.all(res.time > cfg.horizon * cfg.dt)


#: Rows (at 20 Hz) over which batched, sharded and single rollouts must agree to 1 cm: those driven by the first
#: two plans (ticks 0-8). The closed loop amplifies float32-level differences between differently fused programs
#: (vmapped, sharded, single): the third plan may already differ by centimetres at the horizon's end, and with
#: planner core b0ba29a rows 16-19 differed by up to 4.6 cm (README, "Equivalence with the Python loop").
EARLY = 9


@pytest.mark.parametrize("k,i,j", [(0, 1, 2), (1, 1, 1)])
def test_closed_loop_grid_point_equals_a_single_rollout(res, cfg, k, i, j):
    scn = lj.load_scenario(NAMES[k])
    rcfg = RolloutConfig(cfg)
    w = scn.weights._replace(lambda_sim=jnp.float32(LS[i]), lambda_fov=jnp.float32(LF[j]))
    steps = default_steps([lj.load_scenario(n) for n in NAMES], rcfg)
    one = jax.device_get(rollout(rollout_scene(scn, rcfg), w, rcfg, steps))
    assert bool(one.arrived) == bool(res.arrived[k, i, j]) is True
    np.testing.assert_allclose(res.paths[k, i, j, :EARLY], trajectory(one)[:EARLY, 1:3], atol=0.01)


def test_sweep_shapes_and_batching(res_open, cfg):
    res = res_open
    S, Ns, Nf = len(NAMES), len(LS), len(LF)
    assert res.names == NAMES
    assert res.paths.shape == (S, Ns, Nf, cfg.horizon + 1, 2)
    for a in (res.legibility, res.legibility_soft, res.overhead, res.status, res.reversals, res.costs["total"]):
        assert a.shape == (S, Ns, Nf)
    assert res.timing["batches"] == 2 and res.timing["batch_size"] == BATCH and res.timing["plans"] == 14
    assert np.all(np.isfinite(res.paths))
    assert np.all((res.legibility >= 0) & (res.legibility <= 1))
    # every path starts at its scenario's robot
    for k, n in enumerate(NAMES):
        assert np.allclose(res.paths[k, :, :, 0], lj.load_scenario(n).robot.xy, atol=1e-5)
    # λ = 0 on the grid is the baseline
    assert np.allclose(res.paths[:, 0, 0], np.stack([b["path"] for b in res.baseline]), atol=1e-5)
    assert np.allclose(res.overhead[:, 0, 0], 0.0, atol=1e-4)


@pytest.mark.parametrize("k,i,j", [(0, 1, 2), (1, 1, 1), (1, 0, 2)])
def test_grid_point_equals_a_single_plan_call(res_open, cfg, planner, k, i, j):
    res = res_open
    scn = lj.load_scenario(NAMES[k])
    w = scn.weights._replace(lambda_sim=jnp.float32(LS[i]), lambda_fov=jnp.float32(LF[j]))
    plan = lj.plan_to_numpy(planner.plan(scn.build_scene(cfg), w))
    np.testing.assert_allclose(res.paths[k, i, j], plan.path, atol=1e-4)
    assert res.status[k, i, j] == int(plan.status)
    assert res.iterations[k, i, j] == int(plan.iterations)
    np.testing.assert_allclose(res.costs["total"][k, i, j], float(plan.costs["total"]), rtol=1e-4, atol=1e-4)
    sc = score_path(scn, plan.path, cfg.dt)
    assert res.legibility_soft[k, i, j] == pytest.approx(sc["legibility_soft"], abs=1e-4)


def test_baseline_equals_the_planners_baseline(res_open, cfg, planner):
    res = res_open
    scn = lj.load_scenario(NAMES[1])
    plan = lj.plan_to_numpy(planner.plan(scn.build_scene(cfg), scn.weights, baseline=True))
    np.testing.assert_allclose(res.baseline[1]["path"], plan.path, atol=1e-4)


def test_a_sweep_passes_what_its_items_share_once(cfg, planner):
    """run_batches hands the planner the leaves every item shares (one scene, the task weights) once, without a
    batch axis, and its plans are the plans of the fully stacked batch and of single plan calls."""
    from legibot_jax.batching import run_batches, shared_leaves, stack_items
    from legibot_jax.types import Weights

    scn = lj.load_scenario(NAMES[1])
    scene = scn.build_scene(cfg)
    ws = [scn.weights._replace(lambda_sim=jnp.float32(a), lambda_fov=jnp.float32(b)) for a, b in
          ((0.0, 0.0), (3.0, 0.5), (1.0, 1.0))]
    td, flags = shared_leaves([scene, scene, scene])
    assert not any(flags)
    # equal values in another object are shared too; one changed value is not
    copy = jax.tree_util.tree_map(lambda x: np.array(x), scene)
    moved = scene._replace(robot_xy=scene.robot_xy + 0.1)
    assert not any(shared_leaves([scene, copy])[1])
    f_moved = shared_leaves([scene, moved])[1]
    assert sum(f_moved) == 1
    assert f_moved[next(i for i, x in enumerate(jax.tree_util.tree_leaves(scene)) if x is scene.robot_xy)]
    tdw, fw = shared_leaves(ws)
    assert [n for n, f in zip(Weights._fields, fw) if f] == ["lambda_sim", "lambda_fov"]
    batch = stack_items(ws, (tdw, fw))
    assert batch.lambda_sim.shape == (3,) and np.ndim(batch.goal) == 0
    assert stack_items([scene] * 3, (td, flags)).grid_sdf.shape == np.shape(scene.grid_sdf)

    shared, _ = run_batches(cfg, [scene] * 3, ws, batch_size=4)
    stacked, _ = run_batches(cfg, [scene] * 3, ws, batch_size=4, share=False)
    np.testing.assert_allclose(shared["path"], stacked["path"], atol=1e-3)
    for i in (1, 2):
        one = lj.plan_to_numpy(planner.plan(scene, ws[i]))
        np.testing.assert_allclose(shared["path"][i], one.path, atol=1e-3)
        assert shared["status"][i] == int(one.status)
    # N copies of one item: nothing differs, and the batch still plans every copy
    same, _ = run_batches(cfg, [scene] * 2, [ws[1]] * 2, batch_size=2)
    np.testing.assert_allclose(same["path"][0], same["path"][1], atol=0)
    np.testing.assert_allclose(same["path"][0], shared["path"][1], atol=1e-3)


def test_sharded_sweep_equals_unsharded(res, res_open, sharded_run):
    proc, out = sharded_run
    stdout, stderr = proc.communicate(timeout=900)  # a hang guard: a slow VM compiles for minutes
    assert proc.returncode == 0, stderr[-3000:]
    got = np.load(out)
    assert int(got["devices"]) == 2 and int(got["out_devices"]) == 2
    assert int(got["open_devices"]) == 2
    np.testing.assert_allclose(got["open_paths"], res_open.paths, atol=1e-3)
    np.testing.assert_array_equal(got["arrived"], res.arrived)
    np.testing.assert_allclose(got["paths"][..., :EARLY, :], res.paths[..., :EARLY, :], atol=0.01)  # see EARLY


def test_to_dict_is_json_ready(res):
    import json

    d = res.to_dict(include_paths=True)
    text = json.dumps(d, allow_nan=False)
    back = json.loads(text)
    assert back["schema"] == "legibot-sweep/1" and back["loop"] == "closed"
    assert back["lambda_sim"] == LS and back["lambda_fov"] == LF
    s0 = back["scenarios"][0]
    assert np.array(s0["legibility"]).shape == (len(LS), len(LF))
    assert np.array(s0["collisions"]).shape == (len(LS), len(LF)) and np.array(s0["arrived"]).all()
    assert len(s0["paths"]) == len(LS) and len(s0["paths"][0]) == len(LF)
    assert len(s0["paths"][1][2]) == res.n_rows[0, 1, 2]  # each run up to its end
    assert all(0 <= i < len(LS) and 0 <= j < len(LF) for i, j in s0["pareto"])
    assert np.array(back["summary"]["min_legibility"]).shape == (len(LS), len(LF))


def test_sweep_rejects_bad_input(cfg):
    with pytest.raises(InputError):
        sweep(NAMES, "0:1", LF, config=cfg)
    with pytest.raises(InputError):
        sweep([], LS, LF, config=cfg)
    with pytest.raises(InputError):
        sweep(NAMES, LS, LF, config=cfg, devices=99)


# ---- tune ------------------------------------------------------------------------------------

def _rollout_scores(names, cfg, lam_sim, lam_fov):
    """Independent of the sweep's batching and scoring: one rollout per scenario, scored by the evaluator."""
    rcfg = RolloutConfig(cfg)
    steps = default_steps([lj.load_scenario(n) for n in names], rcfg)
    out = []
    for n in names:
        scn = lj.load_scenario(n)
        w = scn.weights._replace(lambda_sim=jnp.float32(lam_sim), lambda_fov=jnp.float32(lam_fov))
        out.append(evaluate_run(scn, trajectory(rollout(rollout_scene(scn, rcfg), w, rcfg, steps))))
    return out


def test_tune_meets_its_target_on_every_scenario(res, cfg):
    target = float(np.median(res.legibility_soft.min(axis=0)))
    choice = tune(NAMES, target, mode="soft", coarse=res, batch_size=BATCH)
    assert choice.feasible and set(choice.per_scenario) == set(NAMES)
    assert all(p["arrived"] and p["collisions"] == 0 for p in choice.per_scenario.values())
    # an unbatched rollout is another compiled program than the sweep's vmapped one: float-level differences,
    # which the closed loop amplifies, move L_soft by as much as the loop moves on its own (runs started 1 µm
    # apart or compiled with XLA's legacy CPU emitters differ by up to 0.0145: benchmarks/bench_spread.py; here
    # 0.5248 against the target 0.5376 under the legacy emitters)
    for ev in _rollout_scores(NAMES, cfg, choice.lambda_sim, choice.lambda_fov):
        assert ev["L_soft"] >= target - 0.02
    assert choice.min_legibility >= target - 1e-9
    assert len(choice.sweeps) == 2  # the refinement ran


def test_tune_gradient_refinement_ascends_through_the_rollout(res, cfg):
    target = float(res.legibility_soft.min(axis=0).min())
    choice = tune(NAMES, target, mode="soft", coarse=res, refine="gradient", gradient_steps=1, mu=0.5,
                  batch_size=BATCH)
    ref = choice.refinement
    assert ref is not None and ref["mu"] == 0.5 and len(ref["steps"]) == 2
    start = ref["steps"][0]
    assert all(np.isfinite(start["grad"])) and np.any(np.abs(start["grad"]) > 0)
    # implicit plan derivatives (through Adam's iterations, this objective's gradients on these two scenes were
    # 1e26-1e30 or NaN at the points of benchmarks/bench_gradients.py)
    assert np.max(np.abs(start["grad"])) < 10.0
    assert ref["steps"][1]["J"] >= start["J"]  # a step that lowers J is undone
    assert len(choice.sweeps) == 2 and choice.sweeps[1].legibility.shape == (len(NAMES), 1, 1)
    assert choice.feasible and choice.min_legibility >= target - 1e-9
    with pytest.raises(InputError):
        tune(NAMES, target, coarse=res, refine="newton")


def test_a_nan_gradient_ends_the_ascent_and_the_evidence_stays_strict_json(res, monkeypatch, tmp_path):
    """Through Adam's iterations (``derivative = "unrolled"``) the closed-loop gradient was NaN at some points, and
    ``legibot tune --refine gradient --evidence`` then died in ``json.dumps``: a NaN gradient ends the ascent
    where it started, and is reported as null."""
    from legibot_jax.outputs import write_json
    from legibot_jax.sweep import tuning

    def nan_grad(*args, **kwargs):
        return lambda theta, *a: (jnp.float32(0.25), jnp.full(2, jnp.nan), {})

    monkeypatch.setattr(tuning, "objective_grad_fn", nan_grad)
    target = float(res.legibility_soft.min(axis=0).min())
    choice = tune(NAMES, target, mode="soft", coarse=res, refine="gradient", gradient_steps=3, batch_size=BATCH)
    steps = choice.refinement["steps"]
    assert [s["grad"] for s in steps] == [[None, None]] * 2 and steps[0]["J"] == 0.25
    assert (steps[1]["lambda_sim"], steps[1]["lambda_fov"]) == (steps[0]["lambda_sim"], steps[0]["lambda_fov"])
    assert not choice.refinement["kept"] and choice.feasible
    write_json(tmp_path / "evidence.json", {"choice": choice.to_dict()})  # strict JSON: raised ValueError
    assert json.loads((tmp_path / "evidence.json").read_text())["choice"]["refinement"]["steps"][0]["grad"] == [None,
                                                                                                             None]


def test_tune_picks_the_least_overhead_feasible_grid_point(res):
    target = float(np.median(res.legibility_soft.min(axis=0)))
    assert res.arrived.all() and not res.collisions.any()  # so feasibility is the legibility target alone
    choice = tune(NAMES, target, mode="soft", coarse=res, refine=False, neighbourhood=0)
    feas = res.legibility_soft.min(axis=0) >= target
    mean_oh = res.overhead.mean(axis=0)
    best = mean_oh[feas].min()
    i, j = LS.index(choice.lambda_sim), LF.index(choice.lambda_fov)
    assert feas[i, j] and mean_oh[i, j] == pytest.approx(best)
    assert choice.n_feasible == int(feas.sum())


def test_tune_says_clearly_when_no_lambda_reaches_the_target(res):
    choice = tune(NAMES, 0.999, mode="soft", coarse=res)
    assert not choice.feasible and choice.n_feasible == 0
    msg = choice.message()
    assert msg.startswith("no (λ_sim, λ_fov) in") and "0.999" in msg and "every scenario" in msg
    assert len(choice.sweeps) == 1  # nothing to refine
    assert "NO grid point met the target" in choice.to_toml()


def test_tune_choice_pastes_into_a_scenario(res, tmp_path):
    choice = tune(NAMES, 0.0, mode="hard", coarse=res, refine=False)
    text = choice.to_toml()
    assert tomllib.loads(text)["planner"] == {"lambda_sim": choice.lambda_sim, "lambda_fov": choice.lambda_fov}
    scenario_file = Path(lj.load_scenario("toy-two-goals").source)
    merged = scenario_file.read_text() + "\n" + text
    scn = parse_scenario(tomllib.loads(merged), source="merged")
    assert float(scn.weights.lambda_sim) == pytest.approx(choice.lambda_sim)
    assert float(scn.weights.lambda_fov) == pytest.approx(choice.lambda_fov)
    # weights tuned under a non-default objective carry it: they mean something else without it
    g = choice.sweeps[0]
    routed = dataclasses.replace(choice, sweeps=[dataclasses.replace(g, config=g.config.replace(route="legible"))])
    table = tomllib.loads(routed.to_toml())["planner"]
    assert table == {"lambda_sim": choice.lambda_sim, "lambda_fov": choice.lambda_fov, "route": "legible"}
    scn = parse_scenario(tomllib.loads(scenario_file.read_text() + "\n" + routed.to_toml()), source="merged")
    assert scn.config.route == "legible"


def test_tune_rejects_bad_targets(res):
    for bad in (1.5, -0.1, "0.9", True):
        with pytest.raises(InputError):
            tune(NAMES, bad, coarse=res)
    with pytest.raises(InputError):
        tune(NAMES, 0.5, mode="median", coarse=res)


def test_choose_prefers_a_point_inside_a_feasible_region_to_an_isolated_one():
    from types import SimpleNamespace

    from legibot_jax.sweep.tuning import choose

    L = np.zeros((1, 5, 5))
    L[0, 1:4, 1:4] = 1.0  # a feasible 3 × 3 block: only its centre has every neighbour feasible
    L[0, 0, 4] = 1.0  # an isolated feasible point, the cheapest of all
    oh = np.full((1, 5, 5), 0.2)
    oh[0, 0, 4], oh[0, 2, 2] = 0.01, 0.1
    res = SimpleNamespace(score=lambda mode: L, legibility_soft=L, overhead=oh, closed_loop=False,
                          values=(np.arange(5.0), np.arange(5.0)))
    alone = choose(res, 0.9, "hard", neighbourhood=0)
    assert (alone.i, alone.j, alone.robust, alone.n_feasible) == (0, 4, False, 10)
    inner = choose(res, 0.9, "hard")  # the default: the 3 × 3 neighbourhood must be feasible too
    assert (inner.i, inner.j, inner.robust, inner.n_feasible) == (2, 2, True, 10)
    L[0, 2, 3] = 0.0  # no point has a feasible neighbourhood any more: the plain rule again
    fallback = choose(res, 0.9, "hard")
    assert (fallback.i, fallback.j, fallback.robust) == (0, 4, False)
    with pytest.raises(InputError):
        choose(res, 0.9, "hard", neighbourhood=-1)
