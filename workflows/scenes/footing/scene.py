"""The footing scene file (``footing.toml`` beside this module): schema, checks, and
the mesh and problems it describes."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

from coupler.errors import InputError
from coupler.macro.gmsh import read_gmsh
from coupler.macro.mesh import MacroMesh
from coupler.macro.newton import NewtonSettings
from coupler.macro.problem import MacroProblem
from coupler.micro import ENGINES, KINEMATICS
from coupler.rve import RVE, load_rve, resolve_rve
from workflows.scene_file import (
    BOOLEAN,
    INTEGER,
    NUMBER,
    STEPS,
    STRING,
    lengths,
    limit_load_tolerance,
    positive,
    read_scene_file,
)
from workflows.scenes.footing.mesh import ground_mesh
from workflows.scenes.footing.problem import CONTROLS, LOAD, SETTLEMENT, footing_problem
from workflows.settings import RunSettings
from workflows.state_steps import check_states

DEFAULT_SCENE = Path(__file__).with_name("footing.toml")
DEFAULTS = tomllib.loads(DEFAULT_SCENE.read_text())
DEFAULTS.pop("scene")
SCHEMA = {
    "ground": {"width": NUMBER, "depth": NUMBER},
    "footing": {
        "width": NUMBER,
        "control": CONTROLS,
        "settlement": NUMBER,
        "force": NUMBER,
        "check": BOOLEAN,
    },
    "mesh": {
        "footing_columns": INTEGER,
        "side_columns": INTEGER,
        "rows": INTEGER,
        "grading": NUMBER,
        "file": STRING,
    },
    "material": {"rve": STRING, "kn": NUMBER},
    "loading": {"steps": INTEGER},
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
MAX_ELEMENTS = 100_000
NEEDED_SETS = ("bottom", "left", "right", "footing")


@dataclass(frozen=True)
class FootingScene:
    """A validated footing scene; ``data`` is the full dict (defaults filled in)."""

    source: str
    data: dict
    rve_path: Path
    newton: NewtonSettings

    kind = "footing"

    def __getitem__(self, key: str):
        section, name = key.split(".")
        return self.data[section][name]

    @property
    def settings(self) -> RunSettings:
        """What the generic run loop needs (workflows/settings.py)."""
        factor = SETTLEMENT if self["footing.control"] == "displacement" else LOAD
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
            progress_factor=factor,
        )

    def run(self, *, out_dir=None, progress=print, **_):
        """Run the scene (workflows/scenes/footing/run.py); returns (run, curve)."""
        from workflows.scenes.footing.run import run_footing

        return run_footing(self, out_dir=out_dir, progress=progress)

    def rve(self) -> RVE:
        return load_rve(self.rve_path, kn=float(self["material.kn"]))

    def mesh(self) -> MacroMesh:
        """The ground: the gmsh file's mesh, else the graded structured one."""
        if self["mesh.file"]:
            path = Path(self["mesh.file"])
            here = Path(self.source[len("scene ") :]).parent
            if not path.is_absolute() and (here / path).exists():
                path = here / path
            try:
                m = read_gmsh(path).macro_mesh()
            except InputError as exc:
                raise InputError(f"{self.source}: mesh.file: {exc}") from None
            missing = [n for n in NEEDED_SETS if n not in m.node_sets]
            if missing:
                raise InputError(f"{self.source}: mesh.file: no physical group {missing[0]!r}")
            return m
        return ground_mesh(
            self["ground.width"],
            self["ground.depth"],
            self["footing.width"],
            footing_columns=self["mesh.footing_columns"],
            side_columns=self["mesh.side_columns"],
            rows=self["mesh.rows"],
            grading=self["mesh.grading"],
        )

    def with_force(self, force: float) -> FootingScene:
        """The same scene with footing.force = ``force`` [N/m]."""
        data = {k: dict(v) for k, v in self.data.items()}
        data["footing"]["force"] = float(force)
        return FootingScene(self.source, data, self.rve_path, self.newton)

    def problem(self, mesh: MacroMesh, control: str | None = None, stages=None) -> MacroProblem:
        """The scene's problem (``control`` overrides footing.control)."""
        return footing_problem(
            mesh,
            control=control or self["footing.control"],
            steps=self["loading.steps"],
            settlement=self["footing.settlement"],
            force=self["footing.force"],
            stages=stages,
        )


def load_scene(path=None, overrides: dict | None = None) -> FootingScene:
    """Read and check a footing scene file (None: the defaults)."""
    path = DEFAULT_SCENE if path is None else path
    data = read_scene_file(path, SCHEMA, DEFAULTS, overrides)
    src = f"scene {path}"
    positive(data, src, "ground.width", "ground.depth", "footing.width", "footing.settlement",
             "footing.force", "mesh.footing_columns", "mesh.side_columns", "mesh.rows",
             "material.kn", "loading.steps", "solver.tolerance",
             "solver.max_iterations")  # fmt: skip
    m = data["mesh"]
    if not m["grading"] >= 1.0:
        raise InputError(f"{src}: mesh.grading: must be >= 1, got {m['grading']}")
    if not data["footing"]["width"] < data["ground"]["width"]:
        raise InputError(f"{src}: footing.width: must be less than ground.width")
    if (m["footing_columns"] + 2 * m["side_columns"]) * m["rows"] > MAX_ELEMENTS:
        raise InputError(f"{src}: mesh: more than {MAX_ELEMENTS} elements")
    lengths(data, src, "ground.width", "ground.depth", "footing.width", "footing.settlement")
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
    scene = FootingScene(src, data, rve_path, newton)
    problem = scene.problem(scene.mesh())  # a bad mesh file fails now, before any work
    check_states(data, src, problem.stages)
    return scene
