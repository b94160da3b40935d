"""Run the triaxial scene on the generic loop (workflows/run/runner.py) with its
checkpoints, ``--restart`` and MPI; the writer (workflows/scenes/triaxial/output.py)
analyses the converged steps (the specimen's averages and the material point) when the
outputs are written.
"""

from __future__ import annotations

import sys

from coupler import parallel
from workflows.run.runner import SceneHooks, run_problem
from workflows.scenes.triaxial.output import TriaxialWriter


def run_triaxial(scene, *, out_dir=None, progress=print, restart=None, comm=None, stop=None):
    """Run the specimen; write the outputs into ``out_dir`` when given.

    Returns ``(run, analysis)`` (the analysis None without ``out_dir``: make it with
    :func:`workflows.scenes.triaxial.analysis.analyse`).  Failure, checkpoints,
    ``restart``, ``comm`` and ``stop`` are :func:`workflows.run.runner.run_problem`'s.
    """
    writer = TriaxialWriter()
    run = run_problem(
        scene.problem(scene.mesh()),
        scene.settings,
        hooks=SceneHooks(writer=writer),
        out_dir=out_dir,
        progress=progress,
        restart=restart,
        comm=comm,
        stop=stop,
    )
    return run, writer.analysis


if __name__ == "__main__":  # [mpiexec -n R] python -m workflows.scenes.triaxial.run [scene]
    from workflows.scenes.triaxial.scene import load_scene

    run_triaxial(load_scene(sys.argv[1] if len(sys.argv) > 1 else None), comm=parallel.world())
