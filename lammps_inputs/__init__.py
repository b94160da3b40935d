"""LAMMPS input templates (``*.lmp``) rendered by the engine and the generator.

Placeholders are written ``{{name}}`` so that they never clash with LAMMPS's
own ``${var}`` variables; see :func:`coupler.lammps.runtime.render_template`.
"""
