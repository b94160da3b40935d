"""The RVE data model: a periodic cell of discs (2D) or spheres (3D), validated on creation.

Positions outside the cell are **wrapped** into it when an RVE is made
(so on every load): a particle with fractional coordinates ``s = H^{-1} X``
outside ``[0, 1)`` (beyond a tolerance of 1e-9) is moved by a lattice vector,
``X <- X - H floor(s)``.  Files from other tools often hold unwrapped
positions (LAMMPS's ``read_data`` wraps them too).  The affine sums of
docs/theory.md (2)-(10) run over all images, so wrapping changes no W, P or A
beyond round-off of the branch vectors; particles inside the tolerance band
are kept bit for bit.

Two particles whose centres coincide (the same point of the periodic
cell, up to 1e-12 in fractional coordinates) are refused: the contact
normal (5) is undefined.  Both engines see the same rule because it is
applied here, on load.

File formats are :mod:`coupler.rve` (HDF5) and :mod:`coupler.lammps.data`; both
build an :class:`RVE` from here (the HDF5 reader dispatches to the LAMMPS one, which
imports only this model).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from coupler.errors import InputError

FRACTION_TOLERANCE = 1e-9
#: the largest contact stiffness accepted [2D: N/m^2, 3D: N/m]: W, P and A are kn times
#: sums of lengths (far below 1e100 for any F an engine accepts), and the relaxed engines
#: square forces kn eps; 1.7e308 gave Infinity and NaN (issue 27)
MAX_KN = 1e100


@dataclass(frozen=True, eq=False)
class RVE:
    """A periodic representative volume element.

    Parameters
    ----------
    positions : ndarray, shape (N, d)
        Reference particle centres X_i [m].
    radii : ndarray, shape (N,)
        Particle radii r_i [m].
    cell : ndarray, shape (d, d)
        Periodic cell H; its columns are the cell vectors [m].
    kn : float
        Normal contact stiffness (docs/theory.md (6)); 2D: N/m^2 (per unit thickness).
    metadata : dict
        Free-form provenance (seed, distribution, p0, ...).
    """

    positions: np.ndarray
    radii: np.ndarray
    cell: np.ndarray
    kn: float
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        validate_arrays(self.positions, self.radii, self.cell, self.kn, source="RVE")
        object.__setattr__(
            self, "positions", placed_positions(self.positions, self.cell, source="RVE")
        )
        for name in ("positions", "radii", "cell"):
            a = np.array(getattr(self, name), dtype=float, order="C")
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        object.__setattr__(self, "kn", float(self.kn))

    @property
    def dimension(self) -> int:
        """Spatial dimension d (2 or 3)."""
        return self.positions.shape[1]

    @property
    def n_particles(self) -> int:
        """Number of particles N."""
        return self.positions.shape[0]

    @property
    def volume(self) -> float:
        """Reference volume V = |det H| (2D: area per unit thickness) [m^d]."""
        return abs(float(np.linalg.det(self.cell)))

    @property
    def packing_fraction(self) -> float:
        """Solid fraction of the cell (overlaps counted twice)."""
        d = self.dimension
        vol = np.pi * self.radii**2 if d == 2 else 4.0 / 3.0 * np.pi * self.radii**3
        return float(vol.sum() / self.volume)


def right_handed(rve: RVE) -> RVE:
    """An equivalent RVE whose cell has ``det H > 0``: ``rve`` itself if it has.

    A left-handed cell ``H`` (det H < 0) becomes ``H D`` with
    ``D = diag(1, ..., 1, -1)``: the same lattice (D is an integer matrix with
    det -1), the same particles (wrapped into the new cell), the same volume
    ``V = |det H|``, hence the same W, P and A.  LAMMPS boxes must be
    right-handed: a left-handed one gives "Box bounds are invalid or missing"
    (docs/lammps_engine.md, "Boxes").
    """
    if np.linalg.det(rve.cell) > 0.0:
        return rve
    cell = rve.cell.copy()
    cell[:, -1] *= -1.0
    return RVE(rve.positions, rve.radii, cell, rve.kn, dict(rve.metadata))


def fail(source: str, what: str) -> None:
    raise InputError(f"{source}: {what}")


def validate_arrays(positions, radii, cell, kn, *, source: str) -> None:
    """Check shapes, finiteness and geometry; raise a one-line InputError."""
    try:
        positions = np.asarray(positions, dtype=float)
        radii = np.asarray(radii, dtype=float)
        cell = np.asarray(cell, dtype=float)
        kn = float(kn)
    except (TypeError, ValueError) as exc:
        fail(source, f"non-numeric data ({exc})")
    if cell.ndim != 2 or cell.shape[0] != cell.shape[1] or cell.shape[0] not in (2, 3):
        fail(source, f"cell must be 2x2 or 3x3, got shape {cell.shape}")
    d = cell.shape[0]
    if positions.ndim != 2 or positions.shape[1] != d:
        fail(source, f"positions must have shape (N, {d}), got {positions.shape}")
    n = positions.shape[0]
    if n == 0:
        fail(source, "positions is empty (no particles)")
    if radii.shape != (n,):
        fail(source, f"radii must have shape ({n},), got {radii.shape}")
    for name, a in (("positions", positions), ("radii", radii), ("cell", cell)):
        if not np.all(np.isfinite(a)):
            fail(source, f"{name} contains NaN or inf")
    check_kn(kn, source=source)
    if np.any(radii <= 0.0):
        fail(source, f"radii must be > 0 (radius {int(np.argmin(radii))} is {radii.min():.6g})")
    det = np.linalg.det(cell)
    scale = np.prod(np.linalg.norm(cell, axis=0))
    if not abs(det) > 1e-12 * scale:
        fail(source, f"cell is singular (det = {det:.6g})")


def check_kn(kn, *, source: str) -> float:
    """``kn`` as a float, or a one-line InputError: a number in (0, ``MAX_KN``]."""
    try:
        kn = float(kn)
    except (TypeError, ValueError):
        fail(source, f"kn must be a number, got {kn!r}")
    if not 0.0 < kn <= MAX_KN:
        fail(source, f"kn must be a positive number of at most {MAX_KN:.0e}, got {kn:g}")
    return kn


def wrap_positions(positions, cell) -> np.ndarray:
    """Positions moved into the cell by lattice vectors (module docstring) [m].

    Rows whose fractional coordinates lie in ``[-1e-9, 1 + 1e-9)`` are returned
    unchanged (bitwise); the others become ``X - H floor(s)``.
    """
    X = np.array(positions, dtype=float)
    H = np.asarray(cell, dtype=float)
    frac = np.linalg.solve(H, X.T).T
    outside = (frac < -FRACTION_TOLERANCE) | (frac >= 1.0 + FRACTION_TOLERANCE)
    rows = np.any(outside, axis=1)
    if np.any(rows):
        shift = np.where(outside[rows], np.floor(frac[rows]), 0.0)
        X[rows] = X[rows] - shift @ H.T
    return X


#: fractional distance (periodic, per coordinate) under which two centres coincide
COINCIDENT_TOLERANCE = 1e-12


def placed_positions(positions, cell, *, source: str) -> np.ndarray:
    """Positions wrapped into the cell, after refusing coincident centres (module docstring).

    Raises
    ------
    InputError
        Two particles share a centre; the message names both (0-based indices).
    """
    X = wrap_positions(positions, cell)
    _refuse_coincident(X, cell, source=source)
    return X


def _refuse_coincident(positions, cell, *, source: str) -> None:
    """One-line InputError naming two particles that share a centre (module docstring)."""
    from scipy.spatial import cKDTree

    frac = np.linalg.solve(cell, np.asarray(positions, dtype=float).T).T
    frac = frac - np.floor(frac)
    frac[frac >= 1.0] = 0.0  # floor of -1e-17 gives 1.0 after the subtraction
    tree = cKDTree(frac, boxsize=1.0)
    pairs = tree.query_pairs(COINCIDENT_TOLERANCE, p=np.inf, output_type="ndarray")
    if len(pairs):
        i, j = sorted(int(v) for v in pairs[np.lexsort(pairs.T[::-1])][0])
        fail(
            source,
            f"particles {i} and {j} share a centre (the same point of the periodic cell); "
            "the contact normal is undefined",
        )
