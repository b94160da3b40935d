"""The triaxial scene as a :class:`~coupler.macro.problem.MacroProblem` (docs/3d.md,
"Scenes in 3D").

A cuboid specimen of hexahedra (``coupler.macro.mesh.box``: node sets "bottom" and "top"
in z, the axis) between two frictionless rigid platens:

* bottom: u_z = 0 (a roller); u_x = u_y = 0 at its corner node of least x and y, and u_y
  = 0 at its corner of largest x and least y (no rigid motion in the plane);
* top: u_z = -strain * H prescribed, ramped by the load factor "platen" (H the specimen
  height), u_x and u_y free (a frictionless platen); or, with ``rigid``, a rigid body
  "platen" tying the top face (coupler/macro/rigid.py) with u_z prescribed so and its
  other five components (u_x, u_y and the rotation vector psi) free: a frictionless
  platen that may slide and tilt, its record six numbers per step;
* the confining traction ``P(I) N`` on the whole boundary: the RVE's own initial stress,
  the pressure p0 it was packed at, so u = 0 is in equilibrium and the lateral faces
  carry the cell pressure as a dead load.  Another cell pressure is another RVE (as in
  the biaxial scene, workflows/scenes/biaxial/problem.py).

One stage, ("compress", steps).  With the affine kinematics and an RVE whose response
has the mirror symmetries of a cube (a simple cubic lattice), every Gauss point has the
same F: the scene's patch test (tests/test_scene_triaxial.py).
"""

from __future__ import annotations

import numpy as np

from coupler.errors import InputError
from coupler.macro.constraints import Fixed, prescribed_displacement, roller
from coupler.macro.loads import Confining
from coupler.macro.mesh import MacroMesh
from coupler.macro.problem import MacroProblem
from coupler.macro.rigid import RigidBody
from coupler.macro.schedule import Stage

PLATEN = "platen"
AXIS = 2  # z: the specimen's axis


def specimen_height(mesh: MacroMesh) -> float:
    """Height H of the specimen [m]: top minus bottom of the node sets (z)."""
    X = mesh.nodes
    return float(X[mesh.node_set("top"), AXIS].mean() - X[mesh.node_set("bottom"), AXIS].mean())


def anchors(mesh: MacroMesh) -> tuple[int, int]:
    """The bottom corner nodes of (least x, least y) and of (largest x, least y)."""
    bottom = mesh.node_set("bottom")
    X = mesh.nodes[bottom]
    a = bottom[np.lexsort((X[:, 0], X[:, 1]))[0]]  # least y, then least x
    b = bottom[np.lexsort((-X[:, 0], X[:, 1]))[0]]  # least y, then largest x
    if a == b:
        raise InputError("triaxial: the specimen's bottom has a single node across x")
    return int(a), int(b)


def triaxial_problem(
    mesh: MacroMesh, *, strain: float, steps: int, rigid: bool = False
) -> MacroProblem:
    """The problem of the module docstring.

    Parameters
    ----------
    mesh : MacroMesh
        A hexahedral mesh with the node sets "bottom" and "top" (z).
    strain : float
        Final nominal axial strain (platen displacement / H), compression positive.
    steps : int
        Load steps of the compression.
    rigid : bool
        The top face tied to a rigid platen (free to slide and tilt), not prescribed.
    """
    if mesh.nodes.shape[1] != 3:
        raise InputError("triaxial: the specimen needs a 3D (hexahedral) mesh")
    a, b = anchors(mesh)
    H = specimen_height(mesh)
    constraints = [
        roller("bottom", "z"),
        Fixed(np.array([a]), (0, 1)),
        Fixed(np.array([b]), (1,)),
        RigidBody(PLATEN, "top", prescribed={"u_z": -strain * H}, schedule=PLATEN)
        if rigid
        else prescribed_displacement("top", (0.0, 0.0, -strain * H), PLATEN, ["z"]),
    ]
    stages = [Stage("compress", steps, {PLATEN: 1.0})]
    return MacroProblem(mesh, constraints, [Confining()], stages)


__all__ = ["PLATEN", "anchors", "specimen_height", "triaxial_problem"]
