"""The 3D footing scene: a smooth rigid square footing on a block of hexahedra with 3D
sphere RVEs, a quarter meshed with symmetry rollers (docs/3d.md, "Scenes in 3D").

Modules: ``problem`` (the mesh and the MacroProblem), ``scene`` (schema and
``footing3d.toml``), ``run`` (the generic loop with checkpoints and MPI), ``output``
(load_settlement.csv, footing3d.png), ``figures``.
"""

from __future__ import annotations


def load_scene(path=None, overrides=None):
    """The 3D footing scene of ``path`` (default: the shipped ``footing3d.toml``)."""
    from workflows.scenes.footing3d.scene import load_scene as load

    return load(path, overrides)


def cli_run(scene, *, out_dir=None, progress=print, restart=None, comm=None, stop=None):
    """``twoscale run footing3d``: timings and the failure (None, or why the run stopped:
    exit 1); checkpoints, ``--restart``, ``mpiexec`` and ``stop`` (``--wall-limit``,
    SIGTERM: :class:`~workflows.run.stop.RunStopped` propagates) as the slope's."""
    from coupler.errors import ConvergenceError, LammpsError
    from workflows.scenes.footing3d.run import run_footing3d

    try:
        run = run_footing3d(scene, out_dir=out_dir, progress=progress, restart=restart,
                            comm=comm, stop=stop)  # fmt: skip
    except (ConvergenceError, LammpsError) as exc:
        return exc.run.timings, str(exc)
    return run.timings, None


def __getattr__(name):
    if name == "WRITER":
        from workflows.scenes.footing3d.output import Footing3DWriter

        return Footing3DWriter
    if name == "DEFAULT_SCENE":
        from workflows.scenes.footing3d.scene import DEFAULT_SCENE

        return DEFAULT_SCENE
    raise AttributeError(name)
