"""The biaxial scene as a :class:`~coupler.macro.problem.MacroProblem`.

A plane-strain specimen (a rectangle, or a gmsh mesh with the node sets
"bottom" and "top") between two frictionless platens:

* bottom: u_y = 0 (a roller), and u_x = 0 at its left-most node (no rigid motion);
* top: u_y = -strain * H prescribed, ramped by the load factor "platen" (H the
  specimen height), u_x free;
* the confining traction ``P(I) N`` on the whole boundary: the RVE's own
  initial stress, i.e. the pressure p0 it was packed at (``twoscale rve
  generate --p0``), so u = 0 is in equilibrium.  Another confining pressure is
  another RVE: applied here as a traction at fixed platens it would confine the
  specimen at constant height (K0), not isotropically.

One stage, ("compress", steps).
With the affine RVE and an RVE whose response has a mirror symmetry in x
(a lattice), every Gauss point has the same F: a patch test of the whole
chain.  A general RVE couples normal strain to shear stress (its fabric is
anisotropic), so the frictionless platens then see a slightly inhomogeneous
deformation (F varies by about 1e-4 at 2 % strain with the 70-disc example).
"""

from __future__ import annotations

import numpy as np

from coupler.macro.constraints import Fixed, prescribed_displacement, roller
from coupler.macro.loads import Confining
from coupler.macro.mesh import MacroMesh
from coupler.macro.problem import MacroProblem
from coupler.macro.schedule import Stage
from workflows.scenes.specimen import specimen_average  # its home; re-exported here

PLATEN = "platen"


def specimen_height(mesh: MacroMesh) -> float:
    """Height H of the specimen [m]: top minus bottom of the node sets."""
    X = mesh.nodes
    return float(X[mesh.node_set("top"), 1].mean() - X[mesh.node_set("bottom"), 1].mean())


def biaxial_problem(mesh: MacroMesh, *, strain: float, steps: int) -> MacroProblem:
    """The problem of the module docstring.

    Parameters
    ----------
    strain : float
        Final nominal axial strain (platen displacement / H), compression positive.
    steps : int
        Load steps of the compression.
    """
    bottom = mesh.node_set("bottom")
    anchor = bottom[np.argmin(mesh.nodes[bottom, 0])]
    H = specimen_height(mesh)
    constraints = [
        roller("bottom", "y"),
        Fixed(np.array([anchor]), (0,)),
        prescribed_displacement("top", (0.0, -strain * H), PLATEN, ["y"]),
    ]
    stages = [Stage("compress", steps, {PLATEN: 1.0})]
    return MacroProblem(mesh, constraints, [Confining()], stages)


__all__ = ["biaxial_problem", "specimen_average", "specimen_height"]
