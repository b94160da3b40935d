"""The biaxial scene: a plane-strain specimen under confining pressure, compressed by a
platen (docs/scenes.md).

Modules: ``problem`` (the MacroProblem), ``scene`` (schema and ``biaxial.toml``),
``run`` (the generic loop, then the specimen's averages and the material point),
``output`` (curves.csv, biaxial.png, the report's patch-test section), ``figures``.
"""

from __future__ import annotations

from workflows.scenes.base import plain_cli_run


def load_scene(path=None, overrides=None):
    """The biaxial scene of ``path`` (default: the shipped ``biaxial.toml``)."""
    from workflows.scenes.biaxial.scene import load_scene as load

    return load(path, overrides)


cli_run = plain_cli_run("biaxial")
"""``twoscale run biaxial`` (no checkpoint, no MPI: one-line refusals)."""


def __getattr__(name):
    if name == "WRITER":
        from workflows.scenes.biaxial.output import BiaxialWriter

        return BiaxialWriter
    if name == "DEFAULT_SCENE":
        from workflows.scenes.biaxial.scene import DEFAULT_SCENE

        return DEFAULT_SCENE
    raise AttributeError(name)
