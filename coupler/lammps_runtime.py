"""Creating LAMMPS instances and rendering the input templates of ``lammps_inputs/``.

The only module besides the LAMMPS engine and the generator that imports
LAMMPS; the macro solver never does.
"""

from __future__ import annotations

import re
from importlib import resources

from coupler.errors import InputError, LammpsError

_PLACEHOLDER = re.compile(r"\{\{\s*([A-Za-z_][A-Za-z0-9_]*)\s*\}\}")


def open_lammps(comm=None, *, screen: bool = False, log: str | None = None):
    """A private LAMMPS instance on ``comm`` (default ``MPI.COMM_SELF``).

    ``mpi4py.MPI`` is imported first: it loads the ``libmpi.so.12`` that the
    LAMMPS wheel links against (LAMMPS-NOTES "Install and import").
    """
    import lammps
    from mpi4py import MPI

    args = ["-nocite"]
    args += [] if screen else ["-screen", "none"]
    args += ["-log", log if log else "none"]
    try:
        return lammps.lammps(cmdargs=args, comm=MPI.COMM_SELF if comm is None else comm)
    except Exception as exc:  # the wheel raises bare Exceptions
        raise LammpsError(f"could not start LAMMPS: {exc}") from exc


def render_template(name: str, **params) -> str:
    """Text of ``lammps_inputs/<name>.lmp`` with every ``{{key}}`` replaced.

    Floats are written with ``repr`` (round-trip exact).  A missing or unused
    parameter is an error, so templates and callers cannot drift apart.
    """
    text = resources.files("lammps_inputs").joinpath(f"{name}.lmp").read_text()
    needed = set(_PLACEHOLDER.findall(text))
    missing = needed - params.keys()
    unused = params.keys() - needed
    if missing or unused:
        raise InputError(f"template {name}.lmp: missing {sorted(missing)}, unused {sorted(unused)}")

    def sub(m):
        v = params[m.group(1)]
        return repr(float(v)) if isinstance(v, float) else str(v)

    return _PLACEHOLDER.sub(sub, text)


def run_commands(lmp, text: str) -> None:
    """Run LAMMPS input text line by line; a failure names the failing command."""
    for line in text.splitlines():
        cmd = line.split("#", 1)[0].strip()
        if not cmd:
            continue
        try:
            lmp.command(cmd)
        except Exception as exc:
            raise LammpsError(f"LAMMPS command failed: {cmd!r}: {exc}") from exc
