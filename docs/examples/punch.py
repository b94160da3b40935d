"""A rigid punch pressed into a confined granular block: a scene in about 30 lines."""

import numpy as np

from coupler.macro.constraints import roller, support
from coupler.macro.loads import BodyForce, Confining, Traction
from coupler.macro.mesh import MacroMesh, rectangle
from coupler.macro.problem import MacroProblem
from coupler.macro.rigid import RigidBody
from coupler.macro.schedule import Stage
from coupler.rve import example_rve_path
from workflows.run.runner import run_problem
from workflows.run.settings import RunSettings


def punch(out_dir=None, nx=12, ny=6, steps=4, progress=print):
    block = rectangle(6.0, 3.0, nx, ny)  # [m]; node sets bottom, top, left, right
    top = block.node_set("top")
    under = top[np.abs(block.nodes[top, 0] - 3.0) <= 1.0]  # the punch: 2 m wide
    mesh = MacroMesh(block.mesh, {**block.node_sets, "punch": under})
    problem = MacroProblem(
        mesh,
        constraints=[
            support("bottom"),
            roller("left", "x"),
            roller("right", "x"),
            # settlement prescribed (displacement control), no tilt, sliding free
            RigidBody("punch", "punch", prescribed={"u_y": -0.03, "theta": 0.0}, schedule="press"),
        ],
        loads=[
            Confining(),  # P(I) N on the whole boundary, always on
            BodyForce(2.5e3, (0.0, -9.81), schedule="gravity"),  # rho_0 g [kg/m^3, m/s^2]
            Traction("top", traction=(0.0, -2.0e4), schedule="gravity"),  # a surcharge [Pa]
        ],
        stages=[Stage("gravity", 1, {"gravity": 1.0}), Stage("press", steps, {"press": 1.0})],
    )
    settings = RunSettings(kind="punch", rve_path=example_rve_path(), kn=2.8e7, engine="native")
    return run_problem(problem, settings, out_dir=out_dir, progress=progress)


if __name__ == "__main__":  # python docs/examples/punch.py OUT_DIR
    import sys

    punch(sys.argv[1] if len(sys.argv) > 1 else None)
