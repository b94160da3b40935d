"""The triaxial scene file (``triaxial.toml`` beside this module): schema, checks, and
the mesh and problem it describes."""

from __future__ import annotations

import tomllib
from pathlib import Path

from coupler.errors import InputError
from coupler.macro.mesh import MacroMesh, box
from coupler.macro.problem import MacroProblem
from workflows.run.scene_file import (
    INTEGER,
    NUMBER,
    check_size,
    lengths,
    positive,
    read_scene_file,
)
from workflows.run.state_steps import check_states
from workflows.scenes.base import OPEN_SECTIONS, SolverScene, solver_schema, solver_settings
from workflows.scenes.triaxial.problem import PLATEN, triaxial_problem

DEFAULT_SCENE = Path(__file__).with_name("triaxial.toml")
DEFAULTS = tomllib.loads(DEFAULT_SCENE.read_text())
DEFAULTS.pop("scene")
COMMON = solver_schema()
SCHEMA = {
    "specimen": {"width": NUMBER, "depth": NUMBER, "height": NUMBER},
    "mesh": {"nx": INTEGER, "ny": INTEGER, "nz": INTEGER},
    "material": COMMON["material"],
    "loading": {"strain": NUMBER, "steps": INTEGER, "platen": ("prescribed", "rigid")},
    "solver": COMMON["solver"],
    "output": COMMON["output"],
    "contact": COMMON["contact"],
    "engine": COMMON["engine"],
}


class TriaxialScene(SolverScene):
    """A validated triaxial scene; ``data`` is the full dict (defaults filled in).

    Its settings are :class:`~workflows.scenes.base.SolverScene`'s; it runs on the generic
    loop with checkpoints, ``--restart`` and MPI (workflows/scenes/triaxial/run.py).
    """

    kind = "triaxial"
    RUN = "workflows.scenes.triaxial.run:run_triaxial"

    @property
    def progress_factor(self) -> str:
        return PLATEN

    def mesh(self) -> MacroMesh:
        """The specimen: a structured box of hexahedra."""
        size = (self["specimen.width"], self["specimen.depth"], self["specimen.height"])
        return box(size, (self["mesh.nx"], self["mesh.ny"], self["mesh.nz"]))

    def problem(self, mesh: MacroMesh) -> MacroProblem:
        return triaxial_problem(mesh, strain=self["loading.strain"], steps=self["loading.steps"],
                                rigid=self["loading.platen"] == "rigid")  # fmt: skip


def load_scene(path=None, overrides: dict | None = None) -> TriaxialScene:
    """Read and check a triaxial scene file (None: the defaults)."""
    path = DEFAULT_SCENE if path is None else path
    data = read_scene_file(path, SCHEMA, DEFAULTS, overrides, OPEN_SECTIONS)
    src = f"scene {path}"
    positive(data, src, "material.kn", "loading.steps", "solver.tolerance",
             "solver.max_iterations", "mesh.nx", "mesh.ny", "mesh.nz", "specimen.width",
             "specimen.depth", "specimen.height")  # fmt: skip
    if not 0.0 < data["loading"]["strain"] < 1.0:
        raise InputError(
            f"{src}: loading.strain: must be in (0, 1), got {data['loading']['strain']}"
        )
    m = data["mesh"]
    check_size(src, m["nx"] * m["ny"] * m["nz"], data["loading"]["steps"], "loading.steps")
    lengths(data, src, "specimen.width", "specimen.depth", "specimen.height")
    rve_path, newton = solver_settings(data, src, dimension=3)
    scene = TriaxialScene(src, data, rve_path, newton)
    problem = scene.problem(scene.mesh())
    check_states(data, src, problem.stages)
    return scene
