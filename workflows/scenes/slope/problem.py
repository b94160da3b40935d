"""The slope problem of docs/theory.md §6 as a generic :class:`MacroProblem`.

Bottom fixed, left and right sides on vertical rollers (u_x = 0), gravity
rho_0 g in -y (factor "gravity", load step 0), the confining traction P(I) N on
the whole boundary (always on), and a rigid footing on the crest between x0
and x1 (its reference centre is the rotation pole) carrying a vertical force at
``load_x`` (factor "footing", in ``footing_steps`` equal steps).
"""

from __future__ import annotations

import numpy as np

from coupler.macro.constraints import roller, support
from coupler.macro.loads import BodyForce, Confining, RigidBodyForce
from coupler.macro.mesh import MacroMesh
from coupler.macro.problem import MacroProblem
from coupler.macro.rigid import RigidBody
from coupler.macro.schedule import Stage
from coupler.macro.system import MacroSystem
from workflows.scenes.slope.mesh import SlopeMesh

FOOTING = "footing"
"""The name of the rigid body (and of its load factor)."""


def slope_footing(sm: SlopeMesh) -> RigidBody:
    """The rigid strip footing of the slope: pole at its reference centre."""
    g = sm.geometry
    nodes = sm.boundary["footing"]
    return RigidBody(
        name=FOOTING,
        nodes=nodes,
        reference=sm.nodes[nodes],
        centre=np.array([0.5 * (g.footing_x0 + g.footing_x1), g.crest_height]),
    )


def load_point(sm: SlopeMesh) -> np.ndarray:
    """Reference position [m] of the footing force: (load_x, crest height)."""
    return np.array([sm.geometry.load_x, sm.geometry.crest_height])


def slope_problem(
    sm: SlopeMesh, *, rho: float, gravity: float, force: float, footing_steps: int = 20
) -> MacroProblem:
    """The slope as a MacroProblem.

    Parameters
    ----------
    rho : float
        Mass density rho_0 [kg/m^3].
    gravity : float
        g [m/s^2], acting in -y.
    force : float
        Vertical footing force at full load [N/m] (negative = downwards).
    footing_steps : int
        Load steps of the footing force after the gravity step.
    """
    b = sm.boundary
    return MacroProblem(
        mesh=MacroMesh(sm.mesh, dict(b)),
        constraints=[
            support(b["bottom"]),
            roller(b["left"], "x"),
            roller(b["right"], "x"),
            slope_footing(sm),
        ],
        loads=[  # the order of the sum of nodal loads: confining, then weight
            Confining(),
            BodyForce(rho, (0.0, -gravity), schedule="gravity", name="weight"),
            RigidBodyForce(FOOTING, np.array([0.0, force]), load_point(sm), schedule=FOOTING),
        ],
        stages=slope_stages(footing_steps),
    )


def slope_stages(footing_steps: int) -> list[Stage]:
    """The slope's schedule: the dead load in load step 0 ("gravity"), then the footing
    force in ``footing_steps`` equal steps ("footing")."""
    return [
        Stage("gravity", 1, {"gravity": 1.0}),
        Stage(FOOTING, int(footing_steps), {FOOTING: 1.0}),
    ]


def slope_system(sm: SlopeMesh, engine, *, rho: float, gravity: float, force: float) -> MacroSystem:
    """The slope's MacroSystem (P(I) for the confining traction from ``engine``)."""
    return slope_problem(sm, rho=rho, gravity=gravity, force=force).system(engine)
