"""The scene registry: every scene type by name and where its pieces are (issue 11, 22).

Targets are ``"module:name"`` strings, imported when used, so that the generic writers
(``workflows/output``) can find a run's scene writer and ``Run`` class by its kind without
importing any scene package at load time.  The scene packages themselves are built on
:mod:`workflows.scenes.base`.
"""

from __future__ import annotations

import importlib
import tomllib
from dataclasses import dataclass
from pathlib import Path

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
    checkpoints : bool
        Whether the type's run writes checkpoints (``twoscale run --restart``).
    """

    name: str
    package: str
    load: str
    default_file: str
    cli_run: str
    help: str = ""
    kinematics_key: str = "solver.kinematics"
    limit_load_key: str | None = None
    checkpoints: bool = False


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
        checkpoints=True,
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
    "triaxial": SceneType(
        "triaxial",
        "workflows.scenes.triaxial",
        "workflows.scenes.triaxial.scene:load_scene",
        "workflows.scenes.triaxial.scene:DEFAULT_SCENE",
        "workflows.scenes.triaxial:cli_run",
        "3D: a cuboid specimen of hexahedra under cell pressure, compressed by a platen",
        limit_load_key="solver.limit_load_tolerance",
        checkpoints=True,
    ),
    "footing3d": SceneType(
        "footing3d",
        "workflows.scenes.footing3d",
        "workflows.scenes.footing3d.scene:load_scene",
        "workflows.scenes.footing3d.scene:DEFAULT_SCENE",
        "workflows.scenes.footing3d:cli_run",
        "3D: a smooth rigid square footing on a block (a quarter), settlement-controlled",
        limit_load_key="solver.limit_load_tolerance",
        checkpoints=True,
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
    """The :class:`~workflows.run.data.Run` class of scene type ``kind``."""
    from workflows.run.data import Run

    pkg = scene_package(kind)
    return getattr(pkg, "RUN_CLASS", Run) if pkg is not None else Run
