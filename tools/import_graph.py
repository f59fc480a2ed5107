"""Print the internal import graph of ``legibot_jax`` and check it for cycles.

Usage::

    python tools/import_graph.py [--package legibot_jax] [--edges] [--local]

Reads every module's source with :mod:`ast` (nothing is imported), lists each internal import edge
``a -> b`` (``(local)`` marks an import inside a function), and reports the strongly connected
components of more than one module (import cycles), counting module-level and function-local imports
alike. Exit status 1 when a cycle exists.
"""

from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path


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
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
