"""Creating LAMMPS instances and rendering the input templates of ``lammps_inputs/``.

The only module besides the LAMMPS engine and the generator that imports
LAMMPS; the macro solver never does.
"""

from __future__ import annotations

import ctypes
import functools
import os
import re
import shutil
import tempfile
from contextlib import contextmanager
from importlib import resources
from pathlib import Path

from coupler.errors import InputError, LammpsError

_PLACEHOLDER = re.compile(r"\{\{\s*([A-Za-z_][A-Za-z0-9_]*)\s*\}\}")


def open_lammps(comm=None, *, screen: bool = False, log: str | None = None):
    """A private LAMMPS instance on ``comm`` (default ``MPI.COMM_SELF``).

    ``mpi4py.MPI`` is imported first: it loads the ``libmpi.so.12`` that the
    LAMMPS wheel links against; ``import lammps`` alone fails with
    ``OSError: libmpi.so.12`` (docs/lammps_engine.md, "Install and import").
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


def lammps_can_take(path: str | os.PathLike) -> bool:
    """Whether LAMMPS can take ``path`` as a quoted command argument: printable ASCII, no
    double quote.  LAMMPS's input parser replaces UTF-8 characters (utils::utf8_subst):
    ``uni_ü/ü.data`` reached the file system as ``uni_\\xbc/\\xbc.data``."""
    return all(" " <= ch <= "~" for ch in os.fspath(path)) and '"' not in os.fspath(path)


@contextmanager
def lammps_folder(prefix: str = "twoscale-"):
    """A fresh temporary folder whose path LAMMPS can take (:func:`lammps_can_take`),
    removed with everything in it afterwards: the system's temporary folder, else /tmp,
    /var/tmp or the current folder where that one's path is not plain ASCII."""
    folder = None
    for base in (None, "/tmp", "/var/tmp", "."):
        try:
            candidate = Path(tempfile.mkdtemp(prefix=prefix, dir=base)).resolve()
        except OSError:
            continue
        if lammps_can_take(candidate):
            folder = candidate
            break
        candidate.rmdir()
    if folder is None:
        raise InputError(
            "no temporary folder whose path LAMMPS can take (printable ASCII): set TMPDIR to one"
        )
    try:
        yield folder
    finally:
        shutil.rmtree(folder, ignore_errors=True)


@contextmanager
def lammps_readable(path: str | os.PathLike):
    """A path to the file ``path`` that LAMMPS can take: its absolute path where LAMMPS can
    take that, else a link to it (a copy where links fail) in a :func:`lammps_folder`."""
    path = Path(path).resolve()
    if lammps_can_take(path):
        yield str(path)
        return
    with lammps_folder() as folder:
        alias = folder / "input.data"
        try:
            alias.symlink_to(path)
        except OSError:
            shutil.copyfile(path, alias)
        yield str(alias)


def render_template(name: str, **params) -> str:
    """Text of ``lammps_inputs/<name>.lmp`` with every ``{{key}}`` replaced.

    Floats are written with ``repr`` (round-trip exact).  A missing or unused
    parameter is a programming error (``ValueError``), so templates and callers
    cannot drift apart.
    """
    return load_template(name).render(**params)


def run_commands(lmp, text: str) -> None:
    """Run LAMMPS input text line by line; a failure names the failing command."""
    run_command_list(lmp, command_lines(text))


def run_command_list(lmp, commands: list[str]) -> None:
    """Run prepared commands (e.g. :meth:`Template.render_commands`); a failure names one.

    The calling thread's OpenMP thread count is first set back to LAMMPS's own
    (:func:`hold_openmp_threads`).
    """
    hold_openmp_threads(lmp)
    for cmd in commands:
        try:
            lmp.command(cmd)
        except Exception as exc:
            message = " ".join(str(exc).split())  # one line
            raise LammpsError(f"LAMMPS command failed: {cmd!r}: {message}") from exc


