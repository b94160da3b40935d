"""The slope stability benchmark of the paper (§5, Figs. 6-7, Table 2; docs/slope.md).

Modules: ``mesh`` (geometry and the structured Q1 mesh), ``scene`` (the TOML
schema and defaults, ``slope.toml``), ``problem`` (the slope as a generic
MacroProblem), ``run`` (``run_slope``), ``data`` (SlopeRun), ``points``
(footing numbers, the four Gauss points of interest), ``figures``, ``tables``
(Table 2), ``report`` and ``output`` (the slope's writer).
"""

from __future__ import annotations


def load_scene(path=None, overrides=None):
    """The slope scene of ``path`` (default: the shipped ``slope.toml``)."""
    from workflows.scenes.slope.scene import load_scene as load

    return load(path, overrides)


def run(scene, **kwargs):
    """``run_slope(scene, **kwargs)`` (workflows/scenes/slope/run.py)."""
    from workflows.scenes.slope.run import run_slope

    return run_slope(scene, **kwargs)


def cli_run(scene, *, out_dir=None, progress=print, restart=None, comm=None, stop=None):
    """``twoscale run slope`` (the same run as ``twoscale slope``): timings and the
    failure (None, or why the run failed: exit 1); ``stop`` (a wall limit, SIGTERM:
    workflows/run/stop.py) ends it on purpose with a RunStopped (exit 3)."""
    from coupler.errors import ConvergenceError, LammpsError
    from workflows.scenes.slope.run import run_slope

    try:
        run_ = run_slope(
            scene, out_dir=out_dir, progress=progress, restart=restart, comm=comm, stop=stop
        )
    except (ConvergenceError, LammpsError) as exc:
        return exc.run.timings, str(exc)
    return run_.timings, None


def __getattr__(name):  # the writer and the record class, imported when asked for
    if name == "WRITER":
        from workflows.scenes.slope.output import SlopeWriter

        return SlopeWriter
    if name == "RUN_CLASS":
        from workflows.scenes.slope.data import SlopeRun

        return SlopeRun
    if name == "DEFAULT_SCENE":
        from workflows.scenes.slope.scene import DEFAULT_SCENE

        return DEFAULT_SCENE
    raise AttributeError(name)
