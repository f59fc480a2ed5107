"""Print the internal import graph of ``legibot_jax`` and check it for cycles and against the layers.

Usage::

    python tools/import_graph.py [--package legibot_jax] [--edges] [--local] [--strict]

Reads every module's source with :mod:`ast` (nothing is imported), lists each internal import edge
``a -> b`` (``(local)`` marks an import inside a function), and reports the strongly connected
components of more than one module (import cycles), counting module-level and function-local imports
alike. It then checks every edge against the layer order (:data:`LAYERS`)::

    core ← scenario ← stack ← sim / robot / ros2 / perception ← evaluation ← commands

A module may import modules of its own layer or of a layer to its left; an import to the right, or a
module that no layer claims, is a violation. Exit status 1 when a cycle exists (with ``--strict``, also
on a layer violation).
"""

from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path


#: The layers, lowest first: ``(name, members)``. A member is a module name relative to the package
#: (``""`` is the package's ``__init__``); it claims that module and its submodules, the longest member
#: wins, and a module named ``*.commands`` (a CLI command module) is always in ``commands``.
#:
#: * core: the planner (pure JAX on pytrees) and leaf utilities with no internal imports.
#: * scenario: scenario files and everything defined on a scenario (its obstacles, plots of it).
#: * stack: the bus, its messages, the production nodes and loop, and ``control/`` (the trajectory
#:   controller, the command limits, the base's kinematics and the safety filter they run).
#: * sim / robot / ros2 / perception: what produces and consumes the stack's messages (the simulator
#:   and the batched JAX rollout, drives, the ROS 2 bridge, sensors). Perception sits here, beside
#:   the drives: it turns sensors into stack messages and needs the stack, while the evaluation
#:   above it may use its camera model.
#: * evaluation: what scores runs (the evaluator, the user study, sweeps and tuning).
#: * commands: the CLI, its shared options and the command modules.
LAYERS = (
    ("core", ("errors", "registry", "types", "geometry", "cost_primitives", "costs", "legibility_objectives",
              "optimize", "planner", "aot", "batching", "maps", "outputs", "tables", "xla")),
    ("scenario", ("", "scenario", "scenario_random", "obstacles", "geodesic", "route", "plotting", "plan_once",
                  "fuzz")),
    ("stack", ("stack", "control")),
    ("sim/robot/ros2/perception", ("sim", "robot", "ros2", "perception", "rollout")),
    ("evaluation", ("evaluation", "sweep")),
    ("commands", ("cli", "argtypes")),
)


def layer_of(module: str, package: str = "legibot_jax") -> int | None:
    """Index in :data:`LAYERS` of a module (dotted name), or None if no layer claims it."""
    rel = module[len(package) + 1:] if module.startswith(package + ".") else ("" if module == package else None)
    if rel is None:
        return None
    if rel.split(".")[-1] == "commands":
        return len(LAYERS) - 1
    best, best_len = None, -1
    for i, (_, members) in enumerate(LAYERS):
        for m in members:
            if (rel == m or (m and rel.startswith(m + "."))) and len(m) > best_len:
                best, best_len = i, len(m)
    return best


def layer_violations(es, package: str = "legibot_jax") -> list[str]:
    """Edges that import upwards, and modules that no layer claims, as printable lines."""
    out = []
    mods = sorted({a for a, _, _ in es} | {b for _, b, _ in es})
    for m in mods:
        if layer_of(m, package) is None:
            out.append(f"{m}: in no layer")
    for a, b, local in es:
        la, lb = layer_of(a, package), layer_of(b, package)
        if la is not None and lb is not None and lb > la:
            out.append(f"{a} ({LAYERS[la][0]}) -> {b} ({LAYERS[lb][0]})" + ("  (local)" if local else ""))
    return out


def module_name(path: Path, root: Path) -> str:
    """Dotted module name of ``path`` (a ``.py`` file under ``root``'s parent)."""
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _resolve(node: ast.ImportFrom, mod: str, is_pkg: bool) -> str:
    if not node.level:
        return node.module or ""
    base = mod.split(".") if is_pkg else mod.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def edges(root: Path) -> list[tuple[str, str, bool]]:
    """Internal import edges ``(importer, imported, local)`` of the package at ``root``.

    ``from pkg import sub`` counts as an edge to ``pkg.sub`` when ``sub`` is a module.
    """
    pkg = root.name
    files = sorted(root.rglob("*.py"))
    modules = {module_name(f, root) for f in files}
    out: set[tuple[str, str, bool]] = set()
    for f in files:
        mod = module_name(f, root)
        tree = ast.parse(f.read_text(encoding="utf-8"))
        local_nodes = set()
        for fn in ast.walk(tree):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                local_nodes.update(id(n) for n in ast.walk(fn) if n is not fn)
        for node in ast.walk(tree):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(node, mod, f.name == "__init__.py")
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
            for t in targets:
                while t and t not in modules:
                    t = t.rpartition(".")[0]
                if t and t.split(".")[0] == pkg and t != mod:
                    out.add((mod, t, id(node) in local_nodes))
    return sorted(out)


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--package", default=str(Path(__file__).resolve().parents[1] / "legibot_jax"))
    ap.add_argument("--edges", action="store_true", help="print every edge")
    ap.add_argument("--local", action="store_true", help="print only the function-local edges")
    ap.add_argument("--strict", action="store_true", help="exit status 1 on a layer violation too")
    args = ap.parse_args(argv)
    root = Path(args.package)
    es = edges(root)
    if args.edges or args.local:
        for a, b, local in es:
            if local or not args.local:
                print(f"{a} -> {b}" + ("  (local)" if local else ""))
    graph: dict[str, set[str]] = {}
    for a, b, _ in es:
        graph.setdefault(a, set()).add(b)
    # an import of a package runs its __init__, but a submodule importing its own package's
    # __init__ is not a cycle of interest unless __init__ imports it back; Tarjan handles both.
    found = cycles(graph)
    n_local = sum(1 for e in es if e[2])
    print(f"{len(es)} internal import edges ({n_local} function-local), {len(found)} cycle(s)")
    for comp in found:
        print("cycle: " + " <-> ".join(comp))
    bad = layer_violations(es, root.name)
    print(f"{len(bad)} layer violation(s) of " + " ← ".join(name for name, _ in LAYERS))
    for line in bad:
        print("layer: " + line)
    return 1 if found or (bad and args.strict) else 0


if __name__ == "__main__":
    sys.exit(main())
