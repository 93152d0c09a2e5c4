"""No import circle anywhere in hrirobust/, function-local imports included.

import-linter (tests/test_layers.py) checks the layers between packages; a circle inside one
package, or one that a function-local import hides (it only runs at call time, so Python never
trips over it), escapes that check. This test reads every module with `ast`, takes every
`import` / `from ... import` of an hrirobust module at any nesting level, and fails on any cycle of
the module graph, naming it.

An edge goes to the module an import names (`from hrirobust.a import b` names `hrirobust.a.b` if
that is a module, else `hrirobust.a`); the implicit import of a package by its own submodules is
not an edge (a package that imports its submodules is not a circle).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "hrirobust"

KNOWN: dict[frozenset[str], str] = {}
"""Cycles tolerated for now, each with the reason and the issue that removes it (none today)."""


def module_files(package: Path = PACKAGE) -> dict[str, Path]:
    """{dotted module name: file} of every module under `package`."""
    out = {}
    for f in sorted(package.rglob("*.py")):
        parts = list(f.relative_to(package.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = f
    return out


def _resolve(name: str, modules) -> str | None:
    """The longest prefix of dotted `name` that is a module (an imported name may be an attribute)."""
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name or None


def import_graph(package: Path = PACKAGE) -> dict[str, set[str]]:
    """{module: the hrirobust modules it imports anywhere in its body}."""
    modules = module_files(package)
    root = package.name
    graph = {}
    for name, f in modules.items():
        here = name if f.name == "__init__.py" else name.rpartition(".")[0]
        deps = set()
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"), str(f))):
            if isinstance(node, ast.Import):
                deps |= {_resolve(a.name, modules) for a in node.names if a.name.split(".")[0] == root}
            elif isinstance(node, ast.ImportFrom):
                if node.level:  # relative: from .x import y
                    base = here.split(".")[:len(here.split(".")) - node.level + 1]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                if target.split(".")[0] != root:
                    continue
                for a in node.names:
                    sub = f"{target}.{a.name}"
                    deps.add(sub if sub in modules else _resolve(target, modules))
        deps.discard(None)
        deps.discard(name)
        graph[name] = deps
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each as one cycle
    through its members, in a stable order."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):  # recursion depth is bounded by the module count (a few hundred)
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(_cycle_through(comp, graph))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def _cycle_through(comp: set[str], graph) -> list[str]:
    """One closed path a -> ... -> a inside the component `comp`, from its first module."""
    start = min(comp)
    prev, frontier = {start: None}, [start]
    while frontier:  # breadth first: the shortest way back to `start`
        nxt = []
        for v in frontier:
            for w in sorted(graph[v] & comp):
                if w == start:
                    path = [v]
                    while prev[path[-1]] is not None:
                        path.append(prev[path[-1]])
                    return [*reversed(path), start]
                if w not in prev:
                    prev[w] = v
                    nxt.append(w)
        frontier = nxt
    raise AssertionError(f"{comp} is not strongly connected")


def test_no_import_circle_in_hrirobust():
    found = cycles(import_graph())
    new = [c for c in found if frozenset(c) not in KNOWN]
    assert not new, "import circles (function-local imports count):\n" + "\n".join(" -> ".join(c) for c in new)
    stale = [", ".join(sorted(k)) for k in KNOWN if k not in {frozenset(c) for c in found}]
    assert not stale, f"KNOWN lists circles that are gone, remove them: {stale}"


def test_the_check_sees_a_circle_hidden_in_a_function(tmp_path):
    pkg = tmp_path / "hrirobust"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "a.py").write_text("from hrirobust.sub.b import thing\n")
    (pkg / "sub" / "b.py").write_text("def thing():\n    from . import a  # hidden at call time\n    return a\n")
    (pkg / "c.py").write_text("import hrirobust.sub.a\n")
    graph = import_graph(pkg)
    assert graph["hrirobust.c"] == {"hrirobust.sub.a"}
    assert cycles(graph) == [["hrirobust.sub.a", "hrirobust.sub.b", "hrirobust.sub.a"]]
