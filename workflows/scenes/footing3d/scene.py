"""The 3D footing scene file (``footing3d.toml`` beside this module): schema, checks, and
the mesh and problem it describes."""

from __future__ import annotations

import tomllib
from pathlib import Path

from coupler.errors import InputError
from coupler.macro.mesh import MacroMesh
from coupler.macro.problem import MacroProblem
from workflows.run.scene_file import INTEGER, NUMBER, check_size, lengths, positive, read_scene_file
from workflows.run.state_steps import check_states
from workflows.scenes.base import OPEN_SECTIONS, SolverScene, solver_schema, solver_settings
from workflows.scenes.footing3d.problem import SETTLEMENT, footing_problem, quarter_block

DEFAULT_SCENE = Path(__file__).with_name("footing3d.toml")
DEFAULTS = tomllib.loads(DEFAULT_SCENE.read_text())
DEFAULTS.pop("scene")
COMMON = solver_schema()
SCHEMA = {
    "ground": {"width": NUMBER, "depth": NUMBER},
    "footing": {"width": NUMBER, "settlement": NUMBER},
    "mesh": {"columns": INTEGER, "rows": INTEGER},
    "material": COMMON["material"],
    "loading": {"steps": INTEGER},
    "solver": COMMON["solver"],
    "output": COMMON["output"],
    "contact": COMMON["contact"],
    "engine": COMMON["engine"],
}


class Footing3DScene(SolverScene):
    """A validated 3D footing scene; ``data`` is the full dict (defaults filled in).

    Its settings are :class:`~workflows.scenes.base.SolverScene`'s; it runs on the generic
    loop with checkpoints, ``--restart`` and MPI (workflows/scenes/footing3d/run.py).
    """

    kind = "footing3d"
    RUN = "workflows.scenes.footing3d.run:run_footing3d"

    @property
    def progress_factor(self) -> str:
        return SETTLEMENT

    def mesh(self) -> MacroMesh:
        """The quarter block with the node set "footing"."""
        return quarter_block(self["ground.width"], self["ground.depth"], self["footing.width"],
                             self["mesh.columns"], self["mesh.rows"])  # fmt: skip

    def problem(self, mesh: MacroMesh) -> MacroProblem:
        return footing_problem(mesh, settlement=self["footing.settlement"],
                               steps=self["loading.steps"])  # fmt: skip


def load_scene(path=None, overrides: dict | None = None) -> Footing3DScene:
    """Read and check a 3D footing scene file (None: the defaults)."""
    path = DEFAULT_SCENE if path is None else path
    data = read_scene_file(path, SCHEMA, DEFAULTS, overrides, OPEN_SECTIONS)
    src = f"scene {path}"
    positive(data, src, "material.kn", "loading.steps", "solver.tolerance",
             "solver.max_iterations", "mesh.columns", "mesh.rows", "ground.width",
             "ground.depth", "footing.width", "footing.settlement")  # fmt: skip
    m = data["mesh"]
    check_size(src, m["columns"] ** 2 * m["rows"], data["loading"]["steps"], "loading.steps")
    lengths(data, src, "ground.width", "ground.depth", "footing.width", "footing.settlement")
    rve_path, newton = solver_settings(data, src, dimension=3)
    scene = Footing3DScene(src, data, rve_path, newton)
    try:
        problem = scene.problem(scene.mesh())
    except InputError as exc:
        raise InputError(f"{src}: {exc}") from None
    check_states(data, src, problem.stages)
    return scene
