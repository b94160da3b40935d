"""RVE files: HDF5 (layout below) and, through :mod:`coupler.lammps.data`, LAMMPS data files.

HDF5 layout (fixed; other tools read it)::

    /positions   (N, d) float   reference centres X_i            [m]
    /radii       (N,)   float   radii r_i                         [m]
    /cell        (d, d) float   periodic cell H, COLUMNS = vectors [m]
    attrs: kn (float, contact stiffness, 2D: N/m^2, 3D: N/m), dimension (int),
           kn_units ("N/m^2" or "N/m")

Every dataset carries its unit as the attribute ``units`` ("m"; docs/theory.md, Units).

Further attributes (seed, distribution, p0, ...) are kept in ``RVE.metadata``.

The model itself (validation, wrapping, coincident centres) is :mod:`coupler.rve_model`;
its names are re-exported here.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from coupler.errors import InputError
from coupler.rve_model import (
    COINCIDENT_TOLERANCE,
    FRACTION_TOLERANCE,
    RVE,
    check_kn,
    fail,
    placed_positions,
    right_handed,
    validate_arrays,
    wrap_positions,
)

__all__ = [
    "COINCIDENT_TOLERANCE",
    "FRACTION_TOLERANCE",
    "RVE",
    "placed_positions",
    "right_handed",
    "fail",
    "validate_arrays",
    "wrap_positions",
]

# ----------------------------------------------------------------- HDF5


HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def is_hdf5(path: str | os.PathLike) -> bool:
    """Whether the file starts with the HDF5 signature (at byte 0, 512, 1024, ...)."""
    with open(path, "rb") as fh:
        offset = 0
        while True:
            fh.seek(offset)
            head = fh.read(8)
            if head == HDF5_SIGNATURE:
                return True
            if len(head) < 8 or offset >= 1 << 20:
                return False
            offset = 512 if offset == 0 else 2 * offset


def load_rve(
    path: str | os.PathLike, *, kn: float | None = None, dimension: int | None = None
) -> RVE:
    """Read an RVE from HDF5 (layout above) or a LAMMPS data file, told apart by content.

    HDF5 files are recognised by their signature, whatever their name; any
    other file is read as a LAMMPS data file through LAMMPS
    (:func:`coupler.lammps.data.read_lammps_data`).

    Parameters
    ----------
    kn : float, optional
        Contact stiffness; overrides the file's (HDF5: kept as ``kn_in_file``
        in the metadata); needed for a LAMMPS data file without ``kn=`` in its title.
    dimension : int, optional
        For a LAMMPS data file that does not say (see :mod:`coupler.lammps.data`);
        for HDF5 it must match the file's.

    Raises
    ------
    InputError
        Unreadable file, missing or malformed field; the message names both.
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a folder, not an RVE file")
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    if kn is not None:
        check_kn(kn, source=str(path))
    try:
        hdf5 = is_hdf5(path)
    except OSError as exc:
        raise InputError(f"{path}: cannot read it ({exc.strerror})") from None
    if not hdf5:
        from coupler.lammps.data import read_lammps_data

        return read_lammps_data(path, kn=kn, dimension=dimension)
    import h5py

    try:
        f = h5py.File(path, "r")
    except (OSError, RuntimeError) as exc:
        raise InputError(f"{path}: not a readable HDF5 file ({exc.__class__.__name__})") from None
    with f:
        rve = read_rve_group(f, str(path))
    if dimension is not None and dimension != rve.dimension:
        raise InputError(f"{path}: a {rve.dimension}D RVE, not {dimension}D as asked")
    if kn is None:
        return rve
    return RVE(rve.positions, rve.radii, rve.cell, kn, dict(rve.metadata, kn_in_file=rve.kn))


def read_rve_group(group, source: str) -> RVE:
    """The RVE stored in an HDF5 group (the file's root, or e.g. ``/rve`` of ``results.h5``).

    ``source`` names the group in error messages: every one is an InputError naming it,
    a corrupt file's HDF5 errors too (h5py raises OSError, RuntimeError or KeyError, e.g.
    "bad global heap collection signature", naming no file).
    """
    try:
        return _read_rve_group(group, source)
    except InputError:
        raise
    except (OSError, RuntimeError, KeyError, ValueError, TypeError) as exc:
        what = " ".join(str(exc).split()) or exc.__class__.__name__
        raise InputError(f"{source}: a corrupt HDF5 RVE, cannot read it ({what})") from None


