"""The footing scene: a rigid strip footing on level ground, settlement- or
force-controlled (docs/scenes.md).

Modules: ``mesh`` (the graded ground), ``problem`` (the MacroProblem), ``scene``
(schema and ``footing.toml``), ``run`` (the generic loop, the force-controlled
check), ``output`` (load_settlement.csv/.png, deformed.png, the report's section),
``figures``.
"""

from __future__ import annotations

from workflows.scenes.base import plain_cli_run


def load_scene(path=None, overrides=None):
    """The footing scene of ``path`` (default: the shipped ``footing.toml``)."""
    from workflows.scenes.footing.scene import load_scene as load

    return load(path, overrides)


cli_run = plain_cli_run("footing")
"""``twoscale run footing`` (no checkpoint, no MPI: one-line refusals)."""


def __getattr__(name):
    if name == "WRITER":
        from workflows.scenes.footing.output import FootingWriter

        return FootingWriter
    if name == "DEFAULT_SCENE":
        from workflows.scenes.footing.scene import DEFAULT_SCENE

        return DEFAULT_SCENE
    raise AttributeError(name)
