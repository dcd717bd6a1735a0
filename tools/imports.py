#!/usr/bin/env python3
"""The project's module import graph, read from the source (nothing is imported).

    python tools/imports.py [--json]

Prints what the structure looks like from the tree itself: module cycles, imports made
inside functions (and their share of all project imports), upward imports against the
layer table of ``tests/test_layers.py``, the number of top-level ``firmware_host`` modules
and the longest parameter list. ``tests/test_layers.py`` and ``tools/draw_architecture.py``
read the graph through :func:`module_imports`.
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("vsynth", "firmware_host")


@dataclass(frozen=True)
class Import:
    """One import statement's target: ``module`` (a project module's dotted name),
    ``line``, and ``nested`` (made inside a function or method, not at module level)."""

    module: str
    line: int
    nested: bool


def project_modules(root: Path = REPO) -> dict[str, Path]:
    """Dotted module name -> file, for every module of the project's packages."""
    out = {}
    for top in PACKAGES:
        for path in sorted((root / top).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def _resolve(name: str, modules: dict[str, Path]) -> str | None:
    """The longest project module that ``name`` (a dotted import target) lies in."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        cand = ".".join(parts[:n])
        if cand in modules:
            return cand
    return None


def _targets(node: ast.AST, package: list[str]) -> list[str]:
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    base = node.module or ""
    if node.level:
        stem = package[: len(package) - node.level + 1]
        base = ".".join(stem + ([base] if base else []))
    return [base] + [f"{base}.{a.name}" for a in node.names]


def module_imports(name: str, path: Path, modules: dict[str, Path]) -> list[Import]:
    """The project modules that module ``name`` imports, one entry per statement and target
    module (``from a import b, c`` of two submodules is two entries)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    out: list[Import] = []

    def visit(node: ast.AST, nested: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = nested or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                 ast.Lambda))
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                seen = set()
                for target in _targets(child, package):
                    mod = _resolve(target, modules)
                    if mod and mod != name and mod not in seen:
                        # ``from pkg import sub`` names pkg and pkg.sub: keep the deeper
                        seen.add(mod)
                found = {m for m in seen if not any(o != m and o.startswith(m + ".")
                                                    for o in seen)}
                out.extend(Import(m, child.lineno, inner) for m in sorted(found))
            visit(child, inner)

    visit(tree, False)
    return out


def graph(root: Path = REPO) -> dict[str, list[Import]]:
    """Every project module -> its project imports."""
    modules = project_modules(root)
    return {name: module_imports(name, path, modules) for name, path in modules.items()}


def cycles(g: dict[str, list[Import]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan), each sorted.

    An import of a package's ``__init__`` from inside that package is left out: a package
    face re-exporting its modules is not a cycle of design."""
    edges = {a: sorted({i.module for i in imps if not a.startswith(i.module + ".")})
             for a, imps in g.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def strong(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                strong(w)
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

    sys.setrecursionlimit(max(10000, sys.getrecursionlimit()))
    for v in sorted(edges):
        if v not in index:
            strong(v)
    return sorted(out)


def longest_signatures(root: Path = REPO, top: int = 5) -> list[tuple[int, str]]:
    """The functions with the most parameters (``self`` / ``cls`` not counted)."""
    found = []
    for name, path in project_modules(root).items():
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                a = node.args
                names = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs]
                n = len([x for x in names if x not in ("self", "cls")])
                found.append((n, f"{name}.{node.name}"))
    return sorted(found, reverse=True)[:top]


def stats(root: Path = REPO) -> dict:
    """The figures the module docstring lists."""
    g = graph(root)
    imports = [i for imps in g.values() for i in imps]
    nested = [(a, i) for a, imps in g.items() for i in imps if i.nested]
    fh_top = sorted(n for n, p in project_modules(root).items()
                    if n.count(".") == 1 and n.startswith("firmware_host.")
                    and p.name != "__init__.py")
    return {
        "modules": len(g),
        "cycles": cycles(g),
        "project_imports": len(imports),
        "nested_imports": len(nested),
        "nested_share": round(len(nested) / max(1, len(imports)), 3),
        "nested": [f"{a}:{i.line} -> {i.module}" for a, i in nested],
        "firmware_host_top_level_modules": len(fh_top),
        "longest_parameter_lists": [f"{n} {f}" for n, f in longest_signatures(root)],
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--json", action="store_true", help="print the whole JSON object")
    a = p.parse_args(argv)
    s = stats()
    if a.json:
        print(json.dumps(s, indent=1))
        return 0
    print(f"modules {s['modules']}, project imports {s['project_imports']}, "
          f"inside functions {s['nested_imports']} ({100 * s['nested_share']:.0f}%)")
    print(f"module cycles: {len(s['cycles'])}")
    for c in s["cycles"]:
        print("  " + " <-> ".join(c))
    print(f"firmware_host top-level modules: {s['firmware_host_top_level_modules']}")
    print("longest parameter lists: " + "; ".join(s["longest_parameter_lists"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