def _read_rve_group(group, source: str) -> RVE:
    import h5py

    f = group
    data = {}
    for name in ("positions", "radii", "cell"):
        if name not in f:
            fail(source, f"missing dataset /{name}")
        if not isinstance(f[name], h5py.Dataset):
            fail(source, f"/{name} is not a dataset")
        if f[name].dtype.kind not in "fiu":  # complex, bool, text: not coordinates
            fail(source, f"/{name} is not a real numeric dataset (dtype {f[name].dtype})")
        try:
            data[name] = np.asarray(f[name][()], dtype=float)
        except (TypeError, ValueError):
            fail(source, f"/{name} is not numeric")
    for name in ("kn", "dimension"):
        if name not in f.attrs:
            fail(source, f"missing attribute {name}")
    try:
        if np.ndim(f.attrs["kn"]) or np.ndim(f.attrs["dimension"]):
            raise TypeError("not scalars")
        kn = float(f.attrs["kn"])
        dimension = float(f.attrs["dimension"])
    except (TypeError, ValueError):
        fail(source, "attributes kn and dimension must be numbers")
    if not (math.isfinite(dimension) and dimension == int(dimension)):
        fail(source, f"attribute dimension must be 2 or 3, got {dimension:g}")
    dimension = int(dimension)
    meta = {k: _plain(v) for k, v in f.attrs.items() if k not in ("kn", "dimension", "kn_units")}
    if dimension not in (2, 3):
        fail(source, f"attribute dimension must be 2 or 3, got {dimension}")
    if data["cell"].shape != (dimension, dimension):
        fail(
            source,
            f"/cell must have shape ({dimension},{dimension}) for dimension "
            f"{dimension}, got {data['cell'].shape}",
        )
    validate_arrays(data["positions"], data["radii"], data["cell"], kn, source=source)
    positions = placed_positions(data["positions"], data["cell"], source=source)
    return RVE(positions, data["radii"], data["cell"], kn, meta)


def _plain(v):
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v


def save_rve(rve: RVE, path: str | os.PathLike) -> Path:
    """Write an RVE to HDF5 atomically (temporary file, then rename).

    Metadata values must be numbers, strings or numeric arrays.
    """

    from coupler.atomic_files import write_h5

    path = Path(path)

    # track_order and fixed timestamps off: identical inputs give identical bytes
    def fill(f):
        write_rve_group(f, rve)

    write_h5(path, fill, track_order=True)
    return path


def write_rve_group(group, rve: RVE) -> None:
    """Store ``rve`` in an HDF5 group (layout above): the file's root or a sub-group."""
    from coupler.units import METRE, create_dataset, stiffness_unit

    for name in ("positions", "radii", "cell"):
        create_dataset(group, name, getattr(rve, name), METRE, track_times=False)
    group.attrs["kn"] = rve.kn
    group.attrs["kn_units"] = stiffness_unit(rve.dimension)
    group.attrs["dimension"] = rve.dimension
    for k, v in rve.metadata.items():
        group.attrs[k] = v


def example_rve_path() -> Path:
    """Path of the small example RVE shipped with the package (70 discs)."""
    from coupler import data

    return data.path("example_rve.h5", must_exist=False)


def shipped_default_rve_path() -> Path:
    """Path of the default RVE shipped with the package (the most uniform 700-disc RVE).

    Built by ``twoscale rve sets`` and shipped so that the main job does not
    regenerate it; its metadata records how it was made.
    """
    from coupler import data

    return data.path("default_rve.h5", must_exist=False)


def user_default_rve_path() -> Path:
    """Where ``twoscale rve sets --install-default`` puts the user's default RVE
    (``coupler.data.user_dir()/default_rve.h5``; never inside the installed package)."""
    from coupler import data

    return data.user_dir() / "default_rve.h5"


def default_rve_path() -> Path:
    """Path of the default RVE of the macro runs: the user's installed one
    (:func:`user_default_rve_path`) where it exists, else the shipped one."""
    user = user_default_rve_path()
    return user if user.is_file() else shipped_default_rve_path()


def resolve_rve(name: str | os.PathLike) -> Path:
    """Scene-file RVE names: ``"default"``, ``"example"`` or a file path."""
    if str(name) == "default":
        path = default_rve_path()
    elif str(name) == "example":
        path = example_rve_path()
    else:
        path = Path(name)
    if path.is_dir():
        raise InputError(f"RVE {str(name)!r}: {path} is a folder, not an RVE file")
    if not path.is_file():
        raise InputError(f"RVE {str(name)!r}: no such file {path}")
    return path
