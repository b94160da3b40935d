"""Run the biaxial scene on the generic loop (workflows/run/runner.py), analyse it
(workflows/scenes/biaxial/analysis.py: the specimen's averages and the material
point) and write the outputs.
"""

from __future__ import annotations

from pathlib import Path

from coupler.errors import ConvergenceError
from workflows.output.writer import check_out_folder
from workflows.run.runner import SceneHooks, run_problem, settings_rve, write_outputs
from workflows.scenes.biaxial.analysis import analyse, engine_factory
from workflows.scenes.biaxial.output import BiaxialWriter


def run_biaxial(scene, *, out_dir=None, progress=print):
    """Run the specimen, analyse it, write the outputs into ``out_dir`` when given.

    Returns ``(run, analysis)``.  A step that does not converge ends the run: the
    converged steps are analysed and written, then the ConvergenceError propagates
    (with ``run`` and ``analysis`` attributes).
    """
    if out_dir is not None:
        check_out_folder(out_dir)
    settings = scene.settings
    problem = scene.problem(scene.mesh())
    failure = None
    try:
        run = run_problem(problem, settings, hooks=SceneHooks(), progress=progress)
    except ConvergenceError as exc:
        failure, run = exc, exc.run
    analysis = analyse(run, engine_factory(settings)) if run.steps else None
    if out_dir is not None and analysis is not None:
        writer = BiaxialWriter(analysis)
        write_outputs(run, Path(out_dir), settings_rve(settings), progress, settings, writer)
    if failure is not None:
        failure.analysis = analysis
        raise failure
    return run, analysis
