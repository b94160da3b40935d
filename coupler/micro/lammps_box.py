"""The LAMMPS box of a deformed periodic cell (THEORY §4), without LAMMPS.

LAMMPS boxes are restricted triclinic: an upper-triangular ``h`` whose tilts
obey ``|xy|, |xz| <= lx/2`` and ``|yz| <= ly/2``.  The deformed cell ``F H``
is split as

    F H M = Q h                    (QR, diag h > 0; THEORY §4)

with ``M`` an integer matrix of determinant 1.  ``H M`` spans the same
lattice as ``H``, so it describes the same periodic system; the particles do
not move.  ``M`` is chosen so that ``h`` is within LAMMPS's tilt limits for
any F (e.g. simple shear to gamma = 5): in 2D by Lagrange-Gauss reduction of
the deformed cell (shortest, most orthogonal basis), then, in any dimension,
by subtracting whole box vectors from the tilted ones (the LAMMPS "flip").
Everything here is a deterministic function of F, so an evaluation stays a
pure function of F.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coupler.tensors import qr_positive

#: a basis vector is swapped for a shorter one only if it is shorter by this factor,
#: so that near F = I the square reference cell keeps M = I
_SWAP_MARGIN = 1.0 - 1e-9


@dataclass(frozen=True)
class LammpsBoxes:
    """The restricted-triclinic boxes of a batch of M deformation gradients.

    Attributes
    ----------
    rotation : ndarray (M, d, d)
        Q, proper rotations; LAMMPS evaluates ``F' = Q^T F`` (THEORY §4).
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
    def tilt_ratios(self) -> np.ndarray:
        """``[xy/lx, xz/lx, yz/ly]`` per box (2D: ``[xy/lx]``); LAMMPS needs each within 1/2."""
        h = self.h
        r = [h[:, 0, 1] / h[:, 0, 0]]
        if h.shape[1] == 3:
            r += [h[:, 0, 2] / h[:, 0, 0], h[:, 1, 2] / h[:, 1, 1]]
        return np.stack(r, axis=-1)


def gauss_reduction(C: np.ndarray) -> np.ndarray:
    """Integer M (M, 2, 2), det M = 1, making each 2D basis ``C M`` Lagrange-Gauss reduced.

    Reduced: ``|b1| <= |b2|`` (up to ``_SWAP_MARGIN``) and ``|b1 . b2| <= |b1|^2 / 2``.
    Vectorised over the batch; a reduced basis is left exactly as it is.
    """
    M = np.tile(np.eye(2, dtype=np.int64), (len(C), 1, 1))
    for _ in range(200):
        B = C @ M
        n1 = np.einsum("mi,mi->m", B[:, :, 0], B[:, :, 0])
        n2 = np.einsum("mi,mi->m", B[:, :, 1], B[:, :, 1])
        swap = n2 < _SWAP_MARGIN * n1
        M[swap] = M[swap][:, :, ::-1]
        B = C @ M
        n1 = np.einsum("mi,mi->m", B[:, :, 0], B[:, :, 0])
        mu = np.rint(np.einsum("mi,mi->m", B[:, :, 0], B[:, :, 1]) / n1).astype(np.int64)
        M[:, :, 1] -= mu[:, None] * M[:, :, 0]
        if not (swap.any() or mu.any()):
            break
    else:  # pragma: no cover - Gauss reduction terminates in a few steps
        raise RuntimeError("Gauss reduction did not terminate")
    det = M[:, 0, 0] * M[:, 1, 1] - M[:, 0, 1] * M[:, 1, 0]
    M[:, :, 1] *= det[:, None]  # det is +-1; make it +1
    return M


def tilt_reduction(h: np.ndarray) -> np.ndarray:
    """Integer upper unitriangular T (M, d, d) with ``h T`` inside LAMMPS's tilt limits.

    Subtracts whole box vectors: ``c -= k b`` (yz), ``c -= k a`` (xz), ``b -= k a`` (xy).
    """
    m, d = h.shape[0], h.shape[1]
    T = np.tile(np.eye(d, dtype=np.int64), (m, 1, 1))
    if d == 3:
        T[:, :, 2] -= np.rint(h[:, 1, 2] / h[:, 1, 1]).astype(np.int64)[:, None] * T[:, :, 1]
        g = h @ T
        T[:, :, 2] -= np.rint(g[:, 0, 2] / g[:, 0, 0]).astype(np.int64)[:, None] * T[:, :, 0]
    T[:, :, 1] -= np.rint(h[:, 0, 1] / h[:, 0, 0]).astype(np.int64)[:, None] * T[:, :, 0]
    return T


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
    """``F H M = Q h`` with h inside LAMMPS's tilt limits, for a batch (module docstring).

    Parameters
    ----------
    F : ndarray (M, d, d)
        Deformation gradients, det F > 0.
    H : ndarray (d, d)
        Reference cell, columns = cell vectors [m].

    Each box depends on its own F only (bitwise), whatever else is in the batch.
    """
    C = F @ H
    d = C.shape[1]
    eye = np.eye(d, dtype=np.int64)
    M = gauss_reduction(C) if d == 2 else np.tile(eye, (len(C), 1, 1))
    Q, h = qr_positive(C @ M)
    for _ in range(3):  # one pass suffices; the others only absorb round-off
        T = tilt_reduction(h)
        if (T == eye).all():
            break
        M = M @ T
        Q, h = qr_positive(C @ M)
    h = np.triu(h)
    return LammpsBoxes(Q, h, M, _integer_inverse(M))
