"""The 3D footing scene as a :class:`~coupler.macro.problem.MacroProblem` (docs/3d.md,
"Scenes in 3D").

A smooth rigid square footing of width B on level, weightless ground: a block of
hexahedra of width W (x and y) and depth D, of which the quarter 0 <= x, y <= W/2 is
meshed (``coupler.macro.mesh.box``) with symmetry rollers on the planes x = 0 and y = 0:

* the footing: the top nodes with x, y <= B/2 (node set "footing"), u_z = -settlement
  prescribed, ramped by the load factor "settlement"; u_x, u_y free (smooth);
* the block's far sides x = W/2 and y = W/2 on rollers (u_x = 0, u_y = 0), the
  symmetry planes likewise, the bottom fixed;
* the confining traction ``P(I) N`` on the whole boundary: the surcharge, the RVE's own
  initial stress, so u = 0 is in equilibrium (as the 2D footing scene).

The footing's force Q [N] is four times the quarter's ``-sum R_z`` over the footing's
nodes: the force above the surcharge's on its area, conjugate to the settlement.
"""

from __future__ import annotations

import numpy as np

from coupler.errors import InputError
from coupler.macro.constraints import prescribed_displacement, roller, support
from coupler.macro.loads import Confining
from coupler.macro.mesh import MacroMesh, box
from coupler.macro.problem import MacroProblem
from coupler.macro.schedule import Stage

FOOTING = "footing"
SETTLEMENT = "settlement"
QUARTERS = 4  # the mesh is a quarter of the block


def quarter_block(width: float, depth: float, footing: float, columns: int, rows: int):
    """The quarter block's mesh with the node set "footing" (module docstring).

    Parameters
    ----------
    width, depth, footing : float
        The block's width W and depth D and the footing's width B [m].
    columns, rows : int
        Elements across the quarter's width W/2 (in x and in y) and in depth.
    """
    half, b = 0.5 * width, 0.5 * footing
    if not 0.0 < b < half:
        raise InputError(f"footing3d: the footing's width {footing:g} m must be below the "
                         f"block's {width:g} m")  # fmt: skip
    k = b / (half / columns)
    if abs(k - round(k)) > 1e-9 or round(k) < 1:
        raise InputError(
            f"footing3d: the footing's half-width {b:g} m must be a whole number of elements "
            f"({half / columns:g} m each: mesh.columns = {columns})"
        )
    m = box((half, half, depth), (columns, columns, rows), origin=(0.0, 0.0, -depth))
    X = m.nodes
    top = m.node_set("top")
    tol = 1e-9 * half
    on = top[(X[top, 0] <= b + tol) & (X[top, 1] <= b + tol)]
    return MacroMesh(m.mesh, {**m.node_sets, FOOTING: np.sort(on)})


def footing_problem(mesh: MacroMesh, *, settlement: float, steps: int) -> MacroProblem:
    """The problem of the module docstring (settlement [m] at load factor 1, ``steps``
    equal load steps)."""
    constraints = [
        support("bottom"),
        roller("left", "x"),
        roller("right", "x"),
        roller("front", "y"),
        roller("back", "y"),
        prescribed_displacement(FOOTING, (0.0, 0.0, -settlement), SETTLEMENT, ["z"]),
    ]
    stages = [Stage("settle", steps, {SETTLEMENT: 1.0})]
    return MacroProblem(mesh, constraints, [Confining()], stages)


def footing_force(reactions: np.ndarray, footing_nodes: np.ndarray) -> float:
    """The whole footing's force Q [N]: ``-4 sum R_z`` over the quarter's footing nodes."""
    return float(-QUARTERS * np.asarray(reactions)[footing_nodes, 2].sum())
