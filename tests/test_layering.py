"""The import layering (STYLE.md; issue 11): coupler is the library, workflows and
rve_gen sit on it, benchmarks on top; no module imports one that imports it back.

Every ``import`` statement counts, also those inside functions (a lazy import is
still a dependency: it only moves the loop from load time to call time).
"""

from __future__ import annotations

import ast
import re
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


def test_the_library_never_imports_its_validation():
    """coupler/validation checks the library; the library (the rest of coupler) does not
    depend on it (issue 22)."""
    bad = [
        f"{m} imports {w}"
        for m, targets in import_graph().items()
        if m.startswith("coupler") and not m.startswith("coupler.validation")
        for w in sorted(targets)
        if w.startswith("coupler.validation")
    ]
    assert bad == []
    assert any(
        w.startswith("coupler.micro") for w in import_graph()["coupler.validation.crosscheck"]
    )


def test_the_macro_solver_imports_no_lammps_module_of_the_project():
    g = import_graph()
    lammps_modules = (
        "coupler.lammps",
        "coupler.micro.affine.lammps",
        "coupler.micro.relaxed.lammps",
    )
    for m, targets in g.items():
        if m.startswith("coupler.macro"):
            assert not [w for w in targets if w.startswith(lammps_modules)], m


#: the harmonic law's arithmetic (docs/theory.md (4), (6), (7), (10)) as the kernels once
#: spelled it: the overlap, the energy, the force and the stiffness's coefficients
_LAW = [
    re.compile(r"\b(rsum\[\w+\]|rsum|radius_sum|rs)\s*-\s*(dist|distance|dd|np\.sqrt)\b"),
    re.compile(r"0\.5\s*\*\s*(kn\s*\*\s*)?(eps|he)\b[^\n,]*\*\s*(eps|he)\b"),
    re.compile(r"-\s*kn\s*\*\s*\(?\s*eps"),
    re.compile(r"\(\s*eps(\[\w+\])?\s*\+\s*(dist|distance)(\[\w+\])?\s*\)\s*\*\s*q"),
    re.compile(r"\b(rsum|rs)\s*/\s*dist\b|\brs\s*\*\s*inv\b"),
]
#: lines of the kernels before the law had its home (main at 371182c): each is found
_OLD_LAW_LINES = [
    "        eps = rsum[k] - dist",  # native.py, generic kernel
    "                aW[q] += 0.5 * he * he",  # native.py, 2D kernel
    "            q = -kn * eps[c] / dist[c]",  # relaxed_kernels._forces2
    "            a_ = (eps[c] + dist[c]) * q * q * q",  # relaxed_kernels._contact_stiffness
    "            c = rsum / dist",  # lammps_kernels.contact_sums
    "        E += 0.5 * eps * eps",  # relaxed_fire
]


def test_the_contact_law_is_written_once():
    """A search for the law's arithmetic finds one place: coupler/micro/contact/harmonic.py
    (every kernel calls its helpers); the search does find it there."""
    home = ROOT / "coupler" / "micro" / "contact" / "harmonic.py"
    hits = []
    for pkg in ("coupler", "rve_gen"):
        for f in sorted((ROOT / pkg).rglob("*.py")):
            if f == home:
                continue
            for n, line in enumerate(f.read_text().splitlines(), start=1):
                code = line.split("#")[0]
                if any(p.search(code) for p in _LAW) and '"""' not in line and "``" not in line:
                    hits.append(f"{f.relative_to(ROOT)}:{n}: {line.strip()}")
    assert hits == []
    text = home.read_text()
    assert sum(bool(p.search(text)) for p in _LAW) >= 4
    assert all(any(p.search(line) for p in _LAW) for line in _OLD_LAW_LINES)


def test_the_generic_writers_never_import_a_scene():
    """The writers (workflows/output) find a run's scene writer and Run class through the
    registry, whose targets are strings imported when used (issue 22): no writer imports
    a scene package or the scenes' base."""
    g = import_graph()
    bad = [
        f"{m} imports {w}"
        for m, targets in g.items()
        if m.startswith(("workflows.output", "workflows.run"))
        for w in sorted(targets)
        if w.startswith("workflows.scenes") and w != "workflows.scenes.registry"
    ]
    assert bad == []
    assert "workflows.scenes.registry" in g["workflows.output.writer"]
    registry = g["workflows.scenes.registry"]
    assert not [w for w in registry if w.startswith(("workflows.scenes", "workflows.output"))]
