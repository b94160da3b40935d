"""The biaxial scene file (``biaxial.toml`` beside this module): schema, checks, and
the mesh and problem it describes."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

from coupler.errors import InputError
from coupler.macro.gmsh import read_gmsh
from coupler.macro.mesh import MacroMesh, rectangle
from coupler.macro.newton import NewtonSettings
from coupler.macro.problem import MacroProblem
from coupler.micro import ENGINES, KINEMATICS
from coupler.rve import RVE, load_rve, resolve_rve
from workflows.scene_file import (
    INTEGER,
    NUMBER,
    STEPS,
    STRING,
    lengths,
    limit_load_tolerance,
    positive,
    read_scene_file,
)
from workflows.scenes.biaxial.problem import PLATEN, biaxial_problem
from workflows.settings import RunSettings
from workflows.state_steps import check_states

DEFAULT_SCENE = Path(__file__).with_name("biaxial.toml")
DEFAULTS = tomllib.loads(DEFAULT_SCENE.read_text())
DEFAULTS.pop("scene")
SCHEMA = {
    "specimen": {"width": NUMBER, "height": NUMBER},
    "mesh": {"nx": INTEGER, "ny": INTEGER, "file": STRING},
    "material": {"rve": STRING, "kn": NUMBER},
    "loading": {"strain": NUMBER, "steps": INTEGER},
    "solver": {
        "engine": ENGINES,
        "kinematics": KINEMATICS,
        "tolerance": NUMBER,
        "max_iterations": INTEGER,
        "max_cuts": INTEGER,
        "limit_load_tolerance": NUMBER,  # optional (not in the defaults): no search
    },
    "output": {"states": STEPS},
}
MAX_ELEMENTS = 100_000  # as the slope's: beyond it a typo, not a specimen


@dataclass(frozen=True)
class BiaxialScene:
    """A validated biaxial scene; ``data`` is the full dict (defaults filled in)."""

    source: str
    data: dict
    rve_path: Path
    newton: NewtonSettings

    kind = "biaxial"

    def __getitem__(self, key: str):
        section, name = key.split(".")
        return self.data[section][name]

    @property
    def settings(self) -> RunSettings:
        """What the generic run loop needs (workflows/settings.py)."""
        return RunSettings(
            kind=self.kind,
            rve_path=self.rve_path,
            kn=float(self["material.kn"]),
            engine=self["solver.engine"],
            kinematics=self["solver.kinematics"],
            newton=self.newton,
            limit_load_tolerance=limit_load_tolerance(self.data, self.source),
            data=self.data,
            source=self.source,
            states=tuple(self["output.states"]),
            progress_factor=PLATEN,
        )

    def run(self, *, out_dir=None, progress=print, **_):
        """Run the scene (workflows/scenes/biaxial/run.py); returns (run, analysis)."""
        from workflows.scenes.biaxial.run import run_biaxial

        return run_biaxial(self, out_dir=out_dir, progress=progress)

    def rve(self) -> RVE:
        return load_rve(self.rve_path, kn=float(self["material.kn"]))

    def mesh(self) -> MacroMesh:
        """The specimen: the gmsh file's mesh, else the structured rectangle."""
        if self["mesh.file"]:
            try:
                m = read_gmsh(self._relative(self["mesh.file"])).macro_mesh()
            except InputError as exc:
                raise InputError(f"{self.source}: mesh.file: {exc}") from None
            for name in ("bottom", "top"):
                if name not in m.node_sets:
                    raise InputError(f"{self.source}: mesh.file: no physical group {name!r}")
            return m
        return rectangle(self["specimen.width"], self["specimen.height"],
                         self["mesh.nx"], self["mesh.ny"])  # fmt: skip

    def _relative(self, name: str) -> Path:
        p = Path(name)
        if not p.is_absolute() and self.source.startswith("scene "):
            here = Path(self.source[len("scene ") :]).parent
            if (here / p).exists():
                return here / p
        return p

    def problem(self, mesh: MacroMesh) -> MacroProblem:
        return biaxial_problem(mesh, strain=self["loading.strain"], steps=self["loading.steps"])


def load_scene(path=None, overrides: dict | None = None) -> BiaxialScene:
    """Read and check a biaxial scene file (None: the defaults)."""
    path = DEFAULT_SCENE if path is None else path
    data = read_scene_file(path, SCHEMA, DEFAULTS, overrides)
    src = f"scene {path}"
    positive(data, src, "material.kn", "loading.steps", "solver.tolerance",
             "solver.max_iterations", "mesh.nx", "mesh.ny", "specimen.width",
             "specimen.height")  # fmt: skip
    if not 0.0 < data["loading"]["strain"] < 1.0:
        raise InputError(
            f"{src}: loading.strain: must be in (0, 1), got {data['loading']['strain']}"
        )
    if data["mesh"]["nx"] * data["mesh"]["ny"] > MAX_ELEMENTS:
        raise InputError(f"{src}: mesh: more than {MAX_ELEMENTS} elements")
    lengths(data, src, "specimen.width", "specimen.height")
    if data["solver"]["max_cuts"] < 0:
        raise InputError(f"{src}: solver.max_cuts: must be >= 0")
    limit_load_tolerance(data, src)
    try:
        rve_path = resolve_rve(data["material"]["rve"])
        rve = load_rve(rve_path, kn=data["material"]["kn"])
    except InputError as exc:
        raise InputError(f"{src}: material.rve: {exc}") from None
    if rve.dimension != 2:
        raise InputError(f"{src}: material.rve: a {rve.dimension}D RVE; the scene needs a 2D one")
    s = data["solver"]
    newton = NewtonSettings(tolerance=float(s["tolerance"]), max_iterations=s["max_iterations"],
                            max_cuts=s["max_cuts"])  # fmt: skip
    scene = BiaxialScene(src, data, rve_path, newton)
    problem = scene.problem(scene.mesh())  # a bad mesh file fails now, before any work
    check_states(data, src, problem.stages)
    return scene