def hold_openmp_threads(lmp) -> None:
    """Give LAMMPS's OpenMP regions the thread count LAMMPS chose, whatever ran before.

    The wheel's ``liblammps`` is loaded ``RTLD_GLOBAL`` with its bundled
    libgomp, and numba's ``omp`` threading layer binds its OpenMP calls to that
    same runtime.  Launching numba's pool sets the calling thread's
    ``nthreads-var`` to the core count, and from then on the OPENMP package's
    ``DomainOMP`` regions (``x2lamda``, ``pbc``, ``lamda2x`` in every
    ``change_box`` and ``run``) fork a team of that size: a futex wake-up per
    region, and a worker competing with the caller on a busy machine.  That
    made every later LAMMPS evaluation 2.7-3.7x slower (docs/lammps_engine.md).
    LAMMPS itself asked for ``nthreads`` threads (1 unless ``OMP_NUM_THREADS``
    or ``package omp`` say otherwise); this restores it for the calling thread
    (an ICV is per thread) at about 0.3 us a call.  numba passes its own thread
    count to every region it launches, so its kernels are unaffected.
    """
    restore = getattr(lmp, "_twoscale_hold_threads", None)
    if restore is None:
        restore = _openmp_restorer(lmp)
        lmp._twoscale_hold_threads = restore
    restore()


def _openmp_restorer(lmp):
    """A no-argument callable setting the OpenMP thread count to LAMMPS's ``nthreads``."""
    try:
        set_threads = lmp.lib.omp_set_num_threads  # the runtime liblammps resolves to
    except AttributeError:  # a LAMMPS built without OpenMP
        return lambda: None
    set_threads.argtypes = [ctypes.c_int]
    set_threads.restype = None
    nthreads = int(lmp.extract_setting("nthreads"))
    return functools.partial(set_threads, max(nthreads, 1))


def command_lines(text: str) -> list[str]:
    """The commands of LAMMPS input text: comments stripped, ``&`` continuations joined."""
    out, pending = [], ""
    for line in text.splitlines():
        part = line.split("#", 1)[0].strip()
        if part.endswith("&"):
            pending += part[:-1].strip() + " "
            continue
        cmd = (pending + part).strip()
        pending = ""
        if cmd:
            out.append(cmd)
    if pending.strip():
        out.append(pending.strip())
    return out


def _format_pattern(command: str) -> str:
    """``command`` as a ``str.format`` pattern: literal braces escaped, ``{{key}}`` -> ``{key}``."""
    parts = _PLACEHOLDER.split(command)  # literal, key, literal, key, ..., literal
    return "".join(
        "{" + p + "}" if k % 2 else p.replace("{", "{{").replace("}", "}}")
        for k, p in enumerate(parts)
    )


@functools.cache
def load_template(name: str) -> Template:
    """The parsed template ``lammps_inputs/<name>.lmp`` (read once per process)."""
    text = resources.files("lammps_inputs").joinpath(f"{name}.lmp").read_text()
    return Template(name, text)


class Template:
    """A LAMMPS input template whose :meth:`render` is cheap enough for every evaluation.

    Same rules as :func:`render_template`: every ``{{key}}`` must be given and
    every given key used; floats are written with ``repr`` (round-trip exact).
    """

    def __init__(self, name: str, text: str):
        self.name = name
        self.text = text
        self.placeholders = frozenset(_PLACEHOLDER.findall(text))
        self._commands = command_lines(text)
        self._formats = [_format_pattern(c) for c in self._commands]

    def _values(self, params) -> dict:
        keys = params.keys()
        if keys != self.placeholders:
            missing = sorted(self.placeholders - keys)
            unused = sorted(keys - self.placeholders)
            raise ValueError(f"template {self.name}.lmp: missing {missing}, unused {unused}")
        return {k: repr(float(v)) if isinstance(v, float) else str(v) for k, v in params.items()}

    def render(self, **params) -> str:
        """The text with every ``{{key}}`` replaced by ``params[key]``."""
        values = self._values(params)
        return _PLACEHOLDER.sub(lambda m: values[m.group(1)], self.text)

    def render_commands(self, **params) -> list[str]:
        """The rendered commands (as :func:`command_lines` of :meth:`render`)."""
        values = self._values(params)
        return [f.format_map(values) for f in self._formats]
