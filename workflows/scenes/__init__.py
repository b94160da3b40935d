"""Scene types: one package per scene (issue 11 item 2).

A scene package holds its geometry and mesh, its file schema and defaults, its
own figures and tables; the macro problem it states (``coupler.macro.problem``)
is solved by a run loop that knows no scene.  :data:`SCENES` names the shipped
types, each a :class:`SceneType`: where its file reader, its default file and
its command-line run are.  ``twoscale run SCENE`` takes a shipped type's name
or a TOML file whose ``scene = "..."`` key names the type
(:func:`workflows.scenes.registry.resolve`).

The slope runs on the generic loop and writers (``workflows/run/runner.py``,
``workflows/output/writer.py``); its package also exposes ``WRITER`` (its
:class:`workflows.output.writer.SceneWriter`) and ``RUN_CLASS`` (its
:class:`~workflows.run.data.Run` subclass), which ``results.h5`` readers look up
by the run's kind (``registry.scene_writer``, ``registry.run_class``).
The registry is :mod:`workflows.scenes.registry`; what the scene types share,
:mod:`workflows.scenes.base`.
"""
