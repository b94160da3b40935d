"""The triaxial scene: a cuboid specimen of hexahedra with 3D sphere RVEs under the cell
pressure, compressed by a frictionless platen (docs/3d.md, "Scenes in 3D").

Modules: ``problem`` (the MacroProblem), ``scene`` (schema and ``triaxial.toml``),
``run`` (the generic loop with checkpoints and MPI), ``analysis`` (the specimen's averages,
the triaxial measures and the material point), ``output`` (curves.csv, triaxial.png, the
report's section), ``figures``.
"""

from __future__ import annotations


def load_scene(path=None, overrides=None):
    """The triaxial scene of ``path`` (default: the shipped ``triaxial.toml``)."""
    from workflows.scenes.triaxial.scene import load_scene as load

    return load(path, overrides)


def cli_run(scene, *, out_dir=None, progress=print, restart=None, comm=None, stop=None):
    """``twoscale run triaxial``: timings and the failure (None, or why the run stopped:
    exit 1); checkpoints, ``--restart``, ``mpiexec`` and ``stop`` (``--wall-limit``,
    SIGTERM: :class:`~workflows.run.stop.RunStopped` propagates) as the slope's."""
    from coupler.errors import ConvergenceError, LammpsError
    from workflows.scenes.triaxial.run import run_triaxial

    try:
        run, _ = run_triaxial(scene, out_dir=out_dir, progress=progress, restart=restart,
                              comm=comm, stop=stop)  # fmt: skip
    except (ConvergenceError, LammpsError) as exc:
        return exc.run.timings, str(exc)
    return run.timings, None


def __getattr__(name):
    if name == "WRITER":
        from workflows.scenes.triaxial.output import TriaxialWriter

        return TriaxialWriter
    if name == "DEFAULT_SCENE":
        from workflows.scenes.triaxial.scene import DEFAULT_SCENE

        return DEFAULT_SCENE
    raise AttributeError(name)
