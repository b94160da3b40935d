"""RVEs as LAMMPS data files (``atom_style sphere``), read and written by LAMMPS itself.

:func:`read_lammps_data` hands the file to LAMMPS's ``read_data``
(``lammps_inputs/data_read.lmp``) and takes the box, ids, diameters and
positions from the LAMMPS instance; :func:`write_lammps_data` builds the box
(``data_write.lmp``), creates the atoms and calls ``write_data``.  So any data
file LAMMPS reads is read the same way here (other atom-style columns, image
flags, Velocities and other sections, atoms outside the box, which read_data
wraps), and every file written here is one LAMMPS wrote.

What a data file does not say:

* **kn** (the contact stiffness) is not part of the format.  Files written here
  carry ``kn=<value> dimension=<d>`` in the title line; otherwise it must be
  given (``kn=``, ``--kn``).  An explicit ``kn`` overrides the title's.
* **dimension**: explicit ``dimension`` first, else the title's ``dimension=``,
  else 2 when the file is a plane layer (every z = 0 in an untilted z slab,
  xz = yz = 0: what LAMMPS writes for ``dimension 2``), else 3.  A 3D
  monolayer with every centre at z = 0 therefore needs ``dimension=3``.

LAMMPS boxes are restricted triclinic (upper-triangular ``h``).  A cell that
is not upper triangular is written in its rotated frame ``H = Q h``
(docs/theory.md §4): positions become ``Q^T X``.  A left-handed cell is first
replaced by the equivalent right-handed one (:func:`coupler.rve.right_handed`).
Reading gives ``h`` and the rotated positions; W, and P and A up to that
rotation, are the same.

The reader's contract: a valid :class:`~coupler.rve.RVE` or an
:class:`~coupler.errors.InputError` with a one-line message.  Before LAMMPS
sees the file a cheap scan (:func:`_guard`) refuses what would make
``read_data`` hang rather than fail: it wraps an atom by adding the box length
once per period, so a coordinate 1e12 box lengths away loops 1e12 times.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np

from coupler.atomic_files import write_text
from coupler.errors import InputError, LammpsError
from coupler.rve_model import RVE, check_kn, placed_positions, right_handed, validate_arrays
from coupler.tensors import qr_positive

#: most atoms read from a data file (a guard against a typo'd count, not a LAMMPS limit)
MAX_ATOMS = 10_000_000
#: farthest an atom coordinate or a tilt may lie from the box, in box lengths
MAX_BOX_LENGTHS = 1000.0
_TITLE_KN = re.compile(r"\bkn=(\S+)")
_TITLE_DIMENSION = re.compile(r"\bdimension=(\S+)")
_BOUNDS = re.compile(r"^\s*(\S+)\s+(\S+)\s+([xyz])lo\s+[xyz]hi\b")
_TILT = re.compile(r"^\s*(\S+)\s+(\S+)\s+(\S+)\s+xy\s+xz\s+yz\b")
_ATOMS_HEADER = re.compile(r"^\s*(\S+)\s+atoms\b")
_SECTION = re.compile(r"^\s*([A-Z][A-Za-z]*(?:\s+[A-Z][A-Za-z]*)*)\s*(#.*)?$")


# ------------------------------------------------------------------ writing


def write_lammps_data(rve: RVE, path: str | os.PathLike) -> Path:
    """Write ``rve`` as a LAMMPS data file with LAMMPS's ``write_data``, atomically.

    The title line is ``granular-twoscale RVE kn=<kn> dimension=<d>`` followed
    by LAMMPS's own title.  LAMMPS writes 16 significant digits, so positions and
    radii round-trip to about one ulp, not bit for bit (HDF5 is the exact format).
    """
    from coupler.lammps.runtime import lammps_folder, open_lammps, render_template, run_commands

    path = Path(path)
    rve = right_handed(rve)  # LAMMPS boxes are right-handed
    d = rve.dimension
    Q, h = qr_positive(rve.cell)
    X = np.zeros((rve.n_particles, 3))
    X[:, :d] = rve.positions @ Q  # rows: Q^T x
    h3 = np.eye(3)
    h3[:d, :d] = h
    box = {
        "dimension": d,
        "lx": float(h3[0, 0]),
        "ly": float(h3[1, 1]),
        "zlo": -0.5 if d == 2 else 0.0,
        "zhi": 0.5 if d == 2 else float(h3[2, 2]),
        "xy": float(h3[0, 1]),
        "xz": float(h3[0, 2]),
        "yz": float(h3[1, 2]),
    }
    lmp = open_lammps()
    try:
        run_commands(lmp, render_template("data_write", **box))
        n = rve.n_particles
        ids = list(range(1, n + 1))
        created = lmp.create_atoms(n, ids, [1] * n, X.ravel().tolist())
        if created != n:
            raise LammpsError(f"LAMMPS created {created} of {n} atoms for {path}")
        atom_id = lmp.numpy.extract_atom("id")[:n]
        lmp.numpy.extract_atom("radius")[:n] = rve.radii[atom_id - 1]
        # LAMMPS writes into a folder whose path it can take (an ASCII path; the target's
        # may not be), then the file is put in place atomically: nothing is left behind
        with lammps_folder() as folder:
            run_commands(
                lmp, f'set group all density 1.0\nwrite_data "{folder / "rve.data"}" nocoeff'
            )
            lines = (folder / "rve.data").read_text().split("\n", 1)
    finally:
        lmp.close()
    title = f"granular-twoscale RVE kn={rve.kn!r} dimension={d} | {lines[0]}"
    return write_text(path, title + "\n" + lines[1])


# ------------------------------------------------------------------ reading


def read_lammps_data(
    path: str | os.PathLike, kn: float | None = None, dimension: int | None = None
) -> RVE:
    """Read an RVE from a LAMMPS data file (``Atoms # sphere``) through LAMMPS's ``read_data``.

    Parameters
    ----------
    path : path
        The data file.
    kn : float, optional
        Contact stiffness [2D: N/m², 3D: N/m]; default: ``kn=`` of the title line.
    dimension : int, optional
        2 or 3; default: ``dimension=`` of the title line, else 2 for a plane
        layer (all z = 0, xz = yz = 0), else 3 (module docstring).

    Returns
    -------
    RVE
        Positions relative to the box origin (wrapped into the box by LAMMPS),
        cell = the box ``h`` (upper triangular), metadata ``source``, ``title``,
        ``dimension_from``.

    Raises
    ------
    InputError
        Anything wrong with the file or the options, in one line naming the file.
    """
    src = str(path)
    text = _read_text(Path(path))
    title = text.split("\n", 1)[0].strip()
    axes = _guard(src, text)
    kn = _stiffness(src, title, kn)
    m = _TITLE_DIMENSION.search(title)
    if dimension == 3 or (dimension is None and m and m.group(1) == "3"):
        _box_lines(src, axes, 3)  # known before LAMMPS runs
    box, ids, radii, x = _lammps_read(src)
    order = np.argsort(ids)
    radii, x = radii[order], x[order]
    lo, h = box
    d, why = _dimension(src, title, dimension, x, h)
    _box_lines(src, axes, d)
    X = (x - lo)[:, :d]
    cell = h[:d, :d]
    validate_arrays(X, radii, cell, kn, source=src)
    X = placed_positions(X, cell, source=src)  # coincident centres named with the file
    return RVE(X, radii, cell, kn, {"source": src, "title": title, "dimension_from": why})


def _read_text(path: Path) -> str:
    if path.is_dir():
        raise InputError(f"{path}: is a folder, not an RVE file")
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read it ({exc.strerror})") from None
    if b"\x00" in raw:
        raise InputError(f"{path}: not a LAMMPS data file (binary content)")
    try:
        return raw.decode("utf-8-sig")  # no byte-order mark in the title
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a LAMMPS data file (not UTF-8 text)") from None


def _number(text: str) -> float | None:
    try:
        v = float(text)
    except ValueError:
        return None
    return v if math.isfinite(v) else None


def _box_lines(src: str, axes, d: int) -> None:
    """Refuse a file without the box lines a d-dimensional RVE needs (``xlo xhi``, ``ylo
    yhi``, in 3D ``zlo zhi``): LAMMPS would read it with its default box, -0.5 to 0.5 m."""
    missing = [f"{a}lo {a}hi" for a in "xyz"[:d] if a not in axes]
    if missing:
        raise InputError(
            f"{src}: no '{missing[0]}' line: a {d}D RVE's data file must give its box "
            f"(LAMMPS would take its default, -0.5 to 0.5 m)"
        )


def _guard(src: str, text: str) -> set:
    """Refuse, before LAMMPS, what would make read_data hang or read the wrong atom style,
    or read a box the file does not give; returns the axes whose bounds it gives."""
    lines = text.splitlines()
    bounds, tilt, atoms_at = {}, (0.0, 0.0, 0.0), None
    for k, line in enumerate(lines[1:], start=1):
        body = line.split("#", 1)[0]
        m = _ATOMS_HEADER.match(body)
        if m:
            n = _number(m.group(1))
            if n is not None and n > MAX_ATOMS:
                raise InputError(f"{src}: {m.group(1)} atoms: more than {MAX_ATOMS} are refused")
        m = _BOUNDS.match(body)
        if m:
            lo, hi = _number(m.group(1)), _number(m.group(2))
            if lo is None or hi is None:
                raise InputError(f"{src}:{k + 1}: box bounds must be finite numbers")
            bounds[m.group(3)] = (lo, hi)
        m = _TILT.match(body)
        if m:
            tilt = tuple(_number(g) for g in m.groups())
            if None in tilt:
                raise InputError(f"{src}:{k + 1}: tilt factors must be finite numbers")
        if body.strip() == "Atoms":
            style = line.split("#", 1)[1].strip() if "#" in line else "sphere"
            if style.split()[:1] != ["sphere"]:
                raise InputError(
                    f"{src}:{k + 1}: Atoms section is atom_style {style!r}; an RVE file "
                    f"needs atom_style sphere (id type diameter density x y z)"
                )
            atoms_at = k
            break
    if atoms_at is None:
        raise InputError(f"{src}: no Atoms section (not a LAMMPS data file of particles)")
    _box_lines(src, bounds, 2)
    scale = max([abs(hi - lo) for lo, hi in bounds.values()] + [0.0])
    if not scale > 0.0:
        raise InputError(f"{src}: no box bounds (xlo xhi, ylo yhi, zlo zhi) of positive size")
    reach = MAX_BOX_LENGTHS * scale
    if max(abs(t) for t in tilt) > reach:
        raise InputError(f"{src}: tilt factors more than {MAX_BOX_LENGTHS:g} box lengths")
    _guard_atoms(src, lines, atoms_at, bounds, reach)
    return set(bounds)


def _guard_atoms(src, lines, atoms_at, bounds, reach) -> None:
    """Every x, y, z of the Atoms section finite and within ``reach`` of the box."""
    centre = [0.5 * sum(bounds.get(a, (0.0, 0.0))) for a in "xyz"]
    seen = False
    for k in range(atoms_at + 1, len(lines)):
        body = lines[k].split("#", 1)[0].split()
        if not body:
            if seen:
                return
            continue
        if _SECTION.match(lines[k]) and not body[0].lstrip("+-").isdigit():
            return  # next section
        seen = True
        for c, v in zip(centre, body[4:7], strict=False):
            x = _number(v)
            if v.lower().lstrip("+-") in ("nan", "inf", "infinity"):
                raise InputError(f"{src}:{k + 1}: atom coordinates must be finite")
            if x is not None and abs(x - c) > reach:
                raise InputError(
                    f"{src}:{k + 1}: atom lies more than {MAX_BOX_LENGTHS:g} box lengths "
                    f"outside the box (wrong units?)"
                )


def _stiffness(src: str, title: str, kn) -> float:
    """The given kn, else the title's ``kn=``; checked (``check_kn``) before LAMMPS runs."""
    if kn is not None:
        return check_kn(kn, source=src)
    m = _TITLE_KN.search(title)
    if not m:
        raise InputError(
            f"{src}: no contact stiffness: LAMMPS data files carry none and the title "
            f"line has no 'kn=<value>'; give it (--kn)"
        )
    value = _number(m.group(1))
    if value is None:
        raise InputError(f"{src}: kn={m.group(1)} in the title line is not a finite number")
    return check_kn(value, source=src)


def _dimension(src: str, title: str, dimension, x: np.ndarray, h: np.ndarray):
    """(d, where it came from): explicit, the title's, or a plane layer -> 2, else 3."""
    plane = bool(np.all(x[:, 2] == 0.0)) and h[0, 2] == 0.0 and h[1, 2] == 0.0
    if dimension is None:
        m = _TITLE_DIMENSION.search(title)
        if m:
            if m.group(1) not in ("2", "3"):
                raise InputError(f"{src}: dimension={m.group(1)} in the title line: need 2 or 3")
            dimension, why = int(m.group(1)), "title"
        else:
            dimension, why = (2, "plane layer") if plane else (3, "not a plane layer")
    else:
        why = "given"
    if dimension not in (2, 3):
        raise InputError(f"{src}: dimension must be 2 or 3, got {dimension!r}")
    if dimension == 2 and not plane:
        raise InputError(
            f"{src}: a 2D RVE needs every z = 0 and xz = yz = 0 (a plane layer); "
            f"this file is not one"
        )
    return dimension, why


def _lammps_read(src: str):
    """``((box origin (3,), h (3, 3)), ids, radii, x)`` of the file, from LAMMPS."""
    from coupler.lammps.runtime import lammps_readable, open_lammps, render_template, run_commands

    try:
        lmp = open_lammps()
    except ImportError as exc:
        raise InputError(f"{src}: reading LAMMPS data files needs LAMMPS ({exc})") from None
    try:
        try:
            with lammps_readable(src) as data_file:  # a path LAMMPS can take (non-ASCII names)
                run_commands(lmp, render_template("data_read", data_file=data_file))
        except LammpsError as exc:
            message = " ".join(str(exc.__cause__ or exc).split())
            raise InputError(f"{src}: LAMMPS cannot read it as a data file: {message}") from None
        lo, hi, xy, yz, xz, _, _ = lmp.extract_box()
        n = int(lmp.extract_setting("nlocal"))
        if n == 0:
            raise InputError(f"{src}: no atoms (no particles)")
        ids = np.array(lmp.numpy.extract_atom("id")[:n], dtype=np.int64)
        radii = np.array(lmp.numpy.extract_atom("radius")[:n], dtype=float)
        x = np.array(lmp.numpy.extract_atom("x")[:n], dtype=float)
    finally:
        lmp.close()
    lo = np.asarray(lo, dtype=float)
    L = np.asarray(hi, dtype=float) - lo
    h = np.array([[L[0], xy, xz], [0.0, L[1], yz], [0.0, 0.0, L[2]]], dtype=float)
    return (lo, h), ids, radii, x


__all__ = ["read_lammps_data", "write_lammps_data"]
