"""The biaxial and footing scenes share one scene class and one command-line run
(workflows.scenes.base.SolverScene, plain_cli_run): settings, refusals, the run's factor."""

import pytest

from coupler.errors import InputError
from workflows.scenes import biaxial, footing
from workflows.scenes import registry as scenes
from workflows.scenes.base import SolverScene


@pytest.mark.parametrize("kind, pkg", [("biaxial", biaxial), ("footing", footing)])
def test_the_plain_command_line_run_refuses_a_restart_and_mpi_naming_its_scene(kind, pkg):
    scene = pkg.load_scene()
    assert isinstance(scene, SolverScene) and scene.kind == kind
    assert scenes.cli_run(scenes.SCENES[kind]) is pkg.cli_run
    with pytest.raises(InputError, match=f"--restart: the {kind} scene keeps no checkpoint"):
        pkg.cli_run(scene, restart=object())
    with pytest.raises(InputError, match=f"the {kind} scene does not run under MPI"):
        pkg.cli_run(scene, comm=object())


def test_each_scene_reports_its_own_factor_through_the_shared_settings():
    assert biaxial.load_scene().settings.progress_factor == "platen"
    by_control = {
        c: footing.load_scene(None, {"footing.control": c}).settings.progress_factor
        for c in ("displacement", "force")
    }
    assert by_control == {"displacement": "settlement", "force": "load"}
    s = footing.load_scene(None, {"solver.kinematics": "relaxed", "output.states": ["last"]})
    assert (s.settings.kinematics, s.settings.states, s.settings.kind) == (
        "relaxed",
        ("last",),
        "footing",
    )
