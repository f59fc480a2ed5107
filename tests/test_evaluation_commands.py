"""evaluate_run, run.json loading, `legibot evaluate` / `compare` / `study render|analyze`, format_table."""

import argparse
import dataclasses
import json

import numpy as np
import pytest

from legibot_jax.errors import InputError
from legibot_jax.evaluation import compare_planners, evaluate_run, format_table, load_run
from legibot_jax.evaluation.commands import register
from legibot_jax.evaluation.handmade import fake_run, polyline_trajectory
from legibot_jax.scenario import load_scenario


@pytest.fixture(scope="module")
def s1():
    return load_scenario("restaurant-s1-target0")


def straight(scn):
    return polyline_trajectory([scn.robot.xy, [0.7, -4.2]])


def veer(scn):  # toward the target's side first, then in
    return polyline_trajectory([scn.robot.xy, [1.8, 0.5], [1.3, -3.2], [0.7, -4.2]])


def cli():
    parser = argparse.ArgumentParser(prog="legibot")
    register(parser.add_subparsers(dest="command", required=True))
    return parser


def run_cli(argv):
    args = cli().parse_args(argv)
    return args.func(args)


def test_evaluate_run_schema_and_json_safety(s1):
    ev = evaluate_run(s1, veer(s1))
    json.dumps(ev, allow_nan=False)
    assert ev["target"] == "table-0" and ev["observer"] == "person-0"
    assert ev["observer_model"] == {"beta": 1.0, "margin": 0.1, "fov_gating": True, "prior": "uniform"}
    assert [p["partial"] for p in ev["partials"]] == [1, 2, 3]
    for p in ev["partials"]:
        assert p["answer"] in ("target", "other", "unsure")
        assert p["correct"] == (p["answer"] == "target")
        assert sum(p["belief"].values()) == pytest.approx(1.0)
    assert 0.0 <= ev["L_hard"] <= 1.0 and 0.0 <= ev["L_soft"] <= 1.0
    for key in ("success", "time_to_goal", "path_length", "path_ratio", "path_irregularity", "min_clearance",
                "min_person_distance", "intrusion_intimate_pct", "intrusion_personal_pct", "jerk",
                "heading_reversals", "target_visibility_pct"):
        assert key in ev["metrics"]
    # veering toward the target's side reads better than the straight line down the middle
    assert ev["L_soft"] > evaluate_run(s1, straight(s1))["L_soft"]


def test_load_run_validation(tmp_path, s1):
    p = tmp_path / "run.json"
    p.write_text(json.dumps(fake_run(s1, veer(s1))))
    run = load_run(p)
    assert run["trajectory"].shape[1] == 4 and run["planner"] == "legible"
    for text, field in (("{", "run"), ("[]", "run"), ('{"scenario": "x"}', "trajectory"),
                        ('{"trajectory": [[0, 0, 0, 0], [1, 0, 0]]}', "trajectory"),
                        ('{"trajectory": [[0, 0, 0, 0], [1, 1, 0, 0]], "planner": 3}', "planner")):
        p.write_text(text)
        with pytest.raises(InputError) as e:
            load_run(p)
        assert e.value.field == field and e.value.source == str(p)
    with pytest.raises(InputError):
        load_run(tmp_path / "absent.json")


def test_cli_evaluate_table_and_json(tmp_path, s1, capsys):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps(fake_run(s1, veer(s1), "legible")))
    b.write_text(json.dumps(fake_run(s1, straight(s1), "baseline")))
    assert run_cli(["evaluate", "restaurant-s1-target0", str(a), str(b)]) == 0
    out = capsys.readouterr().out
    assert "L_hard" in out and "legible" in out and "baseline" in out and len(out.strip().splitlines()) == 4
    assert run_cli(["evaluate", "restaurant-s1-target0", str(a), str(b), "--json", "--beta", "2"]) == 0
    evs = json.loads(capsys.readouterr().out)
    assert [e["planner"] for e in evs] == ["legible", "baseline"]
    assert evs[0]["observer_model"]["beta"] == 2.0
    assert evs[0]["L_soft"] == pytest.approx(evaluate_run(s1, veer(s1), beta=2.0)["L_soft"])
    with pytest.raises(InputError) as e:                     # a run of another scenario
        run_cli(["evaluate", "restaurant-s2-target0", str(a)])
    assert e.value.field == "scenario"


