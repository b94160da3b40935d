"""Micro engines: the RVE's homogenised response to a macroscopic F.

Use :func:`make_engine` to get one; every engine implements
:class:`~coupler.micro.engine.MicroEngine`.
"""

from __future__ import annotations

from coupler.errors import InputError
from coupler.micro.engine import ContactSet, MicroEngine, MicroResponse
from coupler.rve import RVE

ENGINES = ("native", "lammps")


def make_engine(name: str, rve: RVE, **options) -> MicroEngine:
    """Create the engine called ``name`` ("native" or "lammps") for ``rve``.

    LAMMPS is imported only when the LAMMPS engine is asked for.
    """
    if name == "native":
        from coupler.micro.native import NativeEngine

        return NativeEngine(rve, **options)
    if name == "lammps":
        from coupler.micro.lammps import LammpsEngine

        return LammpsEngine(rve, **options)
    raise InputError(f"unknown engine {name!r}; choose one of {', '.join(ENGINES)}")


__all__ = ["ENGINES", "ContactSet", "MicroEngine", "MicroResponse", "make_engine"]
