"""The slope scene on the generic run loop: ``run_slope(scene)``.

Meshes the slope, states it as a :class:`~coupler.macro.problem.MacroProblem`
(workflows/scenes/slope/problem.py: gravity in load step 0, then the footing
force in ``loading.footing_steps`` equal steps) and hands it to
:func:`workflows.run.runner.run_problem` with the slope's own record
(:class:`~workflows.scenes.slope.data.SlopeRun`), progress text (the footing's
motion) and writer (figures, Table 2, the paper comparison).
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np

from coupler import parallel
from coupler.rve import RVE
from workflows.run.runner import SceneHooks, new_run, run_problem, settings_rve
from workflows.scenes.slope.data import SlopeRun
from workflows.scenes.slope.mesh import slope_mesh
from workflows.scenes.slope.problem import FOOTING, slope_problem
from workflows.scenes.slope.scene import Scene


def scene_rve(scene: Scene) -> RVE:
    """The scene's RVE with the scene's kn (it overrides the file's, kept as ``kn_in_file``;
    a LAMMPS data file needs none of its own)."""
    return settings_rve(scene.settings)


def describe_footing(step) -> str:
    """The footing's motion in a progress line."""
    ux, uy, th = step.bodies[FOOTING]
    return f"footing u=({ux:+.3f}, {uy:+.3f}) m theta={np.degrees(th):+.2f} deg"


def _hooks(scene: Scene, sm) -> SceneHooks:
    from workflows.scenes.slope.output import SlopeWriter

    def make_run(problem, system, settings, rve) -> SlopeRun:
        g, ft = scene.geometry, system.body(FOOTING)
        base = new_run(problem, system, settings, rve)
        fields = {k: getattr(base, k) for k in base.__dataclass_fields__}
        fields["boundary"] = {k: v.copy() for k, v in sm.boundary.items()}
        return SlopeRun(
            **fields,
            footing={
                "x0": g.footing_x0,
                "x1": g.footing_x1,
                "load_x": g.load_x,
                "force": float(scene["footing.force"]),
                "centre": ft.centre.copy(),
            },
            rho=float(scene["material.rho"]),
            gravity=float(scene["material.gravity"]),
        )

    return SceneHooks(new_run=make_run, describe=describe_footing, writer=SlopeWriter())


def scene_problem(scene: Scene):
    """``(slope mesh, MacroProblem)`` of the slope scene: its mesh and loads."""
    sm = slope_mesh(scene.geometry, scene.divisions)
    problem = slope_problem(
        sm,
        rho=scene["material.rho"],
        gravity=scene["material.gravity"],
        force=scene["footing.force"],
        footing_steps=int(scene["loading.footing_steps"]),
    )
    return sm, problem


def run_slope(
    scene: Scene,
    *,
    engine: str | None = None,
    out_dir=None,
    progress=print,
    restart=None,
    comm=None,
    stop=None,
) -> SlopeRun:
    """Run the slope scene; write the outputs into ``out_dir`` when given.

    ``engine`` replaces the scene's engine name; everything else (failure,
    checkpoints, ``restart``, ``comm``, ``stop``) is :func:`workflows.run.runner.run_problem`'s.
    """
    sm, problem = scene_problem(scene)
    settings = scene.settings
    if engine is not None:
        settings = dataclasses.replace(settings, engine=engine)
    return run_problem(
        problem,
        settings,
        hooks=_hooks(scene, sm),
        out_dir=out_dir,
        progress=progress,
        restart=restart,
        comm=comm,
        stop=stop,
    )


if __name__ == "__main__":  # [mpiexec -n R] python -m workflows.scenes.slope.run [scene.toml]
    from workflows.scenes.slope.scene import load_scene

    run_slope(load_scene(sys.argv[1] if len(sys.argv) > 1 else None), comm=parallel.world())
