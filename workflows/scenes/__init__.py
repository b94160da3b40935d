"""Scene types: one package per scene (issue 11 item 2).

A scene package holds its geometry and mesh, its file schema and defaults, its
own figures and tables; the macro problem it states (``coupler.macro.problem``)
is solved by a run loop that knows no scene.  :data:`SCENES` names the shipped
types, each a :class:`SceneType`: where its file reader, its default file and
its command-line run are.  ``twoscale run SCENE`` takes a shipped type's name
or a TOML file whose ``scene = "..."`` key names the type
(:func:`resolve`).

The slope runs on the generic loop and writers (``workflows/runner.py``,
``workflows/output.py``); its package also exposes ``WRITER`` (its
:class:`workflows.output.SceneWriter`) and ``RUN_CLASS`` (its
:class:`~workflows.run_data.Run` subclass), which ``results.h5`` readers look up
by the run's kind (:func:`scene_writer`, :func:`run_class`).
"""

from __future__ import annotations

import importlib
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

from coupler.errors import InputError


@dataclass(frozen=True)
class SceneType:
    """Where a scene type's pieces are (``"module:name"`` strings, imported when used).

    Attributes
    ----------
    name : str
        The type's name (``scene = "..."`` in a file; ``twoscale run NAME``).
    package : str
        Its package.
    load : str
        ``load_scene(path, overrides) -> scene``; path None: the shipped file.
    default_file : str
        The module attribute holding the shipped file's path.
    cli_run : str
        ``cli_run(scene, *, out_dir, progress, restart, comm) -> (timings, failure)``:
        the command's run (``failure`` None or a one-line reason: exit 1).
    help : str
        One line for ``twoscale run --help``.
    kinematics_key : str
        The scene key holding the RVE kinematics ("affine" or "relaxed"), which
        ``twoscale run --kinematics`` sets: ``solver.kinematics`` in every shipped
        scene type (the slope also reads its old name, ``engine.kinematics``).
    limit_load_key : str or None
        The scene key holding the tolerance of the limit-load search by bisection,
        which ``twoscale run --limit-load`` sets (None: the scene has none).
    """

    name: str
    package: str
    load: str
    default_file: str
    cli_run: str
    help: str = ""
    kinematics_key: str = "solver.kinematics"
    limit_load_key: str | None = None


def _attr(target: str):
    module, name = target.split(":")
    return getattr(importlib.import_module(module), name)


SCENES = {
    "slope": SceneType(
        "slope",
        "workflows.scenes.slope",
        "workflows.scenes.slope.scene:load_scene",
        "workflows.scenes.slope.scene:DEFAULT_SCENE",
        "workflows.scenes.slope:cli_run",
        "the paper's slope with an eccentric strip footing (twoscale slope's scene)",
        limit_load_key="solver.limit_load_tolerance",
    ),
    "biaxial": SceneType(
        "biaxial",
        "workflows.scenes.biaxial",
        "workflows.scenes.biaxial.scene:load_scene",
        "workflows.scenes.biaxial.scene:DEFAULT_SCENE",
        "workflows.scenes.biaxial:cli_run",
        "a plane-strain specimen compressed by a platen under confining pressure",
        limit_load_key="solver.limit_load_tolerance",
    ),
    "footing": SceneType(
        "footing",
        "workflows.scenes.footing",
        "workflows.scenes.footing.scene:load_scene",
        "workflows.scenes.footing.scene:DEFAULT_SCENE",
        "workflows.scenes.footing:cli_run",
        "a rigid strip footing on level ground, settlement- or force-controlled",
        limit_load_key="solver.limit_load_tolerance",
    ),
}
"""Shipped scene types by name."""


def register(scene_type: SceneType) -> None:
    """Add (or replace) a scene type."""
    SCENES[scene_type.name] = scene_type


def scene_type(name: str, where: str = "scene") -> SceneType:
    """The type called ``name``; a one-line InputError naming the known ones otherwise."""
    if name not in SCENES:
        raise InputError(f"{where}: unknown scene type {name!r} (known: {', '.join(SCENES)})")
    return SCENES[name]


def resolve(spec: str) -> tuple[SceneType, Path | None]:
    """``twoscale run SPEC``: a shipped type's name (its own file), or a TOML file whose
    ``scene = "..."`` key names the type.  Returns the type and the file (None: the
    shipped one)."""
    path = Path(spec)
    if spec in SCENES and not path.is_file():
        return SCENES[spec], None
    if not path.is_file():
        raise InputError(f"scene {spec}: neither a shipped scene ({', '.join(SCENES)}) nor a file")
    try:
        kind = tomllib.loads(path.read_text(encoding="utf-8-sig")).get("scene")
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"scene {spec}: not a readable TOML file ({exc})") from None
    if not isinstance(kind, str):
        raise InputError(
            f'scene {spec}: no scene = "..." key naming its type (one of {", ".join(SCENES)})'
        )
    return scene_type(kind, f"scene {spec}"), path


def load(scene_type_: SceneType, path, overrides=None):
    """The scene of ``path`` (None: the shipped file) read by its type's reader."""
    return _attr(scene_type_.load)(path, overrides)


def default_file(scene_type_: SceneType) -> Path:
    return Path(_attr(scene_type_.default_file))


def cli_run(scene_type_: SceneType):
    return _attr(scene_type_.cli_run)


def scene_package(kind: str):
    """The package of scene type ``kind`` (None if there is none)."""
    st = SCENES.get(kind)
    return None if st is None else importlib.import_module(st.package)


def scene_writer(kind: str):
    """The writer of scene type ``kind`` on the generic writers, or None (generic)."""
    pkg = scene_package(kind)
    return None if pkg is None or not hasattr(pkg, "WRITER") else pkg.WRITER()


