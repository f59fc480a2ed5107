"""The package's layout (issue 13): a missing internal module is an error, never a silently missing command."""

from __future__ import annotations

import pytest

from legibot_jax import cli


def test_a_missing_command_module_is_an_error_not_a_missing_subcommand(monkeypatch):
    monkeypatch.setattr(cli, "COMMAND_MODULES", cli.COMMAND_MODULES + ("legibot_jax.no_such_commands",))
    with pytest.raises(ModuleNotFoundError) as e:
        cli.build_parser()
    assert e.value.name == "legibot_jax.no_such_commands"


def test_every_command_module_registers_its_commands():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name in ("plan", "simulate", "evaluate", "sweep", "tune", "run"):
        assert name in sub.choices, name


# ---- one angle wrap, one SE(2) ----------------------------------------------------------------

import math  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from legibot_jax.geometry import se2_compose, se2_invert, wrap_angle  # noqa: E402


def test_wrap_angle_is_one_function_for_floats_numpy_and_jax():
    a = np.array([-3 * math.pi, -math.pi, -0.5, 0.0, 0.5, math.pi, 3 * math.pi + 0.25, 7.0])
    want = np.arctan2(np.sin(a), np.cos(a))
    want[np.isclose(want, -math.pi)] = math.pi  # (−π, π]
    np.testing.assert_allclose(wrap_angle(a), want, atol=1e-12)
    assert isinstance(wrap_angle(1.0), float) and wrap_angle(0.5) == 0.5  # exact in range
    assert wrap_angle(-math.pi) == math.pi
    out = jax.jit(wrap_angle)(jnp.asarray(a, jnp.float32))
    assert isinstance(out, jax.Array)
    np.testing.assert_allclose(np.asarray(out), want, atol=1e-5)
    assert float(jax.grad(wrap_angle)(jnp.float32(2.0))) == 1.0


def test_se2_compose_and_invert():
    T_ab = (1.0, 2.0, 0.5)
    T_bc = (-0.3, 0.4, 3.0)
    x, y, yaw = se2_compose(T_ab, T_bc)
    c, s = math.cos(0.5), math.sin(0.5)
    assert (x, y) == pytest.approx((1.0 + c * -0.3 - s * 0.4, 2.0 + s * -0.3 + c * 0.4))
    assert yaw == pytest.approx(3.5 - 2 * math.pi)
    assert se2_compose(T_ab, se2_invert(T_ab)) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    assert se2_compose(se2_invert(T_ab), se2_compose(T_ab, T_bc)) == pytest.approx(T_bc, abs=1e-12)


def test_the_ros2_bridge_and_the_pepper_drive_use_the_one_se2():
    from legibot_jax.robot import pepper
    from legibot_jax.ros2 import convert

    assert convert.compose is se2_compose and convert.invert is se2_invert
    assert pepper.se2_compose is se2_compose


# ---- layering -----------------------------------------------------------------------------------

