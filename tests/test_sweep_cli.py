"""``legibot sweep`` and ``legibot tune`` through the main CLI (same small config as test_sweep.py)."""

from __future__ import annotations

import json
import tomllib

import pytest

from legibot_jax.cli import main

SCN = ["head-turn", "crossing-pedestrian"]
SMALL = ["--lambda-sim", "0:3:2", "--lambda-fov", "0:1:3", "--horizon", "8", "--iters", "30", "--batch-size", "8",
         "--cpu-devices", "1"]  # one device: leave the test process's JAX as it is


@pytest.fixture(autouse=True)
def no_persistent_cache(monkeypatch):
    monkeypatch.setenv("LEGIBOT_JAX_CACHE", "off")


def test_sweep_writes_json_and_plot(tmp_path, capsys):
    out, png = tmp_path / "sweep.json", tmp_path / "sweep.png"
    assert main(["sweep", *SCN, *SMALL, "--out", str(out), "--plot", str(png), "--paths"]) == 0
    d = json.loads(out.read_text())
    assert d["schema"] == "legibot-sweep/1" and d["horizon"] == 8 and d["loop"] == "closed"
    assert d["objective"] == {"sim_form": "belief", "observers": "target", "route": "none"}
    assert d["lambda_sim"] == [0.0, 3.0] and d["lambda_fov"] == [0.0, 0.5, 1.0]
    assert [s["name"] for s in d["scenarios"]] == SCN
    for s in d["scenarios"]:
        for key in ("legibility", "legibility_soft", "overhead", "length_overhead", "path_length", "status",
                    "collisions", "arrived", "time"):
            assert len(s[key]) == 2 and all(len(row) == 3 for row in s[key])
        assert len(s["paths"][0][0]) > 9  # whole runs, not 9-waypoint plans
    assert d["timing"]["batches"] == 2
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    cap = capsys.readouterr()
    assert "2/2 batches" in cap.err  # the progress bar
    assert "closed-loop runs" in cap.out and "did not arrive" in cap.out and "wrote" in cap.out


def test_sweep_open_loop_keeps_the_plan_score(tmp_path, capsys):
    out = tmp_path / "sweep.json"
    assert main(["sweep", *SCN, *SMALL, "--open-loop", "--out", str(out), "--paths"]) == 0
    d = json.loads(out.read_text())
    assert d["loop"] == "open" and len(d["scenarios"][0]["paths"][0][0]) == 9
    assert "plans (+2 baseline)" in capsys.readouterr().out


@pytest.mark.parametrize("bad", [["--lambda-sim", "0:2"], ["--lambda-fov", "1:0:3"], ["--horizon", "2"],
                                 ["--batch-size", "0"], ["--beta", "nan"], ["--cpu-devices", "0"],
                                 ["--iters", "x"]])
def test_sweep_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, bad):
    out = tmp_path / "sweep.json"
    assert main(["sweep", SCN[0], *SMALL, *bad, "--out", str(out)]) == 2
    assert not out.exists() and list(tmp_path.iterdir()) == []
    assert capsys.readouterr().err.startswith("error: ")


def test_sweep_unknown_scenario_and_bad_suffix_exit_2(tmp_path):
    assert main(["sweep", "no-such-scenario", *SMALL, "--out", str(tmp_path / "s.json")]) == 2
    assert main(["sweep", SCN[0], *SMALL, "--out", str(tmp_path / "s.txt")]) == 2
    assert list(tmp_path.iterdir()) == []


def test_tune_writes_a_planner_table(tmp_path, capsys):
    out, ev = tmp_path / "choice.toml", tmp_path / "tune.json"
    assert main(["tune", *SCN, *SMALL, "--target-legibility", "0.5", "--mode", "soft", "--out", str(out),
                 "--evidence", str(ev)]) == 0
    choice = tomllib.loads(out.read_text())["planner"]
    assert set(choice) == {"lambda_sim", "lambda_fov"}
    evidence = json.loads(ev.read_text())
    assert evidence["choice"]["feasible"] is True
    assert evidence["choice"]["lambda_sim"] == choice["lambda_sim"]
    assert all(p["legibility"] >= 0.5 for p in evidence["choice"]["per_scenario"].values())
    assert evidence["sweeps"][0]["schema"] == "legibot-sweep/1"
    assert "λ_sim =" in capsys.readouterr().out


def test_tune_unreachable_target_exits_1_without_a_choice_file(tmp_path, capsys):
    out = tmp_path / "choice.toml"
    assert main(["tune", *SCN, *SMALL, "--target-legibility", "0.999", "--mode", "soft", "--out", str(out)]) == 1
    assert not out.exists()
    err = capsys.readouterr().err
    assert "no (λ_sim, λ_fov) in" in err and "0.999" in err


def test_tune_bad_target_exits_2(tmp_path):
    assert main(["tune", SCN[0], *SMALL, "--target-legibility", "1.5"]) == 2
    assert main(["tune", SCN[0], *SMALL, "--target-legibility", "0.5", "--open-loop", "--refine", "gradient"]) == 2
    assert main(["tune", SCN[0], *SMALL, "--target-legibility", "0.5", "--mu", "-1"]) == 2
    assert main(["tune", SCN[0], *SMALL, "--target-legibility", "0.9", "--out", str(tmp_path / "c.json")]) == 2


def test_help_defaults_come_from_the_library(monkeypatch, capsys):
    """The grids, batch size and tune defaults in the help are the library's values, not typed copies."""
    from legibot_jax import cli
    from legibot_jax.sweep import DEFAULT_BATCH, ranges, tuning

    monkeypatch.setitem(ranges.DEFAULT_GRIDS, "lambda_sim", "0:7:8")
    for cmd in ("sweep", "tune"):
        with pytest.raises(SystemExit):
            cli.build_parser().parse_args([cmd, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert "λ_sim grid, inclusive (default 0:7:8)" in text and "(default 0:4:17)" in text
        assert f"(default {DEFAULT_BATCH}; rounded up" in text
    assert f"ascent steps (default {tuning.DEFAULT_GRADIENT_STEPS})" in text
    assert f"refinement (default {tuning.DEFAULT_REFINE_POINTS})" in text
    assert f"overhead (default {tuning.DEFAULT_MU:g})" in text
