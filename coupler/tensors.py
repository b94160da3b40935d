"""Tensor conventions, in one place (docs/theory.md §3-4).

* ``F[i, J]``: deformation gradient, lower case = current, upper = reference.
* ``P[i, J]``: first Piola stress, ``P = dW/dF``.
* ``A[i, J, k, L] = dP_iJ / dF_kL``: first elasticity (tangent) tensor.
* Cauchy ``sigma = P F^T / J`` (docs/theory.md (11) inverted); LAMMPS pressure
  ``p = -sigma`` ordered ``[xx, yy, zz, xy, xz, yz]``.
* Cells ``H`` hold the periodic cell vectors as **columns**.

All functions accept a single tensor or a leading batch axis.
"""

from __future__ import annotations

import numpy as np

from coupler.errors import InputError


def as_deformation_batch(F, dimension: int, *, what: str = "F") -> np.ndarray:
    """Validate deformation gradients and return them as a float (M, d, d) batch.

    Parameters
    ----------
    F : array_like, shape (d, d) or (M, d, d)
        Deformation gradients (dimensionless).
    dimension : int
        Spatial dimension d of the RVE (2 or 3).

    Raises
    ------
    InputError
        Wrong shape, non-finite entries, or ``det F <= 0``.
    """
    F = np.asarray(F, dtype=float)
    d = dimension
    if F.shape == (d, d):
        F = F[None]
    if F.ndim != 3 or F.shape[1:] != (d, d):
        raise InputError(f"{what} must have shape ({d},{d}) or (M,{d},{d}), got {F.shape}")
    if not np.all(np.isfinite(F)):
        bad = int(np.argwhere(~np.isfinite(F).all(axis=(1, 2)))[0, 0])
        raise InputError(f"{what}[{bad}] has a non-finite entry (NaN or inf)")
    with np.errstate(over="ignore", under="ignore"):  # an engine refuses det F = inf
        J = np.linalg.det(F)
    if np.any(J <= 0.0):
        bad = int(np.argwhere(J <= 0.0)[0, 0])
        raise InputError(f"{what}[{bad}] has det F = {J[bad]:.6g} <= 0")
    return np.ascontiguousarray(F)


def smallest_singular_value(F: np.ndarray) -> np.ndarray:
    """sigma_min(F) per deformation gradient, shape (M,).

    ``|F L| >= sigma_min |L|`` bounds how far contacts can reach (docs/theory.md (3)).
    In 2D the closed form ``sigma_max = sqrt((|F|^2 + sqrt(|F|^4 - 4 J^2)) / 2)``,
    ``sigma_min = |J| / sigma_max`` (no cancellation) replaces a batched SVD.
    """
    F = np.asarray(F, dtype=float)
    if F.shape[-2:] != (2, 2):
        return np.linalg.svd(F, compute_uv=False)[..., -1]
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        f2 = np.sum(F * F, axis=(-2, -1))
        out = _smallest_singular_value_2d(F)
    # |F|^4 beyond the range of doubles (|F| > 1e75 or < 1e-75): the closed form overflows
    # or underflows (1e308 I gave 0); there, the same form on F scaled by a power of two
    far = ~((f2 > _SQUARE_RANGE[0]) & (f2 < _SQUARE_RANGE[1]))
    if np.any(far):
        Ff = F[far]
        biggest = np.max(np.abs(Ff), axis=(-2, -1))
        scale = np.ldexp(1.0, -np.frexp(np.where(biggest > 0.0, biggest, 1.0))[1])
        with np.errstate(under="ignore"):
            out[far] = _smallest_singular_value_2d(Ff * scale[:, None, None]) / scale
    return out


#: |F|^2 in this range keeps |F|^4 and 4 J^2 of the 2D closed form finite and normal
_SQUARE_RANGE = (1e-150, 1e150)


def _smallest_singular_value_2d(F: np.ndarray) -> np.ndarray:
    """The closed form of :func:`smallest_singular_value` for (..., 2, 2)."""
    J = np.abs(F[..., 0, 0] * F[..., 1, 1] - F[..., 0, 1] * F[..., 1, 0])
    f2 = np.sum(F * F, axis=(-2, -1))
    smax = np.sqrt(0.5 * (f2 + np.sqrt(np.maximum(f2 * f2 - 4.0 * J * J, 0.0))))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(smax > 0.0, J / smax, 0.0)


