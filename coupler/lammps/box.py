"""The LAMMPS box of a deformed periodic cell (docs/theory.md §4), without LAMMPS.

LAMMPS boxes are restricted triclinic: an upper-triangular ``h`` with tilt
factors xy, xz, yz.  The deformed cell ``F H`` is split as

    F H M = Q h                    (QR, diag h > 0; docs/theory.md (17))

with ``M`` an integer matrix of determinant 1.  ``H M`` spans the same
lattice as ``H``, so it describes the same periodic system; the particles do
not move.  ``M`` makes the basis *pairwise reduced*: no cell vector can be
shortened by adding or subtracting another one, ``|b_p . b_q| <= |b_p|^2 / 2``
for all p != q (in 2D this is Lagrange-Gauss reduction).  The box is then as
close to orthogonal as the lattice allows; in particular simple shear of a
square or cubic cell to any gamma gives tilts within half the box, where
LAMMPS (22 Jul 2025, ``Domain::set_initial_box``) would otherwise warn
"Triclinic box skew is large. LAMMPS will run inefficiently."  A deformed
lattice that is itself strongly skewed (e.g. close to hexagonal) has no such
basis; LAMMPS then warns but computes correctly.

Everything here is a deterministic function of F, so an evaluation stays a
pure function of F.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coupler.tensors import qr_positive

#: a pair is reduced when |t| <= 1/2 up to round-off; without the margin, round-off at a
#: tie (|t| = 1/2, e.g. simple shear by a half-integer gamma) could flip b_q back and forth
_HALF = 0.5 * (1.0 + 1e-9)
#: relative distance from a tilt of exactly half the box that counts as round-off
_TIE_ULPS = 8 * np.finfo(float).eps


@dataclass(frozen=True)
class LammpsBoxes:
    """The restricted-triclinic boxes of a batch of M deformation gradients.

    Attributes
    ----------
    rotation : ndarray (M, d, d)
        Q, proper rotations; LAMMPS evaluates ``F' = Q^T F`` (docs/theory.md §4).
    h : ndarray (M, d, d)
        Upper-triangular box matrices, columns = box vectors [m].
    cell_map : ndarray (M, d, d) int
        M with ``F H M = Q h`` and ``det M = 1``.
    cell_map_inverse : ndarray (M, d, d) int
        ``M^-1`` (integer because ``det M = 1``).
    """

    rotation: np.ndarray
    h: np.ndarray
    cell_map: np.ndarray
    cell_map_inverse: np.ndarray

    def __len__(self) -> int:
        return len(self.h)

    @property
    def skew(self) -> np.ndarray:
        """LAMMPS's skew measure per box: ``|xy|/ly``, in 3D also ``(|xz|+|yz|)/lz``.

        LAMMPS warns that it runs inefficiently when it exceeds 1/2.
        """
        h = self.h
        s = np.abs(h[:, 0, 1]) / h[:, 1, 1]
        if h.shape[1] == 3:
            s = np.maximum(s, (np.abs(h[:, 0, 2]) + np.abs(h[:, 1, 2])) / h[:, 2, 2])
        return s


def pairwise_reduction(C: np.ndarray) -> np.ndarray:
    """Integer M (M, d, d), det M = 1, making each basis ``C M`` pairwise reduced.

    Repeats ``b_q -= rint(t) b_p``, ``t = b_p . b_q / |b_p|^2``, over all pairs
    while some ``|t| > 1/2`` (beyond round-off, ``_HALF``); every change
    shortens a vector, so this terminates.  A
    reduced basis (e.g. the reference cell near F = I) is left exactly as it
    is.  Vectorised over the batch.
    """
    m, d = C.shape[0], C.shape[1]
    M = np.tile(np.eye(d, dtype=np.int64), (m, 1, 1))
    B = C.copy()  # C M, updated with M; it only steers the reduction
    for _ in range(500):
        changed = False
        for p in range(d):
            for q in range(d):
                if p == q:
                    continue
                bp, bq = B[:, :, p], B[:, :, q]
                t = np.einsum("mi,mi->m", bp, bq) / np.einsum("mi,mi->m", bp, bp)
                mu = np.where(np.abs(t) > _HALF, np.rint(t), 0.0)
                if mu.any():
                    M[:, :, q] -= mu.astype(np.int64)[:, None] * M[:, :, p]
                    B[:, :, q] -= mu[:, None] * bp
                    changed = True
        if not changed:
            break
    else:  # pragma: no cover - every step shortens a vector
        raise RuntimeError("lattice reduction did not terminate")
    return M  # column operations keep det M = 1


def _integer_inverse(M: np.ndarray) -> np.ndarray:
    """Inverse of integer matrices with det 1 (exact)."""
    if M.shape[1] == 2:
        Minv = np.empty_like(M)
        Minv[:, 0, 0] = M[:, 1, 1]
        Minv[:, 1, 1] = M[:, 0, 0]
        Minv[:, 0, 1] = -M[:, 0, 1]
        Minv[:, 1, 0] = -M[:, 1, 0]
        return Minv
    return np.rint(np.linalg.inv(M)).astype(np.int64)


def lammps_boxes(F: np.ndarray, H: np.ndarray) -> LammpsBoxes:
    """``F H M = Q h`` with a pairwise-reduced cell ``H M``, for a batch (module docstring).

    Parameters
    ----------
    F : ndarray (M, d, d)
        Deformation gradients, det F > 0.
    H : ndarray (d, d)
        Reference cell, columns = cell vectors [m].

    Each box depends on its own F only (bitwise), whatever else is in the batch.
    """
    C = F @ H
    M = pairwise_reduction(C)
    CM = C @ M
    if C.shape[1] == 2:
        Q, h = qr_2d(CM)
    else:
        Q, h = qr_positive(CM)
        h = np.triu(h)
    return LammpsBoxes(Q, _settle_ties(h), M, _integer_inverse(M))


def qr_2d(C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`coupler.tensors.qr_positive` of 2x2 matrices with det > 0, in closed form.

    One Givens rotation: ``Q = [[c, -s], [s, c]]`` takes the first column onto
    x; ``h = Q^T C`` is upper triangular with ``h_00 = |c_1| > 0`` and
    ``h_11 = det C / h_00 > 0``.  Much faster than LAPACK for a batch of 2x2.
    """
    a = np.hypot(C[:, 0, 0], C[:, 1, 0])
    c = C[:, 0, 0] / a
    s = C[:, 1, 0] / a
    Q = np.empty_like(C)
    Q[:, 0, 0] = c
    Q[:, 0, 1] = -s
    Q[:, 1, 0] = s
    Q[:, 1, 1] = c
    h = np.zeros_like(C)
    h[:, 0, 0] = a
    h[:, 0, 1] = c * C[:, 0, 1] + s * C[:, 1, 1]
    h[:, 1, 1] = c * C[:, 1, 1] - s * C[:, 0, 1]
    return Q, h


def _settle_ties(h: np.ndarray) -> np.ndarray:
    """Set ``xy = +-ly/2`` where QR round-off put it a few ulps beyond that.

    At a tie of the reduction (e.g. simple shear of a square cell by a
    half-integer gamma) every basis has ``|xy| = ly/2`` up to round-off, and
    LAMMPS would warn about a skew of 0.5000000000000001.  The change is
    within the round-off of the QR factorisation itself.
    """
    half = 0.5 * h[:, 1, 1]
    over = (np.abs(h[:, 0, 1]) > half) & (np.abs(h[:, 0, 1]) <= half * (1.0 + _TIE_ULPS))
    h[over, 0, 1] = np.copysign(half[over], h[over, 0, 1])
    return h
