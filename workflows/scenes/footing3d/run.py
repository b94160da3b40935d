"""Run the 3D footing scene on the generic loop (workflows/run/runner.py) with its
checkpoints, ``--restart`` and MPI."""

from __future__ import annotations

import sys

from coupler import parallel
from workflows.run.runner import SceneHooks, run_problem
from workflows.scenes.footing3d.output import Footing3DWriter


def run_footing3d(scene, *, out_dir=None, progress=print, restart=None, comm=None, stop=None):
    """Run the scene; write the outputs into ``out_dir`` when given.  Returns the
    :class:`~workflows.run.data.Run`; failure, checkpoints, ``restart``, ``comm`` and ``stop`` are
    :func:`workflows.run.runner.run_problem`'s."""
    return run_problem(
        scene.problem(scene.mesh()),
        scene.settings,
        hooks=SceneHooks(writer=Footing3DWriter()),
        out_dir=out_dir,
        progress=progress,
        restart=restart,
        comm=comm,
        stop=stop,
    )


if __name__ == "__main__":  # [mpiexec -n R] python -m workflows.scenes.footing3d.run [scene]
    from workflows.scenes.footing3d.scene import load_scene

    run_footing3d(load_scene(sys.argv[1] if len(sys.argv) > 1 else None), comm=parallel.world())