def cauchy_from_first_piola(F: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Cauchy stress ``sigma = P F^T / det F`` (docs/theory.md (11))."""
    J = np.linalg.det(F)
    return np.einsum("...iJ,...kJ->...ik", P, F) / J[..., None, None]


def cauchy_tangent(F: np.ndarray, P: np.ndarray, A: np.ndarray) -> np.ndarray:
    """``d sigma_ij / d F_kL`` of ``sigma = P F^T / det F`` from P and A (docs/theory.md (10)-(11)).

    ``(A_iJkL F_jJ + P_iL delta_jk) / J - sigma_ij F^{-1}_Lk``, shape (..., d, d, d, d).
    """
    J = np.linalg.det(F)[..., None, None, None, None]
    d = F.shape[-1]
    sigma = cauchy_from_first_piola(F, P)
    Finv = np.linalg.inv(F)
    dsig = np.einsum("...iJkL,...jJ->...ijkL", A, F)
    dsig = dsig + np.einsum("...iL,jk->...ijkL", P, np.eye(d))
    return dsig / J - np.einsum("...ij,...Lk->...ijkL", sigma, Finv)


def first_piola_from_cauchy(F: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """First Piola stress ``P = J sigma F^{-T}`` (docs/theory.md (11))."""
    J = np.linalg.det(F)
    Finv = np.linalg.inv(F)
    return J[..., None, None] * np.einsum("...ik,...Jk->...iJ", sigma, Finv)


def cauchy_from_pressure(p6: np.ndarray, dimension: int) -> np.ndarray:
    """Cauchy stress from a LAMMPS pressure vector ``[xx, yy, zz, xy, xz, yz]``.

    LAMMPS reports pressure positive in compression, so ``sigma = -p``.
    """
    p6 = np.asarray(p6, dtype=float)
    xx, yy, zz, xy, xz, yz = (p6[..., k] for k in range(6))
    if dimension == 2:
        rows = [[xx, xy], [xy, yy]]
    else:
        rows = [[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]]
    return -np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def rotate_first_piola(Q: np.ndarray, P: np.ndarray) -> np.ndarray:
    """``P(QF) = Q P(F)`` (objectivity, docs/theory.md §3)."""
    return np.einsum("...ia,...aJ->...iJ", Q, P)


def rotate_tangent(Q: np.ndarray, A: np.ndarray) -> np.ndarray:
    """``A(QF)[i,J,k,L] = Q_ia Q_kb A(F)[a,J,b,L]`` (docs/theory.md §3)."""
    return np.einsum("...ia,...kb,...aJbL->...iJkL", Q, Q, A)


def von_mises(sigma: np.ndarray) -> np.ndarray:
    """von Mises equivalent stress of a 2D (plane) or 3D Cauchy stress.

    In 2D the out-of-plane stress of the disc RVE is zero (no contact carries
    it), so the 2x2 tensor is embedded with ``sigma_33 = 0``.
    """
    sigma = np.asarray(sigma, dtype=float)
    if sigma.shape[-1] == 2:
        full = np.zeros(sigma.shape[:-2] + (3, 3))
        full[..., :2, :2] = sigma
        sigma = full
    dev = sigma - np.trace(sigma, axis1=-2, axis2=-1)[..., None, None] * np.eye(3) / 3.0
    return np.sqrt(1.5 * np.einsum("...ij,...ij->...", dev, dev))


def qr_positive(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split ``M = Q h`` with Q orthogonal and h upper triangular, diag(h) > 0.

    Used for the LAMMPS restricted-triclinic box ``F H = Q h`` (docs/theory.md §4).
    For ``det M > 0`` the factor Q is a proper rotation.
    """
    Q, h = np.linalg.qr(np.asarray(M, dtype=float))
    s = np.sign(np.diagonal(h, axis1=-2, axis2=-1)).copy()
    s[s == 0] = 1.0
    Q = Q * s[..., None, :]
    h = h * s[..., :, None]
    return Q, h
