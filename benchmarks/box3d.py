"""The 3D box problem of the benchmarks (docs/3d.md, "A 3D problem in Python").

A unit cube of n x n x n hexahedra on rollers (bottom in z, left in x, front in y) under
the confining traction P(I) N on its whole boundary and its weight (rho = 1e3 kg/m^3,
g = 9.81 m/s^2 in -z), then its top pushed down by ``strain`` of its height (1 m) in
``steps`` load steps.  Solved by Newton from the zero displacement.
"""

from __future__ import annotations

import time

import numpy as np

from coupler.macro.constraints import prescribed_displacement, roller
from coupler.macro.loads import BodyForce, Confining
from coupler.macro.mesh import box
from coupler.macro.newton import NewtonSettings, solve_increment
from coupler.macro.problem import MacroProblem
from coupler.macro.schedule import Stage


def box_compression(n: int, *, strain: float = 1e-3, steps: int = 2) -> MacroProblem:
    """The problem of the module docstring on n**3 hexahedra."""
    return MacroProblem(
        mesh=box((1.0, 1.0, 1.0), (n, n, n)),
        constraints=[
            roller("bottom", "z"),
            roller("left", "x"),
            roller("front", "y"),
            prescribed_displacement("top", (0.0, 0.0, -strain), "platen", ["z"]),
        ],
        loads=[Confining(), BodyForce(1e3, (0.0, 0.0, -9.81), "gravity")],
        stages=[Stage("gravity", 1, {"gravity": 1.0}), Stage("compress", steps, {"platen": 1.0})],
    )


def solve_box(n: int, engine, **kwargs) -> dict:
    """Solve :func:`box_compression` with ``engine``: wall time [s], the system's timings
    [s], tangent evaluations per Gauss point (the start and one per Newton iteration), the
    unknowns, the final state (``state``) and the system (``system``)."""
    problem = box_compression(n, **kwargs)
    system = problem.system(engine)
    t0 = time.perf_counter()
    state = system.evaluate(np.zeros(system.n_unknowns), problem.initial_load())
    for _, load in problem.load_steps():
        state = solve_increment(system, state, load, NewtonSettings()).state
    wall = time.perf_counter() - t0
    gauss_points = 8 * n**3
    return {
        "elements": n**3,
        "gauss_points": gauss_points,
        "unknowns": int(system.n_unknowns),
        "iterations": system.evaluations["tangent"] // gauss_points,
        "wall_s": wall,
        "timings": dict(system.timings),
        "evaluations": sum(system.evaluations.values()),
        "state": state,
        "system": system,
    }
