"""The import layering (STYLE.md; issue 11): coupler is the library, workflows and
rve_gen sit on it, benchmarks on top; no module imports one that imports it back.

Every ``import`` statement counts, also those inside functions (a lazy import is
still a dependency: it only moves the loop from load time to call time).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("coupler", "workflows", "rve_gen", "lammps_inputs", "benchmarks")
#: what each layer may import (besides itself); every other project import is refused
ALLOWED = {
    "lammps_inputs": (),
    "coupler": ("lammps_inputs",),
    "rve_gen": ("coupler", "lammps_inputs"),
    "workflows": ("coupler", "rve_gen", "lammps_inputs"),
    "benchmarks": ("coupler", "rve_gen", "lammps_inputs", "workflows"),
}


def _modules() -> dict[str, Path]:
    mods = {}
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(f.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join(parts)] = f
    return mods


def import_graph() -> dict[str, set[str]]:
    """Module -> the project modules it imports (``from a import b`` counts a.b if that
    is a module, else a)."""
    mods = _modules()
    graph = {m: set() for m in mods}
    for m, f in mods.items():
        package = m.split(".") if f.name == "__init__.py" else m.split(".")[:-1]
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if isinstance(node, ast.Import):
                graph[m].update(a.name for a in node.names if a.name in mods)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package[: len(package) - node.level + 1]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module
                for a in node.names:
                    sub = f"{target}.{a.name}"
                    if sub in mods:
                        graph[m].add(sub)
                    elif target in mods:
                        graph[m].add(target)
        graph[m].discard(m)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index, low, on, stack, out = {}, {}, set(), [], []
    counter = 0
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on.add(root)
        while work:
            v, children = work[-1]
            for w in children:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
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
    return out


def test_the_graph_sees_the_imports_it_must():
    """The parser finds lazy and relative imports (else the checks below prove nothing)."""
    g = import_graph()
    assert "coupler.micro.engine" in g["coupler.micro"]
    assert "coupler.lammps.runtime" in g["coupler.micro.affine.lammps"]  # imported at top level
    assert "coupler.lammps.data" in g["coupler.rve"]  # imported inside load_rve
    assert "rve_gen.packing" in g["workflows.cli.cmd_rve_generate"]


def test_cycles_are_found():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_layer_imports_upwards():
    bad = [
        f"{m} imports {w}"
        for m, targets in import_graph().items()
        for w in sorted(targets)
        if (top := w.split(".")[0]) != m.split(".")[0] and top not in ALLOWED[m.split(".")[0]]
    ]
    assert bad == []


def test_no_import_cycles():
    assert cycles(import_graph()) == []


def test_the_macro_solver_never_imports_lammps():
    for f in sorted((ROOT / "coupler" / "macro").rglob("*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else []
            )
            for n in names:
                assert not n.startswith(("lammps", "coupler.micro.affine.lammps")), f"{f.name}: {n}"