def run_class(kind: str):
    """The :class:`~workflows.run_data.Run` class of scene type ``kind``."""
    from workflows.run_data import Run

    pkg = scene_package(kind)
    return getattr(pkg, "RUN_CLASS", Run) if pkg is not None else Run


@dataclass(frozen=True)
class SolverScene:
    """A validated scene of a type on the generic loop without checkpoints or MPI (the
    biaxial and footing scenes); ``data`` is the full dict (defaults filled in).

    A subclass names its ``kind``, its run (``RUN``, ``"module:name"`` of
    ``run(scene, out_dir=, progress=)``) and the factor its progress lines report
    (``progress_factor``), and adds its mesh and problem.
    """

    source: str
    data: dict
    rve_path: Path
    newton: object  # coupler.macro.newton.NewtonSettings

    kind: ClassVar[str] = ""
    RUN: ClassVar[str] = ""

    def __getitem__(self, key: str):
        """``scene["solver.engine"]``: a value by its dotted key."""
        section, name = key.split(".")
        return self.data[section][name]

    @property
    def progress_factor(self) -> str | None:
        """The load factor of the progress lines (None: the last stage's first)."""
        return None

    @property
    def settings(self):
        """What the generic run loop needs (:class:`workflows.settings.RunSettings`)."""
        from workflows.scene_file import limit_load_tolerance
        from workflows.settings import RunSettings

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
            progress_factor=self.progress_factor,
        )

    def run(self, *, out_dir=None, progress=print, **_):
        """Run the scene (its ``RUN``); returns what that returns: (run, the scene's result)."""
        return _attr(self.RUN)(self, out_dir=out_dir, progress=progress)

    def rve(self):
        from coupler.rve import load_rve

        return load_rve(self.rve_path, kn=float(self["material.kn"]))

    def gmsh_mesh(self, needed):
        """The mesh of the scene's ``mesh.file`` (coupler/macro/gmsh.py), with the physical
        groups ``needed`` (node sets) checked: any problem is one line naming the key."""
        from coupler.macro.gmsh import read_gmsh

        try:
            m = read_gmsh(self.file_path(self["mesh.file"])).macro_mesh()
        except InputError as exc:
            raise InputError(f"{self.source}: mesh.file: {exc}") from None
        missing = [n for n in needed if n not in m.node_sets]
        if missing:
            raise InputError(f"{self.source}: mesh.file: no physical group {missing[0]!r}")
        return m

    def file_path(self, name: str) -> Path:
        """A file the scene names (``mesh.file``): a relative one beside the scene file
        where it is there, else as given (relative to the working folder)."""
        p = Path(name)
        if not p.is_absolute() and self.source.startswith("scene "):
            here = Path(self.source[len("scene ") :]).parent
            if (here / p).exists():
                return here / p
        return p


def solver_schema() -> dict:
    """The schema tables every :class:`SolverScene` file shares (``material``, ``solver``,
    ``output``; workflows/scene_file.py), for its type's ``SCHEMA``."""
    from coupler.micro import ENGINES, KINEMATICS
    from workflows.scene_file import INTEGER, NUMBER, STEPS, STRING

    return {
        "material": {"rve": STRING, "kn": NUMBER},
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


def solver_settings(data: dict, src: str):
    """The checks every :class:`SolverScene` file shares (``solver.max_cuts``,
    ``solver.limit_load_tolerance``, a 2D RVE read with the scene's kn) and its Newton
    settings: returns ``(rve_path, NewtonSettings)``; one-line InputErrors."""
    from coupler.macro.newton import NewtonSettings
    from coupler.rve import load_rve, resolve_rve
    from coupler.rve_model import check_kn
    from workflows.scene_file import limit_load_tolerance

    if data["solver"]["max_cuts"] < 0:
        raise InputError(f"{src}: solver.max_cuts: must be >= 0")
    limit_load_tolerance(data, src)
    check_kn(data["material"]["kn"], source=f"{src}: material.kn")
    try:
        rve_path = resolve_rve(data["material"]["rve"])
        rve = load_rve(rve_path, kn=data["material"]["kn"])
    except InputError as exc:
        raise InputError(f"{src}: material.rve: {exc}") from None
    if rve.dimension != 2:
        raise InputError(f"{src}: material.rve: a {rve.dimension}D RVE; the scene needs a 2D one")
    s = data["solver"]
    newton = NewtonSettings(
        tolerance=float(s["tolerance"]), max_iterations=s["max_iterations"], max_cuts=s["max_cuts"]
    )
    return rve_path, newton


def plain_cli_run(kind: str):
    """The ``cli_run`` of a scene type without checkpoints or MPI (:class:`SceneType`):
    ``cli_run(scene, *, out_dir, progress, restart, comm) -> (timings, failure)``, runs
    ``scene.run`` and writes ``out_dir``; ``failure`` is None or one line (exit 1, the
    converged steps are written); ``restart`` or ``comm`` is a one-line InputError."""

    def cli_run(scene, *, out_dir=None, progress=print, restart=None, comm=None):
        from coupler.errors import ConvergenceError

        if restart is not None:
            raise InputError(f"--restart: the {kind} scene keeps no checkpoint")
        if comm is not None:
            raise InputError(f"the {kind} scene does not run under MPI; run it without mpiexec")
        try:
            run, _ = scene.run(out_dir=out_dir, progress=progress)
        except ConvergenceError as exc:
            return dict(exc.run.timings), str(exc)
        return dict(run.timings), None

    cli_run.__doc__ = f"``twoscale run {kind}``: :func:`workflows.scenes.plain_cli_run`'s."
    return cli_run