def _edges():
    import importlib.util
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("import_graph", root / "tools" / "import_graph.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.edges(root / "legibot_jax")


CORE = ("legibot_jax.errors", "legibot_jax.registry", "legibot_jax.types", "legibot_jax.geometry",
        "legibot_jax.costs", "legibot_jax.optimize", "legibot_jax.maps", "legibot_jax.scenario")


def test_no_core_module_imports_perception_robot_or_the_stack():
    bad = [(a, b) for a, b, _ in _edges() if a in CORE
           and b.split(".")[1] in ("perception", "robot", "stack", "sim", "ros2", "evaluation")]
    assert bad == []


def test_the_map_type_is_the_bus_message():
    from legibot_jax import maps
    from legibot_jax.stack import messages

    assert messages.OccupancyMap is maps.OccupancyMap


# ---- the production nodes and loop are not in sim/ (issue 13, item 6) ---------------------------

def test_legibot_run_imports_nothing_from_the_simulator_package(tmp_path):
    """``legibot run``'s whole path, up to the robot probe, in a fresh interpreter: no ``legibot_jax.sim``."""
    import subprocess
    import sys

    code = (
        "import argparse, socket, sys\n"
        "from legibot_jax.errors import InputError\n"
        "from legibot_jax.robot import commands\n"
        "p = argparse.ArgumentParser(); commands.register(p.add_subparsers())\n"
        "s = socket.socket(); s.bind(('127.0.0.1', 0)); port = s.getsockname()[1]; s.close()\n"
        f"a = p.parse_args(['run', 'toy-two-goals', '--robot', f'tcp://127.0.0.1:{{port}}', '--record', {str(tmp_path / 'x.mcap')!r}])\n"
        "try:\n"
        "    a.func(a)\n"
        "except InputError as e:\n"
        "    assert e.field == '--robot', e\n"
        "else:\n"
        "    raise SystemExit('the closed port was reachable')\n"
        "import legibot_jax.stack.loop, legibot_jax.stack.nodes, legibot_jax.ros2.record\n"
        "print(' '.join(sorted(m for m in sys.modules if m.startswith('legibot_jax'))))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    loaded = proc.stdout.split()
    assert "legibot_jax.robot.pepper" in loaded and "legibot_jax.stack.loop" in loaded  # the path really ran
    assert [m for m in loaded if m == "legibot_jax.sim" or m.startswith("legibot_jax.sim.")] == []


def test_the_simulator_reexports_the_one_loop():
    from legibot_jax import sim
    from legibot_jax.sim import loop as sim_loop
    from legibot_jax.stack import loop, nodes

    assert sim.run_closed_loop is loop.run_closed_loop and sim_loop.clearance_at is loop.clearance_at
    assert loop.PlannerNode is nodes.PlannerNode and loop.ControllerNode is nodes.ControllerNode


# ---- the import graph is a DAG that follows the layers (issue 13, item 5) ------------------------------

def _import_graph_tool():
    import importlib.util
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("import_graph", root / "tools" / "import_graph.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod, mod.edges(root / "legibot_jax")


#: Upward imports that exist today, each to be removed by moving the module (not by adding to this list).
#: None are left: the controller, limits, kinematics and safety filter that the production loop runs
#: live in ``control/``, in the stack's layer.
KNOWN_LAYER_VIOLATIONS: set[str] = set()


def test_the_import_graph_has_no_cycle():
    tool, es = _import_graph_tool()
    graph: dict[str, set[str]] = {}
    for a, b, _ in es:
        graph.setdefault(a, set()).add(b)
    assert tool.cycles(graph) == []
    # the tool finds a cycle when there is one
    assert tool.cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_core_module_imports_anything_above_the_core():
    tool, es = _import_graph_tool()
    core = [m for m in {a for a, _, _ in es} | {b for _, b, _ in es} if tool.layer_of(m) == 0]
    assert {"legibot_jax.costs", "legibot_jax.optimize", "legibot_jax.geometry", "legibot_jax.types"} <= set(core)
    bad = [(a, b) for a, b, _ in es if tool.layer_of(a) == 0 and tool.layer_of(b) != 0]
    assert bad == []
    above = ("perception", "robot", "sim", "stack", "ros2", "evaluation", "sweep", "cli", "argtypes")
    assert [(a, b) for a, b, _ in es if a in core and b.split(".")[1] in above] == []


def test_every_module_has_a_layer_and_no_new_upward_import():
    tool, es = _import_graph_tool()
    bad = set(tool.layer_violations(es))
    assert not [v for v in bad if v.endswith("in no layer")]
    assert bad - KNOWN_LAYER_VIOLATIONS == set()
    assert tool.layer_of("legibot_jax.evaluation.commands") == tool.layer_of("legibot_jax.cli") == len(tool.LAYERS) - 1
    assert tool.layer_violations([("legibot_jax.costs", "legibot_jax.scenario", False)]) == [
        "legibot_jax.costs (core) -> legibot_jax.scenario (scenario)"]


def test_no_command_module_imports_the_cli_and_the_library_never_imports_a_command_module():
    _, es = _import_graph_tool()
    assert [a for a, b, _ in es if b == "legibot_jax.cli"] == []
    assert [(a, b) for a, b, _ in es if b.endswith(".commands") and not a.endswith(".commands")
            and a not in ("legibot_jax.cli",)] == []


def test_function_local_internal_imports_are_gone_from_the_evaluation_simulator_and_cli():
    # what remains function-local elsewhere is an optional dependency's module (qi, rosbags, mediapipe, ...)
    _, es = _import_graph_tool()
    mine = ("legibot_jax.evaluation", "legibot_jax.sim", "legibot_jax.cli", "legibot_jax.argtypes",
            "legibot_jax.obstacles", "legibot_jax.geometry", "legibot_jax.control.safety", "legibot_jax.perception.camera",
            "legibot_jax.stack.loop")
    assert [(a, b) for a, b, local in es if local and a.startswith(mine)] == []