@dataclasses.dataclass
class FakeRun:
    trajectory: np.ndarray
    scenario: str
    planner: str
    reached: bool = True
    collisions: int = 0

    def to_json(self):
        return {"scenario": self.scenario, "planner": self.planner, "trajectory": self.trajectory.tolist(),
                "reached": self.reached, "collisions": self.collisions}


def fake_simulate(scenario, planner="legible", **kw):
    t = scenario.target_goal.xy
    end = t + np.array([0.0, 1.0]) if scenario.robot.xy[1] > t[1] else t - np.array([0.0, 1.0])
    if planner == "legible":
        side = np.sign(t[0] - np.mean([g.xy[0] for g in scenario.goals])) or 1.0
        mid = 0.5 * (scenario.robot.xy + end) + np.array([1.0 * side, 0.0])
        pts = [scenario.robot.xy, mid, end]
    else:
        pts = [scenario.robot.xy, end]
    return FakeRun(polyline_trajectory(pts, speed=0.45, dt=0.1), scenario.name, planner)


def test_compare_with_a_fake_simulator(tmp_path):
    res = compare_planners(["restaurant-s1-target0", "restaurant-s1-target1"], tmp_path / "cmp",
                           simulate=fake_simulate, n_resamples=200)
    assert res["planners"] == ["legible", "baseline"] and len(res["evaluations"]) == 4
    per = res["per_planner"]
    assert per["legible"]["L_soft_mean"] > per["baseline"]["L_soft_mean"]
    assert set(res["path_length_ratio"]) == {"restaurant-s1-target0", "restaurant-s1-target1"}
    assert all(r > 1.0 for r in res["path_length_ratio"].values())
    for f in ("compare.json", "compare.txt", "legibility.png", "legibility_soft.png", "partials.png",
              "runs/restaurant-s1-target0-legible.json"):
        assert (tmp_path / "cmp" / f).stat().st_size > 0
    data = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    assert data["per_planner"]["legible"]["L_hard_mean"] == per["legible"]["L_hard_mean"]


def test_cli_study_render_from_a_run_and_analyze(tmp_path, s1, capsys):
    run = tmp_path / "run.json"
    traj = polyline_trajectory([s1.robot.xy, [0.7, 2.0]], speed=0.5, dt=0.1)   # 3 s
    run.write_text(json.dumps(fake_run(s1, traj)))
    assert run_cli(["study", "render", "restaurant-s1-target0", "--run", str(run), "--viewpoint", "person-1",
                    "--out", str(tmp_path / "stim"), "--fps", "2", "--width", "64", "--height", "48"]) == 0
    assert "viewpoint person-1" in capsys.readouterr().out
    assert (tmp_path / "stim" / "observer_cut3_50-75.gif").exists()
    csv_path = tmp_path / "r.csv"
    lines = ["participant,planner,scenario,arrangement,partial,answer"]
    for pid, pl, ans in (("a", "legible", "target"), ("b", "legible", "target"), ("c", "baseline", "unsure"),
                         ("d", "baseline", "other")):
        lines += [f"{pid},{pl},s1,left,{k},{ans}" for k in (1, 2, 3)]
    csv_path.write_text("\n".join(lines) + "\n")
    assert run_cli(["study", "analyze", str(csv_path), "--out", str(tmp_path / "an")]) == 0
    out = capsys.readouterr().out
    assert "Mann-Whitney U" in out and "legible" in out
    bad = tmp_path / "bad.csv"
    bad.write_text(lines[0] + "\na,legible,s1,left,1,yes\n")
    with pytest.raises(InputError) as e:
        run_cli(["study", "analyze", str(bad), "--out", str(tmp_path / "bad")])
    assert e.value.field == "row 1, column 'answer'"


def test_format_table():
    t = format_table([{"name": "a", "L": 0.5, "ok": True, "n": 3}, {"name": "bb", "L": None, "extra": "x"}])
    lines = t.splitlines()
    assert lines[0].split() == ["name", "L", "ok", "n", "extra"]
    assert lines[2].split() == ["a", "0.500", "yes", "3", "-"]
    assert lines[3].split() == ["bb", "-", "-", "-", "x"]
    assert lines[2].index("0.500") + len("0.500") == lines[0].index("L") + 1   # numbers right-aligned
    assert format_table([]) == ""
